"""Scene and knife files are TOML with dotted keys checked against a schema: each key has a
default, a kind, a one-line description with its unit and a range check, so a wrong value is
reported with the file, the key, what fits and why (:class:`SceneError`).

    values = resolve("rock_chop.toml", SCHEMA, flatten(read_toml(path)), overrides)
"""

from __future__ import annotations

import difflib
import math
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from vmdsl import datapath


class SceneError(Exception):
    """A scene or knife file (or an override) is invalid; the message says why and what fits."""


@dataclass(frozen=True)
class Field:
    """One key of a TOML schema.

    default: value used when the file omits the key (None: the key is required);
    kind: ``float`` | ``int`` | ``str`` | ``bool`` | ``vec2`` | ``vec3`` | ``floats`` (a list of
    any length);
    doc: one line with the unit, shown in error messages;
    check: optional ``value -> error message or None``;
    unit: the SI unit of a number, as a .vm file writes it (``m``, ``rad``, ``N``; empty for a
    pure number), for values a scene provides to a mechanism's parameters.
    """

    default: object
    kind: str
    doc: str
    check: Callable[[object], str | None] | None = None
    unit: str = ""

    @property
    def si_unit(self) -> str:
        """The unit given, or that of its range check (:func:`within`)."""
        return self.unit or getattr(self.check, "unit", "")


def positive(v) -> str | None:
    return None if all(x > 0 for x in np.atleast_1d(v)) else "must be > 0"


def nonnegative(v) -> str | None:
    return None if all(x >= 0 for x in np.atleast_1d(v)) else "must be >= 0"


def within(lo: float, hi: float, unit: str, why: str, *, open_low: bool = False):
    """A range check for a number or every element of a list: ``lo <= v <= hi`` (``lo < v``
    with ``open_low``); the message gives the range, its unit and the reason for it."""

    def check(v):
        ok = all((lo < x if open_low else lo <= x) and x <= hi for x in np.atleast_1d(v))
        return None if ok else f"must be in {'(' if open_low else '['}{lo:g}, {hi:g}] {unit}: {why}"

    check.unit = unit
    return check


def flatten(table: dict, prefix: str = "") -> dict[str, object]:
    """``{"a": {"b": 1}}`` -> ``{"a.b": 1}`` (arrays are leaves)."""
    out: dict[str, object] = {}
    for key, value in table.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict):
            out.update(flatten(value, name + "."))
        else:
            out[name] = value
    return out


def unknown_key_message(where: str, key: str, valid: list[str]) -> str:
    close = difflib.get_close_matches(key, valid, n=1)
    hint = f" (did you mean {close[0]!r}?)" if close else ""
    return f"{where}: unknown key {key!r}{hint}; valid keys: {', '.join(valid)}"


def coerce(where: str, key: str, field: Field, value: object) -> object:
    """Check one value against its field; return it in canonical Python form."""

    def bad(msg: str) -> SceneError:
        return SceneError(f"{where}: {key} = {value!r} {msg} ({field.doc})")

    kind = field.kind
    if kind in ("float", "int"):
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise bad("must be a number")
        if kind == "int" and float(value) != int(value):
            raise bad("must be an integer")
        out: object = int(value) if kind == "int" else float(value)
        if not math.isfinite(float(out)):
            raise bad("must be finite")
    elif kind == "str":
        if not isinstance(value, str):
            raise bad("must be a string")
        out = value
    elif kind == "bool":
        if not isinstance(value, bool):
            raise bad("must be true or false")
        out = value
    elif kind in ("vec2", "vec3", "floats"):
        n = None if kind == "floats" else int(kind[-1])
        if (
            not isinstance(value, (list, tuple, np.ndarray))
            or (n is not None and len(value) != n)
            or any(isinstance(x, bool) or not isinstance(x, (int, float, np.number)) for x in value)
        ):
            raise bad(f"must be a list of {n} numbers" if n else "must be a list of numbers")
        out = tuple(float(x) for x in value)
        if not all(math.isfinite(x) for x in out):
            raise bad("must be finite")
    else:  # pragma: no cover - schema bug
        raise ValueError(f"unknown field kind {kind!r}")
    if field.check is not None:
        msg = field.check(out)
        if msg:
            raise bad(msg)
    return out


def resolve(
    where: str,
    schema: dict[str, Field],
    values: dict[str, object],
    overrides: dict[str, object] | None = None,
    override_where: str = "override",
) -> dict[str, object]:
    """Validate file values and overrides (both dotted) against ``schema``; fill defaults."""
    valid = list(schema)
    out: dict[str, object] = {}
    for source, table in ((where, values), (override_where, overrides or {})):
        for key, value in table.items():
            if key not in schema:
                raise SceneError(unknown_key_message(source, key, valid))
            out[key] = coerce(source, key, schema[key], value)
    for key, field in schema.items():
        if key not in out:
            if field.default is None:
                raise SceneError(f"{where}: missing key {key!r} ({field.doc})")
            out[key] = coerce(where, key, field, field.default)
    return out


def read_toml(path: Path) -> dict:
    try:
        return tomllib.loads(path.read_text())
    except OSError as exc:
        raise SceneError(f"cannot read {path}: {exc.strerror or exc}") from None
    except tomllib.TOMLDecodeError as exc:
        raise SceneError(f"{path}: {exc}") from None


def find_file(name_or_path: str | Path, kind: str, base: Path | None = None) -> Path:
    """A ``.toml`` path (relative to ``base`` or the working directory) or the name of a
    ``kind`` (``scene``, ``knife``) on the search path of :mod:`vmdsl.datapath`."""
    text = str(name_or_path)
    if text.endswith(".toml") or "/" in text or "\\" in text:
        candidates = [Path(text)]
        if base is not None and not Path(text).is_absolute():
            candidates.insert(0, base / text)
        for candidate in candidates:
            if candidate.is_file():
                return candidate.resolve()
        raise SceneError(f"{kind} file not found: {text}")
    found = datapath.find(kind, text)
    if found is None:
        raise SceneError(datapath.not_found(kind, text))
    return found
