"""Reading and parsing input files, and resolving imports inside the import roots.

Every way a file can be unusable (missing, a directory, a device or a pipe, unreadable,
binary, too large, not UTF-8, a syntax error) becomes a diagnostic; nothing here raises to
the user. A file is only opened when it is a regular file, never blocks (a FIFO swapped in
after the check is opened non-blocking and refused) and is read with a byte bound.

Imports resolve inside the import roots only (docs/language.md, "Imports"): the folder of the
checked file and below, the folders of ``$VMDSL_IMPORT_PATH`` (and the ``import_path`` of
:func:`vmdsl.checker.check`), and the library bundled with vmdsl (``vmdsl/library``).
Symlinks are resolved before the containment test, so a link cannot lead outside.
"""

from __future__ import annotations

import os
import stat
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable, Iterator

from . import nodes
from .diagnostics import DiagnosticError, Reporter
from .parser import parse
from .source import Source, Span

MAX_BYTES = 2_000_000  # [bytes] larger inputs are refused (E003)
IMPORT_PATH_ENV = "VMDSL_IMPORT_PATH"  # os.pathsep-separated folders searched for imports
LIBRARY = Path(__file__).resolve().with_name("library")  # the bundled .vm library ("lib/plane.vm")

_SPECIAL = ((stat.S_ISFIFO, "a named pipe (FIFO)"), (stat.S_ISCHR, "a character device"),
            (stat.S_ISBLK, "a block device"), (stat.S_ISSOCK, "a socket"))


def special_kind(mode: int) -> str | None:
    """What a file that is neither a regular file nor a directory is ("a character device")."""
    for test, words in _SPECIAL:
        if test(mode):
            return words
    return None if stat.S_ISREG(mode) or stat.S_ISDIR(mode) else "not a regular file"


def search_path(extra: Iterable[str | os.PathLike] = ()) -> list[Path]:
    """The user's import folders: ``extra`` first, then ``$VMDSL_IMPORT_PATH``, resolved."""
    entries = [*extra, *os.environ.get(IMPORT_PATH_ENV, "").split(os.pathsep)]
    return [Path(os.path.realpath(p)) for p in entries if str(p)]


@dataclass(frozen=True)
class ImportRoots:
    """The folders imports may read from, resolved (no symlinks), in search order."""

    main: Path | None  # the checked file's folder
    user: tuple[Path, ...] = ()
    library: Path = LIBRARY

    @classmethod
    def for_file(cls, path: Path | None, extra: Iterable[str | os.PathLike] = ()) -> "ImportRoots":
        folder = Path(path).parent if path is not None else Path.cwd()
        return cls(Path(os.path.realpath(folder)), tuple(search_path(extra)))

    @property
    def all(self) -> tuple[Path, ...]:
        return tuple(r for r in (self.main, *self.user, self.library) if r is not None)

    def describe(self) -> str:
        """The roots in words, without machine-specific absolute paths of vmdsl itself."""
        user = ", ".join(str(p) for p in self.user) if self.user else "unset"
        bundled = sorted(p.relative_to(self.library).as_posix() for p in self.library.rglob("*.vm"))
        return (f"the mechanism's folder and below, the folders of ${IMPORT_PATH_ENV} ({user}) and "
                f"vmdsl's library ({', '.join(bundled) or 'empty'})")

    def inside(self, real: Path, root: Path | None = None) -> bool:
        roots = (root,) if root is not None else self.all
        return any(real == r or r in real.parents for r in roots)


@dataclass(frozen=True)
class Resolved:
    """Where an import string leads: a file inside the roots (``path``), or why not (``code``)."""

    path: Path | None
    display: str
    code: str | None = None
    message: str = ""
    hint: str | None = None


def _shown(candidate: Path) -> str:
    """A path as diagnostics print it: relative to the working directory when below it."""
    try:
        return str(candidate.relative_to(Path.cwd()))
    except ValueError:
        return str(candidate)


@dataclass
class Loader:
    reporter: Reporter
    roots: ImportRoots | None = None
    max_bytes: int = MAX_BYTES
    _cache: dict[Path, nodes.Module | None] = field(default_factory=dict)

    # ------------------------------------------------------------ reading one file

    def read(self, path: Path, display: str, at: Span | None = None) -> Source | None:
        """The decoded text of a file, or None after reporting why it cannot be used.
        Emits: E001, E003, E002."""
        where = {"file": display} if at is None else {}
        code_span = at  # import errors point at the import statement

        def refuse(code: str, message: str) -> None:
            self.reporter.error(code, message, code_span, **where)

        try:
            info = os.stat(path)  # follows symlinks: the type of the target
            if stat.S_ISDIR(info.st_mode):
                refuse("E001", f"'{display}' is a directory, not a .vm file")
                return None
            kind = special_kind(info.st_mode)
            if kind is not None:
                refuse("E001", f"'{display}' is {kind}, not a .vm file; vmdsl reads regular files only")
                return None
            if info.st_size > self.max_bytes:
                refuse("E003", f"'{display}' is {info.st_size:,} bytes; the limit is {self.max_bytes:,}")
                return None
            data = self._read_bounded(path)
        except FileNotFoundError:
            refuse("E001", f"no such file: '{display}'")
            return None
        except PermissionError:
            refuse("E001", f"permission denied: '{display}'")
            return None
        except _NotRegular as exc:
            refuse("E001", f"'{display}' is {exc}, not a .vm file; vmdsl reads regular files only")
            return None
        except OSError as exc:
            refuse("E001", f"cannot read '{display}': {exc.strerror or exc}")
            return None
        if len(data) > self.max_bytes:  # it grew after the size check
            refuse("E003", f"'{display}' is more than {self.max_bytes:,} bytes; the limit is {self.max_bytes:,}")
            return None
        if b"\x00" in data:
            refuse("E002", f"'{display}' is a binary file, not .vm text")
            return None
        try:
            text = data.decode("utf-8")
        except UnicodeDecodeError as exc:
            refuse("E002", f"'{display}' is not UTF-8 text (byte {exc.start})")
            return None
        if text.startswith("\ufeff"):
            text = text[1:]
        return Source(display, text, path)

    def _read_bounded(self, path: Path) -> bytes:
        """At most max_bytes + 1 bytes of a regular file; never blocks (O_NONBLOCK, and the
        opened file's type is checked again: it may have been swapped since the stat)."""
        flags = os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_NOCTTY", 0) | getattr(os, "O_CLOEXEC", 0)
        fd = os.open(path, flags)
        try:
            kind = special_kind(os.fstat(fd).st_mode)
            if kind is not None:
                raise _NotRegular(kind)
            chunks, left = [], self.max_bytes + 1
            while left > 0:
                chunk = os.read(fd, min(left, 1 << 20))
                if not chunk:
                    break
                chunks.append(chunk)
                left -= len(chunk)
            return b"".join(chunks)
        finally:
            os.close(fd)

    def load(self, path: Path, display: str, at: Span | None = None) -> nodes.Module | None:
        key = Path(os.path.realpath(path))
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

    def quiet(self) -> "Loader":
        """A loader with the same roots that reports nowhere (for probing imported files)."""
        return Loader(Reporter(), self.roots, self.max_bytes)

    # ------------------------------------------------------------ imports

    def resolve_import(self, importer: Source, target: str) -> Resolved:
        """The file an import string names: relative to the importing file's folder, then to
        each user folder, then to the bundled library; the first that exists inside its root.
        An absolute path, or one that leads outside every root, is E607; none found is E600.
        Emits (as ``Resolved.code``, reported by the importing check): E607, E600."""
        roots = self.roots or ImportRoots.for_file(importer.path)
        if Path(target).is_absolute() or target.startswith("~"):
            return Resolved(None, target, "E607", f"cannot import '{target}': an import path is relative "
                            "to the import roots, not absolute",
                            hint=f"put the file below this mechanism's folder or add its folder to "
                            f"${IMPORT_PATH_ENV}")
        base = importer.path.parent if importer.path is not None else roots.main
        candidates = [(base, None)] + [(root, root) for root in (*roots.user, roots.library)]
        itself = Path(os.path.realpath(importer.path)) if importer.path is not None else None
        outside = False
        for folder, root in candidates:
            candidate = folder / target
            real = Path(os.path.realpath(candidate))
            if not roots.inside(real, root):
                outside = outside or os.path.lexists(candidate) or root is None
                continue
            if os.path.lexists(candidate) or real == itself:  # itself: checked from a text, a cycle
                shown = os.path.relpath(candidate) if root is None else _shown(candidate)
                return Resolved(candidate, shown)
        if outside:
            return Resolved(None, target, "E607", f"cannot import '{target}': it is outside the import roots",
                            hint=f"imports are read from {roots.describe()}")
        return Resolved(None, target, "E600", f"cannot import '{target}': no such file",
                        hint=f"searched {roots.describe()}")

    def imports_of(self, module: nodes.Module) -> Iterator[tuple[nodes.Import, Resolved]]:
        """The import statements of a parsed file, each with where it leads."""
        for sub in module.items:
            if isinstance(sub, nodes.Import):
                yield sub, self.resolve_import(module.source, sub.path)

    def import_cycle(self, path: Path, display: str, span: Span, stack: list) -> list | None:
        """The chain of imports from ``stack`` (``(resolved path, display, span)`` entries, the
        importing file last) through ``path`` that comes back to a file on the chain, or None.
        Files further down are parsed quietly: only their import statements are read here."""
        probe = self.quiet()
        finished: set[Path] = set()

        def visit(path: Path, display: str, span: Span, stack: list) -> list | None:
            key = path.resolve()
            if any(entry[0] == key for entry in stack):
                return stack + [(key, display, span)]
            if key in finished or not path.is_file():
                return None
            module = probe.load(path, display)
            for sub, target in probe.imports_of(module) if module is not None else ():
                if target.path is None:
                    continue
                found = visit(target.path, target.display, sub.path_span, stack + [(key, display, span)])
                if found is not None:
                    return found
            finished.add(key)
            return None

        return visit(path, display, span, stack)


class _NotRegular(OSError):
    """The opened file turned out not to be a regular file (raced with the stat)."""
