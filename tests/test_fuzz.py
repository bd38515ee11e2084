"""The front end on token-level mutants of the bundled mechanisms (tests/fuzz_mutants.py): no
traceback, no hang, and no mutant that passes check but fails to compile without a location.
The default suite runs a small seeded set; the slow suite a larger one (the 10,000-mutant run
is `python tests/fuzz_mutants.py --n 10000`)."""

from __future__ import annotations

import random

import pytest

from fuzz_mutants import KINDS, load_corpus, mutate, run


def assert_clean(report):
    assert report.failed == 0, report.text(examples=5)
    outcomes = report.outcomes
    assert outcomes["check_error"] > 0 and outcomes["compile_ok"] > 0, report.text()  # both paths ran
    assert report.mutants == sum(outcomes.values())


def test_mutants_are_single_token_edits():
    """Every mutation kind occurs, each mutant differs from its source, and the same seed gives
    the same mutants."""
    corpus = load_corpus()
    first = [mutate(corpus, random.Random(7), i) for i in range(1)]
    rng = random.Random(7)
    mutants = [mutate(corpus, rng, i) for i in range(400)]
    assert mutants[0] == first[0]
    assert all(m.text != corpus.files[m.file] for m in mutants)
    described = " ".join(m.description for m in mutants)
    for kind in ("delete", "duplicate", "swap", "replace", "number", "unit", "name"):
        assert kind in described, kind
    assert set(KINDS) == {"delete", "duplicate", "swap", "replace", "number", "unit", "name"}
    assert {m.file for m in mutants} == set(corpus.files)


def test_mutants_default():
    assert_clean(run(n=150, seed=20260101, timeout=30, workers=1))


@pytest.mark.slow
def test_mutants_slow():
    assert_clean(run(n=3000, seed=4242, timeout=30, workers=2))
