"""vmdsl: a checked language for virtual-model controllers."""

__version__ = "0.1.0"
