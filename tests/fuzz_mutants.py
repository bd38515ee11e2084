"""Token-level mutation fuzzing of the front end: `python tests/fuzz_mutants.py --n 10000 --seed 1`.

Each mutant is one bundled mechanism (``mechanisms/*.vm``, the library ``vmdsl/library/**/*.vm``)
with one token changed: deleted, duplicated, swapped with its neighbour, replaced by another
token of the grammar, a number's digits, exponent or sign changed, a unit changed, or a name
changed. Every mutant is checked (``vmdsl.checker.check``, its diagnostics rendered as text and
JSON) and, when the check passes, compiled (``vmdsl.compile``). A library mutant is checked on
its own and through ``rock_chop.vm``, which imports it. What must never happen:

* a traceback (any exception out of check, render or compile other than a CompileError);
* a hang (each mutant has ``--timeout`` seconds; the worker is killed past it);
* a mutant that passes check but whose CompileError has no location (a checker gap).

The counts printed: mutants, check errors by code, check ok, compile ok, compile errors with and
without a location, tracebacks, timeouts; then the first failures of each kind with the mutation
that made them (``--save DIR`` writes those mutants as files). The exit status is 1 when a
failure was found. ``tests/test_fuzz.py`` runs a small seeded set in the default suite and a
larger one in the slow suite.
"""

from __future__ import annotations

import argparse
import collections
import multiprocessing as mp
import os
import random
import re
import sys
import tempfile
import time
import traceback
from dataclasses import dataclass, field
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

HOST = "rock_chop.vm"  # the mechanism that imports the library
_NUMBER = re.compile(r"(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?")
_WORD = re.compile(r"[A-Za-z_][A-Za-z0-9_]*(?:[*/^][A-Za-z0-9_-]+)*")
NUMBER_EDITS = ("digit", "exponent", "sign", "zero", "huge", "tiny", "fraction")
KINDS = ("delete", "duplicate", "swap", "replace", "number", "unit", "name")


@dataclass(frozen=True)
class Corpus:
    """The bundled files (relative path -> text) and their tokens (start, end, type)."""

    files: dict[str, str]
    tokens: dict[str, list[tuple[int, int, str]]]
    pool: tuple[str, ...]  # replacement tokens: the grammar's literals and the corpus' words
    names: tuple[str, ...]
    units: tuple[str, ...]


def load_corpus() -> Corpus:
    from vmdsl.loader import LIBRARY
    from vmdsl.parser import _parser
    from vmdsl.units import UNITS

    files = {p.name: p.read_text(encoding="utf-8") for p in sorted((ROOT / "mechanisms").glob("*.vm"))}
    files.update({p.relative_to(LIBRARY).as_posix(): p.read_text(encoding="utf-8")
                  for p in sorted(LIBRARY.rglob("*.vm"))})
    parser = _parser()
    tokens, words = {}, set()
    for rel, text in files.items():
        toks = [(t.start_pos, t.end_pos, t.type) for t in parser.lex(text, dont_ignore=True)
                if t.type != "COMMENT" and not t.type.startswith("__IGNORE")]
        tokens[rel] = toks
        words.update(text[a:b] for a, b, kind in toks if kind in ("NAME", "UNIT"))
    literals = {t.pattern.value for t in parser.terminals if t.pattern.type == "str"}
    pool = sorted(literals | words | {"0", "1", "-1", "2.5", "1e3", '"lib/plane.vm"', "_"})
    units = sorted(set(UNITS) | {"N/m", "N*s/m", "N*m", "kg*m^2", "m/s^2", "Hz", "m^-1", "s^-2", "Nm", "N/m^2"})
    return Corpus(files, tokens, tuple(pool), tuple(sorted(words)), tuple(units))


@dataclass(frozen=True)
class Mutant:
    index: int
    file: str  # relative path in the corpus
    text: str
    description: str


def _is_unit(word: str) -> bool:
    from vmdsl.parser import _is_unit as is_unit

    return is_unit(word)


def _number_edit(rng: random.Random, token: str) -> tuple[str, str]:
    kind = rng.choice(NUMBER_EDITS)
    if kind == "digit":
        digits = [i for i, ch in enumerate(token) if ch.isdigit()]
        i = rng.choice(digits)
        new = token[:i] + rng.choice("0123456789") + token[i + 1:]
    elif kind == "exponent":
        new = token.split("e")[0].split("E")[0] + rng.choice(["e308", "e309", "e-400", "e-324", "e30", "e-30", "e400"])
    elif kind == "sign":
        new = "-" + token
    elif kind == "zero":
        new = "0"
    elif kind == "huge":
        new = rng.choice(["1e300", "9" * 400, "1.7976931348623157e308", "123456789012345678901234567890"])
    elif kind == "tiny":
        new = rng.choice(["1e-300", "5e-324", "0.000000000000000000001"])
    else:
        new = rng.choice(["0.5", ".5", "1.", "3.14159"])
    return new, f"number {kind}"


def mutate(corpus: Corpus, rng: random.Random, index: int) -> Mutant:
    """One mutant: a random file, a random token, a random mutation of it (never a no-op)."""
    while True:
        mutant = _mutate_once(corpus, rng, index)
        if mutant.text != corpus.files[mutant.file]:
            return mutant


def _mutate_once(corpus: Corpus, rng: random.Random, index: int) -> Mutant:
    rel = rng.choice(sorted(corpus.files))
    text, toks = corpus.files[rel], corpus.tokens[rel]
    kind = rng.choice(KINDS)
    i = rng.randrange(len(toks))
    if kind == "number":
        numbers = [j for j, (a, b, _t) in enumerate(toks) if _NUMBER.fullmatch(text[a:b])]
        i = rng.choice(numbers) if numbers else i
        kind = "number" if numbers else "replace"
    elif kind == "unit":
        units = [j for j, (a, b, _t) in enumerate(toks)
                 if j > 0 and _WORD.fullmatch(text[a:b]) and _is_unit(text[a:b])
                 and (_NUMBER.fullmatch(text[toks[j - 1][0]:toks[j - 1][1]]) or text[toks[j - 1][0]] == ")")]
        i = rng.choice(units) if units else i
        kind = "unit" if units else "replace"
    elif kind == "name":
        names = [j for j, (a, b, t) in enumerate(toks) if t in ("NAME", "UNIT")]
        i = rng.choice(names)
    a, b, _type = toks[i]
    token = text[a:b]
    line = text.count("\n", 0, a) + 1
    if kind == "delete":
        new, what = "", f"delete '{token}'"
    elif kind == "duplicate":
        new, what = f"{token} {token}", f"duplicate '{token}'"
    elif kind == "swap" and i + 1 < len(toks):
        c, d, _ = toks[i + 1]
        other = text[c:d]
        return Mutant(index, rel, text[:a] + other + text[b:c] + token + text[d:],
                      f"{rel}:{line}: swap '{token}' and '{other}'")
    elif kind == "number":
        new, what = _number_edit(rng, token)
        what = f"{what} '{token}' -> '{new}'"
    elif kind == "unit":
        new = rng.choice(corpus.units)
        what = f"unit '{token}' -> '{new}'"
    elif kind == "name":
        choice = rng.random()
        if choice < 0.5:
            new = rng.choice(corpus.names)
        elif choice < 0.75 and len(token) > 1:
            j = rng.randrange(len(token))
            new = token[:j] + token[j + 1:]
        else:
            new = rng.choice(["world", "pi", "time", "mode_time", "rate", "x", "_x", "initial", "tau"])
        what = f"name '{token}' -> '{new}'"
    else:
        new = rng.choice(corpus.pool)
        what = f"replace '{token}' by '{new}'"
    return Mutant(index, rel, text[:a] + new + text[b:], f"{rel}:{line}: {what}")


# ---------------------------------------------------------------- running one mutant


def _located(exc) -> bool:
    return bool(exc.diagnostics) and all(d.span is not None for d in exc.diagnostics)


def evaluate(mutant: Mutant, work: Path) -> tuple[str, object]:
    """(outcome, detail) of one mutant: ("check_error", codes), ("compile_ok", None),
    ("compile_located", codes), ("compile_unlocated", message), ("traceback", text)."""
    import vmdsl
    from vmdsl.checker import check
    from vmdsl.diagnostics import render_all

    folder = work / f"m{mutant.index}"
    path = folder / mutant.file
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(mutant.text, encoding="utf-8")
    target = path
    stage = "check"
    try:
        if mutant.file != HOST and "/" in mutant.file:  # a library file: also through its host
            result = check(path)
            render_all(result.diagnostics)
            render_all(result.diagnostics, "json")
            target = folder / HOST
            target.write_text((ROOT / "mechanisms" / HOST).read_text(encoding="utf-8"), encoding="utf-8")
        result = check(target)
        render_all(result.diagnostics)
        render_all(result.diagnostics, "json")
        errors = sorted({d.code for d in result.diagnostics if d.severity == "error"})
        if not result.ok:
            return "check_error", errors or ["(no mechanism)"]
        stage = "compile"
        try:
            vmdsl.compile(target)
        except vmdsl.CompileError as exc:
            if _located(exc):
                return "compile_located", sorted({d.code for d in exc.diagnostics})
            return "compile_unlocated", str(exc)
        return "compile_ok", None
    except Exception:  # noqa: BLE001 - the point of the fuzzer
        return "traceback", f"in {stage}: " + traceback.format_exc()
    finally:
        for p in sorted(folder.rglob("*"), reverse=True):
            p.unlink() if p.is_file() else p.rmdir()
        folder.rmdir()


def _worker(conn, work: str) -> None:
    work_dir = Path(work)
    while True:
        mutant = conn.recv()
        if mutant is None:
            return
        conn.send(evaluate(mutant, work_dir))


@dataclass
class Report:
    mutants: int = 0
    outcomes: collections.Counter = field(default_factory=collections.Counter)
    check_codes: collections.Counter = field(default_factory=collections.Counter)
    compile_codes: collections.Counter = field(default_factory=collections.Counter)
    failures: dict[str, list[tuple[Mutant, str]]] = field(default_factory=lambda: collections.defaultdict(list))
    wall: float = 0.0

    FAILURES = ("traceback", "timeout", "compile_unlocated")

    @property
    def failed(self) -> int:
        return sum(self.outcomes[k] for k in self.FAILURES)

    def add(self, mutant: Mutant, outcome: str, detail) -> None:
        self.mutants += 1
        self.outcomes[outcome] += 1
        if outcome == "check_error":
            self.check_codes.update(detail)
        elif outcome == "compile_located":
            self.compile_codes.update(detail)
        if outcome in self.FAILURES:
            self.failures[outcome].append((mutant, str(detail)))

    def text(self, examples: int = 3) -> str:
        o = self.outcomes
        codes = ", ".join(f"{c} {k}" for c, k in sorted(self.check_codes.items()))
        lines = [
            f"mutants: {self.mutants} in {self.wall:.1f} s",
            f"check errors: {o['check_error']} ({codes})",
            f"check ok: {o['compile_ok'] + o['compile_located'] + o['compile_unlocated']}",
            f"compile ok: {o['compile_ok']}",
            f"compile errors with a location: {o['compile_located']}"
            + (f" ({', '.join(f'{c} {k}' for c, k in sorted(self.compile_codes.items()))})" if self.compile_codes else ""),
            f"compile errors without a location: {o['compile_unlocated']}",
            f"tracebacks: {o['traceback']}",
            f"timeouts: {o['timeout']}",
        ]
        for kind in self.FAILURES:
            for mutant, detail in self.failures.get(kind, [])[:examples]:
                lines.append(f"\n--- {kind}: mutant {mutant.index}: {mutant.description}\n{detail.rstrip()}")
        return "\n".join(lines)


def run(n: int, seed: int, timeout: float = 10.0, workers: int = 1, save: Path | None = None,
        progress=None) -> Report:
    """Check (and compile) ``n`` mutants made with ``seed``; ``workers`` processes, each mutant
    with ``timeout`` [s]."""
    import vmdsl.checker  # noqa: F401 - imported once before forking: workers start warm
    from vmdsl.parser import _parser

    _parser()
    corpus = load_corpus()
    rng = random.Random(seed)
    mutants = [mutate(corpus, rng, i) for i in range(n)]
    report = Report()
    start = time.perf_counter()
    ctx = mp.get_context("fork")
    with tempfile.TemporaryDirectory(prefix="vmdsl-fuzz-") as work:
        pool: list = []

        def spawn():
            parent, child = ctx.Pipe()
            proc = ctx.Process(target=_worker, args=(child, work), daemon=True)
            proc.start()
            child.close()
            return [proc, parent, None, 0.0]  # process, pipe, mutant in progress, its start

        pool = [spawn() for _ in range(max(1, workers))]
        todo = collections.deque(mutants)
        done = 0
        while done < n:
            for slot in pool:
                proc, conn, current, began = slot
                if current is None and todo:
                    slot[2], slot[3] = todo.popleft(), time.perf_counter()
                    conn.send(slot[2])
            ready = mp.connection.wait([s[1] for s in pool if s[2] is not None], timeout=0.05)
            now = time.perf_counter()
            for i, slot in enumerate(pool):
                proc, conn, current, began = slot
                if current is None:
                    continue
                if conn in ready:
                    try:
                        outcome, detail = conn.recv()
                    except EOFError:  # the worker died (a crash in C code)
                        outcome, detail = "traceback", f"worker exited with {proc.exitcode}"
                        pool[i] = spawn()
                    else:
                        slot[2] = None
                elif now - began > timeout:
                    proc.kill()
                    proc.join()
                    outcome, detail = "timeout", f"no answer in {timeout:g} s"
                    pool[i] = spawn()
                else:
                    continue
                report.add(current, outcome, detail)
                if outcome in Report.FAILURES and save is not None:
                    save.mkdir(parents=True, exist_ok=True)
                    (save / f"{outcome}_{current.index}_{Path(current.file).name}").write_text(current.text)
                done += 1
                if progress is not None and done % 500 == 0:
                    print(f"  {done}/{n} ({time.perf_counter() - start:.0f} s)", file=progress, flush=True)
        for proc, conn, _, _ in pool:
            conn.send(None)
            proc.join(timeout=5)
            if proc.is_alive():
                proc.kill()
    report.wall = time.perf_counter() - start
    return report


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--n", type=int, default=1000, help="number of mutants (default 1000)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--timeout", type=float, default=10.0, help="seconds per mutant (default 10)")
    ap.add_argument("--workers", type=int, default=max(1, min(4, (os.cpu_count() or 1))))
    ap.add_argument("--save", type=Path, help="write the failing mutants into this folder")
    ap.add_argument("--examples", type=int, default=3, help="failures shown per kind")
    args = ap.parse_args(argv)
    report = run(args.n, args.seed, args.timeout, args.workers, args.save, progress=sys.stderr)
    print(report.text(args.examples))
    return 1 if report.failed else 0


if __name__ == "__main__":
    sys.exit(main())
