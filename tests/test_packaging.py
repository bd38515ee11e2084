"""The dependency declarations stay honest: every requirement has a floor, CI installs exactly
the floors (constraints.txt), rerun-sdk (whose API moves between minors) is capped, and CI
runs the README's own commands."""

from __future__ import annotations

import re
import tomllib

import pytest

from conftest import ROOT

PYPROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text())
REQUIREMENT = re.compile(r"^(?P<name>[A-Za-z0-9_.-]+)>=(?P<floor>[0-9][0-9.]*)(?:,<(?P<cap>[0-9][0-9.]*))?$")
CAPPED = {"rerun-sdk": "0.47", "mujoco": "5", "pin": "5", "ray": "3"}
"""Upper bounds: the next rerun minor (its blueprint API changed in 0.45), the next major of
MuJoCo and pinocchio (4.0 of each moved APIs vmdsl uses), the next Ray major (vmdsl.sweep uses
ray.init, ray.remote, ray.wait and ray.get). matplotlib has none: vmdsl.plot uses
its long-stable Figure/Axes calls, matplotlib deprecates for two minors before it removes, and
CI's newest stage runs the plot tests on the newest release."""


def normalized(name: str) -> str:
    return re.sub(r"[-_.]+", "-", name).lower()


def requirements() -> list[str]:
    project = PYPROJECT["project"]
    extras = [r for extra, reqs in project["optional-dependencies"].items() if extra != "dev"
              for r in reqs]
    return project["dependencies"] + extras + PYPROJECT["build-system"]["requires"]


def pinned() -> dict[str, str]:
    pins = {}
    for line in (ROOT / "constraints.txt").read_text().splitlines():
        line = line.split("#", 1)[0].strip()
        if line:
            name, _, version = line.partition("==")
            pins[normalized(name)] = version
    return pins


def release(version: str) -> tuple[int, ...]:
    parts = [int(p) for p in version.split(".")]
    while len(parts) > 1 and parts[-1] == 0:
        parts.pop()
    return tuple(parts)


@pytest.mark.parametrize("requirement", requirements())
def test_each_floor_is_what_ci_installs(requirement):
    match = REQUIREMENT.match(requirement)
    assert match, f"{requirement!r}: write 'name>=floor' or 'name>=floor,<cap'"
    name = normalized(match["name"])
    assert name in pinned(), f"{name} is not in constraints.txt; regenerate it (see its header)"
    assert release(pinned()[name]) == release(match["floor"]), (
        f"constraints.txt pins {name}=={pinned()[name]}, pyproject's floor is {match['floor']}")
    assert match["cap"] == CAPPED.get(name), f"{name}: cap {match['cap']}, expected {CAPPED.get(name)}"


def test_dev_extra_is_the_others():
    extras = PYPROJECT["project"]["optional-dependencies"]
    (dev,) = extras["dev"]
    assert re.fullmatch(r"vmdsl\[([a-z,]+)\]", dev)
    assert set(dev[6:-1].split(",")) == set(extras) - {"dev"}


def test_matplotlib_is_a_core_dependency():
    """vmdsl plot and compare are commands of every install: matplotlib comes with vmdsl, at the
    first release built for NumPy 2 (the NumPy floor)."""
    assert "matplotlib>=3.8.4" in PYPROJECT["project"]["dependencies"]


def test_ci_installs_the_notebook_kernel():
    ci = (ROOT / ".ci" / "run").read_text()
    assert 'PIP_CONSTRAINT="$repo/constraints.txt" .venv/bin/pip install -q nbclient ipykernel' in ci
    assert ".venv-newest/bin/pip install -q --upgrade nbclient ipykernel" in ci


def test_ci_runs_the_readme_commands():
    readme = (ROOT / "README.md").read_text()
    ci = (ROOT / ".ci" / "run").read_text()
    setup = "python3 -m venv .venv && .venv/bin/pip install -e '.[test]'"
    tests = ".venv/bin/python -m pytest -q"
    assert setup in readme and tests in readme
    assert "\n" + tests + "\n" in ci
    assert "PIP_CONSTRAINT=\"$repo/constraints.txt\"" in ci
    assert "install -q --upgrade -e '.[test,hardware,panda,cluster]'" in ci  # the newest, no constraints
