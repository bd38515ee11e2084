"""Knife files (``knives/<name>.toml``, bundled or on ``$VMDSL_PATH``): a parametric rock-chop knife and its mount.

Geometry lives in the *spine frame* S of the knife: origin on the spine where the printed mount
clamps the blade, x normal to the blade plane, y along the spine towards the tip, z up (away
from the edge). The scene places S in the robot's ``knife_mount`` frame (see
:mod:`vmdsl.sim.scene`); for the bundled knives the two coincide.

The blade outline is the spine (a straight line at z = 0 from the heel to the tip), the heel
(a vertical line of height ``blade.height``) and the edge: one circular arc of radius
``blade.belly_radius`` through the heel's edge point and the tip. The arc's lowest point lies
between heel and tip, so the blade rolls on its belly. In MuJoCo the edge is a thin cylinder
(a disk) of that radius: disks roll on a box without sticking (capsule chains and hull meshes
catch on their corners).

A knife is a description: its geometry and masses in the spine frame. The model specification
(:mod:`vmdsl.sim.model`) places it on the robot.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from vmdsl import datapath
from vmdsl.sim.schema import Field, SceneError, find_file, flatten, positive, read_toml, resolve, within

__all__ = ["ARC_SEGMENTS", "KNIFE_SCHEMA", "Knife", "MassProperties", "SceneError", "available_knives",
           "belly_radius_range", "box_mass", "cylinder_mass", "knife_from_values", "load_knife", "plate_mass"]

# --------------------------------------------------------------------------------------------
# Mass properties


@dataclass(frozen=True)
class MassProperties:
    """A rigid body's mass [kg], centre of mass ``com`` [m] and inertia about the COM
    [kg*m^2], both in one reference frame."""

    mass: float
    com: np.ndarray
    inertia: np.ndarray

    def __add__(self, other: "MassProperties") -> "MassProperties":
        m = self.mass + other.mass
        com = (self.mass * self.com + other.mass * other.com) / m
        inertia = self.shifted(com) + other.shifted(com)
        return MassProperties(m, com, inertia)

    def shifted(self, point: np.ndarray) -> np.ndarray:
        """Inertia about ``point`` (parallel-axis theorem) [kg*m^2]."""
        d = self.com - np.asarray(point, dtype=float)
        return self.inertia + self.mass * (d @ d * np.eye(3) - np.outer(d, d))

    def transformed(self, rot: np.ndarray, pos: np.ndarray) -> "MassProperties":
        """The same body seen from a frame in which this one has rotation ``rot`` and
        origin ``pos``."""
        return MassProperties(self.mass, rot @ self.com + pos, rot @ self.inertia @ rot.T)


def box_mass(mass: float, full_size, center) -> MassProperties:
    """A solid box with edges ``full_size`` [m] along the frame axes."""
    a, b, c = (float(s) for s in full_size)
    inertia = mass / 12.0 * np.diag([b * b + c * c, a * a + c * c, a * a + b * b])
    return MassProperties(mass, np.asarray(center, dtype=float), inertia)


def cylinder_mass(mass: float, radius: float, height: float, center) -> MassProperties:
    """A solid cylinder with its axis along the frame's z axis."""
    ixx = mass * (3 * radius**2 + height**2) / 12.0
    inertia = np.diag([ixx, ixx, mass * radius**2 / 2.0])
    return MassProperties(mass, np.asarray(center, dtype=float), inertia)


def plate_mass(mass: float, outline_yz: np.ndarray, thickness: float) -> MassProperties:
    """A flat plate of uniform density in the y-z plane (x = 0 mid-plane), bounded by the
    counter-clockwise polygon ``outline_yz`` (n, 2) [m]; exact polygon integrals."""
    y, z = outline_yz[:, 0], outline_yz[:, 1]
    y1, z1 = np.roll(y, -1), np.roll(z, -1)
    c = y * z1 - y1 * z
    area = c.sum() / 2.0
    if area <= 0:
        raise ValueError("plate outline must be counter-clockwise and non-degenerate")
    cy = ((y + y1) * c).sum() / (6 * area)
    cz = ((z + z1) * c).sum() / (6 * area)
    iyy = ((y * y + y * y1 + y1 * y1) * c).sum() / 12.0  # integral of y^2 dA
    izz = ((z * z + z * z1 + z1 * z1) * c).sum() / 12.0  # integral of z^2 dA
    iyz = ((y * z1 + 2 * y * z + 2 * y1 * z1 + y1 * z) * c).sum() / 24.0
    sigma = mass / area
    t2 = mass * thickness**2 / 12.0
    about_origin = np.array(
        [
            [sigma * (iyy + izz), 0.0, 0.0],
            [0.0, sigma * izz + t2, -sigma * iyz],
            [0.0, -sigma * iyz, sigma * iyy + t2],
        ]
    )
    com = np.array([0.0, cy, cz])
    inertia = about_origin - mass * (com @ com * np.eye(3) - np.outer(com, com))
    return MassProperties(mass, com, inertia)


# --------------------------------------------------------------------------------------------
# The knife

PAYLOAD = "an FR3 or Panda carries at most 3 kg"
KNIFE = "beyond a kitchen knife (chef's knives: blades 0.15-0.30 m long, 2-3 mm thick)"
#: Lengths of the handle, the mount and the sensor [m]: a tool this large is out of scale.
PART = within(0, 0.5, "m", "a part larger than 0.5 m is not a knife's", open_low=True)

KNIFE_SCHEMA: dict[str, Field] = {
    "name": Field("", "str", "knife name"),
    "description": Field("", "str", "one line"),
    "blade.length": Field(None, "float", "heel to tip along the spine [m]",
                          within(0, 0.6, "m", KNIFE, open_low=True)),
    "blade.height": Field(None, "float", "spine to edge at the heel [m]",
                          within(0, 0.2, "m", KNIFE, open_low=True)),
    "blade.belly_radius": Field(None, "float", "radius of the edge arc [m]", positive),
    "blade.thickness": Field(0.002, "float", "blade thickness [m]", within(0, 0.02, "m", KNIFE, open_low=True)),
    "blade.heel": Field(None, "float", "heel position along the spine frame y [m]",
                        within(-0.5, 0.5, "m", "the heel lies near the mount")),
    "blade.mass": Field(None, "float", "blade mass [kg]", within(0, 3, "kg", PAYLOAD, open_low=True)),
    "handle.length": Field(0.12, "float", "handle length from the heel [m]", PART),
    "handle.height": Field(0.025, "float", "handle height [m]", PART),
    "handle.width": Field(0.02, "float", "handle width [m]", PART),
    "handle.drop": Field(0.01, "float", "handle axis below the spine [m]",
                         within(-0.5, 0.5, "m", "the handle lies near the spine")),
    "handle.mass": Field(0.05, "float", "handle mass [kg]", within(0, 3, "kg", PAYLOAD)),
    "mount.offset": Field(0.10, "float", "flange to spine along the flange axis [m]", PART),
    "mount.mass": Field(0.04, "float", "printed adapter mass (tool side) [kg]",
                        within(0, 3, "kg", PAYLOAD)),
    "mount.size": Field((0.03, 0.05), "vec2", "adapter cross-section x, y [m]", PART),
    "sensor.height": Field(0.0375, "float", "wrist F/T sensor height [m]", PART),
    "sensor.radius": Field(0.0375, "float", "wrist F/T sensor radius [m]", PART),
    "sensor.mass": Field(0.30, "float", "wrist F/T sensor mass (flange side) [kg]",
                         within(0, 3, "kg", PAYLOAD, open_low=True)),
}

#: Number of straight segments approximating the edge arc in outlines and meshes.
ARC_SEGMENTS = 48


@dataclass(frozen=True)
class Knife:
    """A loaded knife. Lengths [m], masses [kg]; positions in the spine frame S.

    Derived geometry: ``belly_center`` (y, z) of the edge circle, ``low_point`` (y, z) of the
    edge's lowest point, ``tip`` and ``heel_edge`` (y, z) [m].
    """

    name: str
    description: str
    source: Path | None
    length: float
    height: float
    belly_radius: float
    thickness: float
    heel: float
    blade_mass: float
    handle_length: float
    handle_height: float
    handle_width: float
    handle_drop: float
    handle_mass: float
    mount_offset: float
    mount_mass: float
    mount_size: tuple[float, float]
    sensor_height: float
    sensor_radius: float
    sensor_mass: float

    @property
    def tip(self) -> np.ndarray:
        return np.array([self.heel + self.length, 0.0])

    @property
    def heel_edge(self) -> np.ndarray:
        return np.array([self.heel, -self.height])

    @property
    def belly_center(self) -> np.ndarray:
        p, q = self.heel_edge, self.tip
        chord = q - p
        c = float(np.hypot(*chord))
        normal = np.array([-chord[1], chord[0]]) / c
        return (p + q) / 2 + normal * math.sqrt(self.belly_radius**2 - c * c / 4)

    @property
    def low_point(self) -> np.ndarray:
        yc, zc = self.belly_center
        return np.array([yc, zc - self.belly_radius])

    def edge_angles(self) -> tuple[float, float]:
        """Angles [rad] of heel-edge and tip on the edge circle, measured from straight down
        (positive towards the tip)."""
        yc, zc = self.belly_center
        heel = math.atan2(self.heel - yc, zc + self.height)
        tip = math.atan2(self.heel + self.length - yc, zc)
        return heel, tip

    def edge_points(self, n: int = ARC_SEGMENTS + 1) -> np.ndarray:
        """``n`` points along the edge from heel to tip, (n, 3) in the spine frame [m]."""
        a0, a1 = self.edge_angles()
        phi = np.linspace(a0, a1, n)
        yc, zc = self.belly_center
        r = self.belly_radius
        return np.column_stack([np.zeros(n), yc + r * np.sin(phi), zc - r * np.cos(phi)])

    def outline(self) -> np.ndarray:
        """Blade outline (spine, heel, edge) as a counter-clockwise (y, z) polygon [m]."""
        edge = self.edge_points()[:, 1:]
        heel_top = np.array([[self.heel, 0.0]])
        # heel top -> heel edge -> along the edge -> tip (last edge point), closed by the spine
        return np.vstack([heel_top, edge])

    def blade_mesh(self) -> tuple[np.ndarray, np.ndarray]:
        """The blade as a closed triangle mesh: (vertices (2n, 3) [m], faces (m, 3) int),
        the outline extruded by ``thickness`` along x, faces wound outwards."""
        poly = self.outline()
        n = len(poly)
        h = self.thickness / 2
        verts = np.vstack(
            [
                np.column_stack([np.full(n, h), poly]),  # +x side
                np.column_stack([np.full(n, -h), poly]),  # -x side
            ]
        )
        faces = []
        for i in range(1, n - 1):  # the outline is convex: fans
            faces.append((0, i, i + 1))  # +x face, counter-clockwise seen from +x
            faces.append((n, n + i + 1, n + i))
        for i in range(n):
            j = (i + 1) % n
            faces.append((i, n + i, n + j))
            faces.append((i, n + j, j))
        return verts, np.asarray(faces, dtype=np.int32)

    def handle_center(self) -> np.ndarray:
        """Centre of the handle box in the spine frame [m]."""
        return np.array([0.0, self.heel - self.handle_length / 2, -self.handle_drop])

    def tool_mass(self) -> MassProperties:
        """Mass properties of everything below the sensor's measuring face (adapter, blade,
        handle), in the spine frame."""
        blade = plate_mass(self.blade_mass, self.outline(), self.thickness)
        handle = box_mass(
            self.handle_mass,
            (self.handle_width, self.handle_length, self.handle_height),
            self.handle_center(),
        )
        parts = blade + handle
        if self.mount_mass > 0:
            center, size = self.adapter_box()
            parts = parts + box_mass(self.mount_mass, size, center)
        return parts

    def sensor_mass_properties(self) -> MassProperties:
        """The F/T sensor body (flange side of the measuring face), in the spine frame."""
        center = np.array([0.0, 0.0, self.mount_offset - self.sensor_height / 2])
        return cylinder_mass(self.sensor_mass, self.sensor_radius, self.sensor_height, center)

    @property
    def sensor_face(self) -> np.ndarray:
        """The wrench reference point (sensor measuring face centre) in the spine frame [m]."""
        return np.array([0.0, 0.0, self.mount_offset - self.sensor_height])

    def adapter_box(self) -> tuple[np.ndarray, np.ndarray]:
        """(centre, full size) of the printed adapter between the sensor face and the spine,
        in the spine frame [m]."""
        h = self.mount_offset - self.sensor_height
        return np.array([0.0, 0.0, h / 2]), np.array([self.mount_size[0], self.mount_size[1], h])


def belly_radius_range(length: float, height: float) -> tuple[float, float]:
    """Radii [m] for which the edge arc through heel-edge and tip stays under the spine and has
    its lowest point between heel and tip: ((L^2+H^2)/(2L), (L^2+H^2)/(2H))."""
    s = length**2 + height**2
    return s / (2 * length), s / (2 * height)


def load_knife(name_or_path: str | Path, overrides: dict[str, object] | None = None,
               base: Path | None = None) -> Knife:
    """Load the knife ``<name>`` (``knives/<name>.toml`` on the search path of
    :mod:`vmdsl.datapath`) or a knife file by path.

    overrides: dotted keys such as ``{"blade.belly_radius": 0.25}``; unknown keys raise
    :class:`SceneError` listing the valid ones. base: directory for relative paths.
    """
    path = find_file(name_or_path, "knife", base)
    values = resolve(str(path), KNIFE_SCHEMA, flatten(read_toml(path)), overrides, "knife override")
    return knife_from_values(values, path)


def knife_from_values(v: dict[str, object], source: Path | None) -> Knife:
    where = str(source) if source else "knife"
    length, height, radius = v["blade.length"], v["blade.height"], v["blade.belly_radius"]
    lo, hi = belly_radius_range(length, height)
    if not lo <= radius < hi:
        raise SceneError(
            f"{where}: blade.belly_radius = {radius} m does not fit a {length} m long, "
            f"{height} m high blade; valid: {lo:.4f} <= belly_radius < {hi:.4f} m (smaller "
            f"bends the edge above the spine, larger puts its lowest point behind the heel)"
        )
    if v["mount.offset"] <= v["sensor.height"]:
        raise SceneError(
            f"{where}: mount.offset = {v['mount.offset']} m must exceed sensor.height = "
            f"{v['sensor.height']} m (the adapter sits between sensor and spine)"
        )
    if v["handle.drop"] + v["handle.height"] / 2 > height:
        raise SceneError(f"{where}: the handle reaches below the heel's edge; lower handle.drop")
    if v["blade.thickness"] >= height:
        raise SceneError(f"{where}: blade.thickness must be much smaller than blade.height")
    return Knife(
        name=v["name"] or (source.stem if source else "knife"),
        description=v["description"],
        source=source,
        length=length,
        height=height,
        belly_radius=radius,
        thickness=v["blade.thickness"],
        heel=v["blade.heel"],
        blade_mass=v["blade.mass"],
        handle_length=v["handle.length"],
        handle_height=v["handle.height"],
        handle_width=v["handle.width"],
        handle_drop=v["handle.drop"],
        handle_mass=v["handle.mass"],
        mount_offset=v["mount.offset"],
        mount_mass=v["mount.mass"],
        mount_size=v["mount.size"],
        sensor_height=v["sensor.height"],
        sensor_radius=v["sensor.radius"],
        sensor_mass=v["sensor.mass"],
    )


def available_knives() -> list[str]:
    """Names of the knives on the search path (``$VMDSL_PATH``, then the bundled ones)."""
    return datapath.available("knife")
