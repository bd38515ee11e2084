"""Units and dimensions. A dimension is a vector of integer exponents of (kg, m, s); angles
are dimensionless, as in SI. Every literal is converted to SI when it is read.
"""

from __future__ import annotations

import functools
import math
import re
from dataclasses import dataclass


@dataclass(frozen=True, order=True)
class Dim:
    """Exponents of kilogram, metre and second."""

    kg: int = 0
    m: int = 0
    s: int = 0

    def __mul__(self, other: "Dim") -> "Dim":
        return Dim(self.kg + other.kg, self.m + other.m, self.s + other.s)

    def __truediv__(self, other: "Dim") -> "Dim":
        return Dim(self.kg - other.kg, self.m - other.m, self.s - other.s)

    def __pow__(self, k: int) -> "Dim":
        return Dim(self.kg * k, self.m * k, self.s * k)

    def root(self, k: int) -> "Dim | None":
        """The k-th root, or None when an exponent is not divisible by k."""
        if any(e % k for e in (self.kg, self.m, self.s)):
            return None
        return Dim(self.kg // k, self.m // k, self.s // k)

    @property
    def dimensionless(self) -> bool:
        return self == NONE

    def __str__(self) -> str:
        return format_dim(self)


NONE = Dim()
KG = Dim(kg=1)
M = Dim(m=1)
S = Dim(s=1)
N = Dim(1, 1, -2)
J = Dim(1, 2, -2)

# Derived dimensions people think in, by name: shown in messages and used by component specs.
LENGTH, MASS, TIME = M, KG, S
FORCE = N
ENERGY = J
STIFFNESS = N / M
DAMPING = N * S / M
VELOCITY = M / S
FREQUENCY = NONE / S

# unit name -> (factor to SI, dimension)
UNITS: dict[str, tuple[float, Dim]] = {
    "m": (1.0, M), "mm": (1e-3, M), "cm": (1e-2, M), "um": (1e-6, M), "km": (1e3, M),
    "kg": (1.0, KG), "g": (1e-3, KG), "mg": (1e-6, KG),
    "s": (1.0, S), "ms": (1e-3, S), "us": (1e-6, S), "min": (60.0, S),
    "N": (1.0, N), "kN": (1e3, N), "mN": (1e-3, N),
    "J": (1.0, J), "mJ": (1e-3, J),
    "W": (1.0, J / S), "mW": (1e-3, J / S),
    "Hz": (1.0, FREQUENCY), "kHz": (1e3, FREQUENCY),
    "rad": (1.0, NONE), "mrad": (1e-3, NONE), "deg": (math.pi / 180.0, NONE),
    "Pa": (1.0, N / M**2), "kPa": (1e3, N / M**2), "MPa": (1e6, N / M**2),
}

_ATOM = "|".join(sorted(UNITS, key=len, reverse=True))
# One unit expression, no spaces: atoms joined by * or /, each with an optional integer power.
UNIT_PATTERN = rf"(?:{_ATOM})(?:\^-?[0-9]+)?(?![A-Za-z0-9_])(?:[*/](?:{_ATOM})(?:\^-?[0-9]+)?(?![A-Za-z0-9_]))*"
_FACTOR_RE = re.compile(rf"([*/]?)({_ATOM})(?:\^(-?[0-9]+))?")


class UnitError(ValueError):
    pass


@functools.lru_cache(maxsize=1024)  # a file repeats its few units; the result is immutable
def parse_unit(text: str) -> tuple[float, Dim]:
    """``"N*s/m"`` -> (1.0, Dim(1, 0, -1)); operators apply left to right."""
    pos, factor, dim = 0, 1.0, NONE
    if not text:
        raise UnitError("empty unit")
    if text.startswith("1/"):  # as printed for pure denominators: 1/m/s
        pos = 1
    while pos < len(text):
        m = _FACTOR_RE.match(text, pos)
        if not m or (pos == 0 and m.group(1)) or (pos > 0 and not m.group(1)):
            raise UnitError(f"cannot read unit {text!r} at {text[pos:]!r}")
        op, name, power = m.group(1), m.group(2), int(m.group(3) or 1)
        f, d = UNITS[name]
        if op == "/":
            factor /= f**power
            dim = dim / d**power
        else:
            factor *= f**power
            dim = dim * d**power
        pos = m.end()
    return factor, dim


# Names shown for whole dimensions, preferred over a composition.
_NAMED: dict[Dim, str] = {
    NONE: "1", M: "m", KG: "kg", S: "s", N: "N", J: "J", J / S: "W", FREQUENCY: "Hz",
    STIFFNESS: "N/m", DAMPING: "N*s/m", VELOCITY: "m/s", M / S**2: "m/s^2",
    N * S: "N*s", N / M**2: "Pa", KG * M**2: "kg*m^2", M**2: "m^2", M**3: "m^3",
    J * S: "J*s", STIFFNESS / M: "N/m^2",
}


def format_dim(d: Dim) -> str:
    """The shortest readable unit for a dimension: ``N/m``, ``N*s/m``, ``kg``, ``m/s^2``."""
    if d in _NAMED:
        return _NAMED[d]
    candidates = [
        [("kg", d.kg), ("m", d.m), ("s", d.s)],
        [("N", d.kg), ("m", d.m - d.kg), ("s", d.s + 2 * d.kg)],
    ]
    best = min(candidates, key=lambda c: (sum(abs(e) for _, e in c), c[0][0] != "N"))
    return _compose(best)


def _compose(factors: list[tuple[str, int]]) -> str:
    num = [(u, e) for u, e in factors if e > 0]
    den = [(u, -e) for u, e in factors if e < 0]

    def part(items):
        return "*".join(u if e == 1 else f"{u}^{e}" for u, e in items)

    if not num and not den:
        return "1"
    text = part(num) if num else "1"
    for u, e in den:
        text += "/" + (u if e == 1 else f"{u}^{e}")
    return text


_WORDS: dict[Dim, str] = {
    M: "a length", KG: "a mass", S: "a time", N: "a force", J: "an energy",
    STIFFNESS: "a stiffness", DAMPING: "a damping", VELOCITY: "a velocity",
    NONE: "a dimensionless number", FREQUENCY: "a frequency", J / S: "a power",
}


def describe(d: Dim) -> str:
    """``[N/m]`` with a word for common dimensions: ``a stiffness [N/m]``."""
    word = _WORDS.get(d)
    return f"{word} [{format_dim(d)}]" if word else f"[{format_dim(d)}]"
