"""Every bundled mechanism checks clean, compiles, and keeps what the paper specifies."""

from __future__ import annotations

import pytest

import vmdsl
from conftest import MECHANISMS
from vmdsl.checker import check
from vmdsl.loader import LIBRARY

FILES = sorted(MECHANISMS.glob("*.vm")) + sorted(LIBRARY.rglob("*.vm"))


@pytest.mark.parametrize("path", FILES, ids=[p.name for p in FILES])
def test_checks_clean(path):
    result = check(path)
    assert result.ok, "\n".join(d.render() for d in result.diagnostics)
    assert not result.diagnostics, "\n".join(d.render() for d in result.diagnostics)


@pytest.mark.parametrize("path", sorted(MECHANISMS.glob("*.vm")), ids=lambda p: p.stem)
def test_compiles(path):
    mech = vmdsl.compile(path)
    ctx = mech.new_context()
    tau = mech.step(ctx, 0.0, mech.profile.q_start if mech.profile else None, mech._no_dq if not mech.profile else
                    mech.profile.q_start * 0)
    assert tau.shape == ((mech.profile.nq,) if mech.profile else (0,))


def test_rock_chop_structure():
    mech = check(MECHANISMS / "rock_chop.vm").mechanism
    assert set(mech.modes) == {"cut", "raise"} and mech.initial_mode == "cut"
    assert {m for m in mech.masses} == {"pa", "pb", "p3.keeper", "p4.keeper", "p5.keeper", "p6.keeper"}
    assert mech.masses["pa"].free == (1,) and mech.masses["pb"].free == (1, 2)
    kinds = {name: (c.category, c.kind) for name, c in mech.components.items()}
    assert kinds["tip"] == ("spring", "tanh") and kinds["handle"] == ("spring", "tanh")
    assert kinds["drive"] == ("follower", "tau")
    assert sum(1 for c in kinds.values() if c == ("spring", "tanh")) == 6  # tip, handle, 4 plane keepers
    assert [s.text for s in mech.switches] == ["cut -> raise", "raise -> cut"]
    cut = mech.switches[0]
    assert [a.kind for a in cut.actions] == ["shift", "count"] and cut.actions[0].target == "task"


# The paper's Tables 5 and 6 (SI units); 'default' is the robustness set.
PAPER = {
    "default": dict(k1=30, k2=130, sigma2=25, c2=2, k_ori=800, r22y=0.63, r22z=0.4, delta1=0.01, delta2=0.2, tau=0.1),
    "sim": dict(k1=60, k2=130, sigma2=25, c2=2, k_ori=800, r22y=0.53, r22z=0.35, delta1=0.01, delta2=0.2, tau=0.2),
    "uniform": dict(k1=25, k2=150, sigma2=25, c2=2, k_ori=1200, r22y=0.58, r22z=0.4, delta1=0.02, delta2=0.15,
                    tau=0.5),
    "fast": dict(k1=45, k2=200, sigma2=30, c2=2, k_ori=800, r22y=0.73, r22z=0.35, delta1=0.035, delta2=0.145,
                 tau=0.015),
    "slow": dict(k1=25, k2=120, sigma2=25, c2=2, k_ori=800, r22y=0.58, r22z=0.4, delta1=0.02, delta2=0.15, tau=0.5),
}
COMMON = dict(sigma1=10, c1=1, sigma_ori=50, c_ori=10, r21y=0.43, r21z=-0.1, pa_z=-0.1, m_a=0.1, m_ori=0.1)


@pytest.mark.parametrize("name", sorted(PAPER))
def test_parameter_sets_match_the_paper(name):
    from vmdsl.overrides import resolve_params

    mech = check(MECHANISMS / "rock_chop.vm").mechanism
    values, diags = resolve_params(mech, None if name == "default" else name)
    assert not diags
    for key, want in {**COMMON, **PAPER[name]}.items():
        assert values[key] == pytest.approx(want), key


def test_points_match_the_paper():
    """p1..p6 of Table 5 in the knife frame [m] (the knife mount moved and turned as the file
    says, tests/reference_rock_chop.KNIFE_FRAME_XYZ and KNIFE_FRAME_ROT_X)."""
    import numpy as np

    mech = vmdsl.compile(MECHANISMS / "rock_chop.vm")
    ctx = mech.new_context()
    R, p = _knife_pose(mech)
    expect = {"p1": (0, 0.2, 0.05), "p2": (0, -0.2, 0.05), "p3.at": (0, 0.5, 0), "p4.at": (0, -0.5, 0),
              "p5.at": (0, 0, 0.5), "p6.at": (0, 0, -0.5)}
    for name, local in expect.items():
        np.testing.assert_allclose(mech.point(ctx, name), R @ np.array(local) + p, atol=1e-12)


def _knife_pose(mech):
    import numpy as np
    import pinocchio as pin

    model = mech.profile.pin_model()
    data = model.createData()
    pin.framesForwardKinematics(model, data, mech.profile.q_start)
    spec = mech.profile.frames["knife_mount"]
    from reference_rock_chop import KNIFE_FRAME_ROT_X, KNIFE_FRAME_XYZ

    M = data.oMf[model.getFrameId(spec.link)]
    mount = M.rotation @ spec.rotation()
    R = mount @ pin.rpy.rpyToMatrix(KNIFE_FRAME_ROT_X, 0.0, 0.0)
    return R, M.rotation @ np.array(spec.xyz) + M.translation + mount @ np.array(KNIFE_FRAME_XYZ)


def test_a_library_template_may_use_templates_its_file_imports():
    """main.vm imports `pair` from mid.vm, whose body uses `pull`, which mid.vm imports from
    base.vm (main.vm never names it)."""
    from conftest import FIXTURES

    mech = vmdsl.compile(FIXTURES / "compile" / "nested" / "main.vm")
    assert mech.component_names == ["x.p.s", "x.d"]
