"""Builds the C evaluation kernel; everything else is in pyproject.toml."""
from setuptools import Extension, setup

setup(
    ext_modules=[
        Extension(
            "vmdsl._kernel",
            sources=["vmdsl/_kernel.c"],
            extra_compile_args=["-O3", "-std=c99"],
        )
    ]
)
