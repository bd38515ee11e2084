"""`vmdsl replay` without a display: a user error (exit ``no_display``) with the hint to use
--web or --screenshot, never the viewer's raw windowing error."""

from __future__ import annotations

import pytest

from conftest import run_cli
from vmdsl.exitcodes import code_of
from vmdsl.record.replay import display_problem

HINT = "--web"


@pytest.fixture(scope="module")
def tiny_rrd(tmp_path_factory):
    import rerun as rr

    path = tmp_path_factory.mktemp("rrd") / "tiny.rrd"
    rec = rr.RecordingStream("vmdsl_test_tiny")
    rec.save(str(path))
    rec.log("points", rr.Points3D([[0, 0, 0]]))
    rec.flush()
    rec.disconnect()
    return path


@pytest.mark.parametrize("environ, platform, can", [
    ({}, "linux", False),
    ({"DISPLAY": ""}, "linux", False),
    ({"DISPLAY": ":0"}, "linux", True),
    ({"WAYLAND_DISPLAY": "wayland-0"}, "linux", True),
    ({}, "darwin", True),
    ({}, "win32", True),
    ({}, "freebsd14", False),
])
def test_display_problem(environ, platform, can):
    assert (display_problem(environ, platform) is None) == can


def test_no_display_is_a_user_error_with_the_web_hint(tiny_rrd):
    env = {"DISPLAY": "", "WAYLAND_DISPLAY": "", "WAYLAND_SOCKET": ""}
    r = run_cli("replay", str(tiny_rrd), env=env, timeout=60)
    assert r.returncode == code_of("no_display") == 7
    assert "error: no display for the rerun viewer's window" in r.stderr
    assert HINT in r.stderr and "--screenshot" in r.stderr
    assert "winit" not in r.stderr and "Traceback" not in r.stderr


def test_a_display_without_a_server_is_the_same_user_error(tiny_rrd):
    """DISPLAY names an X server that is not there: the viewer's own failure, recognised."""
    r = run_cli("replay", str(tiny_rrd), env={"DISPLAY": ":97", "WAYLAND_DISPLAY": ""}, timeout=60)
    assert r.returncode == 7, r.stderr
    assert "cannot open a window" in r.stderr and HINT in r.stderr and "\x1b[" not in r.stderr
