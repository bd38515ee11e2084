"""Helpers for the fault tests: a small tmpfs (a full disk, a read-only disk) and a check
that no file of a run folder is corrupt."""

from __future__ import annotations

import json
import subprocess
from contextlib import contextmanager
from pathlib import Path

import pytest

from vmdsl.outputs import EVENTS, METRICS, RECORDING, TIMESERIES
from vmdsl.record.replay import rerun_binary
from vmdsl.runlog import RunLog


@contextmanager
def tmpfs(path: Path, size: str, read_only: bool = False):
    """A tmpfs of ``size`` (``200k``) mounted at ``path``; skips the test where mounting is
    refused (not root, no mount namespace)."""
    path.mkdir(parents=True, exist_ok=True)
    options = f"size={size}" + (",ro" if read_only else "")
    try:
        r = subprocess.run(["mount", "-t", "tmpfs", "-o", options, "tmpfs", str(path)], capture_output=True,
                           text=True, timeout=30)
    except (OSError, subprocess.TimeoutExpired) as exc:
        pytest.skip(f"cannot mount a tmpfs here: {exc}")
    if r.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {r.stderr.strip() or r.returncode}")
    try:
        yield path
    finally:
        subprocess.run(["umount", "-l", str(path)], capture_output=True, timeout=30)


def fill(path: Path) -> None:
    """Fill the file system of ``path`` to the last byte."""
    with open(path / "filler", "wb", buffering=0) as f:
        try:
            while True:
                f.write(b"\0" * 4096)
        except OSError:
            pass


def check_files(folder: Path) -> dict[str, bool]:
    """Which final files exist; each one that exists must be complete and readable (the
    recording: accepted by `rerun rrd verify`)."""
    present = {}
    for name in (TIMESERIES, EVENTS, METRICS, RECORDING):
        path = folder / name
        present[name] = path.exists()
        if not path.exists():
            continue
        if name == TIMESERIES:
            RunLog.load(path)
        elif name == RECORDING:
            r = subprocess.run([rerun_binary(), "rrd", "verify", str(path)], capture_output=True, text=True,
                               timeout=120)
            assert r.returncode == 0, f"{path}: {r.stderr}"
        else:
            json.loads(path.read_text())
    return present


def leftovers(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir() if p.name.startswith(".tmp-"))
