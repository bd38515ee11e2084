"""Shapes that are not in the robot's URDF (board, knife, food), as plain data.

The simulator builds its MuJoCo scene from them; the recorder draws them in rerun. Each shape
is fixed to a URDF link (it moves with the robot) or to the world.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class Shape:
    """One rigid primitive.

    name: entity name, unique in a scene, e.g. ``board`` or ``knife/blade``;
    kind: ``box`` | ``cylinder`` | ``sphere`` | ``capsule`` | ``ellipsoid`` | ``mesh``;
    parent_link: URDF link the shape is fixed to, or None for the world;
    pos: position in the parent frame [m]; rot: 3x3 rotation in the parent frame;
    size: box half extents [m]; cylinder and capsule (radius, half length, 0) with the axis
    along local z; sphere (radius, 0, 0); ellipsoid semi-axes; mesh: scale;
    vertices / faces: triangle mesh for ``mesh`` (vertices [m] in the shape frame);
    rgba: colour, components in [0, 1].
    """

    name: str
    kind: str
    parent_link: str | None
    pos: np.ndarray
    rot: np.ndarray
    size: np.ndarray
    rgba: tuple[float, float, float, float] = (0.7, 0.7, 0.7, 1.0)
    vertices: np.ndarray | None = None
    faces: np.ndarray | None = None
    tags: dict = field(default_factory=dict)
