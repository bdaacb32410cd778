"""The paper's cross-check, for the whole robot along the motion it will really make.

Everything is swept along the controller motions of :mod:`nvp_hri.safety.motion` — the same
motions every robot backend commands (one ``movel`` each: the TCP on a straight line, the tool
turning along the shortest rotation) — starting from the robot's true pose and what it really holds:

* **Gripper and carried object** (first pass, exact and continuous): the gripper's box and the held
  object's box, rigid on the TCP, as an axis-aligned box relative to the TCP taken over the
  orientations the motion passes through (sampled every ``angle_step_deg``, padded for the chord
  between samples); that box swept along the TCP segment meets an obstacle iff the segment meets
  the obstacle grown by it (a Minkowski sum), tested with the slab method.
* **Every link of the arm** (:mod:`nvp_hri.safety.arm`): the UR5's collision meshes at the joints
  its closed-form IK gives along the motion, against every obstacle, the table and the operator's
  keep-out boxes, proven clear between samples by a bound on how far any link point moves.
* **Plan rules**: grasp width and place, pour over its target, a release only onto a support (the
  released object then rests there in Γ), positions inside the workspace.

Obstacles are the Γ boxes padded by ``clearance``; the table is the half-space below
``scene.table_height``. Contact is exempted only where it is meant: the grasp target during a
vertical final descent onto it, the just-released object during a vertical retreat from it, and
the held object (never an obstacle to the arm that holds it).
"""

from __future__ import annotations

import hashlib
import hmac
import json
import math
import secrets
import threading
from collections import OrderedDict
from dataclasses import dataclass, field

import numpy as np

from ..actions import Plan
from ..errors import ConfigError
from ..scene import Scene, why_not_graspable
from .motion import GripperAction, Motion, ToolPose, tool_rotation, trajectory

TABLE = -1  # obstacle index reported for the table
#: How far (m) a held object may dip into the table top: the play of a measured table plane. The sim
#: arm calls a contact deeper than 1 mm a protective stop.
TABLE_TOUCH = 0.0005
OPERATOR = -2  # obstacle index reported for the operator's keep-out boxes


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
    #: A release is allowed when the object's bottom is at most this far (m) above what it lands on.
    support_tolerance: float = 0.02
    #: A release is allowed only with the tool at most this far (deg) from upright.
    release_tilt_deg: float = 5.0
    #: Check the arm's links too (the UR5 model); off only for the swept-box part alone (benchmarks).
    whole_arm: bool = True
    #: Sample spacing of the arm check before its refinement (m, deg).
    arm_step_m: float = 0.02
    arm_step_deg: float = 4.0

    def __post_init__(self) -> None:
        if self.clearance < 0:
            raise ConfigError("CrossCheckConfig.clearance must be >= 0 m")
        if self.tool_z_range[0] >= self.tool_z_range[1]:
            raise ConfigError("CrossCheckConfig.tool_z_range must be (min, max) with min < max")
        if not 0.5 <= self.angle_step_deg <= 30:
            raise ConfigError("CrossCheckConfig.angle_step_deg must be within 0.5..30")
        if not 0 < self.support_tolerance <= 0.05:
            raise ConfigError("CrossCheckConfig.support_tolerance must be within (0, 0.05] m")
        if not (0.001 <= self.arm_step_m <= 0.05 and 0.5 <= self.arm_step_deg <= 10):
            raise ConfigError("CrossCheckConfig.arm_step_m / arm_step_deg must be within 0.001..0.05 m / 0.5..10 deg")


@dataclass(frozen=True)
class Collision:
    """Step index, obstacle Γ index (-1: the table) and where the moving box first touches it:
    ``point`` is the TCP position at first contact (metres, base frame)."""

    step: int
    obstacle: int
    point: tuple[float, float, float]
    link: str | None = None  # the arm link that touches (None: the gripper's or the held object's box)

    def to_dict(self) -> dict:
        d = {"step": self.step, "obstacle": self.obstacle, "point": [round(v, 4) for v in self.point]}
        if self.link:
            d["link"] = self.link
        return d

    def describe(self) -> str:
        what = {TABLE: "the table", OPERATOR: "the operator's keep-out"}.get(self.obstacle, f"object {self.obstacle}")
        x, y, z = self.point
        who = f"the arm's {self.link}" if self.link else "the gripper or what it holds"
        return f"step {self.step}: {who} hits {what} with the TCP at ({x:.3f}, {y:.3f}, {z:.3f}) m"


@dataclass(frozen=True)
class Segment:
    """One motion as swept: TCP from ``start`` to ``end`` carrying the box [rel_min, rel_max]."""

    step: int
    start: tuple[float, float, float]
    end: tuple[float, float, float]
    rel_min: tuple[float, float, float]
    rel_max: tuple[float, float, float]
    carrying: int | None
    held_reach: float = 0.0  # how far (m) the held object reaches from the TCP (0: nothing held)


@dataclass(frozen=True)
class Verdict:
    """The cross-check's answer. ``ok`` iff there is no collision and no problem. ``unreachable``
    lists the steps the robot's kinematics refused (their reasons are in ``problems``). ``start``
    and ``held`` are the state the plan was checked from; ``motions`` what the robot will do."""

    ok: bool
    collisions: tuple[Collision, ...] = ()
    problems: tuple[str, ...] = ()
    segments: tuple[Segment, ...] = field(default=(), repr=False)
    unreachable: tuple[int, ...] = ()
    start: ToolPose | None = None
    held: int | None = None
    motions: tuple = field(default=(), repr=False)
    timings: dict = field(default_factory=dict, repr=False, compare=False)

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
    """A plan that passed the cross-check against one scene from one start state (TCP pose and
    what is held), sealed by :func:`approve`. Robots execute only these, and only from that state."""

    plan: Plan
    verdict: Verdict
    start: ToolPose
    start_held: int | None
    scene_digest: str
    seal: str

    @property
    def start_tcp(self) -> tuple[float, float, float]:
        return self.start.position

    def is_authentic(self) -> bool:
        expected = _seal(self.plan, self.start, self.start_held, self.scene_digest)
        return self.verdict.ok and hmac.compare_digest(self.seal, expected)


def _digest(data) -> str:
    return hashlib.sha256(json.dumps(data, sort_keys=True).encode()).hexdigest()


def _seal(plan: Plan, start: ToolPose, start_held, scene_digest: str) -> str:
    pose = [round(float(v), 6) for v in (*start.position, start.yaw_deg, start.tilt_deg)]
    message = json.dumps([plan.to_dict(), pose, start_held, scene_digest], sort_keys=True).encode()
    return hmac.new(_SEAL_KEY, message, hashlib.sha256).hexdigest()


def approve(plan: Plan, verdict: Verdict, scene: Scene, start_tcp=None, start_held: int | None = None) -> CheckedPlan:
    """Seal a plan whose verdict passed for ``scene``, from the state the verdict was checked from.
    Refuses a failed verdict, and a ``start_tcp`` / ``start_held`` other than the verdict's."""
    if not verdict.ok:
        raise ValueError("approve: the verdict did not pass; a failed plan never reaches a robot")
    if verdict.start is not None:
        start, held = verdict.start, verdict.held
        if start_tcp is not None and math.dist(start.position, [float(v) for v in start_tcp]) > 1e-6:
            raise ValueError("approve: start_tcp differs from the state the plan was checked from")
        if start_held is not None and start_held != held:
            raise ValueError(f"approve: the plan was checked holding {held}, not {start_held}")
    else:  # a verdict made by hand (tests of the robots' refusals): the caller states the start
        if start_tcp is None:
            raise ValueError("approve: a verdict without a start state needs start_tcp")
        start, held = ToolPose(tuple(float(v) for v in start_tcp)), start_held
    scene_digest = _digest(scene.to_dict())
    return CheckedPlan(plan, verdict, start, held, scene_digest, _seal(plan, start, held, scene_digest))


def _box_corners(lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    return np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])


class MovingBody:
    """The moving body relative to the TCP: the tool box and, once grasped, the held object's box,
    both as corners in the tool frame (the held box is captured at the grasp's orientation)."""

    def __init__(self, cfg: CrossCheckConfig):
        self.cfg = cfg
        self.tool = _box_corners(np.array([-cfg.tool_half_x, -cfg.tool_half_y, cfg.tool_z_range[0]]),
                                 np.array([cfg.tool_half_x, cfg.tool_half_y, cfg.tool_z_range[1]]))
        self.held: np.ndarray | None = None  # corners of the held box in the tool frame
        self._held_box = None  # the held box as an oriented box on the TCP (arm.AttachedBox)

    def grasp(self, obj_min, obj_max, tcp, yaw_deg, tilt_deg, rotation=None) -> None:
        from .arm import AttachedBox

        R = tool_rotation(yaw_deg, tilt_deg) if rotation is None else np.asarray(rotation, float)
        lo, hi = np.asarray(obj_min, float), np.asarray(obj_max, float)
        corners = _box_corners(lo, hi) - tcp
        self.held = corners @ R  # base -> tool: R^T applied to row vectors
        # Its axes are the base axes at the grasp: R^T in the tool frame.
        self._held_box = AttachedBox(tuple(R.T @ ((lo + hi) / 2 - np.asarray(tcp, float))), tuple((hi - lo) / 2),
                                     tuple(map(tuple, R.T)))

    def attached(self) -> list:
        """The gripper's box and the held object's as oriented boxes on the TCP, with how far each
        may go into the table (the held object may rest on it, the gripper keeps the clearance)."""
        from .arm import AttachedBox

        c = self.cfg
        z0, z1 = c.tool_z_range
        tool = AttachedBox((0.0, 0.0, (z0 + z1) / 2), (c.tool_half_x, c.tool_half_y, (z1 - z0) / 2))
        out = [(tool, False)]
        if self.held is not None and self._held_box is not None:
            out.append((self._held_box, True))
        return out

    @property
    def points(self) -> np.ndarray:
        return self.tool if self.held is None else np.vstack([self.tool, self.held])

    @property
    def reach(self) -> float:
        """How far (m) the body reaches from the TCP."""
        return float(np.max(np.linalg.norm(self.points, axis=1)))

    def extents_of(self, motion: Motion) -> tuple[np.ndarray, np.ndarray, float, float | None]:
        """Over every orientation of ``motion``, relative to the TCP (base axes): the whole body's
        AABB (lo, hi), and the lowest point of the gripper's box and of the held object's (None
        when nothing is held), each padded for the chord between sampled orientations."""
        n = max(1, math.ceil(motion.turn_deg / self.cfg.angle_step_deg))
        rotations = motion.rotations(np.linspace(0.0, 1.0, n + 1))
        world = np.einsum("nij,kj->nki", rotations, self.points)  # (orientations, corners, 3)
        # Between two sampled orientations a corner leaves their chord by at most r (1 - cos(Δθ/2)).
        sag = self.reach * (1.0 - math.cos(math.radians(motion.turn_deg / n) / 2.0))
        lo, hi = world.min(axis=(0, 1)) - sag, world.max(axis=(0, 1)) + sag
        k = len(self.tool)
        tool_low = float(world[:, :k, 2].min()) - sag
        held_low = float(world[:, k:, 2].min()) - sag if self.held is not None else None
        return lo, hi, tool_low, held_low

    def extent_of(self, motion: Motion) -> tuple[np.ndarray, np.ndarray]:
        """The body's AABB relative to the TCP (base axes) over every orientation of ``motion``."""
        lo, hi, _, _ = self.extents_of(motion)
        return lo, hi

    def extent(self, yaw0, tilt0, yaw1, tilt1) -> tuple[np.ndarray, np.ndarray]:
        """Union over the orientations the controller passes through from (yaw0, tilt0) to
        (yaw1, tilt1) — the motions :func:`~nvp_hri.safety.motion.trajectory` makes of that turn."""
        from ..actions import Move

        start = ToolPose((0.0, 0.0, 0.0), yaw0, tilt0)
        plan = Plan((Move((0.0, 0.0, 0.0), yaw1, tilt1),), 0.0)
        los, his = zip(*(self.extent_of(m) for m in trajectory(plan, start, (0.0, 0.0, 0.0))))
        return np.min(los, axis=0), np.max(his, axis=0)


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


#: Arm models kept per gripper opening, most recently used last; a cell has one gripper, and a
#: process that sees many openings (a service checking plans for many cells, a fuzzer) must not
#: keep a model for every one of them.
_ARMS: OrderedDict[float, object] = OrderedDict()
_ARMS_KEPT = 4
_ARMS_LOCK = threading.Lock()


def shared_arm(gripper_max_opening: float = 0.085):
    """The process's :class:`~nvp_hri.safety.arm.ArmModel` for this gripper (built once, ~0.3 s;
    the last :data:`_ARMS_KEPT` openings are kept)."""
    from .arm import ArmModel

    key = round(float(gripper_max_opening), 4)
    with _ARMS_LOCK:
        if key in _ARMS:
            _ARMS.move_to_end(key)
        else:
            _ARMS[key] = ArmModel(key)
            while len(_ARMS) > _ARMS_KEPT:
                _ARMS.popitem(last=False)  # freed (its physics client disconnected) once no one holds it
        return _ARMS[key]


def cross_check(plan: Plan, scene: Scene, start_tcp=None, config: CrossCheckConfig | None = None,
                start_yaw_deg: float = 0.0, *, start_tilt_deg: float = 0.0, start_quat=None, held: int | None = None,
                start_joints=None, arm=None, keep_out=()) -> Verdict:
    """Check ``plan`` against ``scene`` from the robot's state: TCP ``start_tcp`` (default: home;
    m, base frame), ``start_yaw_deg`` / ``start_tilt_deg`` and the Γ index it ``held`` (what the
    robot says, never the plan's ``carried``; ``start_quat``: the exact orientation (x, y, z, w) when
    yaw and tilt describe it only approximately), with the arm at ``start_joints`` (rad; default: the
    IK solution nearest the folded rest pose). ``keep_out``: boxes the arm must not enter (the
    operator's; :class:`~nvp_hri.safety.envelope.Box` or ``(min, max)``). ``arm``: the
    :class:`~nvp_hri.safety.arm.ArmModel` to use (default: the process's shared one).

    Returns a Verdict listing every collision (step, obstacle, TCP point at first contact, the link
    for the arm's) and every plan-level problem (unknown target, grasp too wide/narrow or away from
    the object, release in mid-air or with nothing held, pour with nothing held or not over its
    target, a waypoint outside the workspace, a pose the arm cannot reach).
    """
    import time

    cfg = config or CrossCheckConfig()
    t_start = time.perf_counter()
    timings = {"boxes_s": 0.0, "kinematics_s": 0.0, "arm_s": 0.0}
    tcp = np.asarray(cfg.home_tcp if start_tcp is None else start_tcp, dtype=float)
    if tcp.shape != (3,) or not np.all(np.isfinite(tcp)):
        return Verdict(False, problems=(f"start TCP {tcp.tolist()}: expected 3 finite numbers (metres)",))
    if np.any(tcp < np.asarray(cfg.workspace_min)) or np.any(tcp > np.asarray(cfg.workspace_max)):
        return Verdict(False, problems=(f"start TCP {[round(float(v), 3) for v in tcp]} is outside the workspace",))
    if not (math.isfinite(start_yaw_deg) and math.isfinite(start_tilt_deg) and abs(start_tilt_deg) <= 180):
        return Verdict(False, problems=(f"start orientation yaw {start_yaw_deg}, tilt {start_tilt_deg}: "
                                        "expected finite degrees, |tilt| <= 180",))
    if not (math.isfinite(scene.table_height) and cfg.workspace_min[2] - 0.1 <= scene.table_height <= cfg.workspace_max[2]):
        return Verdict(False, problems=(f"table_height {scene.table_height}: expected a finite height (m) near the "
                                        "robot base's z = 0",))
    quat = None if start_quat is None else tuple(float(v) for v in start_quat)
    start = ToolPose(tuple(float(v) for v in tcp), float(start_yaw_deg), float(start_tilt_deg), quat)
    problems: list[str] = []
    if plan.carried is not None and plan.carried != held:
        problems.append(f"plan.carried says object {plan.carried} is held, the robot holds "
                        f"{'nothing' if held is None else f'object {held}'}; what is held comes from the robot")
    body = MovingBody(cfg)
    if held is not None:
        if held not in scene:
            return Verdict(False, problems=(f"the held object {held} is not in the scene",), start=start, held=held)
        o = scene.get(held)  # the scene holds the carried object where it hangs now, under the TCP
        body.grasp(o.box_min, o.box_max, tcp, start.yaw_deg, start.tilt_deg, start.rotation)
    ws_lo, ws_hi = np.asarray(cfg.workspace_min), np.asarray(cfg.workspace_max)
    collisions: list[Collision] = []
    segments: list[Segment] = []
    pad = cfg.clearance
    # Objects the plan has already moved (released somewhere else) are obstacles where they now rest.
    boxes = {o.index: (np.asarray(o.box_min, float), np.asarray(o.box_max, float)) for o in scene.objects}
    items = trajectory(plan, start, cfg.home_tcp, held)
    steps = plan.steps
    def exempt(k: int, motion: Motion) -> frozenset[int]:
        """Γ indices motion ``k`` may touch: contact is meant only on straight vertical moves."""
        nxt = items[k + 1] if k + 1 < len(items) else None
        prv = items[k - 1] if k > 0 else None
        ex: set[int] = set()
        if not motion.is_vertical:
            return frozenset()
        down = motion.end.xyz[2] <= motion.start.xyz[2]
        # The fingers straddle the object they close on, on the final descent onto it...
        if isinstance(nxt, GripperAction) and nxt.kind == "grasp" and down:
            ex.add(nxt.target)
        if isinstance(prv, GripperAction) and not down:
            # ...leave the object they let go of, on the retreat from it...
            if prv.kind == "release" and prv.held is not None:
                ex.add(prv.held)
            # ...and lift the grasped object off what it stood on.
            if prv.kind == "grasp" and prv.target in boxes:
                lo, hi = boxes[prv.target]
                ex.update(j for j, (blo, bhi) in boxes.items() if j != prv.target
                          and abs(bhi[2] - lo[2]) <= cfg.support_tolerance
                          and np.all(blo[:2] < hi[:2]) and np.all(bhi[:2] > lo[:2]))
        return frozenset(ex)

    def sweep(i: int, motion: Motion, exclude: frozenset[int], held_now: int | None) -> None:
        rel_lo, rel_hi, tool_lo_z, held_lo_z = body.extents_of(motion)
        p0, p1 = motion.start.xyz, motion.end.xyz
        held_reach = float(np.max(np.linalg.norm(body.held, axis=1))) if body.held is not None else 0.0
        segments.append(Segment(i, tuple(p0), tuple(p1), tuple(rel_lo), tuple(rel_hi), held_now, held_reach))
        flagged: list[tuple[int, tuple]] = []
        for index, (lo, hi) in boxes.items():
            if index in exclude or index == held_now:
                continue
            t = segment_hits_box(p0, p1, lo - pad - rel_hi, hi + pad - rel_lo)
            if t is not None:
                flagged.append((index, tuple(float(v) for v in p0 + t * (p1 - p0))))
        # The table: the gripper must stay ``clearance`` above it; a held object may touch it (it is
        # lifted off it and put down on it) but never go into it (TABLE_TOUCH, a measurement's play).
        held_low = min(p0[2], p1[2]) + held_lo_z if held_lo_z is not None else np.inf
        tool_low = min(p0[2], p1[2]) + tool_lo_z
        if tool_low < scene.table_height + pad or held_low < scene.table_height - TABLE_TOUCH:
            t_low = 0.0 if p0[2] <= p1[2] else 1.0
            flagged.append((TABLE, tuple(float(v) for v in p0 + t_low * (p1 - p0))))
        if not flagged:
            return
        if not cfg.whole_arm:  # the swept boxes alone: every overlap of the conservative box counts
            collisions.extend(Collision(i, index, point) for index, point in flagged)
            return
        # The axis-aligned box over every orientation over-covers a turned gripper: each overlap it
        # finds is confirmed (or dismissed) by the oriented boxes themselves, exactly and continuously.
        t_conf = time.perf_counter()
        model = arm if arm is not None else shared_arm(scene.gripper_max_opening)
        for index, _first in flagged:
            if index == TABLE:
                obstacle = _table_obstacle(scene)
            else:
                lo, hi = boxes[index]
                obstacle = _as_obstacle(index, lo, hi)
            for box, is_held in body.attached():
                clearance = -TABLE_TOUCH if (is_held and index == TABLE) else pad
                hit = model.sweep_attached(motion, box, obstacle, clearance)
                if hit is not None:
                    collisions.append(Collision(i, index, tuple(float(v) for v in motion.positions([hit[0]])[0])))
                    break
        timings["confirm_s"] = timings.get("confirm_s", 0.0) + time.perf_counter() - t_conf

    held_now = held
    checked_steps: set[int] = set()
    arm_motions: list[tuple[int, Motion, frozenset[int], int | None, dict]] = []
    for k, item in enumerate(items):
        i = item.step
        if isinstance(item, Motion):
            goal = item.end.xyz
            if i not in checked_steps and (np.any(goal < ws_lo - 1e-9) or np.any(goal > ws_hi + 1e-9)):
                problems.append(f"step {i}: position {np.round(goal, 3).tolist()} is outside the workspace "
                                f"{list(cfg.workspace_min)}..{list(cfg.workspace_max)}")
                checked_steps.add(i)
            ex = exempt(k, item)
            sweep(i, item, ex, held_now)
            arm_motions.append((i, item, ex, held_now, dict(boxes)))
            continue
        pose = item.pose
        p_now = pose.xyz
        if item.kind == "grasp":
            step = steps[i]
            if held_now is not None:
                problems.append(f"step {i}: grasp while already holding object {held_now}")
                continue
            if step.target not in scene:
                problems.append(f"step {i}: grasp target {step.target} does not exist")
                continue
            o = scene.get(step.target)
            o_min, o_max = boxes[o.index]
            if not o.graspable:
                problems.append(f"step {i}: {why_not_graspable(o, scene.gripper_max_opening)}")
            closing = pose.rotation[:, 1]  # the fingers close along tool y
            closing_axis = int(np.argmax(np.abs(closing[:2])))
            # The box's extent along the closing direction (its projection), not along the nearest base
            # axis: a grasp 45° across a box must open to its diagonal.
            width = float(np.abs(closing) @ (o_max - o_min))
            if step.width > scene.gripper_max_opening + 1e-9:
                problems.append(f"step {i}: opening {step.width:.3f} m exceeds the gripper's "
                                f"{scene.gripper_max_opening:.3f} m")
            if step.width < width:
                across = "base " + "xy"[closing_axis] if abs(closing[closing_axis]) > 0.999 else "the closing direction"
                problems.append(f"step {i}: opening {step.width:.3f} m is narrower than object {o.index} "
                                f"({width:.3f} m across {across})")
            gap = np.maximum(0.0, np.maximum(o_min - p_now, p_now - o_max))
            if np.linalg.norm(gap) > cfg.grasp_tolerance:
                problems.append(f"step {i}: grasp of object {o.index} with the TCP {np.linalg.norm(gap):.3f} m "
                                f"away from it")
            body.grasp(o_min, o_max, p_now, pose.yaw_deg, pose.tilt_deg, pose.rotation)
            held_now = step.target
        elif item.kind == "release":
            if held_now is None:
                problems.append(f"step {i}: release with nothing held")
            else:
                world = p_now + body.held @ pose.rotation.T
                lo, hi = world.min(axis=0), world.max(axis=0)
                problem, drop = _support_problem(i, held_now, lo, hi, boxes, scene.table_height, cfg)
                if abs(pose.tilt_deg) > cfg.release_tilt_deg:
                    problems.append(f"step {i}: release with the tool tilted {pose.tilt_deg:.0f}° "
                                    f"(at most {cfg.release_tilt_deg:.0f}°): the object would not land upright")
                if problem:
                    problems.append(problem)
                boxes[held_now] = (lo - np.array([0, 0, drop]), hi - np.array([0, 0, drop]))  # where it rests
            held_now = None
            body.held = None
        elif item.kind == "pour_hold":
            step = steps[i]
            if held_now is None:
                problems.append(f"step {i}: pour with nothing held")
            if step.target not in scene:
                problems.append(f"step {i}: pour target {step.target} does not exist")
            if held_now is not None and step.target in scene and body.held is not None:
                problems.extend(_pour_problems(i, body, p_now, pose, step.target, scene))
    timings["boxes_s"] = time.perf_counter() - t_start
    unreachable: list[int] = []
    if cfg.whole_arm and not problems and arm_motions:
        arm_collisions, refused, t_kin, t_arm = _arm_check(arm_motions, scene, cfg, arm, start_joints, keep_out, start)
        collisions.extend(arm_collisions)
        for i, why in refused:
            problems.append(f"step {i}: unreachable: {why}")
            unreachable.append(i)
        timings["kinematics_s"], timings["arm_s"] = t_kin, t_arm
    timings["total_s"] = time.perf_counter() - t_start
    ok = not collisions and not problems
    return Verdict(ok, tuple(collisions), tuple(problems), tuple(segments), tuple(unreachable), start, held,
                   tuple(items), timings)


def _support_problem(i: int, index: int, lo, hi, boxes, table: float, cfg: CrossCheckConfig) -> tuple[str | None, float]:
    """Is the released box [lo, hi] resting on something? (problem or None, how far it drops in m)."""
    centre = (lo[:2] + hi[:2]) / 2
    support, under, name = table, None, "the table"
    for j, (blo, bhi) in boxes.items():
        if j == index:
            continue
        overlaps = np.all(blo[:2] < hi[:2]) and np.all(bhi[:2] > lo[:2])
        if overlaps and bhi[2] <= lo[2] + cfg.support_tolerance and bhi[2] > support:
            support, under, name = float(bhi[2]), j, f"object {j}"
    gap = float(lo[2] - support)
    if gap > cfg.support_tolerance:
        return (f"step {i}: release in mid-air: the bottom of object {index} would be {gap * 100:.1f} cm above "
                f"{name} (at most {cfg.support_tolerance * 100:.0f} cm); lower it onto a support first", max(gap, 0.0))
    if under is not None:
        blo, bhi = boxes[under]
        if not (np.all(centre >= blo[:2]) and np.all(centre <= bhi[:2])):
            return (f"step {i}: object {index} would be released with its centre off object {under}: it would tip "
                    "over the edge", max(gap, 0.0))
    return None, max(gap, 0.0)


def _as_obstacle(index: int, lo, hi):
    from .arm import Obstacle

    return Obstacle(index, tuple(map(float, lo)), tuple(map(float, hi)))


def _table_obstacle(scene: Scene):
    from .arm import TABLE as ARM_TABLE
    from .arm import Obstacle

    t = scene.table_height
    return Obstacle(ARM_TABLE, (-3.0, -3.0, t - 0.1), (3.0, 3.0, t), "table")


def _obstacle_boxes(boxes: dict, scene: Scene, cfg: CrossCheckConfig, keep_out) -> list:
    from .arm import OPERATOR as ARM_OPERATOR
    from .arm import Obstacle

    obstacles = [_as_obstacle(j, lo, hi) for j, (lo, hi) in sorted(boxes.items())]
    obstacles.append(_table_obstacle(scene))
    for b in keep_out:
        lo, hi = (b.min, b.max) if hasattr(b, "min") else b
        obstacles.append(Obstacle(ARM_OPERATOR, tuple(map(float, lo)), tuple(map(float, hi)), getattr(b, "name", "keep-out")))
    return obstacles


def _arm_check(arm_motions, scene: Scene, cfg: CrossCheckConfig, arm, start_joints, keep_out, start: ToolPose):
    """The arm's links along every motion, in order, from the start joints."""
    import time

    t0 = time.perf_counter()
    arm = arm if arm is not None else shared_arm(scene.gripper_max_opening)
    if start_joints is None:
        q = arm.ik(start.xyz, start.rotation, arm.home_joints(cfg.home_tcp))
        if q is None:
            return [], [(0, f"no IK solution at the start pose {np.round(start.xyz, 3).tolist()}")], 0.0, 0.0
    else:
        q = np.asarray(start_joints, dtype=float)
        if q.shape != (6,) or not np.all(np.isfinite(q)):
            return [], [(0, f"start joints {q.tolist()}: expected 6 finite angles (rad)")], 0.0, 0.0
    collisions, refused = [], []
    seen: set[tuple[int, int]] = set()
    t_kin = 0.0
    for i, motion, exempt, held_now, boxes in arm_motions:
        obstacles = tuple(_obstacle_boxes(boxes, scene, cfg, keep_out))
        ex = set(exempt) | ({held_now} if held_now is not None else set())
        result = arm.sweep(motion, q, obstacles, cfg.clearance, frozenset(ex), cfg.arm_step_m, cfg.arm_step_deg)
        t_kin += result.ik_s
        if result.unreachable:
            refused.append((i, result.unreachable))
            break  # the rest starts from a pose the arm cannot reach
        for h in result.hits:
            if (i, h.obstacle) not in seen:
                seen.add((i, h.obstacle))
                collisions.append(Collision(i, h.obstacle, h.tcp, h.link))
        q = result.joints[-1]
    total = time.perf_counter() - t0
    return collisions, refused, t_kin, total - t_kin


def _pour_problems(i: int, body: MovingBody, tcp, pose: ToolPose, target: int, scene: Scene) -> list[str]:
    """The held object's mouth (centre of its top face) must end over the target's footprint,
    with the tool at the pour's orientation ``pose``."""
    held = body.held
    lo, hi = held.min(axis=0), held.max(axis=0)
    # In the tool frame the object's top (base +z at grasp) is tool -z: the smallest tool z.
    mouth_tool = np.array([(lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, lo[2]])
    mouth = np.asarray(tcp) + pose.rotation @ mouth_tool
    t = scene.get(target)
    inner_lo = t.box_min[:2] + 0.2 * t.size[:2]
    inner_hi = t.box_max[:2] - 0.2 * t.size[:2]
    if np.any(mouth[:2] < inner_lo) or np.any(mouth[:2] > inner_hi):
        return [f"step {i}: after tilting, the mouth of the held object is at "
                f"({mouth[0]:.3f}, {mouth[1]:.3f}) m, not over object {t.index}"]
    if mouth[2] < t.top:
        return [f"step {i}: after tilting, the mouth is below the top of object {t.index}"]
    return []
