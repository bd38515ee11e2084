"""Reading and parsing input files, and resolving imports.

Every way a file can be unusable (missing, a directory, unreadable, binary, too large, not
UTF-8, a syntax error) becomes a diagnostic; nothing here raises to the user.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

from . import nodes
from .diagnostics import DiagnosticError, Note, Reporter
from .parser import parse
from .source import Source, Span

MAX_BYTES = 2_000_000  # [bytes] larger inputs are refused (E003)


@dataclass
class Loader:
    reporter: Reporter
    max_bytes: int = MAX_BYTES
    _cache: dict[Path, nodes.Module | None] = field(default_factory=dict)

    def read(self, path: Path, display: str, at: Span | None = None) -> Source | None:
        """The decoded text of a file, or None after reporting why it cannot be used."""
        where = {"file": display} if at is None else {}
        code_span = at  # import errors point at the import statement
        try:
            if path.is_dir():
                self.reporter.error("E001", f"'{display}' is a directory, not a .vm file", code_span, **where)
                return None
            size = path.stat().st_size
            if size > self.max_bytes:
                self.reporter.error("E003", f"'{display}' is {size:,} bytes; the limit is {self.max_bytes:,}",
                                    code_span, **where)
                return None
            data = path.read_bytes()
        except FileNotFoundError:
            self.reporter.error("E001", f"no such file: '{display}'", code_span, **where)
            return None
        except PermissionError:
            self.reporter.error("E001", f"permission denied: '{display}'", code_span, **where)
            return None
        except OSError as exc:
            self.reporter.error("E001", f"cannot read '{display}': {exc.strerror or exc}", code_span, **where)
            return None
        if b"\x00" in data:
            self.reporter.error("E002", f"'{display}' is a binary file, not .vm text", code_span, **where)
            return None
        try:
            text = data.decode("utf-8")
        except UnicodeDecodeError as exc:
            self.reporter.error("E002", f"'{display}' is not UTF-8 text (byte {exc.start})", code_span, **where)
            return None
        if text.startswith("\ufeff"):
            text = text[1:]
        return Source(display, text, path)

    def load(self, path: Path, display: str, at: Span | None = None) -> nodes.Module | None:
        key = path.resolve() if path.exists() else path
        if key in self._cache:
            return self._cache[key]
        source = self.read(path, display, at)
        module = None
        if source is not None:
            try:
                module = parse(source)
            except DiagnosticError as exc:
                self.reporter.extend(exc.diagnostics)
        self._cache[key] = module
        return module

    @staticmethod
    def resolve_import(importer: Source, target: str) -> tuple[Path, str]:
        """The path of an imported file (relative to the importing file) and its display name."""
        base = importer.path.parent if importer.path is not None else Path.cwd()
        path = (base / target)
        display = os.path.relpath(path) if not Path(target).is_absolute() else target
        return path, display


def cycle_note(chain: list[tuple[str, Span]]) -> list[Note]:
    return [Note(f"'{name}' is imported here", span) for name, span in chain]
