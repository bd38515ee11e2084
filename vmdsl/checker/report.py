"""Reporting for one check: each diagnostic once, with the notes of the template uses being
expanded, and the cascade bookkeeping that keeps one mistake from being reported again."""

from __future__ import annotations

from .. import ir
from ..diagnostics import Note, Reporter
from ..ir import T_ERROR, Var
from ..source import Span


def error_value(span: Span | None) -> ir.E:
    """The value of an expression that already produced a diagnostic: its type is ``error``,
    so whatever uses it reports nothing more."""
    return ir.Const(T_ERROR, Var.CONST, span, 0.0)


class Report:
    """The diagnostics of one check, collected into a :class:`vmdsl.diagnostics.Reporter`.

    ``error`` reports a diagnostic once per code, message and place, with the notes of the
    template uses being expanded (``notes``: "in 'use p3 = keeper(...)'"). The cascade
    bookkeeping keeps one mistake from being reported twice:

    - ``unresolved``: the names a failed import would have brought; their uses say nothing;
    - ``expansion_stopped``: E606 was reported; no more expansions and no follow-up errors;
    - ``pending``: warnings reported only when the file has no error (errors leave things
      unused or unconnected);
    - ``failed``: declarations (refs) whose value already produced a diagnostic, so that
      what needs that value (a ref's binding) says nothing more.
    """

    def __init__(self, reporter: Reporter):
        self.reporter = reporter
        self.reported: set[tuple] = set()
        self.notes: list[Note] = []
        self.unresolved: set[str] = set()
        self.expansion_stopped = False
        self.pending: list[tuple[str, str, Span]] = []
        self.failed: set[str] = set()

    def error(self, code: str, message: str, span: Span | None, hint: str | None = None,
              notes: tuple[Note, ...] = ()) -> None:
        key = (code, message, id(span.source) if span else None, span.start if span else None)
        if key in self.reported:
            return
        self.reported.add(key)
        self.reporter.error(code, message, span, hint=hint, notes=tuple(notes) + tuple(self.notes))

    @property
    def has_errors(self) -> bool:
        return self.reporter.has_errors
