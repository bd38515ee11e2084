"""The argument binder: a call site's arguments (positional, then named) matched to a
signature's parameters, defaults filled in, each value typed and accepted by its parameter.

Template ``use`` statements and component kinds (with their force laws' arguments) both bind
through :func:`bind`; they differ only in their :class:`Signature` (the words of the messages)
and in how each :class:`Parameter` accepts a value (types, dimensions, ranges).
"""

from __future__ import annotations

from typing import Callable, NamedTuple

from .. import ir
from .. import nodes as n
from ..diagnostics import did_you_mean
from ..ir import ERROR
from ..source import Span
from .report import Report
from .scope import Scope

Accept = Callable[[n.Arg, ir.E], "ir.E | None"]  # the bound value, or None after reporting why not


class Parameter(NamedTuple):
    """One parameter: its name; its default (None: the argument is required); ``words``, which
    gives its type for the missing-argument message ('a stiffness [N/m]'; a function, so that
    the words are only made for a message), None when the parameter itself is broken (already
    reported: it binds nothing and says nothing more); ``accept``."""

    name: str
    default: ir.E | None
    words: Callable[[], str] | None
    accept: Accept


class Signature(NamedTuple):
    """What a call site can bind, and the callee's words for the messages.

    ``text``: the signature shown ('linear(k, rest=0, deadband=0)'); ``callee``: who takes the
    arguments ('linear()', "template 'keeper'"); ``noun``: what a name names ('argument',
    'parameter'); ``too_many``: the message for an extra positional argument;
    ``unknown_hint``: the hint for an unknown name without a close one; ``needer`` and
    ``needed_at``: who needs a missing argument ("spring 'tip'") and where that is reported.
    """

    params: tuple[Parameter, ...]
    text: str
    callee: str
    noun: str
    too_many: str
    unknown_hint: str
    needer: str
    needed_at: Span


def bind(report: Report, typer, sig: Signature, args: tuple[n.Arg, ...], scope: Scope) -> dict[str, ir.E] | None:
    """The bound values by parameter name, or None after an error (all of them reported).
    Every argument is typed once, in order, before the parameters accept them. Emits: E205."""
    names = [p.name for p in sig.params]
    given: dict[str, tuple[n.Arg, ir.E]] = {}
    ok = True
    for i, arg in enumerate(args):
        if arg.name is None:
            if any(a.name for a in args[:i]):
                report.error("E205", "a positional argument after a named one", arg.span)
                ok = False
                continue
            if i >= len(names):
                report.error("E205", sig.too_many, arg.span)
                ok = False
                continue
            key = names[i]
        else:
            key = arg.name
            if key not in names:
                report.error("E205", f"{sig.callee} has no {sig.noun} '{key}'", arg.name_span,
                             hint=did_you_mean(key, names) or sig.unknown_hint)
                ok = False
                continue
        if key in given:
            report.error("E205", f"argument '{key}' given twice", arg.span)
            ok = False
            continue
        given[key] = (arg, typer.expr(arg.value, scope))
    bound: dict[str, ir.E] = {}
    for p in sig.params:
        if p.name not in given:
            if p.default is None:
                if p.words is not None:
                    report.error("E205", f"{sig.needer} needs argument '{p.name}' ({p.words()}): {sig.text}",
                                 sig.needed_at)
                ok = False
                continue
            bound[p.name] = p.default
            continue
        arg, e = given[p.name]
        value = None if e.type.kind == ERROR or p.words is None else p.accept(arg, e)
        if value is None:
            ok = False
            continue
        bound[p.name] = value
    return bound if ok else None


def argument_span(args: tuple[n.Arg, ...], names: list[str], name: str, fallback: Span) -> Span:
    """Where the argument for parameter ``name`` is written (by name or by position)."""
    for i, arg in enumerate(args):
        if arg.name == name or (arg.name is None and i < len(names) and names[i] == name):
            return arg.span
    return fallback
