"""The virtual step by blocks (docs/semantics.md, "Stability"; vmdsl/lower.py coupled_groups):
the lowering puts the masses that a component couples into one block and the kernel solves
each block alone. Checked: the groups found for each way of coupling (a coordinate of two
masses, a chain, a ref bound to different masses in different modes); the block solve equals
the dense solve of all virtual DoFs at once (coupled, uncoupled and mixed, nonlinear laws,
switches, a robot); a hand-assembled numpy backward Euler of linear springs and dampers; a
block that needs the explicit fallback leaves the other blocks implicit."""

from __future__ import annotations

import numpy as np
import pytest

import vmdsl
from conftest import MECHANISMS


def write(tmp_path, text: str, name: str = "m.vm"):
    path = tmp_path / name
    path.write_text(text)
    return path


def masses_text(n: int, pairs=(), chain: bool = False, law: str = "linear(k)") -> str:
    """n free masses, each on a spring (law) and a damper to its own anchor; `pairs` adds a
    spring between masses i and j, `chain` one between each mass and the next."""
    lines = ["param k = 800 N/m", "param c = 3 N*s/m", "param kc = 300 N/m"]
    for i in range(n):
        lines += [f"point p{i} = world({0.1 * i:.2f}, 0, 0) m",
                  f"point s{i} = world({0.1 * i + 0.02:.2f}, {0.01 * (i % 3):.2f}, {0.03 - 0.01 * (i % 4):.2f}) m",
                  f"mass m{i} = {1 + 0.5 * (i % 3)} kg free in world near s{i}",
                  f"spring k{i} = {law} from m{i} to p{i}",
                  f"damper c{i} = linear(c) on m{i} - p{i}"]
    links = list(pairs) + ([(i, i + 1) for i in range(n - 1)] if chain else [])
    lines += [f"spring j{a}_{b} = linear(kc, rest = 5 cm) from m{a} to m{b}" for a, b in links]
    return "\n".join(lines) + "\n"


def groups(mech) -> list[list[str]]:
    """The masses of each block, by name, from the program's tables."""
    prog = mech.program
    out = []
    for bk in prog.blocks:
        dofs = [prog.vdofs[p].dof for p in range(bk.pos, bk.pos + bk.ndof)]
        names = []
        for i in dofs:
            name = prog.mass_names[prog.vdofs[i].mass]
            if name not in names:
                names.append(name)
        out.append(names)
    return out


REF_SWITCHED = """
point home = world(0, 0, 0) m
point s0 = world(0, 0, 0.1) m
point s1 = world(0.2, 0, 0.1) m
point s2 = world(0.4, 0, 0.1) m
point s3 = world(0.6, 0, 0.1) m
ref r = a
mass lead = 1 kg slides along world.z near s0
mass a = 1 kg slides along world.z near s1
mass b = 2 kg slides along world.z near s2
mass alone = 1 kg slides in world.xz near s3
spring pull = linear(100 N/m) from lead to r
spring ha = linear(50 N/m) from a to home
spring hb = linear(50 N/m) from b to home
spring hl = linear(50 N/m) from alone to home
damper d = linear(2 N*s/m) on (lead - alone).x
initial mode up
mode down { r = b }
switch up -> down when lead.z < 0.05 m
switch down -> up when lead.z > 0.09 m
"""


@pytest.mark.parametrize("text,expected", [
    (masses_text(3), [["m0"], ["m1"], ["m2"]]),
    (masses_text(4, pairs=[(0, 2)]), [["m0", "m2"], ["m1"], ["m3"]]),
    (masses_text(4, chain=True), [["m0", "m1", "m2", "m3"]]),
    (masses_text(5, pairs=[(3, 1), (4, 3)]), [["m0"], ["m1", "m3", "m4"], ["m2"]]),
    # a ref couples its user with every mass it is bound to in some mode; a damper on a
    # coordinate of two masses couples them
    (REF_SWITCHED, [["lead", "a", "b", "alone"]]),
    (REF_SWITCHED.replace("on (lead - alone).x", "on alone.x"), [["lead", "a", "b"], ["alone"]]),
])
def test_coupled_masses_share_a_block(tmp_path, text, expected):
    mech = vmdsl.compile(write(tmp_path, text))
    assert sorted(map(sorted, groups(mech))) == sorted(map(sorted, expected))
    dense = vmdsl.compile(write(tmp_path, text), dense=True)
    assert groups(dense) == [list(mech.program.mass_names)]


def coords(mech, ctx, name: str) -> np.ndarray:
    """The virtual coordinates of mass `name` [m] (its position along its free axes)."""
    row = mech.program.masses[mech.program.mass_names.index(name)]
    return ctx.x_virtual[row.dof:row.dof + row.ndof]


def run(mech, ticks: int, q=None, dq=None):
    """x, v of the virtual DoFs, the torques and the energy block after each tick."""
    ctx = mech.new_context(q0=q)
    h = mech.control_period
    out = []
    for i in range(ticks):
        tau = mech.step(ctx, i * h, q, dq)
        e = mech.energy(ctx)
        out.append(np.concatenate([ctx.x_virtual, ctx.v_virtual, tau, [e[k] for k in sorted(e)]]))
    return np.array(out), ctx


@pytest.mark.parametrize("text", [
    masses_text(6),
    masses_text(6, chain=True),
    masses_text(7, pairs=[(0, 3), (3, 5), (1, 2)]),
    masses_text(5, pairs=[(0, 4)], law="tanh(k, 20 N)"),
    REF_SWITCHED,
    REF_SWITCHED.replace("on (lead - alone).x", "on alone.x"),
], ids=["uncoupled", "chain", "mixed", "tanh", "ref", "ref-split"])
def test_blocks_equal_the_dense_solve(tmp_path, text):
    """The same mechanism lowered with one dense block of all virtual DoFs: every tick's state,
    torques and energies agree to rounding (the solves differ only in the order of sums)."""
    path = write(tmp_path, text)
    blocks, ctx = run(vmdsl.compile(path), 1500)
    dense, ctx_dense = run(vmdsl.compile(path, dense=True), 1500)
    assert np.all(np.isfinite(blocks))
    scale = np.maximum(np.abs(dense).max(axis=0), 1e-9)
    assert np.max(np.abs(blocks - dense) / scale) < 1e-10
    assert [(e.t, e.rule) for e in ctx.events] == [(e.t, e.rule) for e in ctx_dense.events]
    assert np.ptp(blocks[:, 0]) > 1e-3  # the masses moved


def test_blocks_equal_the_dense_solve_with_a_robot():
    """rock_chop on the FR3 at a fixed joint state with a joint velocity: the follower masses
    and the knife's mass run in their blocks; torques and virtual states as the dense solve."""
    path = MECHANISMS / "rock_chop.vm"
    mech = vmdsl.compile(path)
    assert len(mech.program.blocks) > 1
    q = mech.profile.q_start.copy()
    dq = np.linspace(-0.2, 0.2, len(q))
    blocks, _ = run(mech, 400, q, dq)
    dense, _ = run(vmdsl.compile(path, dense=True), 400, q, dq)
    scale = np.maximum(np.abs(dense).max(axis=0), 1e-9)
    assert np.max(np.abs(blocks - dense) / scale) < 1e-10


def reference_linear(n: int, links, k: float, c: float, kc: float, h: float, ticks: int):
    """Backward Euler of n free point masses on zero-rest linear springs k and dampers c to
    their anchors and zero-rest springs kc between linked masses, assembled by hand:
    M (v' - v) = h (-K (x + h v' - x_rest) - D v'), with K, D over the 3n coordinates.
    Positions of each tick [m], in world coordinates, mass by mass."""
    text = masses_text(n)
    anchors = np.array([[0.1 * i, 0.0, 0.0] for i in range(n)])
    start = np.array([[0.1 * i + 0.02, 0.01 * (i % 3), 0.03 - 0.01 * (i % 4)] for i in range(n)])
    m = np.repeat([1 + 0.5 * (i % 3) for i in range(n)], 3)
    K = np.zeros((n, n))
    for i in range(n):
        K[i, i] += k
    for a, b in links:
        K[a, a] += kc
        K[b, b] += kc
        K[a, b] -= kc
        K[b, a] -= kc
    K = np.kron(K, np.eye(3))
    D = np.kron(c * np.eye(n), np.eye(3))
    f0 = -k * anchors.ravel()  # the anchors' pull: F = K x + f0
    x, v = start.ravel().copy(), np.zeros(3 * n)
    A = np.diag(m) + h * D + h * h * K
    out = []
    for _ in range(ticks):
        dv = np.linalg.solve(A, h * (-(K @ x + f0) - D @ v - h * K @ v))
        v = v + dv
        x = x + h * v
        out.append(x.copy())
    return text, np.array(out)


@pytest.mark.parametrize("links", [[], [(0, 1)], [(0, 1), (1, 2), (3, 4)]])
def test_blocks_match_a_numpy_backward_euler(tmp_path, links):
    n, ticks = 5, 800
    text, want = reference_linear(n, links, 800.0, 3.0, 300.0, 1e-3, ticks)
    text += "".join(f"spring z{a}_{b} = linear(kc) from m{a} to m{b}\n" for a, b in links)
    mech = vmdsl.compile(write(tmp_path, text))
    assert len(mech.program.blocks) == n - len(links)
    ctx = mech.new_context()
    start = np.concatenate([mech.point(ctx, f"m{j}") for j in range(n)])
    x0 = np.concatenate([coords(mech, ctx, f"m{j}") for j in range(n)])
    got = []
    for i in range(ticks):
        mech.step(ctx, i * 1e-3, None, None)
        got.append(start + np.concatenate([coords(mech, ctx, f"m{j}") for j in range(n)]) - x0)
    assert np.ptp(want) > 0.01 and np.max(np.abs(np.array(got) - want)) < 1e-12


def test_the_explicit_fallback_stays_in_its_block(tmp_path):
    """Mass q sits on a rest-length spring compressed to 1 mm (a negative transverse stiffness:
    its block is not positive definite, so it steps explicitly), mass z on a stiff spring
    (omega h = 1.9): z still follows backward Euler, as when it is alone."""
    q_part = """
point anchor = world(-0.001, 0, 0) m
point start = world(0, 1e-6, 0) m
mass q = 1 kg slides along world.y near start
spring s = linear(7014 N/m, rest = 0.5 m) from q to anchor
damper dq = linear(100 N*s/m) on q.y
"""
    z_part = """
point home = world(0, 0, 0) m
point zs = world(0, 0, 0.1) m
mass z = 1 kg slides along world.z near zs
spring sz = linear(3.6e6 N/m) from z to home
"""
    both = vmdsl.compile(write(tmp_path, q_part + z_part, "both.vm"))
    alone = vmdsl.compile(write(tmp_path, z_part, "z.vm"))
    assert groups(both) == [["q"], ["z"]]
    ctx, ctx_alone = both.new_context(), alone.new_context()
    k, h, x, v = 3.6e6, 1e-3, 0.1, 0.0
    z = np.array([-0.001, -1e-6])  # anchor - q
    push = 7014.0 * (np.hypot(*z) - 0.5) * z[1] / np.hypot(*z)  # -J^T F on q [N]
    for i in range(300):
        both.step(ctx, i * h, None, None)
        alone.step(ctx_alone, i * h, None, None)
        v = (v - h * k * x) / (1.0 + h * h * k)
        x = x + h * v
        assert coords(both, ctx, "z")[0] == pytest.approx(x, rel=1e-12, abs=1e-15)
        if i == 0:  # explicit: v' = v + h Q / m
            row = both.program.masses[both.program.mass_names.index("q")]
            assert ctx.v_virtual[row.dof] == pytest.approx(h * push, rel=1e-9)
    assert coords(both, ctx, "z")[0] == coords(alone, ctx_alone, "z")[0]
    assert np.isfinite(ctx.x_virtual).all()
