"""The one motion model: the path a plan makes the robot take, shared by the cross-check, the robot
envelope and every robot backend, so that what is checked is what moves.

A plan is turned into controller motions by :func:`trajectory`. Each :class:`Motion` is one
``movel`` of a UR controller: the TCP goes along the straight line between its two poses and the
tool turns along the **shortest rotation** between their orientations (a slerp), both with one
common progress parameter ``s`` in [0, 1] — how the UR controller interpolates a linear move. The
cross-check sweeps exactly these motions (:meth:`Motion.sample`), the ``ur`` and ``dry-run``
backends send one ``movel`` per motion, and the simulated arm executes the same samples.

A planned turn larger than :data:`MAX_TURN_PER_MOTION_DEG` is cut into several motions along the
plan's own yaw/tilt path, because the shortest rotation becomes ambiguous near 180° (tilt 100° →
−100° would go through "pointing up" on the controller, through "pointing down" in the plan). Each
piece turns at most that much, so the controller and the check agree on which way the tool turns,
and the tool follows the plan's orientation path at every piece's ends.

Frames and units: base frame, metres, degrees (yaw about base z, tilt about base x, as in
:mod:`nvp_hri.actions`).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from ..actions import Grasp, Home, Move, Plan, Pour, Release

#: The largest turn (deg) one controller motion makes; larger planned turns are split.
MAX_TURN_PER_MOTION_DEG = 30.0
#: A move is vertical (a straight descent or retreat) when it shifts at most this much sideways (m)
#: and does not turn the tool (deg).
VERTICAL_XY_TOLERANCE = 0.002
VERTICAL_TURN_TOLERANCE_DEG = 0.5


def tool_rotation(yaw_deg: float, tilt_deg: float) -> np.ndarray:
    """Rotation base <- tool of the gripper pointing down (tool z = -base z), turned by ``yaw_deg``
    about base z (0: fingers close along base y) and then tilted by ``tilt_deg`` about base x."""
    cy, sy = math.cos(math.radians(yaw_deg)), math.sin(math.radians(yaw_deg))
    ct, st = math.cos(math.radians(tilt_deg)), math.sin(math.radians(tilt_deg))
    # Rx(tilt) @ Rz(yaw) @ diag(1, -1, -1), multiplied out.
    return np.array([[cy, sy, 0.0], [ct * sy, -ct * cy, st], [st * sy, -st * cy, -ct]])


def _log(R: np.ndarray) -> np.ndarray:
    """Rotation vector (rad) of the rotation matrix R."""
    cos = (np.trace(R) - 1.0) / 2.0
    angle = math.acos(min(1.0, max(-1.0, cos)))
    if angle < 1e-9:
        return np.zeros(3)
    if angle > math.pi - 1e-3:  # near a half turn the skew part vanishes: use the general routine
        return Rotation.from_matrix(R).as_rotvec()
    w = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    return w * (angle / (2.0 * math.sin(angle)))


def _exp(rotvecs: np.ndarray) -> np.ndarray:
    """Rotation matrices (n, 3, 3) of rotation vectors (n, 3) (Rodrigues' formula)."""
    theta = np.linalg.norm(rotvecs, axis=1)
    k = np.divide(rotvecs, theta[:, None], out=np.zeros_like(rotvecs), where=theta[:, None] > 1e-12)
    K = np.zeros((len(rotvecs), 3, 3))
    K[:, 0, 1], K[:, 0, 2], K[:, 1, 2] = -k[:, 2], k[:, 1], -k[:, 0]
    K[:, 1, 0], K[:, 2, 0], K[:, 2, 1] = k[:, 2], -k[:, 1], k[:, 0]
    s, c = np.sin(theta)[:, None, None], (1.0 - np.cos(theta))[:, None, None]
    return np.eye(3) + s * K + c * (K @ K)


@dataclass(frozen=True)
class ToolPose:
    """TCP position (m, base frame) and the gripper's yaw and tilt (deg). ``quat``: the exact
    orientation (x, y, z, w; base <- tool) when the robot reports one that yaw and tilt describe
    only approximately (stopped part way through a turn); it then wins over yaw and tilt."""

    position: tuple[float, float, float]
    yaw_deg: float = 0.0
    tilt_deg: float = 0.0
    quat: tuple[float, float, float, float] | None = None

    @property
    def rotation(self) -> np.ndarray:
        if self.quat is not None:
            return Rotation.from_quat(self.quat).as_matrix()
        return tool_rotation(self.yaw_deg, self.tilt_deg)

    @property
    def xyz(self) -> np.ndarray:
        return np.asarray(self.position, dtype=float)


def turn_deg(a: ToolPose, b: ToolPose) -> float:
    """Angle (deg) of the shortest rotation from orientation ``a`` to ``b``."""
    return float(np.degrees(np.linalg.norm(_log(a.rotation.T @ b.rotation))))


@dataclass(frozen=True)
class Motion:
    """One controller motion (a ``movel``) of plan step ``step``: from ``start`` to ``end``,
    position linear, orientation along the shortest rotation. ``kind``: "move", "home", "pour"
    (tilting into the pour) or "pour_back"; ``speed``: the plan's requested TCP speed (m/s) or None;
    ``held``: the Γ index of what the gripper holds during it."""

    step: int
    start: ToolPose
    end: ToolPose
    kind: str
    speed: float | None = None
    held: int | None = None

    @functools.cached_property
    def _relative(self) -> tuple[np.ndarray, np.ndarray]:
        """(R0, rotation vector of R0ᵀ R1): the turn as one rotation about a fixed tool axis."""
        R0 = self.start.rotation
        return R0, _log(R0.T @ self.end.rotation)

    @property
    def distance(self) -> float:
        return float(np.linalg.norm(self.end.xyz - self.start.xyz))

    @functools.cached_property
    def turn_deg(self) -> float:
        return float(np.degrees(np.linalg.norm(self._relative[1])))

    @property
    def is_vertical(self) -> bool:
        d = self.end.xyz - self.start.xyz
        return bool(np.hypot(d[0], d[1]) <= VERTICAL_XY_TOLERANCE and self.turn_deg <= VERTICAL_TURN_TOLERANCE_DEG)

    def samples(self, step_m: float = 0.005, step_deg: float = 2.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The motion at ``n + 1`` evenly spaced values of ``s`` (0 and 1 included), spaced so that
        neighbours are at most ``step_m`` apart in position and ``step_deg`` in orientation.
        Returns (s (n+1,), positions (n+1, 3) m, rotations (n+1, 3, 3) base <- tool)."""
        n = max(1, math.ceil(self.distance / step_m), math.ceil(self.turn_deg / step_deg))
        s = np.linspace(0.0, 1.0, n + 1)
        return s, self.positions(s), self.rotations(s)

    def positions(self, s) -> np.ndarray:
        s = np.asarray(s, dtype=float)[:, None]
        return self.start.xyz + s * (self.end.xyz - self.start.xyz)

    def rotations(self, s) -> np.ndarray:
        """Orientations at ``s``: R0 · exp(s · log(R0ᵀ R1)), the shortest rotation at a constant rate."""
        s = np.asarray(s, dtype=float)
        R0, rv = self._relative
        if self.turn_deg < 1e-9:
            return np.repeat(R0[None], len(s), axis=0)
        return R0 @ _exp(s[:, None] * rv)


@dataclass(frozen=True)
class GripperAction:
    """A step that does not move the TCP: "grasp" (of ``target``), "release" or "pour_hold"."""

    step: int
    kind: str
    pose: ToolPose
    target: int | None = None
    held: int | None = None


def trajectory(plan: Plan, start: ToolPose, home_tcp, held: int | None = None) -> list[Motion | GripperAction]:
    """Everything the robot does for ``plan`` from ``start`` holding ``held``, in order.

    ``home`` keeps the yaw and returns the tilt to 0; a pour tilts to its angle, holds, and tilts back
    to the tilt it started from. Planned turns beyond :data:`MAX_TURN_PER_MOTION_DEG` become several
    motions along the plan's yaw/tilt path (see the module docstring)."""
    out: list[Motion | GripperAction] = []
    pose = ToolPose(tuple(float(v) for v in start.position), float(start.yaw_deg), float(start.tilt_deg), start.quat)

    def go(i: int, goal: ToolPose, kind: str, speed: float | None) -> None:
        nonlocal pose
        planned = abs(goal.yaw_deg - pose.yaw_deg) + abs(goal.tilt_deg - pose.tilt_deg)
        n = max(1, math.ceil(planned / MAX_TURN_PER_MOTION_DEG - 1e-9))
        p0, p1 = pose.xyz, goal.xyz
        for k in range(1, n + 1):
            f = k / n
            end = goal if k == n else ToolPose(tuple(float(v) for v in p0 + f * (p1 - p0)),
                                               pose.yaw_deg + f * (goal.yaw_deg - pose.yaw_deg),
                                               pose.tilt_deg + f * (goal.tilt_deg - pose.tilt_deg))
            start_k = out[-1].end if k > 1 else pose
            out.append(Motion(i, start_k, end, kind, speed, held))
        pose = goal

    for i, step in enumerate(plan.steps):
        if isinstance(step, Move):
            go(i, ToolPose(tuple(float(v) for v in step.position), step.yaw_deg, step.tilt_deg), "move", step.speed)
        elif isinstance(step, Home):
            go(i, ToolPose(tuple(float(v) for v in home_tcp), pose.yaw_deg, 0.0), "home", None)
        elif isinstance(step, Grasp):
            out.append(GripperAction(i, "grasp", pose, step.target, held))
            held = step.target
        elif isinstance(step, Release):
            out.append(GripperAction(i, "release", pose, None, held))
            held = None
        elif isinstance(step, Pour):
            back = pose.tilt_deg
            upright = pose
            go(i, ToolPose(pose.position, pose.yaw_deg, step.angle_deg), "pour", None)
            out.append(GripperAction(i, "pour_hold", pose, step.target, held))
            go(i, upright if back == upright.tilt_deg else ToolPose(pose.position, pose.yaw_deg, back), "pour_back", None)
    return out


def pose_from_rotation(position, R: np.ndarray) -> ToolPose:
    """A ToolPose for an orientation ``R`` (base <- tool), with the yaw and tilt that describe it
    best (exact when R is a yaw-then-tilt of the gripper pointing down) and R itself kept exactly."""
    R = np.asarray(R, dtype=float)
    tilt = math.degrees(math.atan2(R[1, 2], -R[2, 2]))
    c, s = math.cos(math.radians(tilt)), math.sin(math.radians(tilt))
    yaw = math.degrees(math.atan2(R[1, 0] * c + R[2, 0] * s, R[0, 0]))
    quat = tuple(float(v) for v in Rotation.from_matrix(R).as_quat())
    return ToolPose(tuple(float(v) for v in position), yaw, tilt, quat)


def motions(items) -> list[Motion]:
    return [m for m in items if isinstance(m, Motion)]


def end_pose(items, start: ToolPose) -> ToolPose:
    """The TCP pose after everything in ``items`` (``start`` if nothing moves)."""
    ms = motions(items)
    return ms[-1].end if ms else start
