"""Syntax tree -> checked mechanism (:mod:`vmdsl.ir`).

Resolves names (forward references are allowed) and imports, expands templates, types every
expression, checks dimensions and the robot binding, and reports *every* problem it finds.
``check(path)`` returns a :class:`CheckResult` (the mechanism or None, and the diagnostics);
it never raises for bad input.

The parts, each usable on its own:

- ``report``: diagnostics collected once each, with the cascade bookkeeping;
- ``scope``: symbols, scopes and what a name means (``Names``);
- ``typer``: the expression typer (``Typer.alone(reporter)`` needs no declarations), with
  ``operators`` (the operators' rules) and ``builtins`` (the builtin functions' table);
- ``binder``: arguments bound to a signature (template uses, component kinds);
- ``imports``: the names an import brings (where it leads is :mod:`vmdsl.loader`'s);
- one module per declaration kind: ``params``, ``places`` (frames, points, refs), ``masses``,
  ``components``, ``templates``, ``modes`` (modes and switch rules), ``samples`` (tables of
  samples from CSV files), ``ranges`` (values with paramsets and --set), ``warn`` (the warnings);
- ``core``: the driver (``Checker``).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Iterable

from .. import ir
from ..diagnostics import Diagnostic, DiagnosticError, Reporter
from ..loader import ImportRoots, Loader
from ..source import Source
from .core import Checker
from .templates import MAX_TEMPLATE_DECLARATIONS, MAX_TEMPLATE_DEPTH
from .warn import DEFAULT_CONTROL_RATE, OMEGA_H_LIMIT, control_rate, param_value, stiffness_warnings

__all__ = ["check", "CheckResult", "Checker", "control_rate", "param_value", "stiffness_warnings",
           "MAX_TEMPLATE_DECLARATIONS", "MAX_TEMPLATE_DEPTH", "OMEGA_H_LIMIT", "DEFAULT_CONTROL_RATE"]


@dataclass
class CheckResult:
    mechanism: ir.CheckedMechanism | None
    diagnostics: list[Diagnostic]

    @property
    def ok(self) -> bool:
        return self.mechanism is not None and not any(d.severity == "error" for d in self.diagnostics)


def check(path: str | Path, *, robot: str | None = None, display: str | None = None,
          text: str | None = None, import_path: Iterable[str | Path] = ()) -> CheckResult:
    """Check one file (or ``text`` given as that file). Never raises for bad input.
    import_path: folders searched for imports before ``$VMDSL_IMPORT_PATH`` (docs/language.md).
    Emits: E005."""
    try:
        return _check(path, robot, display, text, import_path)
    except RecursionError:
        reporter = Reporter()
        reporter.error("E005", "expressions are nested too deeply to check (thousands of levels)",
                       None, file=display or str(path),
                       hint="split the expression with 'let' definitions")
        return CheckResult(None, reporter.diagnostics)


def _check(path, robot, display, text, import_path) -> CheckResult:
    reporter = Reporter()
    path = Path(path)
    loader = Loader(reporter, ImportRoots.for_file(path, import_path))
    shown = display or str(path)
    if text is not None:
        from ..parser import parse

        source = Source(shown, text, path)
        try:
            module = parse(source)
        except DiagnosticError as exc:
            return CheckResult(None, exc.diagnostics)
    else:
        module = loader.load(path, shown)
    if module is None:
        return CheckResult(None, reporter.diagnostics)
    checker = Checker(loader, reporter, robot_override=robot)
    mech = checker.check_module(module, shown)
    return CheckResult(mech, reporter.diagnostics)
