"""A compiled program runs from its .vmp file alone: tests/vmp_driver.c, built here with the
system C compiler against vmdsl/kernel/vm.c only (no Python), loads the file `vmdsl compile`
writes, reads random states with the kinematics pinocchio computes for them, runs the ticks
(switch rules and their actions included) and prints torques, virtual state and energies; they
equal the Python runtime's on the same states to 1e-12."""

from __future__ import annotations

import os
import shutil
import struct
import subprocess
from pathlib import Path

import numpy as np
import pytest

import vmdsl
from conftest import FIXTURES, MECHANISMS
from vmdsl.cli import main

ROOT = Path(__file__).resolve().parent.parent
KERNEL = ROOT / "vmdsl" / "kernel"
TOL = 1e-12

CASES = {  # name: (file, ticks, random-walk step of q [rad], least switches the states make)
    "rock_chop": (MECHANISMS / "rock_chop.vm", 3000, 0.02, 4),
    "switching_1dof": (MECHANISMS / "switching_1dof.vm", 6000, 0.0, 2),
    "reach": (MECHANISMS / "reach.vm", 2000, 0.02, 0),
    "actions": (FIXTURES / "compile" / "actions.vm", 400, 0.0, 3),  # set with bounds, shift, enable, disable, count
}


@pytest.fixture(scope="module")
def driver(tmp_path_factory) -> Path:
    cc = shutil.which(os.environ.get("CC", "cc")) or shutil.which("gcc")
    assert cc, "no C compiler (cc or gcc, or $CC) to build tests/vmp_driver.c"
    exe = tmp_path_factory.mktemp("driver") / "vmp_driver"
    subprocess.run([cc, "-std=c99", "-O2", "-Wall", "-Werror", "-ffp-contract=off", f"-I{KERNEL}",
                    str(ROOT / "tests" / "vmp_driver.c"), str(KERNEL / "vm.c"), "-lm", "-o", str(exe)],
                   check=True, capture_output=True, text=True)
    return exe


def random_states(mech, ticks: int, step: float, rng) -> list[tuple[float, np.ndarray, np.ndarray]]:
    """(t, q, dq) at the control period: q a random walk from the profile's start, dq random."""
    nq = mech.program.nq
    q = np.array(mech.profile.q_start, dtype=float) if nq else np.zeros(0)
    out = []
    for k in range(ticks):
        if k:
            q = np.clip(q + rng.normal(0, step, nq), mech.profile.q_lower, mech.profile.q_upper) if nq else q
        out.append((k * mech.control_period, q.copy(), rng.normal(0, 0.5, nq)))
    return out


def write_states(mech, states, path: Path) -> None:
    """The driver's input: each state with pinocchio's kinematics (data.J, the host joints' oMi)."""
    import pinocchio as pin

    p = mech.program
    model = mech.profile.pin_model() if p.nq else None
    data = model.createData() if model is not None else None
    with open(path, "wb") as f:
        f.write(struct.pack("<4i", len(states), p.nq, len(p.hosts), 0))
        for t, q, dq in states:
            parts = [np.array([t]), q, dq]
            if p.nq:
                pin.computeJointJacobians(model, data, q)
                parts.append(np.asarray(data.J).reshape(-1, order="F"))
                for h in p.hosts:
                    M = data.oMi[h.joint]
                    parts += [np.asarray(M.rotation).reshape(-1, order="F"), np.asarray(M.translation)]
            f.write(np.concatenate(parts).astype("<f8").tobytes())


def python_run(mech, states) -> list[dict]:
    """What the Python runtime gives on the same states, in the driver's terms."""
    t0, q0, _ = states[0]
    ctx = mech.new_context(q0 if mech.program.nq else None, t0)
    rows = [state(mech, ctx, 0)]
    for t, q, dq in states[1:]:
        n = len(ctx.events)
        mech.step(ctx, t, q if mech.program.nq else None, dq if mech.program.nq else None)
        switched = len(ctx.events) > n
        rows.append(state(mech, ctx, 1 if switched else 0, ctx.events[-1] if switched else None))
    return rows


def state(mech, ctx, status: int, event=None) -> dict:
    return {"status": status, "mode": mech.mode_names.index(ctx.mode), "event": event.index if event else -1,
            "jump": event.energy_jump if event else None, "tau": ctx.tau.copy(), "x": ctx.x_virtual.copy(),
            "v": ctx.v_virtual.copy(), "energy": np.array(list(mech.energy(ctx).values()))}


def parse(output: str) -> list[dict]:
    rows = []
    for line in output.splitlines()[1:]:
        words = line.split()
        fields, key = {}, None
        for w in words[2:]:
            try:
                fields.setdefault(key, []).append(float(w))
            except ValueError:
                key = w
        rows.append({"status": int(fields["status"][0]), "mode": int(fields["mode"][0]),
                     "event": int(fields["event"][0]), "jump": fields["jump"][0],
                     **{k: np.array(fields.get(k, [])) for k in ("tau", "x", "v", "energy")}})
    return rows


@pytest.mark.parametrize("name", sorted(CASES))
def test_the_c_host_gives_the_python_torques(driver, tmp_path, name, capsys):
    path, ticks, step, least_switches = CASES[name]
    prog = tmp_path / f"{name}.vmp"
    assert main(["compile", str(path), "-o", str(prog)]) == 0
    assert f"wrote {prog}" in capsys.readouterr().out
    mech = vmdsl.compile(path)
    assert prog.read_bytes() == mech.image  # the file is the program the Python runtime runs
    states = random_states(mech, ticks, step, np.random.default_rng(len(name)))
    write_states(mech, states, tmp_path / "states.bin")
    run = subprocess.run([str(driver), str(prog), str(tmp_path / "states.bin")], capture_output=True, text=True)
    assert run.returncode == 0, run.stderr
    got, want = parse(run.stdout), python_run(mech, states)
    assert len(got) == len(want) == ticks
    switches = 0
    for k, (c, py) in enumerate(zip(got, want)):
        assert (c["status"], c["mode"], c["event"]) == (py["status"], py["mode"], py["event"]), f"tick {k}"
        for key in ("tau", "x", "v", "energy"):
            np.testing.assert_allclose(c[key], py[key], rtol=0, atol=TOL, err_msg=f"{key} at tick {k}")
        if py["jump"] is not None:
            assert abs(c["jump"] - py["jump"]) <= TOL
            switches += 1
    assert switches >= least_switches, f"the states made {switches} switches"
    if mech.program.nq:
        assert max(np.abs(r["tau"]).max() for r in want) > 0.1  # the torques are not trivially zero


def test_the_driver_refuses_a_file_that_is_not_a_program(driver, tmp_path):
    bad = tmp_path / "bad.vmp"
    bad.write_bytes(b"VMDSLPRG" + b"\0" * 40)
    run = subprocess.run([str(driver), str(bad), str(bad)], capture_output=True, text=True)
    assert run.returncode == 1 and "program format version 0" in run.stderr
