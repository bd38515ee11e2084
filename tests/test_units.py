"""Unit algebra: properties (hypothesis) and the table of units."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, strategies as st

from vmdsl.units import DAMPING, NONE, STIFFNESS, UNITS, Dim, UnitError, format_dim, parse_unit

exps = st.integers(min_value=-4, max_value=4)
dims = st.builds(Dim, exps, exps, exps)
atoms = st.sampled_from(sorted(UNITS))
powers = st.integers(min_value=-3, max_value=3).filter(lambda p: p != 0)


@given(dims, dims, dims)
def test_multiplication_is_an_abelian_group(a, b, c):
    assert (a * b) * c == a * (b * c)
    assert a * b == b * a
    assert a * NONE == a
    assert (a / a) == NONE
    assert a / b == a * (NONE / b)


@given(dims, st.integers(min_value=-3, max_value=3))
def test_powers_and_roots(d, k):
    assert d ** k == Dim(d.kg * k, d.m * k, d.s * k)
    assert (d * d).root(2) == d


@given(dims)
def test_formatted_dimension_parses_back(d):
    text = format_dim(d)
    if text == "1":
        return
    factor, back = parse_unit(text)
    assert back == d
    assert factor == pytest.approx(1.0)


@given(st.lists(st.tuples(st.sampled_from("*/"), atoms, powers), min_size=1, max_size=4))
def test_composed_units_multiply_factors_and_dimensions(parts):
    text, factor, dim = "", 1.0, NONE
    for i, (op, atom, p) in enumerate(parts):
        f, d = UNITS[atom]
        piece = atom if p == 1 else f"{atom}^{p}"
        if i == 0:
            text = piece
            factor, dim = f**p, d**p
        else:
            text += op + piece
            factor = factor * f**p if op == "*" else factor / f**p
            dim = dim * d**p if op == "*" else dim / d**p
    got_factor, got_dim = parse_unit(text)
    assert got_dim == dim
    assert math.isclose(got_factor, factor, rel_tol=1e-12)


@pytest.mark.parametrize("text,factor,dim", [
    ("N/m", 1.0, STIFFNESS), ("N*s/m", 1.0, DAMPING), ("mm", 1e-3, Dim(m=1)), ("g", 1e-3, Dim(kg=1)),
    ("ms", 1e-3, Dim(s=1)), ("Hz", 1.0, Dim(s=-1)), ("deg", math.pi / 180, NONE), ("kg*m^2", 1.0, Dim(1, 2, 0)),
    ("N*m/rad", 1.0, Dim(1, 2, -2)), ("m/s^2", 1.0, Dim(0, 1, -2)), ("cm", 1e-2, Dim(m=1)),
])
def test_known_units(text, factor, dim):
    f, d = parse_unit(text)
    assert d == dim and math.isclose(f, factor)


@pytest.mark.parametrize("bad", ["", "Nm", "N /m", "*N", "N//m", "parsec"])
def test_bad_units(bad):
    with pytest.raises(UnitError):
        parse_unit(bad)


@pytest.mark.parametrize("dim,text", [(STIFFNESS, "N/m"), (DAMPING, "N*s/m"), (Dim(kg=1), "kg"), (NONE, "1"),
                                      (Dim(1, 2, -2), "J"), (Dim(0, 1, -1), "m/s")])
def test_readable_names(dim, text):
    assert format_dim(dim) == text
