"""The plant in pinocchio: the same :class:`~vmdsl.sim.model.ModelSpec` MuJoCo is built from,
as a pinocchio model (for controllers, identification and tests that need the plant's own
dynamics)."""

from __future__ import annotations

import xml.etree.ElementTree as ET

import numpy as np

from vmdsl.sim.model import as_model
from vmdsl.sim.schema import SceneError


def pinocchio_model(model):
    """(pinocchio model, knife frame id) with the plant's dynamics: the profile's URDF without
    the links below the tool link (hand, fingers), plus the tool's bodies fixed to it, the
    profile's armature, and the knife frame K added as ``vmdsl_knife_frame``. ``model``: a
    :class:`~vmdsl.sim.model.ModelSpec` (or a scene). Its gravity torque equals
    :meth:`Plant.gravity_torque` and its mass matrix MuJoCo's (the profile's ``pin_model()``
    still carries the Franka hand instead)."""
    import pinocchio as pin

    spec = as_model(model)
    profile = spec.profile
    root = ET.parse(profile.urdf_path).getroot()
    dropped = set(spec.replaced_links)
    for joint in root.findall("joint"):
        child = joint.find("child")
        if child is not None and child.get("link") in dropped:
            root.remove(joint)
    for link in root.findall("link"):
        if link.get("name") in dropped:
            root.remove(link)
    for element in list(root):  # transmissions etc. naming dropped joints
        if element.tag not in ("link", "joint"):
            root.remove(element)
    pm = pin.buildModelFromXML(ET.tostring(root, encoding="unicode"))
    names = [pm.names[j] for j in range(1, pm.njoints)]
    if tuple(names) != profile.joint_names:
        raise SceneError(f"pinocchio joints {names} do not match the profile's {list(profile.joint_names)}")
    fid = pm.getFrameId(spec.link)
    frame = pm.frames[fid]
    for body in spec.bodies:
        mp = body.inertia
        inertia = pin.Inertia(mp.mass, body.pos + body.rot @ mp.com, body.rot @ mp.inertia @ body.rot.T)
        pm.inertias[int(frame.parentJoint)] += frame.placement.act(inertia)
    pm.armature[:] = np.asarray(profile.armature, dtype=float)
    krot, kpos = spec.tool_frame
    kid = pm.addFrame(pin.Frame("vmdsl_knife_frame", int(frame.parentJoint), int(fid),
                                frame.placement * pin.SE3(krot, kpos), pin.FrameType.OP_FRAME))
    return pm, int(kid)
