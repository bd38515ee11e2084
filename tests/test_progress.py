"""The progress display of `vmdsl simulate`: on a terminal (a pty here) it starts at once with
the set-up stages, redraws cleanly (a shorter text never leaves the tail of a longer one), shows
the write phase, and leaves no trace; on a pipe it prints nothing but the output line."""

from __future__ import annotations

import io
import os
import pty
import re
import select
import subprocess
import sys

import pytest

from conftest import MECHANISMS, ROOT, run_cli, vmdsl_command
from vmdsl.simulate import Progress

ESC_K = "\x1b[K"


class Screen:
    """Just enough of a terminal: \\r, \\n, ESC[K (clear to the end of the line) and text that
    overwrites from the cursor. ``frames``: the visible line each time one was cleared to its
    end, with the text drawn since the last \\r."""

    def __init__(self):
        self.lines, self.line, self.col, self.frames, self.drawn = [], [], 0, [], ""

    def feed(self, text: str) -> None:
        i = 0
        while i < len(text):
            if text.startswith(ESC_K, i):
                del self.line[self.col:]
                self.frames.append(("".join(self.line), self.drawn))
                i += len(ESC_K)
                continue
            c = text[i]
            if c == "\r":
                self.col, self.drawn = 0, ""
            elif c == "\n":
                self.lines.append("".join(self.line))
                self.line, self.col, self.drawn = [], 0, ""
            else:
                if self.col < len(self.line):
                    self.line[self.col] = c
                else:
                    self.line.append(c)
                self.col += 1
                self.drawn += c
            i += 1


def run_in_pty(*args: str, timeout: float = 120) -> tuple[int, str]:
    """``vmdsl ARGS`` with its stdout and stderr on a pseudo-terminal; (exit code, output)."""
    master, slave = pty.openpty()
    env = dict(os.environ, NO_COLOR="1", PYTHONPATH=os.environ.get("PYTHONPATH", str(ROOT)), COLUMNS="120")
    proc = subprocess.Popen(vmdsl_command() + list(args), stdin=subprocess.DEVNULL, stdout=slave, stderr=slave,
                            cwd=ROOT, env=env)
    os.close(slave)
    chunks = []
    try:
        while True:
            ready, _, _ = select.select([master], [], [], timeout)
            if not ready:
                proc.kill()
                raise AssertionError(f"no output for {timeout} s")
            try:
                data = os.read(master, 65536)
            except OSError:  # EIO: the child closed the terminal
                break
            if not data:
                break
            chunks.append(data)
    finally:
        os.close(master)
        code = proc.wait(timeout)
    return code, b"".join(chunks).decode("utf-8", "replace").replace("\r\n", "\n")


@pytest.fixture(scope="module")
def pty_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("progress") / "run"
    code, text = run_in_pty("simulate", str(MECHANISMS / "rock_chop.vm"), "--duration", "3s", "--out", str(out))
    assert code == 0, text
    screen = Screen()
    screen.feed(text)
    return text, screen


def test_stages_from_the_start_to_the_last_file(pty_run):
    _, screen = pty_run
    shown = [visible for visible, _ in screen.frames if visible]
    order = ["checking ", "loading the scene rock_chop", "compiling ", "finding the start pose",
             "building the MuJoCo plant", "simulating [", "computing the metrics", "writing timeseries.parquet", "writing events.json",
             "writing recording.rrd", "writing metrics.json"]
    firsts = [next((i for i, s in enumerate(shown) if s.startswith(stage)), None) for stage in order]
    assert None not in firsts, dict(zip(order, firsts))
    assert firsts == sorted(firsts), dict(zip(order, firsts))
    assert shown[0].startswith("checking ")  # the first thing drawn: nothing silent before it
    odd = [s for s in shown if not s.startswith("simulating [") and not re.search(r" \.\.\. \d+\.\d s$", s)]
    assert not odd, odd


def test_every_redraw_shows_exactly_its_text(pty_run):
    """The old bar wrote 'mode cut' over 'mode raise' and showed 'mode cutse'."""
    _, screen = pty_run
    assert screen.frames
    for visible, drawn in screen.frames:
        assert visible == drawn, (visible, drawn)
    assert not any("cutse" in v for v, _ in screen.frames)


def test_the_terminal_keeps_only_the_output_line_and_the_summary(pty_run):
    _, screen = pty_run
    final = screen.lines + ["".join(screen.line)]
    assert final[0].startswith("output: ")
    assert final[1].startswith("completed: simulated 3 s")
    assert not any(s in line for line in final for s in ("simulating [", "writing ", " ... "))


def test_nothing_but_the_output_line_on_a_pipe(tmp_path):
    r = run_cli("simulate", str(MECHANISMS / "switching_1dof.vm"), "--duration", "2s", "--out", str(tmp_path / "r"))
    assert r.returncode == 0, r.stderr
    assert "\r" not in r.stderr and ESC_K not in r.stderr
    assert r.stderr.strip().splitlines() == [f"output: {tmp_path / 'r'} (a new folder)"]


class FakeTerminal(io.StringIO):
    def isatty(self):
        return True


def test_errors_print_above_the_progress_line(monkeypatch):
    term = FakeTerminal()
    monkeypatch.setattr(sys, "stderr", term)
    with Progress(10.0, term, interval=3600) as bar, bar.above():
        bar.stage("compiling x.vm")
        print("x.vm:1:1: error[E101]: ...", file=sys.stderr)
        bar.stage("raise")
        bar.update(1.0, "mode raise")
        bar.update(2.0, "mode cut")
        bar.stage("writing metrics.json")
    screen = Screen()
    screen.feed(term.getvalue())
    assert screen.lines == ["x.vm:1:1: error[E101]: ..."]
    assert "".join(screen.line) == ""  # closed: the line is cleared
    assert all(visible == drawn for visible, drawn in screen.frames)


def test_no_terminal_no_drawing():
    stream = io.StringIO()
    with Progress(5.0, stream) as bar:
        bar.stage("compiling")
        bar.update(1.0)
        bar.println("output: runs/x (a new folder)")
    assert stream.getvalue() == "output: runs/x (a new folder)\n"
