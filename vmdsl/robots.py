"""Robot profiles: a TOML file (bundled in ``robots/``, or on ``$VMDSL_PATH``) naming a URDF that is already on disk, the
controlled joints and their limits, simulator joint friction, named frames and a start pose.

Loading a profile only reads TOML and the URDF's XML (fast, no pinocchio); the pinocchio model
is built on first use by :meth:`RobotProfile.pin_model`.
"""

from __future__ import annotations

import functools
import importlib.util
import os
import tomllib
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

from vmdsl import datapath

DEFAULT_CONTROL_RATE = 1000.0  # [Hz] of a bare URDF and of a profile that names none

if TYPE_CHECKING:  # numpy only for annotations here: `vmdsl check` does not import it
    import numpy as np


class ProfileError(Exception):
    """A robot profile or its URDF cannot be loaded; the message says why and what to do."""


@dataclass(frozen=True)
class FrameSpec:
    """A named frame fixed to a URDF link: ``link`` placement times the offset.

    xyz: translation in the link frame [m]; rpy: roll, pitch, yaw [rad] (rotation
    Rz(yaw) Ry(pitch) Rx(roll), as in URDF).
    """

    name: str
    link: str
    xyz: tuple[float, float, float] = (0.0, 0.0, 0.0)
    rpy: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def rotation(self):
        return rpy_matrix(*self.rpy)


def rpy_matrix(roll: float, pitch: float, yaw: float):
    """URDF rotation Rz(yaw) @ Ry(pitch) @ Rx(roll) as a (3, 3) numpy array."""
    import numpy as np

    cr, sr = np.cos(roll), np.sin(roll)
    cp, sp = np.cos(pitch), np.sin(pitch)
    cy, sy = np.cos(yaw), np.sin(yaw)
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


class _NamedFrames:
    """Frame lookup shared by profiles and frame tables (``frames`` aliases + URDF ``links``)."""

    frames: dict
    links: tuple

    def frame_names(self) -> list[str]:
        """Names usable as ``<robot>.<name>`` in a .vm file: aliases, then URDF links."""
        return list(self.frames) + [ln for ln in self.links if ln not in self.frames]

    def frame_spec(self, name: str) -> FrameSpec | None:
        if name in self.frames:
            return self.frames[name]
        if name in self.links:
            return FrameSpec(name, name)
        return None


@dataclass(frozen=True, eq=False)
class RobotProfile(_NamedFrames):
    """Everything vmdsl knows about one robot. Arrays are per controlled joint, in order."""

    name: str
    description: str
    source: Path | None  # the profile file, None for a bare URDF
    urdf_path: Path
    mesh_root: Path  # relative mesh file names start here
    package_dirs: tuple[Path, ...]  # roots for package:// mesh URIs
    joint_names: tuple[str, ...]
    locked_joints: dict[str, float]
    q_lower: np.ndarray  # [rad]
    q_upper: np.ndarray  # [rad]
    dq_max: np.ndarray  # [rad/s]
    tau_max: np.ndarray  # [N*m]
    dtau_max: np.ndarray  # [N*m/s]
    damping: np.ndarray  # [N*m*s/rad]
    armature: np.ndarray  # [kg*m^2]
    frictionloss: np.ndarray  # [N*m]
    control_rate: float  # [Hz]
    gravity_compensated: bool
    frames: dict[str, FrameSpec]
    q_start: np.ndarray  # [rad]
    links: tuple[str, ...] = field(default=())
    # the arm's collision reflex (libfranka set_collision_behavior), used by `vmdsl run` and
    # by the simulated plant alike: external joint torque [N*m] and external force at the end
    # effector [N] above which the arm stops; None: no reflex
    reflex_torque: float | None = None
    reflex_force: float | None = None
    # what drives the robot in `vmdsl run`: a name of vmdsl.hardware.registry.BACKENDS or a
    # module path defining open_backend (``[control] backend``); None: the profile names none
    backend: str | None = None
    # the velocity [rad/s] over which the simulated dry friction rises to its Coulomb level
    # (frictionloss / its slope at zero velocity), per joint (``[dynamics] friction_width``);
    # None: MuJoCo's default soft friction (1-7 mrad/s on the FR3, a near-Coulomb kink)
    friction_width: np.ndarray | None = None

    @property
    def nq(self) -> int:
        return len(self.joint_names)

    def pin_model(self):
        """The reduced pinocchio model (locked joints removed), built once per profile."""
        return _pin_model(self)


@functools.lru_cache(maxsize=None)
def _pin_model_cached(urdf: str, locked: tuple[tuple[str, float], ...], joints: tuple[str, ...]):
    import pinocchio as pin

    full = pin.buildModelFromUrdf(urdf)
    q_ref = pin.neutral(full)
    lock_ids = []
    for jname, value in locked:
        if not full.existJointName(jname):
            raise ProfileError(f"locked joint {jname!r} is not in {urdf}")
        jid = int(full.getJointId(jname))
        lock_ids.append(jid)
        q_ref[full.joints[jid].idx_q] = value
    extra = [
        int(j)
        for j in range(1, full.njoints)
        if full.names[j] not in joints and j not in lock_ids
    ]
    lock_ids += extra
    model = pin.buildReducedModel(full, sorted(lock_ids), q_ref) if lock_ids else full
    names = [model.names[j] for j in range(1, model.njoints)]
    if tuple(names) != joints:
        raise ProfileError(f"URDF joints {names} do not match the profile's {list(joints)}")
    return model


def _pin_model(profile: RobotProfile):
    return _pin_model_cached(
        str(profile.urdf_path),
        tuple(sorted(profile.locked_joints.items())),
        profile.joint_names,
    )


def available_profiles() -> list[str]:
    """Names of the profiles on the search path (:mod:`vmdsl.datapath`)."""
    return datapath.available("profile")


def find_profile(name: str) -> Path | None:
    """``<name>.toml`` on the search path: ``$VMDSL_PATH``, then the bundled profiles."""
    return datapath.find("profile", name)


def load_profile(name_or_path: str | os.PathLike) -> RobotProfile:
    """Load a profile by name (``fr3``), by ``.toml`` path, or wrap a bare ``.urdf`` file."""
    text = str(name_or_path)
    return _load(text)


def frame_table(name_or_path: str | os.PathLike) -> "FrameTable":
    """Only the frames of a profile (aliases and URDF links): what ``vmdsl check`` needs,
    without numpy or pinocchio."""
    text = str(name_or_path)
    if text.endswith(".urdf"):
        path = Path(text).resolve()
        if not path.is_file():
            raise ProfileError(f"URDF not found: {path}")
        joints = _urdf_joints(path)
        return FrameTable(path.stem, {}, tuple(_urdf_links(path)), tuple(joints), _prismatic(path, joints))
    path = Path(text) if text.endswith(".toml") else find_profile(text)
    if path is None or not path.is_file():
        raise ProfileError(datapath.not_found("profile", text))
    data = _read_toml(path.resolve())
    try:
        urdf, _, _ = _locate_urdf(data["urdf"], path.parent)
    except KeyError as exc:
        raise ProfileError(f"{path}: missing key {exc}") from None
    joints = tuple(data.get("joints", {}).get("names", ()))
    return FrameTable(data.get("name", path.stem), _frames(data, path, _urdf_links(urdf)), tuple(_urdf_links(urdf)),
                      joints, _prismatic(urdf, joints))


def profile_control_rate(name_or_path: str | os.PathLike) -> float:
    """The control rate [Hz] of a profile, read from its TOML alone (no numpy, no URDF): what
    ``vmdsl check`` needs for W102. A bare URDF or a profile without [control] rate runs at DEFAULT_CONTROL_RATE, as with
    :func:`load_profile`."""
    text = str(name_or_path)
    if text.endswith(".urdf"):
        return DEFAULT_CONTROL_RATE
    path = Path(text) if text.endswith(".toml") else find_profile(text)
    if path is None or not path.is_file():
        raise ProfileError(datapath.not_found("profile", text))
    return float(_read_toml(path.resolve()).get("control", {}).get("rate", DEFAULT_CONTROL_RATE))


@dataclass(frozen=True)
class FrameTable(_NamedFrames):
    """The frames and controlled joints of a robot, without its dynamics: what the checker needs."""

    name: str
    frames: dict
    links: tuple
    joint_names: tuple = ()
    prismatic: tuple = ()  # per joint: True for a prismatic joint (its coordinate is a length)


@functools.lru_cache(maxsize=None)
def _read_toml(path: Path) -> dict:
    try:
        return tomllib.loads(path.read_text())
    except (OSError, tomllib.TOMLDecodeError) as exc:
        raise ProfileError(f"{path}: {exc}") from None


def _frames(data: dict, path: Path, links) -> dict[str, FrameSpec]:
    frames = {
        fname: FrameSpec(
            fname,
            spec["link"],
            tuple(float(v) for v in spec.get("xyz", (0, 0, 0))),
            tuple(float(v) for v in spec.get("rpy", (0, 0, 0))),
        )
        for fname, spec in data.get("frames", {}).items()
    }
    for spec in frames.values():
        if spec.link not in links:
            raise ProfileError(f"{path}: frame {spec.name!r} is on unknown link {spec.link!r}")
    return frames


def _load(text: str) -> RobotProfile:
    if text.endswith(".urdf"):
        return _load_bare_urdf(Path(text))
    path = Path(text) if text.endswith(".toml") else find_profile(text)
    if path is None or not path.is_file():
        raise ProfileError(datapath.not_found("profile", text))
    return _load_profile_file(path.resolve())


#: Every key a profile file may hold, per table (docs/robots.md documents each); a frame table
#: ``[frames.NAME]`` holds FRAME_KEYS.
PROFILE_KEYS: dict[str, frozenset[str] | None] = {
    "name": None, "description": None,
    "urdf": frozenset({"package", "path", "mesh_root", "cmeel_share", "file", "locked_joints"}),
    "joints": frozenset({"names", "lower", "upper", "velocity", "effort", "torque_rate"}),
    "dynamics": frozenset({"damping", "armature", "frictionloss", "friction_width"}),
    "control": frozenset({"rate", "gravity_compensated", "backend"}),
    "frames": None,
    "start": frozenset({"q"}),
    "reflex": frozenset({"torque_threshold", "force_threshold"}),
}
FRAME_KEYS = frozenset({"link", "xyz", "rpy"})


def _check_keys(data: dict, path: Path) -> None:
    """A key the loader would ignore is a mistake (a typo would silently do nothing)."""
    def unknown(key: str, allowed, where: str) -> ProfileError:
        import difflib

        near = difflib.get_close_matches(key, sorted(allowed), n=1)
        hint = f"; did you mean '{near[0]}'?" if near else f" (allowed: {', '.join(sorted(allowed))})"
        return ProfileError(f"{path}: unknown key '{key}' in {where}{hint}")

    for key, value in data.items():
        if key not in PROFILE_KEYS:
            raise unknown(key, PROFILE_KEYS, "the profile")
        allowed = PROFILE_KEYS[key]
        if allowed is not None and isinstance(value, dict):
            for sub in value:
                if sub not in allowed:
                    raise unknown(sub, allowed, f"[{key}]")
    for name, frame in data.get("frames", {}).items():
        for sub in frame if isinstance(frame, dict) else ():
            if sub not in FRAME_KEYS:
                raise unknown(sub, FRAME_KEYS, f"[frames.{name}]")


@functools.lru_cache(maxsize=None)
def _load_profile_file(path: Path) -> RobotProfile:
    import numpy as np

    data = _read_toml(path)
    _check_keys(data, path)
    try:
        urdf_tab = data["urdf"]
        urdf_path, mesh_root, package_dirs = _locate_urdf(urdf_tab, path.parent)
        joints = data["joints"]
        names = tuple(joints["names"])
        n = len(names)

        def arr(table: dict, key: str, default: float | None = None):
            if key not in table:
                if default is None:
                    raise ProfileError(f"{path}: [{_table_name(table, data)}] needs '{key}'")
                return np.full(n, default)
            value = np.asarray(table[key], dtype=float)
            if value.shape == ():
                value = np.full(n, float(value))
            if value.shape != (n,):
                raise ProfileError(f"{path}: '{key}' needs {n} values, got {value.size}")
            return value

        dyn = data.get("dynamics", {})
        control = data.get("control", {})
        links = _urdf_links(urdf_path)
        frames = _frames(data, path, links)
        q_start = arr(data.get("start", {}), "q", 0.0)
        return RobotProfile(
            name=data.get("name", path.stem),
            description=data.get("description", ""),
            source=path,
            urdf_path=urdf_path,
            mesh_root=mesh_root,
            package_dirs=package_dirs,
            joint_names=names,
            locked_joints={k: float(v) for k, v in urdf_tab.get("locked_joints", {}).items()},
            q_lower=arr(joints, "lower"),
            q_upper=arr(joints, "upper"),
            dq_max=arr(joints, "velocity"),
            tau_max=arr(joints, "effort"),
            dtau_max=arr(joints, "torque_rate", np.inf),
            damping=arr(dyn, "damping", 0.0),
            armature=arr(dyn, "armature", 0.0),
            frictionloss=arr(dyn, "frictionloss", 0.0),
            control_rate=float(control.get("rate", DEFAULT_CONTROL_RATE)),
            gravity_compensated=bool(control.get("gravity_compensated", True)),
            frames=frames,
            q_start=q_start,
            links=tuple(links),
            reflex_torque=_optional_positive(data.get("reflex", {}), "torque_threshold", path),
            reflex_force=_optional_positive(data.get("reflex", {}), "force_threshold", path),
            backend=_backend_name(control, path),
            friction_width=_friction_width(dyn, n, path),
        )
    except KeyError as exc:
        raise ProfileError(f"{path}: missing key {exc}") from None


def _friction_width(dyn: dict, n: int, path) -> np.ndarray | None:
    """``[dynamics] friction_width`` [rad/s]: one positive value or one per joint (None when absent)."""
    import numpy as np

    if "friction_width" not in dyn:
        return None
    value = dyn["friction_width"]
    values = value if isinstance(value, list) else [value]
    if not all(isinstance(v, (int, float)) and not isinstance(v, bool) and v > 0 for v in values) \
            or len(values) not in (1, n):
        raise ProfileError(f"{path}: [dynamics] friction_width = {value!r} must be one positive number "
                           f"or {n} of them [rad/s]")
    return np.broadcast_to(np.asarray(values, dtype=float), (n,)).copy()


def _optional_positive(table: dict, key: str, path) -> float | None:
    """A positive number from ``table`` (None when absent)."""
    if key not in table:
        return None
    value = table[key]
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not value > 0:
        raise ProfileError(f"{path}: [reflex] {key} = {value!r} must be a positive number")
    return float(value)


def _backend_name(control: dict, path) -> str | None:
    """``[control] backend``: a backend name or module path (None when absent)."""
    value = control.get("backend")
    if value is None:
        return None
    if not isinstance(value, str) or not all(part.isidentifier() for part in value.split(".")):
        raise ProfileError(f"{path}: [control] backend = {value!r} must be a backend name (franka, mujoco) "
                           "or a Python module path such as \"mypkg.ur_rtde\"")
    return value


def _table_name(table: dict, data: dict) -> str:
    return next((k for k, v in data.items() if v is table), "?")


def _locate_urdf(tab: dict, base: Path) -> tuple[Path, Path, tuple[Path, ...]]:
    """Find a URDF without importing anything: an installed package's data, a cmeel share
    folder (example-robot-data), or a file next to the profile."""
    if "package" in tab:
        spec = importlib.util.find_spec(tab["package"])
        if spec is None or not spec.submodule_search_locations:
            raise ProfileError(
                f"the URDF comes from the Python package {tab['package']!r}, which is not "
                f"installed; `pip install {tab['package'].replace('_', '-')}`"
            )
        root = Path(next(iter(spec.submodule_search_locations)))
        urdf = root / tab["path"]
        mesh_root = root / tab.get("mesh_root", Path(tab["path"]).parent)
        package_dirs = (root.parent,)
    elif "cmeel_share" in tab:
        share = _cmeel_share()
        if share is None:
            raise ProfileError(
                "the URDF comes from a cmeel package (example-robot-data), which is not "
                "installed; `pip install example-robot-data` (or `pip install -e .[panda]`)"
            )
        urdf = share / tab["cmeel_share"]
        mesh_root = urdf.parent
        package_dirs = (share,)
    elif "file" in tab:
        urdf = (base / tab["file"]).resolve()
        mesh_root = urdf.parent
        package_dirs = (urdf.parent,)
    else:
        raise ProfileError("[urdf] needs one of 'package'+'path', 'cmeel_share' or 'file'")
    if not urdf.is_file():
        raise ProfileError(f"URDF not found: {urdf}")
    return urdf, mesh_root, package_dirs


def _cmeel_share() -> Path | None:
    import sysconfig  # only when needed: it is slow to import

    for key in ("purelib", "platlib"):
        share = Path(sysconfig.get_paths()[key]) / "cmeel.prefix" / "share"
        if share.is_dir():
            return share
    return None


CONTROLLED_JOINT_TYPES = ("revolute", "prismatic", "continuous")


@functools.lru_cache(maxsize=None)
def _urdf_joint_types(urdf: Path) -> dict[str, str]:
    """Every joint of a URDF with its type, in file order."""
    try:
        root = ET.parse(urdf).getroot()
    except (OSError, ET.ParseError) as exc:
        raise ProfileError(f"cannot read URDF {urdf}: {exc}") from None
    return {j.get("name"): j.get("type") for j in root.iter("joint") if j.get("name")}


def _urdf_joints(urdf: Path) -> list[str]:
    """The joints of a bare URDF that are controlled (revolute, prismatic, continuous), in order."""
    return [name for name, kind in _urdf_joint_types(urdf).items() if kind in CONTROLLED_JOINT_TYPES]


def _prismatic(urdf: Path, joints) -> tuple[bool, ...]:
    types = _urdf_joint_types(urdf)
    return tuple(types.get(name) == "prismatic" for name in joints)


@functools.lru_cache(maxsize=None)
def _urdf_links(urdf: Path) -> list[str]:
    try:
        root = ET.parse(urdf).getroot()
    except (OSError, ET.ParseError) as exc:
        raise ProfileError(f"cannot read URDF {urdf}: {exc}") from None
    return [el.get("name") for el in root.iter("link") if el.get("name")]


#: What a bare URDF gets where a profile would say more (docs/robots.md, "A robot from a URDF
#: alone"): a missing <limit> attribute's value [rad, rad/s, N*m].
BARE_LIMITS = {"lower": -3.141592653589793, "upper": 3.141592653589793, "velocity": 1.0, "effort": 10.0}


def bare_urdf_note(profile: RobotProfile) -> str | None:
    """One line saying what a robot without a profile runs with (None for a profile)."""
    if profile.source is not None:
        return None
    return (f"robot {profile.urdf_path.name} has no profile: {profile.nq} joints "
            f"({', '.join(profile.joint_names)}) with the limits of its <limit> tags (missing: +-pi rad, "
            f"{BARE_LIMITS['velocity']:g} rad/s, {BARE_LIMITS['effort']:g} N*m), no torque-rate limit, no joint "
            f"friction, no collision reflex, the limits enforced without margin, control rate "
            f"{profile.control_rate:g} Hz, start pose in the middle of each range; write a profile to change them "
            f"(docs/robots.md)")


def _load_bare_urdf(path: Path) -> RobotProfile:
    """A profile synthesised from a URDF alone: every revolute/prismatic joint is controlled,
    limits come from its <limit> tags, no friction, start at the middle of the joint range."""
    import numpy as np

    path = path.resolve()
    if not path.is_file():
        raise ProfileError(f"URDF not found: {path}")
    try:
        root = ET.parse(path).getroot()
    except ET.ParseError as exc:
        raise ProfileError(f"cannot read URDF {path}: {exc}") from None
    names, lo, hi, vel, eff = [], [], [], [], []
    for joint in root.iter("joint"):
        if joint.get("type") not in CONTROLLED_JOINT_TYPES:
            continue
        limit = joint.find("limit")
        get = (lambda k, d: float(limit.get(k, d))) if limit is not None else (lambda k, d: d)
        names.append(joint.get("name"))
        lo.append(get("lower", BARE_LIMITS["lower"]))
        hi.append(get("upper", BARE_LIMITS["upper"]))
        vel.append(get("velocity", BARE_LIMITS["velocity"]))
        eff.append(get("effort", BARE_LIMITS["effort"]))
    n = len(names)
    lo_a, hi_a = np.array(lo), np.array(hi)
    return RobotProfile(
        name=path.stem,
        description=f"bare URDF {path.name}",
        source=None,
        urdf_path=path,
        mesh_root=path.parent,
        package_dirs=(path.parent,),
        joint_names=tuple(names),
        locked_joints={},
        q_lower=lo_a,
        q_upper=hi_a,
        dq_max=np.array(vel),
        tau_max=np.array(eff),
        dtau_max=np.full(n, np.inf),
        damping=np.zeros(n),
        armature=np.zeros(n),
        frictionloss=np.zeros(n),
        control_rate=DEFAULT_CONTROL_RATE,
        gravity_compensated=True,
        frames={},
        q_start=(lo_a + hi_a) / 2,
        links=tuple(_urdf_links(path)),
    )


def chain_tip(profile: RobotProfile) -> str:
    """The child link of the profile's last controlled joint in its URDF (a bare URDF's tool
    link: where a scene without a knife puts the flange)."""
    root = ET.parse(profile.urdf_path).getroot()
    last = profile.joint_names[-1] if profile.joint_names else None
    for joint in root.iter("joint"):
        if joint.get("name") == last and joint.find("child") is not None:
            return joint.find("child").get("link")
    return profile.links[-1] if profile.links else "world"
