"""The table-top objects of the simulated living room and how to spawn them in PyBullet.

Cups are pybullet_data's mug (same mesh, two colours, as in the paper's study); bowls, the plate and
the cereal box are built from primitive shapes; the "unknown" objects are pybullet_data models no
detector in this package was trained on (duck, teddy, jenga block, lego brick, random_urdfs shapes).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: Object kinds. Only the scenario scorer reads them; perception never does.
CUP, BOWL, PLATE, UNKNOWN = "cup", "bowl", "plate", "unknown"


@dataclass(frozen=True)
class ObjectSpec:
    """How to spawn one object. ``urdf`` is relative to pybullet_data; ``shape`` names a procedural one."""

    name: str
    kind: str
    rgba: tuple[float, float, float, float] | None = None
    urdf: str | None = None
    scale: float = 1.0
    shape: str | None = None  # "bowl" | "plate" | "cylinder" (dims: radius, height) | "box" (dims: x, y, z)
    dims: tuple[float, ...] = ()  # procedural dimensions (metres), meaning per shape
    yaw_choices: tuple[float, ...] = (0.0, 90.0)  # degrees; a jitter of +-10 deg is added


# Handles face the camera's side (base -y), as a person sets a cup down facing them: a handle the
# camera cannot see is a real hazard for a top-down grasp (see the README's limitations).
CUPS = (
    ObjectSpec("red cup", CUP, (0.85, 0.12, 0.10, 1.0), urdf="objects/mug.urdf", scale=0.85, yaw_choices=(180.0,)),
    ObjectSpec("blue cup", CUP, (0.10, 0.30, 0.85, 1.0), urdf="objects/mug.urdf", scale=0.85, yaw_choices=(180.0,)),
)
BOWLS = (
    ObjectSpec("green bowl", BOWL, (0.15, 0.65, 0.25, 1.0), shape="bowl", dims=(0.075, 0.055)),
    ObjectSpec("yellow bowl", BOWL, (0.95, 0.80, 0.15, 1.0), shape="bowl", dims=(0.075, 0.055)),
)
PLATE_SPEC = ObjectSpec("plate", PLATE, (0.92, 0.92, 0.90, 1.0), shape="plate", dims=(0.10, 0.014))

#: Objects no detector knows that fit the 85 mm gripper ...
SMALL_UNKNOWNS = (
    ObjectSpec("duck", UNKNOWN, None, urdf="duck_vhacd.urdf", scale=0.8),
    ObjectSpec("teddy", UNKNOWN, None, urdf="teddy_vhacd.urdf", scale=0.75),
    ObjectSpec("jenga block", UNKNOWN, None, urdf="jenga/jenga.urdf", scale=1.0),
    ObjectSpec("lego brick", UNKNOWN, None, urdf="lego/lego.urdf", scale=1.6),
)
#: ... and ones too wide for it, which stay obstacles.
WIDE_UNKNOWNS = (
    ObjectSpec("odd shape 000", UNKNOWN, (0.6, 0.4, 0.7, 1.0), urdf="random_urdfs/000/000.urdf", scale=1.0),
    ObjectSpec("odd shape 004", UNKNOWN, (0.4, 0.6, 0.6, 1.0), urdf="random_urdfs/004/004.urdf", scale=1.0),
    ObjectSpec("cereal box", UNKNOWN, (0.80, 0.45, 0.15, 1.0), shape="box", dims=(0.11, 0.17, 0.21)),
    ObjectSpec("tray", UNKNOWN, None, urdf="tray/traybox.urdf", scale=0.33),
)
UNKNOWN_POOL = SMALL_UNKNOWNS + WIDE_UNKNOWNS


def _bowl_body(p, radius: float, height: float, rgba, orientation) -> int:
    """A bowl as a floor disc plus a ring of wall slabs fixed to it (PyBullet has no concave primitive)."""
    n, wall, floor_h = 16, 0.007, 0.008
    half_wall = [wall / 2, 2 * np.pi * radius / n * 1.08 / 2, height / 2]
    floor_col = p.createCollisionShape(p.GEOM_CYLINDER, radius=radius, height=floor_h)
    floor_vis = p.createVisualShape(p.GEOM_CYLINDER, radius=radius, length=floor_h, rgbaColor=rgba)
    wall_col = p.createCollisionShape(p.GEOM_BOX, halfExtents=half_wall)
    wall_vis = p.createVisualShape(p.GEOM_BOX, halfExtents=half_wall, rgbaColor=rgba)
    positions, orientations = [], []
    for i in range(n):
        a = 2 * np.pi * i / n
        positions.append([radius * np.cos(a), radius * np.sin(a), height / 2 - floor_h / 2])
        orientations.append(p.getQuaternionFromEuler([0, 0, a]))
    return p.createMultiBody(
        0.2, floor_col, floor_vis, [0, 0, 1.0], orientation,
        linkMasses=[0.01] * n, linkCollisionShapeIndices=[wall_col] * n,
        linkVisualShapeIndices=[wall_vis] * n, linkPositions=positions,
        linkOrientations=orientations, linkInertialFramePositions=[[0, 0, 0]] * n,
        linkInertialFrameOrientations=[[0, 0, 0, 1]] * n, linkParentIndices=[0] * n,
        linkJointTypes=[p.JOINT_FIXED] * n, linkJointAxis=[[0, 0, 1]] * n)


def spawn(p, spec: ObjectSpec, position, yaw_deg: float, data_path: str) -> int:
    """Create the body with its AABB centre at ``position`` (x, y) and its lowest point at z."""
    orn = p.getQuaternionFromEuler([0, 0, np.radians(yaw_deg)])
    if spec.shape is None:
        body = p.loadURDF(f"{data_path}/{spec.urdf}", [0, 0, 1.0], orn, globalScaling=spec.scale)
        if spec.rgba is not None:
            for link in range(-1, p.getNumJoints(body)):
                p.changeVisualShape(body, link, rgbaColor=spec.rgba)
    elif spec.shape == "bowl":
        body = _bowl_body(p, *spec.dims, spec.rgba, orn)
    elif spec.shape in ("plate", "cylinder"):
        radius, height = spec.dims
        col = p.createCollisionShape(p.GEOM_CYLINDER, radius=radius, height=height)
        vis = p.createVisualShape(p.GEOM_CYLINDER, radius=radius, length=height, rgbaColor=spec.rgba)
        body = p.createMultiBody(0.4, col, vis, [0, 0, 1.0], orn)
    elif spec.shape == "box":
        half = [d / 2 for d in spec.dims]
        col = p.createCollisionShape(p.GEOM_BOX, halfExtents=half)
        vis = p.createVisualShape(p.GEOM_BOX, halfExtents=half, rgbaColor=spec.rgba)
        body = p.createMultiBody(0.5, col, vis, [0, 0, 1.0], orn)
    else:  # pragma: no cover - specs are defined above
        raise ValueError(f"unknown procedural shape {spec.shape!r}")
    lo, hi = body_aabb(p, body)
    base_pos, base_orn = p.getBasePositionAndOrientation(body)
    centre = (np.asarray(lo) + np.asarray(hi)) / 2
    offset = np.asarray(base_pos) - np.array([centre[0], centre[1], lo[2]])
    target = np.asarray(position, dtype=float) + offset + np.array([0, 0, 0.001])
    p.resetBasePositionAndOrientation(body, target.tolist(), base_orn)
    p.changeDynamics(body, -1, lateralFriction=1.0, rollingFriction=0.001, spinningFriction=0.001)
    return body


def body_aabb(p, body: int) -> tuple[np.ndarray, np.ndarray]:
    """AABB of a body over its base and all its links (metres, world frame)."""
    lo, hi = p.getAABB(body, -1)
    lo, hi = np.asarray(lo), np.asarray(hi)
    for link in range(p.getNumJoints(body)):
        llo, lhi = p.getAABB(body, link)
        lo, hi = np.minimum(lo, llo), np.maximum(hi, lhi)
    return lo, hi
