"""Shared test helpers: paths, running the real `vmdsl` entry point, seeded randomness."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
MECHANISMS = ROOT / "mechanisms"
FIXTURES = Path(__file__).resolve().parent / "fixtures"


def vmdsl_command() -> list[str]:
    """The installed console script when there is one, else ``python -m vmdsl``."""
    exe = shutil.which("vmdsl")
    if exe and Path(exe).resolve().parent == Path(sys.executable).resolve().parent:
        return [exe]
    return [sys.executable, "-m", "vmdsl"]


def run_cli(*args: str, cwd: Path | None = None, timeout: float = 120, env: dict | None = None):
    """Run ``vmdsl ARGS`` as a user would; returns the CompletedProcess (text mode)."""
    full_env = dict(os.environ)
    full_env.pop("VMDSL_DEBUG", None)
    full_env["NO_COLOR"] = "1"
    full_env.setdefault("PYTHONPATH", str(ROOT))
    if env:
        full_env.update(env)
    return subprocess.run(vmdsl_command() + list(args), cwd=cwd or ROOT, capture_output=True, text=True,
                          timeout=timeout, env=full_env)


@pytest.fixture
def cli():
    return run_cli
