"""Text -> syntax tree. ``parse(source)`` returns a :class:`nodes.Module` or raises
:class:`DiagnosticError` with one located syntax error (parsing stops at the first one)."""

from __future__ import annotations

import functools
import re
from pathlib import Path
from typing import TYPE_CHECKING

from . import nodes as n
from .diagnostics import Diagnostic, DiagnosticError
from .source import Source, Span
from .units import UNIT_PATTERN, UNITS

if TYPE_CHECKING:  # lark is imported by the first parse that needs it: a cached tree needs none
    from lark import Lark, Token
    from lark.exceptions import UnexpectedInput

_GRAMMAR = Path(__file__).with_name("grammar.lark")

STATEMENT_KEYWORDS = (
    "robot", "import", "frame", "param", "let", "paramset", "point", "ref", "mass",
    "template", "use", "mode", "initial", "switch",
)


# keep_all_tokens instead of propagate_positions: the builder takes every node's extent
# from its first and last token, which is cheaper than lark's position propagation
_LARK_OPTIONS = dict(parser="lalr", lexer="contextual", keep_all_tokens=True, maybe_placeholders=False,
                     start=["start", "value"])


@functools.lru_cache(maxsize=1)
def _parser() -> Lark:
    """The LALR parser: built from the grammar (~140 ms) once per grammar and lark version, then
    loaded from the user's cache (~15 ms; :func:`cache_file`)."""
    from lark import Lark

    grammar = _GRAMMAR.read_text().replace("__UNIT__", UNIT_PATTERN.replace("/", "\\/"))
    path = cache_file(grammar)
    parser = _load_cached(path) if path is not None else None
    if parser is None:
        parser = Lark(grammar, **_LARK_OPTIONS)
        if path is not None:
            _write_private(path, parser.save)
    return parser


def cache_root() -> Path | None:
    """The user's cache folder of vmdsl: ``$VMDSL_CACHE_DIR`` (empty: no cache), else
    ``$XDG_CACHE_HOME/vmdsl``, else ``~/.cache/vmdsl``; None without a home."""
    import os

    root = os.environ.get("VMDSL_CACHE_DIR")
    if root is None:
        base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
        root = os.path.join(base, "vmdsl") if os.path.isabs(base) else ""
    return Path(root) if root else None


def cache_file(grammar: str) -> Path | None:
    """Where the parser built from ``grammar`` is cached, in :func:`cache_root`: named by a hash
    of the grammar, the options, lark's and Python's versions."""
    import hashlib
    import sys

    import lark

    root = cache_root()
    if root is None:
        return None
    key = repr((grammar, sorted(_LARK_OPTIONS.items()), lark.__version__, sys.version_info[:2]))
    return root / f"parser-{hashlib.sha256(key.encode()).hexdigest()[:24]}.pickle"


def _load_cached(path: Path) -> Lark | None:
    """The cached parser at ``path``, or None (missing, not this user's own, not a parser's
    data). Only plain data is unpickled (lark's tokens aside), so a changed file cannot run code."""
    import pickle

    from lark import Lark, Token

    class PlainData(pickle.Unpickler):
        def find_class(self, module, name):
            if (module, name) == ("lark.lexer", "Token"):
                return Token
            raise pickle.UnpicklingError(f"{module}.{name} in a parser cache")

    data = _unpickle_private(path, PlainData)
    try:
        return Lark.load(data) if data is not None else None
    except Exception:  # a foreign file's data: build the parser again
        return None


def _unpickle_private(path: Path, unpickler):
    """What ``unpickler(file).load()`` reads from ``path`` when it is this user's own file
    (:func:`_open_private`), else None (missing, foreign, truncated)."""
    f = _open_private(path)
    if f is None:
        return None
    with f:
        try:
            return unpickler(f).load()
        except Exception:
            return None


def _open_private(path: Path):
    """``path`` opened for reading when it is a regular file of this user that nobody else may
    write (checked on the open file, links not followed), else None."""
    import os
    import stat

    try:
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_NOFOLLOW", 0))
    except OSError:
        return None
    info = os.fstat(fd)
    owner = os.getuid() if hasattr(os, "getuid") else info.st_uid
    if not stat.S_ISREG(info.st_mode) or info.st_uid != owner or info.st_mode & 0o022:
        os.close(fd)
        return None
    return os.fdopen(fd, "rb")


def _write_private(path: Path, write) -> None:
    """``write(file)`` into ``path``, in a folder only this user may enter, the file replaced
    at once; nothing when it cannot be written (a read-only home, a full disk)."""
    import os
    import pickle
    import tempfile

    tmp = None
    try:
        path.parent.mkdir(mode=0o700, parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=".vmdsl-", suffix=".tmp")
        with os.fdopen(fd, "wb") as f:
            write(f)
        os.replace(tmp, path)
    except (OSError, pickle.PicklingError):
        if tmp is not None:
            Path(tmp).unlink(missing_ok=True)


# ---------------------------------------------------------------- syntax trees of files, cached

#: The modules whose code decides a file's syntax tree (with the grammar): a cached tree is
#: used only if they are the ones that made it.
_TREE_CODE = ("grammar.lark", "parser.py", "nodes.py", "source.py", "units.py")


@functools.lru_cache(maxsize=1)
def _tree_code() -> str:
    """A hash of the code that makes syntax trees: :data:`_TREE_CODE`, lark's ``__init__.py``
    (its version; read, not imported), Python's version."""
    import hashlib
    import importlib.util
    import sys

    h = hashlib.sha256(repr(sys.version_info[:2]).encode())
    paths = [Path(__file__).with_name(name) for name in _TREE_CODE] + [Path(importlib.util.find_spec("lark").origin)]
    for path in paths:
        h.update(path.read_bytes())
    return h.hexdigest()


def _tree_file(source: Source) -> Path | None:
    """Where the syntax tree of the file ``source`` names is cached (one entry a file name)."""
    import hashlib

    root = cache_root()
    if root is None:
        return None
    return root / "trees" / f"{hashlib.sha256((source.name + _tree_code()).encode()).hexdigest()[:32]}.pickle"


def _text_key(source: Source) -> str:
    import hashlib

    return hashlib.sha256(source.text.encode()).hexdigest()


def _cached_tree(source: Source, path: Path) -> n.Module | None:
    """The cached tree of ``source`` (its spans in ``source``), or None: no entry for its name,
    another text, not this user's own file. Only syntax-tree classes are unpickled."""
    import pickle

    class TreeData(pickle.Unpickler):
        def persistent_load(self, pid):
            if pid == "source":
                return source
            raise pickle.UnpicklingError(f"reference {pid!r} in a syntax-tree cache")

        def find_class(self, module, name):
            if module == "vmdsl.nodes" and isinstance(getattr(n, name, None), type) and name[0].isupper():
                return getattr(n, name)
            if (module, name) == ("vmdsl.source", "Span"):
                return Span
            raise pickle.UnpicklingError(f"{module}.{name} in a syntax-tree cache")

    got = _unpickle_private(path, TreeData)
    if not (isinstance(got, tuple) and len(got) == 2):  # missing, truncated or foreign: parse again
        return None
    text_key, module = got
    return module if text_key == _text_key(source) and isinstance(module, n.Module) else None


#: The trees kept at most (the files parsed last): ~30 kB each.
TREE_ENTRIES = 200


def _save_tree(source: Source, module: n.Module, path: Path) -> None:
    """Cache ``module``, the tree of ``source``, at ``path``; the oldest entries beyond
    :data:`TREE_ENTRIES` are removed."""
    import pickle

    class TreePickler(pickle.Pickler):
        def persistent_id(self, obj):  # the spans' source is the caller's, not a copy
            return "source" if obj is source else None

    _write_private(path, lambda f: TreePickler(f, protocol=pickle.HIGHEST_PROTOCOL).dump((_text_key(source), module)))
    try:
        entries = sorted(path.parent.glob("*.pickle"), key=lambda p: p.stat().st_mtime)
        for old in entries[:-TREE_ENTRIES]:
            old.unlink()
    except OSError:  # a folder that cannot be listed, an entry removed meanwhile
        pass


def parse(source: Source, start: str = "start"):
    """``source`` as a syntax tree (a :class:`nodes.Module`; with ``start="value"`` one
    expression). A file's tree is kept in the user's cache (:func:`cache_root`) and used again
    while its text and vmdsl's parser are the same (~1 ms against ~40 ms)."""
    path = _tree_file(source) if start == "start" else None
    if path is not None:
        cached = _cached_tree(source, path)
        if cached is not None:
            return cached
    module = _parse(source, start)
    if path is not None:
        _save_tree(source, module, path)
    return module


def _parse(source: Source, start: str):
    if start == "value":
        plain = _plain_number(source)
        if plain is not None:
            return plain
    from lark import Token
    from lark.exceptions import UnexpectedInput

    parser = _parser()
    try:
        tree = parser.parse(source.text, start=start)
    except UnexpectedInput as exc:
        diag = _misspelt_unit(source, exc) or _syntax_diagnostic(source, exc, parser)
        if diag.code in ("E100", "E102") and diag.hint is None:
            diag = _explain_stray_unit(source, parser, start, diag)
        raise DiagnosticError([diag]) from None
    return _Build(source, Token).transform(tree)


#: The grammar's NUMBER (tests/test_startup.py keeps them equal) and UNIT, as lark's lexer
#: matches them (the first alternative that matches, not the longest).
_NUMBER = re.compile(r"(?:[0-9]+(?:\.(?!\.)[0-9]*)?|\.[0-9]+)(?:[eE][+-]?[0-9]+)?")
_UNIT = re.compile(UNIT_PATTERN)
_BLANKS = re.compile(r"[ \t]*")


def _plain_number(source: Source) -> n.Number | None:
    """A value that is one number with an optional unit (``0.42 m``, what a scene provides),
    as the grammar's ``number`` rule builds it, without lark; None for anything else."""
    text = source.text
    at = _BLANKS.match(text).end()
    if not "0" <= text[at:at + 1] <= "9":
        return None
    number = _NUMBER.match(text, at)
    unit = _UNIT.match(text, _BLANKS.match(text, number.end()).end())
    last = unit or number
    if _BLANKS.match(text, last.end()).end() != len(text):
        return None
    return n.Number(source.span(at, last.end()), float(number.group()), unit.group() if unit else None,
                    source.span(unit.start(), unit.end()) if unit else None)


def parse_expression(text: str, name: str = "<value>") -> tuple[n.Expr, Source]:
    """Parse one value (``150 N/m``, ``(0, 0.6, 0.4) m``)."""
    source = Source(name, text)
    return parse(source, start="value"), source


# ---------------------------------------------------------------- syntax errors

_AFTER_VALUE = re.compile(r"(?:[0-9]|\))[ \t]*([A-Za-z][A-Za-z0-9_]*(?:[*/^][A-Za-z0-9_-]+)*)")


def _misspelt_unit(source: Source, exc: UnexpectedInput) -> Diagnostic | None:
    """A word right after a number or ')' that is not a unit, on the line of the error or the
    one before: ``30 Nm``. The grammar reads it as the start of a component, so the parser
    only fails later; name the real mistake instead. Emits: E103."""
    from lark.exceptions import UnexpectedCharacters

    from .components import CATEGORIES

    if isinstance(exc, UnexpectedCharacters):
        return None
    tok = getattr(exc, "token", None)
    pos = tok.start_pos if tok is not None and tok.start_pos is not None else len(source.text)
    if tok is None or tok.type == "$END":
        pos = len(source.text)
    line_start = source.text.rfind("\n", 0, max(source.text.rfind("\n", 0, pos), 0)) + 1
    window = source.text[line_start:pos + 1]
    for m in reversed(list(_AFTER_VALUE.finditer(window))):
        word = m.group(1)
        head = re.split(r"[*/^]", word)[0]
        if head in CATEGORIES or head in STATEMENT_KEYWORDS or head in _WORDS:
            continue
        if _is_unit(word):
            continue
        start = line_start + m.start(1)
        if start >= pos:  # the unexpected token itself: the parser's message is the right one
            continue
        close = _suggest_unit(word)
        hint = (close + " " if close else "") + "units: " + " ".join(UNITS) + \
            "; combine them with * / ^ and no spaces, e.g. N*s/m"
        return Diagnostic("E103", f"unknown unit '{word}'", source.span(start, start + len(word)), hint=hint)
    return None


_VALUE_END = {"RPAR", "NUMBER", "UNIT", "NAME"}


def _explain_stray_unit(source: Source, parser: Lark, start: str, diag: Diagnostic) -> Diagnostic:
    """A unit name after a value that cannot take one (``(1) m``, ``p.z m``, ``30 N/m m``) is
    read as the category of a new component statement, so the parser only fails a few tokens
    later; add a hint naming the stray unit."""
    from lark.exceptions import UnexpectedInput

    ip = parser.parse_interactive(source.text, start=start)
    prev = suspect = None
    try:
        for tok in ip.iter_parse():  # each token before it is fed
            if "ROBOT" in ip.choices():  # a new statement may start at this token
                suspect = None
                if (tok.type == "NAME" and str(tok) in UNITS and prev is not None and prev.type in _VALUE_END
                        and prev.line == tok.line):
                    suspect = (tok, prev)
            prev = tok
        ip.feed_eof(prev)
    except UnexpectedInput:
        pass
    if suspect is None:
        return diag
    tok, prev = suspect
    unit = str(tok)
    if prev.type == "UNIT":
        hint = f"units are written without spaces: '{prev}*{unit}'"
    else:
        hint = (f"a unit only follows a number, a vector (x, y, z) or a point in a frame; "
                f"to give another value a unit, multiply: (...) * 1 {unit}")
    where = f"the unit '{unit}' at {tok.line}:{tok.column} is read as the start of a new statement"
    return Diagnostic(diag.code, diag.message, diag.span, notes=diag.notes, hint=f"{where}; {hint}")


def _is_unit(word: str) -> bool:
    from .units import UnitError, parse_unit

    try:
        parse_unit(word)
        return True
    except UnitError:
        return False


def _suggest_unit(word: str) -> str | None:
    """``"did you mean 'N*s/m'?"`` for ``Ns/m``: each unknown factor of a unit expression run
    together (``Nm`` -> ``N*m``) or misspelt (``Deg`` -> ``deg``); None when nothing fits."""
    import difflib  # only when needed: it is slow to import

    parts = re.split(r"([*/])", word)
    fixed = []
    for part in parts:
        atom, _, power = part.partition("^")
        if part in ("*", "/") or atom in UNITS:
            fixed.append(part)
            continue
        close = _split_units(atom) or next(iter(difflib.get_close_matches(atom, list(UNITS), n=1, cutoff=0.6)),
                                           None)
        if close is None:
            lowered = {u.lower(): u for u in UNITS}
            close = lowered.get(atom.lower())
        if close is None:
            return None
        fixed.append(close + (f"^{power}" if power else ""))
    joined = "".join(fixed)
    return f"did you mean '{joined}'?" if joined != word and _is_unit(joined) else None


def _split_units(word: str) -> str | None:
    """'Nm' -> 'N*m', 'Ns' -> 'N*s': a word that is unit names run together."""
    best: dict[int, list[str]] = {0: []}
    for i in range(len(word)):
        if i not in best:
            continue
        for unit in UNITS:
            if word.startswith(unit, i) and i + len(unit) not in best:
                best[i + len(unit)] = best[i] + [unit]
    parts = best.get(len(word))
    return "*".join(parts) if parts and len(parts) > 1 else None


_WORDS = {"from", "to", "on", "in", "at", "near", "when", "priority", "dwell", "by", "and", "or",
          "not", "free", "slides", "along"}

_READABLE = {
    "NAME": "a name", "NUMBER": "a number", "STRING": 'a string ("...")', "UNIT": "a unit",
    "BLANK": "'_'", "$END": "the end of the file",
}


def _terminal_text(name: str, parser: Lark) -> str:
    if name in _READABLE:
        return _READABLE[name]
    for term in parser.terminals:
        if term.name == name:
            if term.pattern.type == "str":
                return f"'{term.pattern.value}'"
            break
    return name.lower()


_VALUE_START = {"NAME", "NUMBER", "LPAR", "MINUS"}


def _describe_expected(expected: set[str], parser: Lark) -> str:
    if _VALUE_START <= expected:
        rest = expected - _VALUE_START - {"PLUS", "BLANK", "NOT"}
        extra = [_terminal_text(t, parser) for t in sorted(rest)]
        return "expected a value (a number, a name, '(' ...)" + (" or " + ", ".join(extra) if extra else "")
    names = sorted(expected)
    keywords = [t for t in names if t.lower() in STATEMENT_KEYWORDS]
    if len(keywords) >= 6:
        others = [t for t in names if t not in keywords]
        parts = [_terminal_text(t, parser) for t in others if t != "SEMICOLON"]
        statement = "a statement (robot, frame, param, point, mass, a component, mode, switch, ...)"
        parts = [p for p in parts if p != "a name"]
        if len(parts) > 8:
            parts = parts[:8] + ["..."]
        return "expected " + ", ".join(parts + [statement])
    texts = [_terminal_text(t, parser) for t in names]
    if len(texts) > 8:
        texts = texts[:8] + ["..."]
    return "expected " + (texts[0] if len(texts) == 1 else "one of " + ", ".join(texts))


def _syntax_diagnostic(source: Source, exc: UnexpectedInput, parser: Lark) -> Diagnostic:
    """The diagnostic for lark's exception: an unexpected character, the end of the file, a
    misspelt unit, or an unexpected token with what was expected there.
    Emits: E101, E102, E103, E100."""
    from lark.exceptions import UnexpectedCharacters, UnexpectedEOF, UnexpectedToken

    if isinstance(exc, UnexpectedCharacters):
        pos = exc.pos_in_stream
        ch = source.text[pos] if pos < len(source.text) else ""
        shown = repr(ch) if ch and not ch.isprintable() else f"'{ch}'"
        hint = {"'": "strings use double quotes", "\u00b5": "write micro as 'u': 5 um, 20 us",
                "\u03bc": "write micro as 'u': 5 um, 20 us", "\u00b7": "units multiply with '*': N*m",
                "\u00d7": "multiply with '*'", "\u2212": "write minus as '-'"}.get(ch)
        return Diagnostic("E101", f"unexpected character {shown}", source.span(pos, pos + 1), hint=hint)
    if isinstance(exc, UnexpectedEOF) or (isinstance(exc, UnexpectedToken) and exc.token.type == "$END"):
        expected = set(getattr(exc, "expected", []) or [])
        last = getattr(exc, "token", None)  # lark's $END token borrows the last token's position
        end = last.end_pos if last is not None and last.end_pos else len(source.text.rstrip())
        message = "unexpected end of file" + ("; " + _describe_expected(expected, parser) if expected else "")
        return Diagnostic("E102", message, source.span(max(end - 1, 0), end))
    assert isinstance(exc, UnexpectedToken)
    tok = exc.token
    start = tok.start_pos if tok.start_pos is not None else 0
    span = source.span(start, start + len(str(tok)))
    shown = f"'{tok}'" if tok.type not in ("NAME", "NUMBER", "STRING") else f"{_READABLE[tok.type][2:]} '{tok}'"
    expected = set(exc.expected or [])
    before = source.text[:start].rstrip(" \t")
    if tok.type == "NAME" and (("UNIT" in expected and before[-1:] in (")", "[")) or before[-1:].isdigit()) \
            and str(tok) not in _WORDS and str(tok) not in STATEMENT_KEYWORDS:
        word = re.match(r"[A-Za-z_][A-Za-z0-9_]*(?:[*/^][A-Za-z0-9_-]+)*", source.text[start:]).group(0)
        close = _suggest_unit(word)
        return Diagnostic("E103", f"unknown unit '{word}'", source.span(start, start + len(word)),
                          hint=(close + " " if close else "") + "units: " + " ".join(UNITS) +
                          "; combine them with * / ^ and no spaces")
    message = f"unexpected {shown}; {_describe_expected(expected, parser)}"
    hint = None
    if tok.type == "NAME" and str(tok) in UNITS and "UNIT" not in expected:
        hint = "a unit goes right after a number, a vector or a point: '30 N/m', '(0, 0.2, 0) m'"
    elif tok.type == "NAME" and str(tok) == "between":
        hint = "components attach with 'from A to B' or 'on <coordinate>'"
    elif tok.type == "NAME" and str(tok) in ("and", "or") and "EQUAL" not in expected:
        hint = None
    elif _dangling_line(source, start) is not None:
        line, op = _dangling_line(source, start)
        hint = f"line {line} ends with '{op}' and its value is missing, so this line is read as that value"
    elif str(tok) in ("<", "<=", ">", ">=", "==", "!=") and re.search(r"[<>]|==|!=", before[before.rfind("\n") + 1:]):
        hint = "comparisons do not chain: write 'a < b and b < c'"
    elif str(tok) == "=" and "__ANON_3" in expected:
        hint = "compare with '==' (a single '=' defines a name)"
    return Diagnostic("E100", message, span, hint=hint)


def _dangling_line(source: Source, pos: int) -> tuple[int, str] | None:
    """(line, operator) when the last line with code before the one holding ``pos`` ends with
    '=' or an arithmetic operator: a statement left without its value."""
    line = source.line_col(pos)[0]
    for prev in range(line - 1, 0, -1):
        code = re.sub(r"#[^\n]*", "", source.line_text(prev)).rstrip()
        if code:
            m = re.search(r"(=|\+|-|\*|/|\^)$", code)
            return (prev, m.group(1)) if m and not code.endswith(("==", "<=", ">=", "!=", "->")) else None
    return None


# ---------------------------------------------------------------- tree -> nodes


def _tok_span(source: Source, tok: Token) -> Span:
    return source.span(tok.start_pos, tok.end_pos)


class _Initial:
    """The ``initial`` marker of a mode statement, with its extent."""

    def __init__(self, span):
        self.span = span


# terminals that carry content; every other token (keywords, punctuation) only marks extent
_CONTENT = frozenset({"NAME", "NUMBER", "STRING", "UNIT", "BLANK"})


class _Extent:
    """Where a rule's tokens start and end (what lark's ``meta`` would give)."""

    __slots__ = ("start_pos", "end_pos", "empty")

    def __init__(self, start, end):
        self.start_pos, self.end_pos, self.empty = start, end, start is None


def _bounds(c, token, outer=None):
    if isinstance(c, token):
        return (c.start_pos, c.end_pos) if c.start_pos is not None else None
    if outer and id(c) in outer:  # a parenthesised expression: its extent includes ( )
        return outer[id(c)]
    span = getattr(c, "span", None)
    if isinstance(span, Span):
        return span.start, span.end
    if isinstance(c, (list, tuple)):
        first = last = None
        for x in c:
            b = _bounds(x, token, outer)
            if b is not None:
                first = b if first is None else first
                last = b
        return (first[0], last[1]) if first is not None else None
    return None


class _Build:
    """lark's tree -> nodes, bottom up (as a lark ``Transformer`` without token callbacks: one
    method per rule, given the rule's extent and its children that carry content)."""

    def __init__(self, source: Source, token: type):
        self.src, self.token = source, token  # token: lark's Token class
        self.outer: dict[int, tuple[int, int]] = {}  # id(expression) -> extent with its parentheses

    def transform(self, tree):
        return self._call_userfunc(tree, [self.transform(c) if hasattr(c, "children") else c for c in tree.children])

    def _call_userfunc(self, tree, new_children=None):
        children = tree.children if new_children is None else new_children
        extent = _bounds(children, self.token, self.outer)
        meta = _Extent(*extent) if extent else _Extent(None, None)
        kept = [c for c in children if not isinstance(c, self.token) or c.type in _CONTENT]
        return getattr(self, tree.data)(meta, kept)

    def _span(self, meta) -> Span:
        if meta.empty:
            return self.src.span(0, 0)
        return self.src.span(meta.start_pos, meta.end_pos)

    def atom(self, meta, ch):  # ( expr ): the expression keeps its span; its parent's includes ( )
        self.outer[id(ch[0])] = (meta.start_pos, meta.end_pos)
        return ch[0]

    def _t(self, tok: Token) -> Span:
        return _tok_span(self.src, tok)

    # statements
    def value(self, meta, ch):
        return ch[0]

    def start(self, meta, items):
        return n.Module(self.src, [i for i in items if isinstance(i, n.Stmt)])

    def empty(self, meta, _):
        return None

    def robot_stmt(self, meta, ch):
        target = ch[-1]
        binding = ch[0] if len(ch) == 2 else (target if target.type == "NAME" else None)
        is_path = target.type == "STRING"
        bname = str(binding) if binding is not None else "robot"
        bspan = self._t(binding) if binding is not None else self._t(target)
        tval = str(target)[1:-1] if is_path else str(target)
        return n.Robot(self._span(meta), bname, bspan, tval, self._t(target), is_path)

    def import_stmt(self, meta, ch):
        names = tuple((str(t), self._t(t)) for t in ch[:-1])
        return n.Import(self._span(meta), names, str(ch[-1])[1:-1], self._t(ch[-1]))

    def frame_stmt(self, meta, ch):
        return n.FrameDecl(self._span(meta), str(ch[0]), self._t(ch[0]), ch[1])

    def param_stmt(self, meta, ch):
        lower = upper = None
        if len(ch) == 3:
            lower, upper = ch[2]
        return n.ParamDecl(self._span(meta), str(ch[0]), self._t(ch[0]), ch[1], lower, upper)

    def bounds(self, meta, ch):
        return (ch[0], ch[1])

    def let_stmt(self, meta, ch):
        return n.LetDecl(self._span(meta), str(ch[0]), self._t(ch[0]), ch[1])

    def paramset_stmt(self, meta, ch):
        return n.ParamSet(self._span(meta), str(ch[0]), self._t(ch[0]), tuple(ch[1:]))

    def assign(self, meta, ch):
        return n.Assign(str(ch[0]), self._t(ch[0]), ch[1])

    def point_stmt(self, meta, ch):
        return n.PointDecl(self._span(meta), str(ch[0]), self._t(ch[0]), ch[1])

    def integral_stmt(self, meta, ch):
        lower, upper = ch[2] if len(ch) > 2 else (None, None)
        return n.IntegralDecl(self._span(meta), str(ch[0]), self._t(ch[0]), ch[1], lower, upper)

    def samples_stmt(self, meta, ch):
        return n.SamplesDecl(self._span(meta), str(ch[0]), self._t(ch[0]), str(ch[1])[1:-1], self._t(ch[1]))

    def ref_stmt(self, meta, ch):
        return n.RefDecl(self._span(meta), str(ch[0]), self._t(ch[0]), ch[1] if len(ch) > 1 else None)

    def mass_stmt(self, meta, ch):
        at = near = None
        for extra in ch[3:]:
            if extra[0] == "at":
                at = extra[1]
            else:
                near = extra[1]
        return n.MassDecl(self._span(meta), str(ch[0]), self._t(ch[0]), ch[1], ch[2], at, near)

    def free(self, meta, ch):
        return n.Motion("free", ch[0], self._span(meta))

    def along(self, meta, ch):
        return n.Motion("along", ch[0], self._span(meta))

    def within(self, meta, ch):
        return n.Motion("within", ch[0], self._span(meta))

    def at_clause(self, meta, ch):
        return ("at", ch[0])

    def near_clause(self, meta, ch):
        return ("near", ch[0])

    def component_stmt(self, meta, ch):
        cat, name, kind = ch[0], ch[1], ch[2]
        args = ch[3] if len(ch) == 5 else ()
        return n.ComponentDecl(self._span(meta), str(name), self._t(name), str(cat), self._t(cat),
                               str(kind), self._t(kind), tuple(args), ch[-1])

    def between(self, meta, ch):
        return n.Attach("between", (ch[0], ch[1]), self._span(meta))

    def on(self, meta, ch):
        return n.Attach("on", (ch[0],), self._span(meta))

    def template_stmt(self, meta, ch):
        name, rest = ch[0], ch[1:]
        params: tuple = ()
        if rest and isinstance(rest[0], list):
            params, rest = tuple(rest[0]), rest[1:]
        body = tuple(s for s in rest if isinstance(s, n.Stmt))
        return n.TemplateDecl(self._span(meta), str(name), self._t(name), params, body)

    def tparams(self, meta, ch):
        return list(ch)

    def tparam(self, meta, ch):
        name, rest = ch[0], ch[1:]
        typ = next((c for c in rest if isinstance(c, n.TypeSpec)), None)
        default = next((c for c in rest if isinstance(c, n.Expr)), None)
        return n.TemplateParam(str(name), self._t(name), typ, default)

    def t_point(self, meta, ch):
        return n.TypeSpec("point", None, self._span(meta))

    def t_frame(self, meta, ch):
        return n.TypeSpec("frame", None, self._span(meta))

    def t_name(self, meta, ch):
        return n.TypeSpec(str(ch[0]), None, self._span(meta))

    def t_dim(self, meta, ch):
        return n.TypeSpec("dim", str(ch[0]), self._span(meta))

    def t_dimless(self, meta, ch):
        return n.TypeSpec("dim", None if str(ch[0]) == "1" else "?" + str(ch[0]), self._span(meta))

    def use_stmt(self, meta, ch):
        repeat = ch.pop() if isinstance(ch[-1], n.Repeat) else None
        args = ch[2] if len(ch) == 3 else ()
        return n.UseDecl(self._span(meta), str(ch[0]), self._t(ch[0]), str(ch[1]), self._t(ch[1]), tuple(args),
                         repeat)

    def repeat(self, meta, ch):
        name, first, last = ch
        return n.Repeat(self._span(meta), str(name), self._t(name), str(first), self._t(first), str(last),
                        self._t(last))

    def initial(self, meta, ch):
        return _Initial(self._span(meta))

    def mode_stmt(self, meta, ch):
        initial = bool(ch) and isinstance(ch[0], _Initial)
        rest = ch[1:] if initial else ch
        name = rest[0]
        body = tuple(rest[1]) if len(rest) > 1 else ()
        return n.ModeDecl(self._span(meta), str(name), self._t(name), initial, body)

    def mode_body(self, meta, ch):
        return list(ch)

    def bind(self, meta, ch):
        return n.Bind(self._span(meta), str(ch[0]), self._t(ch[0]), ch[1])

    def dotted(self, meta, ch):
        return (".".join(str(t) for t in ch), self.src.span(ch[0].start_pos, ch[-1].end_pos))

    def enable(self, meta, ch):
        name, span = ch[0]
        return n.Toggle(self._span(meta), True, name, span)

    def disable(self, meta, ch):
        name, span = ch[0]
        return n.Toggle(self._span(meta), False, name, span)

    def switch_stmt(self, meta, ch):
        source, target, guard, rest = ch[0], ch[1], ch[2], ch[3:]
        priority = dwell = None
        actions: tuple = ()
        for r in rest:
            if isinstance(r, tuple) and r[0] == "priority":
                priority = r[1]
            elif isinstance(r, tuple) and r[0] == "dwell":
                dwell = r[1]
            elif isinstance(r, list):
                actions = tuple(r)
        return n.SwitchDecl(self._span(meta), str(source), self._t(source), str(target), self._t(target),
                            guard, priority, dwell, actions)

    def priority(self, meta, ch):
        return ("priority", ch[0])

    def dwell(self, meta, ch):
        return ("dwell", ch[0])

    def action_block(self, meta, ch):
        return list(ch)

    def shift(self, meta, ch):
        return n.Shift(self._span(meta), str(ch[0]), self._t(ch[0]), ch[1])

    def set_param(self, meta, ch):
        return n.SetParam(self._span(meta), str(ch[0]), self._t(ch[0]), ch[1], ch[2] if len(ch) > 2 else None)

    def every(self, meta, ch):
        return n.Every(self._span(meta), str(ch[0]), self._t(ch[0]), str(ch[1]), self._t(ch[1]))

    def count(self, meta, ch):
        return n.Count(self._span(meta), str(ch[0]), self._t(ch[0]))

    # expressions
    def _bin(op):  # noqa: N805 - a factory for the methods below
        def method(self, meta, ch):
            return n.BinOp(self._span(meta), op, ch[0], ch[1])

        return method

    or_op, and_op = _bin("or"), _bin("and")
    lt, le, gt, ge, eq, ne = _bin("<"), _bin("<="), _bin(">"), _bin(">="), _bin("=="), _bin("!=")
    add, sub, mul, div, pow = _bin("+"), _bin("-"), _bin("*"), _bin("/"), _bin("^")
    del _bin

    def not_op(self, meta, ch):
        return n.UnaryOp(self._span(meta), "not", ch[0])

    def neg(self, meta, ch):
        return n.UnaryOp(self._span(meta), "-", ch[0])

    def pos(self, meta, ch):
        return n.UnaryOp(self._span(meta), "+", ch[0])

    def attr(self, meta, ch):
        return n.Attr(self._span(meta), ch[0], str(ch[1]), self._t(ch[1]))

    def index(self, meta, ch):
        return n.Index(self._span(meta), ch[0], ch[1])

    def number(self, meta, ch):
        unit = ch[1] if len(ch) > 1 else None
        return n.Number(self._span(meta), float(ch[0]), str(unit) if unit else None,
                        self._t(unit) if unit else None)

    def name(self, meta, ch):
        return n.Name(self._span(meta), str(ch[0]))

    def call(self, meta, ch):
        callee, rest = ch[0], ch[1:]
        args: tuple = ()
        unit = None
        for r in rest:
            if isinstance(r, list):
                args = tuple(r)
            elif isinstance(r, self.token) and r.type == "UNIT":
                unit = r
        name = callee.id if isinstance(callee, n.Name) else callee.span.text
        target = None if isinstance(callee, n.Name) else callee
        return n.Call(self._span(meta), name, callee.span, args,
                      str(unit) if unit else None, self._t(unit) if unit else None, target)

    def vector(self, meta, ch):
        unit = ch[3] if len(ch) > 3 else None
        return n.Vector(self._span(meta), (ch[0], ch[1], ch[2]), str(unit) if unit else None,
                        self._t(unit) if unit else None)

    def blank(self, meta, ch):
        return n.Blank(self._span(meta))

    def arglist(self, meta, ch):
        return [c if isinstance(c, n.Arg) else n.Arg(c) for c in ch]

    def kwarg(self, meta, ch):
        return n.Arg(ch[1], str(ch[0]), self._t(ch[0]))
