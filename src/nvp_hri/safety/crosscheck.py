"""The paper's cross-check: sweep the carried box along the trajectory and intersect it with every
obstacle box (A ∩ B ≠ ∅ → collision), plus the plan-level checks a robot must never skip.

Model (robot base frame, metres):

* Every obstacle is the axis-aligned box of its Γ (``SceneObject.box_min``/``box_max``), padded by
  ``clearance``; the table is the half-space below ``scene.table_height``.
* The moving body is the gripper's box and, once something is grasped, the held object's box rigidly
  attached to the TCP. For each motion the body's axis-aligned extent relative to the TCP is taken
  over the orientations the motion passes through (sampled every ``angle_step_deg``), so rotation
  is covered conservatively.
* A translation sweeps that relative box along the TCP segment. The swept volume meets an obstacle
  iff the segment meets the obstacle grown by the relative box (a Minkowski sum), tested exactly with
  the slab method: the check is continuous, not only at waypoints.
* The object about to be grasped is not an obstacle for the descent that ends at the grasp (the
  fingers must straddle it); the held object is never an obstacle to itself.
"""

from __future__ import annotations

import hashlib
import hmac
import json
import secrets
from dataclasses import dataclass, field

import numpy as np

from ..errors import ConfigError
from ..geometry import rotation_about_axis
from ..planning.language import Grasp, Home, Move, Plan, Pour, Release
from ..scene import Scene

TABLE = -1  # obstacle index reported for the table


@dataclass(frozen=True)
class CrossCheckConfig:
    """Geometry the check needs. Tool box offsets are in the tool frame relative to the TCP
    (tool z points out of the flange, i.e. *down* when the gripper points down)."""

    home_tcp: tuple[float, float, float] = (0.22, 0.0, 0.48)
    clearance: float = 0.005
    tool_half_x: float = 0.03
    tool_half_y: float = 0.06
    tool_z_range: tuple[float, float] = (-0.15, 0.025)  # from above the wrist down to the fingertips
    workspace_min: tuple[float, float, float] = (-0.25, -0.80, -0.005)
    workspace_max: tuple[float, float, float] = (0.95, 0.80, 0.90)
    angle_step_deg: float = 5.0
    grasp_tolerance: float = 0.01  # how far (m) the TCP may be from the object's box when grasping

    def __post_init__(self) -> None:
        if self.clearance < 0:
            raise ConfigError("CrossCheckConfig.clearance must be >= 0 m")
        if self.tool_z_range[0] >= self.tool_z_range[1]:
            raise ConfigError("CrossCheckConfig.tool_z_range must be (min, max) with min < max")
        if not 0.5 <= self.angle_step_deg <= 30:
            raise ConfigError("CrossCheckConfig.angle_step_deg must be within 0.5..30")


@dataclass(frozen=True)
class Collision:
    """Step index, obstacle Γ index (-1: the table) and where the moving box first touches it:
    ``point`` is the TCP position at first contact (metres, base frame)."""

    step: int
    obstacle: int
    point: tuple[float, float, float]

    def to_dict(self) -> dict:
        return {"step": self.step, "obstacle": self.obstacle, "point": [round(v, 4) for v in self.point]}

    def describe(self) -> str:
        what = "the table" if self.obstacle == TABLE else f"object {self.obstacle}"
        x, y, z = self.point
        return f"step {self.step} hits {what} with the TCP at ({x:.3f}, {y:.3f}, {z:.3f}) m"


@dataclass(frozen=True)
class Segment:
    """One motion as swept: TCP from ``start`` to ``end`` carrying the box [rel_min, rel_max]."""

    step: int
    start: tuple[float, float, float]
    end: tuple[float, float, float]
    rel_min: tuple[float, float, float]
    rel_max: tuple[float, float, float]
    carrying: int | None


@dataclass(frozen=True)
class Verdict:
    """The cross-check's answer. ``ok`` iff there is no collision and no problem. ``unreachable``
    lists the steps the robot's own kinematic check refused (their reasons are in ``problems``)."""

    ok: bool
    collisions: tuple[Collision, ...] = ()
    problems: tuple[str, ...] = ()
    segments: tuple[Segment, ...] = field(default=(), repr=False)
    unreachable: tuple[int, ...] = ()

    def to_dict(self) -> dict:
        d = {"ok": self.ok, "collisions": [c.to_dict() for c in self.collisions], "problems": list(self.problems)}
        if self.unreachable:
            d["unreachable"] = list(self.unreachable)
        return d

    def reasons(self) -> list[str]:
        return [c.describe() for c in self.collisions] + list(self.problems)


_SEAL_KEY = secrets.token_bytes(32)  # per process: only approve() below can seal a plan


@dataclass(frozen=True)
class CheckedPlan:
    """A plan that passed the cross-check against one scene from one start state, sealed by
    :func:`approve`. Robots execute only these, and only from the state they were checked from."""

    plan: Plan
    verdict: Verdict
    start_tcp: tuple[float, float, float]
    start_held: int | None
    scene_digest: str
    seal: str

    def is_authentic(self) -> bool:
        expected = _seal(self.plan, self.start_tcp, self.start_held, self.scene_digest)
        return self.verdict.ok and hmac.compare_digest(self.seal, expected)


def _digest(data) -> str:
    return hashlib.sha256(json.dumps(data, sort_keys=True).encode()).hexdigest()


def _seal(plan: Plan, start_tcp, start_held, scene_digest: str) -> str:
    message = json.dumps([plan.to_dict(), [round(float(v), 6) for v in start_tcp], start_held, scene_digest],
                         sort_keys=True).encode()
    return hmac.new(_SEAL_KEY, message, hashlib.sha256).hexdigest()


def approve(plan: Plan, verdict: Verdict, scene: Scene, start_tcp, start_held: int | None = None) -> CheckedPlan:
    """Seal a plan whose verdict passed for ``scene`` from ``start_tcp``; refuses a failed verdict."""
    if not verdict.ok:
        raise ValueError("approve: the verdict did not pass; a failed plan never reaches a robot")
    tcp = tuple(float(v) for v in start_tcp)
    scene_digest = _digest(scene.to_dict())
    return CheckedPlan(plan, verdict, tcp, start_held, scene_digest, _seal(plan, tcp, start_held, scene_digest))


def tool_rotation(yaw_deg: float, tilt_deg: float) -> np.ndarray:
    """Rotation base <- tool of the gripper pointing down (tool z = -base z), turned by ``yaw_deg``
    about base z (0: fingers close along base y) and then tilted by ``tilt_deg`` about base x."""
    down = np.array([[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]])
    yaw = rotation_about_axis([0, 0, 1], np.radians(yaw_deg))
    tilt = rotation_about_axis([1, 0, 0], np.radians(tilt_deg))
    return tilt @ yaw @ down


def _box_corners(lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    return np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])


class MovingBody:
    """The moving body relative to the TCP: the tool box and, once grasped, the held object's box,
    both as corners in the tool frame (the held box is captured at the grasp's yaw and tilt)."""

    def __init__(self, cfg: CrossCheckConfig):
        self.cfg = cfg
        self.tool = _box_corners(np.array([-cfg.tool_half_x, -cfg.tool_half_y, cfg.tool_z_range[0]]),
                                 np.array([cfg.tool_half_x, cfg.tool_half_y, cfg.tool_z_range[1]]))
        self.held: np.ndarray | None = None  # corners of the held box in the tool frame

    def grasp(self, obj_min, obj_max, tcp, yaw_deg, tilt_deg) -> None:
        R = tool_rotation(yaw_deg, tilt_deg)
        corners = _box_corners(np.asarray(obj_min), np.asarray(obj_max)) - tcp
        self.held = corners @ R  # base -> tool: R^T applied to row vectors

    def extent(self, yaw0, tilt0, yaw1, tilt1) -> tuple[np.ndarray, np.ndarray]:
        """Union over the orientations between (yaw0, tilt0) and (yaw1, tilt1) of the body's AABB
        relative to the TCP (base axes)."""
        span = max(abs(yaw1 - yaw0), abs(tilt1 - tilt0))
        n = max(1, int(np.ceil(span / self.cfg.angle_step_deg)))
        pts = self.tool if self.held is None else np.vstack([self.tool, self.held])
        lo = np.full(3, np.inf)
        hi = np.full(3, -np.inf)
        for s in np.linspace(0.0, 1.0, n + 1):
            R = tool_rotation(yaw0 + s * (yaw1 - yaw0), tilt0 + s * (tilt1 - tilt0))
            world = pts @ R.T
            lo = np.minimum(lo, world.min(axis=0))
            hi = np.maximum(hi, world.max(axis=0))
        return lo, hi


def segment_hits_box(p0: np.ndarray, p1: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> float | None:
    """Slab test: the smallest t in [0, 1] with p0 + t (p1 - p0) inside [lo, hi], or None."""
    d = p1 - p0
    t_enter, t_exit = 0.0, 1.0
    for axis in range(3):
        if abs(d[axis]) < 1e-12:
            if p0[axis] < lo[axis] or p0[axis] > hi[axis]:
                return None
            continue
        t0 = (lo[axis] - p0[axis]) / d[axis]
        t1 = (hi[axis] - p0[axis]) / d[axis]
        if t0 > t1:
            t0, t1 = t1, t0
        t_enter = max(t_enter, t0)
        t_exit = min(t_exit, t1)
        if t_enter > t_exit:
            return None
    return t_enter


def cross_check(plan: Plan, scene: Scene, start_tcp=None, config: CrossCheckConfig | None = None,
                start_yaw_deg: float = 0.0) -> Verdict:
    """Check ``plan`` against ``scene`` starting from TCP ``start_tcp`` (default: home).

    Returns a Verdict listing every collision (step, obstacle, TCP point at first contact) and every
    plan-level problem (unknown target, grasp too wide/narrow, grasp away from the object, release
    or pour with nothing held, pour not over its target, waypoint outside the workspace).
    """
    cfg = config or CrossCheckConfig()
    tcp = np.asarray(cfg.home_tcp if start_tcp is None else start_tcp, dtype=float)
    if tcp.shape != (3,) or not np.all(np.isfinite(tcp)):
        return Verdict(False, problems=(f"start TCP {tcp.tolist()}: expected 3 finite numbers (metres)",))
    if np.any(tcp < np.asarray(cfg.workspace_min)) or np.any(tcp > np.asarray(cfg.workspace_max)):
        return Verdict(False, problems=(f"start TCP {np.round(tcp, 3).tolist()} is outside the workspace",))
    yaw, tilt = float(start_yaw_deg), 0.0
    body = MovingBody(cfg)
    held: int | None = plan.carried
    if held is not None:
        if held not in scene:
            return Verdict(False, problems=(f"plan.carried: object {held} is not in the scene",))
        o = scene.get(held)  # the scene holds the carried object where it hangs now, under the TCP
        body.grasp(o.box_min, o.box_max, tcp, yaw, tilt)
    ws_lo, ws_hi = np.asarray(cfg.workspace_min), np.asarray(cfg.workspace_max)
    collisions: list[Collision] = []
    problems: list[str] = []
    segments: list[Segment] = []
    pad = cfg.clearance
    # Objects the plan has already moved (released somewhere else) are obstacles where they now are.
    boxes = {o.index: (o.box_min, o.box_max) for o in scene.objects}
    just_released: int | None = None

    def sweep(i: int, p0, p1, rel_lo, rel_hi, exclude: set[int]) -> None:
        segments.append(Segment(i, tuple(p0), tuple(p1), tuple(rel_lo), tuple(rel_hi), held))
        for index, (lo, hi) in boxes.items():
            if index in exclude or index == held:
                continue
            t = segment_hits_box(p0, p1, lo - pad - rel_hi, hi + pad - rel_lo)
            if t is not None:
                collisions.append(Collision(i, index, tuple(float(v) for v in p0 + t * (p1 - p0))))
        # The table: the lowest point of the body must stay above it along the whole segment. A held
        # object starts *on* the table, so touching it (within the clearance) is not a collision.
        low = min(p0[2], p1[2]) + rel_lo[2]
        if low < scene.table_height - pad:
            t_low = 0.0 if p0[2] <= p1[2] else 1.0
            collisions.append(Collision(i, TABLE, tuple(float(v) for v in p0 + t_low * (p1 - p0))))

    steps = plan.steps
    for i, step in enumerate(steps):
        if isinstance(step, (Move, Home)):
            if isinstance(step, Move):
                goal = np.asarray(step.position, dtype=float)
                yaw1, tilt1 = step.yaw_deg, step.tilt_deg
            else:
                goal = np.asarray(cfg.home_tcp, dtype=float)
                yaw1, tilt1 = yaw, 0.0
            if np.any(goal < ws_lo) or np.any(goal > ws_hi):
                problems.append(f"step {i}: position {np.round(goal, 3).tolist()} is outside the workspace "
                                f"{list(cfg.workspace_min)}..{list(cfg.workspace_max)}")
            next_step = steps[i + 1] if i + 1 < len(steps) else None
            exclude = {next_step.target} if isinstance(next_step, Grasp) and held is None else set()
            if just_released is not None:
                exclude.add(just_released)  # the fingers leave the object they just let go of
                just_released = None
            rel_lo, rel_hi = body.extent(yaw, tilt, yaw1, tilt1)
            sweep(i, tcp, goal, rel_lo, rel_hi, exclude)
            tcp, yaw, tilt = goal, yaw1, tilt1
        elif isinstance(step, Grasp):
            if held is not None:
                problems.append(f"step {i}: grasp while already holding object {held}")
                continue
            if step.target not in scene:
                problems.append(f"step {i}: grasp target {step.target} does not exist")
                continue
            o = scene.get(step.target)
            o_min, o_max = boxes[o.index]
            if not o.graspable:
                problems.append(f"step {i}: object {o.index} is wider than the gripper opens; it is an obstacle")
            closing_axis = 1 if abs(np.cos(np.radians(yaw))) >= abs(np.sin(np.radians(yaw))) else 0
            width = float(o.size[closing_axis])
            if step.width > scene.gripper_max_opening + 1e-9:
                problems.append(f"step {i}: opening {step.width:.3f} m exceeds the gripper's "
                                f"{scene.gripper_max_opening:.3f} m")
            if step.width < width:
                problems.append(f"step {i}: opening {step.width:.3f} m is narrower than object {o.index} "
                                f"({width:.3f} m along base {'xy'[closing_axis]})")
            gap = np.maximum(0.0, np.maximum(o_min - tcp, tcp - o_max))
            if np.linalg.norm(gap) > cfg.grasp_tolerance:
                problems.append(f"step {i}: grasp of object {o.index} with the TCP {np.linalg.norm(gap):.3f} m "
                                f"away from it")
            body.grasp(o_min, o_max, tcp, yaw, tilt)
            held = step.target
        elif isinstance(step, Release):
            if held is None:
                problems.append(f"step {i}: release with nothing held")
            else:
                world = tcp + body.held @ tool_rotation(yaw, tilt).T
                boxes[held] = (world.min(axis=0), world.max(axis=0))
                just_released = held
            held = None
            body.held = None
        elif isinstance(step, Pour):
            if held is None:
                problems.append(f"step {i}: pour with nothing held")
            if step.target not in scene:
                problems.append(f"step {i}: pour target {step.target} does not exist")
            rel_lo, rel_hi = body.extent(yaw, tilt, yaw, step.angle_deg)
            sweep(i, tcp, tcp, rel_lo, rel_hi, set())
            if held is not None and step.target in scene and body.held is not None:
                problems.extend(_pour_problems(i, body, tcp, yaw, step, scene))
    return Verdict(not collisions and not problems, tuple(collisions), tuple(problems), tuple(segments))


def _pour_problems(i: int, body: MovingBody, tcp, yaw, step: Pour, scene: Scene) -> list[str]:
    """The held object's mouth (centre of its top face) must end over the target's footprint."""
    held = body.held
    lo, hi = held.min(axis=0), held.max(axis=0)
    # In the tool frame the object's top (base +z at grasp) is tool -z: the smallest tool z.
    mouth_tool = np.array([(lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, lo[2]])
    mouth = tcp + tool_rotation(yaw, step.angle_deg) @ mouth_tool
    t = scene.get(step.target)
    inner_lo = t.box_min[:2] + 0.2 * t.size[:2]
    inner_hi = t.box_max[:2] - 0.2 * t.size[:2]
    if np.any(mouth[:2] < inner_lo) or np.any(mouth[:2] > inner_hi):
        return [f"step {i}: after tilting, the mouth of the held object is at "
                f"({mouth[0]:.3f}, {mouth[1]:.3f}) m, not over object {t.index}"]
    if mouth[2] < t.top:
        return [f"step {i}: after tilting, the mouth is below the top of object {t.index}"]
    return []
