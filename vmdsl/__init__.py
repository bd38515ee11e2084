"""vmdsl: a checked language for virtual-model controllers.

    import vmdsl
    mech = vmdsl.compile("mechanisms/rock_chop.vm", params="sim", overrides={"k2": "150 N/m"})
    ctx = mech.new_context(q0)
    tau = mech.step(ctx, t, q, dq)
    mech.save("rock_chop.vmp")   # the program a C/C++ host runs with vmdsl/kernel (docs/program.md)
"""

from __future__ import annotations

__version__ = "0.1.0"

__all__ = ["compile", "check", "CompileError", "__version__"]


class CompileError(Exception):
    """A .vm file (or its parameters) that cannot be compiled; ``diagnostics`` says why."""

    def __init__(self, diagnostics, message: str | None = None):
        from .diagnostics import render_all

        self.diagnostics = list(diagnostics)
        super().__init__(message or render_all(self.diagnostics))


def check(path, robot: str | None = None, import_path=()):
    """Parse and check a .vm file: a :class:`vmdsl.checker.CheckResult`. import_path:
    folders searched for imports before ``$VMDSL_IMPORT_PATH`` (docs/language.md, "Imports")."""
    from .checker import check as _check

    return _check(path, robot=robot, import_path=import_path)


def compile(path, *, robot: str | None = None, params: str | None = None, overrides=None,  # noqa: A001
            control_rate: float | None = None, import_path=(), dense: bool = False, checked=None):
    """Compile a .vm file into a :class:`vmdsl.runtime.Mechanism` (whose ``image`` is the
    program the C kernel runs, ``save(path)`` writes it as a .vmp).

    robot: another robot profile than the file's (name or path); params: a named parameter
    set; overrides: ``{"k2": "150 N/m"}`` or SI numbers, or ``["k2=150N/m"]``;
    control_rate: ticks per second [Hz] (default: the robot profile's, else 1000);
    import_path: folders searched for imports before ``$VMDSL_IMPORT_PATH``;
    dense: solve the virtual step as one dense block of all virtual DoFs instead of one block
    per group of coupled DoFs (the same result; the reference of tests and benchmarks);
    checked: the :class:`vmdsl.checker.CheckResult` of this file for this robot, when the caller
    has one (the file is then not parsed and checked again).
    Raises :class:`CompileError` with located diagnostics. The mechanism's ``warnings`` list the
    first tick's torques beyond the robot's limits at its start pose (W103, :mod:`vmdsl.startload`).
    """
    from .checker import check as _check
    from .lower import LoweringError, lower
    from .overrides import resolve_params
    from .robots import ProfileError, load_profile
    from .runtime import Mechanism, ParameterError
    from .startload import start_warnings

    result = checked if checked is not None else _check(path, robot=robot, import_path=import_path)
    errors = [d for d in result.diagnostics if d.severity == "error"]
    if errors or result.mechanism is None:
        raise CompileError(errors or result.diagnostics)
    mech = result.mechanism
    values, diags = resolve_params(mech, params, overrides)
    errors = [d for d in diags if d.severity == "error"]
    if errors:
        raise CompileError(errors)
    profile = None
    if mech.robot is not None:
        try:
            profile = load_profile(mech.robot.target)
        except ProfileError as exc:
            raise CompileError([], str(exc)) from None
    try:
        program = lower(mech, profile, dense=dense)
        mechanism = Mechanism(program, values, control_rate=control_rate)
        mechanism.new_context()  # validates parameter-dependent values once
        mechanism.warnings = start_warnings(mechanism)
    except ParameterError as exc:
        if exc.span is None:
            raise CompileError([], f"{path}: {exc}") from None
        from .diagnostics import Diagnostic

        raise CompileError([Diagnostic("E308", str(exc), exc.span)]) from None
    except LoweringError as exc:
        raise CompileError([], f"{path}: {exc}") from None
    return mechanism
