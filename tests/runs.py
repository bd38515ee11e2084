"""Run folders shared by the summary, plot, compare and notebook tests: each simulated once per
session through the Python API (as `vmdsl simulate` does), without a recording unless asked.

Import the fixtures into a test module (``from runs import one_dof_run``) to use them.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from conftest import MECHANISMS

_made: dict[tuple, Path] = {}


def simulate_into(folder: Path, file: str, duration: float, *, seed: int = 0, params: str | None = None,
                  overrides: list[str] | None = None, record: bool = False) -> Path:
    """Simulate ``mechanisms/FILE`` for ``duration`` [s] into ``folder`` (the rock chop with
    its scene's first slice, as the CLI sets it); returns the folder."""
    import vmdsl
    from vmdsl.simulate import simulate

    path = MECHANISMS / file
    scene = None
    sets = list(overrides or [])
    if file == "rock_chop.vm":
        from vmdsl.sim.scene import load_scene

        scene = load_scene("rock_chop")
        sets = [f"x0={scene.slice_x0!r} m"] + sets
    mech = vmdsl.compile(path, params=params, overrides=sets or None)
    meta = {"mechanism": str(path), "params": params, "set": sets, "argv": ["simulate", str(path)]}
    result = simulate(mech, scene, duration, seed=seed, out_dir=folder, record=record, meta=meta)
    assert result.files and not result.write_errors, result.message
    return folder


def shared_run(factory, file: str, duration: float, **kwargs) -> Path:
    """The run folder of these arguments, simulated at its first use in the session."""
    key = (file, duration, tuple(sorted((k, str(v)) for k, v in kwargs.items())))
    if key not in _made:
        folder = factory.mktemp(Path(file).stem)
        _made[key] = simulate_into(folder / "run", file, duration, **kwargs)
    return _made[key]


@pytest.fixture(scope="session")
def one_dof_run(tmp_path_factory) -> Path:
    """switching_1dof.vm for 40 s: 8 cycles of its limit cycle."""
    return shared_run(tmp_path_factory, "switching_1dof.vm", 40.0)


@pytest.fixture(scope="session")
def reach_run(tmp_path_factory) -> Path:
    """reach.vm for 2 s: a mechanism without switches or a cutting task."""
    return shared_run(tmp_path_factory, "reach.vm", 2.0)


@pytest.fixture(scope="session")
def rock_seed0(tmp_path_factory) -> Path:
    """The rock chop for 8 s, seed 0."""
    return shared_run(tmp_path_factory, "rock_chop.vm", 8.0, seed=0)


@pytest.fixture(scope="session")
def rock_seed1(tmp_path_factory) -> Path:
    """The rock chop for 8 s, seed 1 (another sensor noise)."""
    return shared_run(tmp_path_factory, "rock_chop.vm", 8.0, seed=1)


@pytest.fixture(scope="session")
def rock_stiffer(tmp_path_factory) -> Path:
    """The rock chop for 8 s with another parameter set: k2 = 160 N/m (default 130 N/m)."""
    return shared_run(tmp_path_factory, "rock_chop.vm", 8.0, overrides=["k2=160 N/m"])


def assert_picture(path: Path, min_ink: float = 0.02) -> None:
    """``path`` is a PNG with something drawn on it: at least ``min_ink`` of its pixels not
    the background, in more than a handful of colours."""
    import numpy as np
    from matplotlib.image import imread

    assert path.is_file() and path.stat().st_size > 5000, path
    rgb = imread(path)[..., :3]
    ink = np.any(np.abs(rgb - rgb[0, 0]) > 0.05, axis=-1).mean()
    colours = len(np.unique((rgb * 255).astype(np.uint8).reshape(-1, 3), axis=0))
    assert ink > min_ink and colours > 20, (path, ink, colours)


def read_csv(path: Path) -> dict[str, list[float]]:
    """A CSV written by vmdsl (header of names) as columns of floats (empty: NaN)."""
    import csv

    with open(path, newline="", encoding="utf-8") as fh:
        rows = list(csv.reader(fh))
    return {name: [float(r[i]) if r[i] else float("nan") for r in rows[1:]] for i, name in enumerate(rows[0])}
