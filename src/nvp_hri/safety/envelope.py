"""The safety envelope: limits every robot backend checks before anything moves.

The cross-check (:mod:`nvp_hri.safety.crosscheck`) asks whether the carried box touches the scene;
the envelope asks whether the plan stays inside what this *cell* allows, independent of what the
camera saw:

* every waypoint is finite and inside the **workspace box**;
* no straight TCP segment (grown by the tool's radius) enters a **keep-out box**: the fixed ones
  of the cell file and the operator's **torso and head** from the latest skeleton, padded;
* no requested TCP speed exceeds the cap (default 0.25 m/s, the reduced speed of ISO 10218-1 for
  collaborative operation);
* every grasp opening is inside the gripper's range;
* the plan starts where the arm is (start-state tolerance);
* the robot's own kinematics reach every waypoint (IK succeeds, joint limits hold): the robot's
  ``check_reachable`` is passed in as ``reach``.

:func:`check_envelope` is a pure function returning an :class:`EnvelopeVerdict` with every reason;
:class:`Envelope` holds the configuration and the person's current keep-out boxes and is what a
:class:`~nvp_hri.robots.base.Robot` calls inside ``execute``. Base frame, metres, m/s throughout.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from ..actions import Grasp, Home, Move, Plan, Pour
from ..errors import ConfigError
from .crosscheck import segment_hits_box

#: ISO 10218-1 reduced speed for collaborative operation: 250 mm/s at the TCP.
ISO_10218_REDUCED_SPEED = 0.25
#: The UR5's rated tool speed (m/s): no setting may go above it.
UR5_RATED_TCP_SPEED = 1.0
#: The most a plan's start may be from where the arm is (m), and the least margin around the operator (m).
MAX_START_TOLERANCE = 0.02
MIN_PERSON_PAD = 0.10
#: How far the workspace box may reach (m): the UR5 reaches 0.85 m from its shoulder, plus the gripper.
MAX_WORKSPACE_XY = 1.0
MAX_WORKSPACE_Z = 1.1


def _vec3(value, where: str) -> tuple[float, float, float]:
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ConfigError(f"{where}: expected 3 numbers (metres, base frame)") from None
    if arr.shape != (3,) or not np.all(np.isfinite(arr)):
        raise ConfigError(f"{where}: expected 3 finite numbers (metres, base frame)")
    return tuple(float(v) for v in arr)  # type: ignore[return-value]


@dataclass(frozen=True)
class Box:
    """An axis-aligned box in the base frame (metres); ``name`` says what it protects."""

    min: tuple[float, float, float]
    max: tuple[float, float, float]
    name: str = "keep-out"

    def __post_init__(self) -> None:
        lo, hi = _vec3(self.min, f"{self.name}.min"), _vec3(self.max, f"{self.name}.max")
        if any(a >= b for a, b in zip(lo, hi)):
            raise ConfigError(f"{self.name}: min {list(lo)} must be below max {list(hi)} on every axis")
        object.__setattr__(self, "min", lo)
        object.__setattr__(self, "max", hi)

    def padded(self, pad: float) -> Box:
        return Box(tuple(v - pad for v in self.min), tuple(v + pad for v in self.max), self.name)

    def contains(self, p) -> bool:
        p = np.asarray(p, float)
        return bool(np.all(p >= self.min) and np.all(p <= self.max))


@dataclass(frozen=True)
class EnvelopeConfig:
    """The cell's limits. ``tool_radius``: how far the gripper (and what it holds) reaches around
    the TCP, added to every keep-out box; ``person_pad``: margin around the operator's torso and
    head; ``torso_depth``: how far the torso box reaches below the shoulders."""

    workspace_min: tuple[float, float, float] = (-0.25, -0.80, -0.005)
    workspace_max: tuple[float, float, float] = (0.95, 0.80, 0.90)
    keep_out: tuple[Box, ...] = ()
    max_tcp_speed: float = ISO_10218_REDUCED_SPEED
    max_tcp_acceleration: float = 1.2
    gripper_min_width: float = 0.0
    gripper_max_width: float = 0.085
    start_tolerance: float = 0.01
    tool_radius: float = 0.05
    person_pad: float = 0.15
    torso_depth: float = 0.50
    #: While the arm moves, the operator must come this much further into the pad before the arm
    #: stops: hysteresis, so that a skeleton's joint noise near the edge does not stop it.
    person_motion_tolerance: float = 0.05
    #: A person shares the cell: the TCP speed stays at most the ISO 10218-1 reduced speed. Only a
    #: cell without people (``collaborative = false``) may go faster, up to the arm's rated speed.
    collaborative: bool = True

    def __post_init__(self) -> None:
        lo = _vec3(self.workspace_min, "envelope.workspace_min")
        hi = _vec3(self.workspace_max, "envelope.workspace_max")
        if any(a >= b for a, b in zip(lo, hi)):
            raise ConfigError("envelope.workspace_min must be below envelope.workspace_max on every axis")
        object.__setattr__(self, "workspace_min", lo)
        object.__setattr__(self, "workspace_max", hi)
        object.__setattr__(self, "keep_out", tuple(self.keep_out))
        for b in self.keep_out:
            if not isinstance(b, Box):
                raise ConfigError("envelope.keep_out: expected Box entries")
        if not isinstance(self.collaborative, bool):
            raise ConfigError(f"envelope.collaborative: expected true or false, got {self.collaborative!r}")
        speed_cap = ISO_10218_REDUCED_SPEED if self.collaborative else UR5_RATED_TCP_SPEED
        for name, top in (("max_tcp_speed", speed_cap), ("max_tcp_acceleration", 150.0)):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and 0 < v <= top + 1e-12):
                why = ""
                if name == "max_tcp_speed" and self.collaborative and isinstance(v, (int, float)) \
                        and math.isfinite(v) and ISO_10218_REDUCED_SPEED < v <= UR5_RATED_TCP_SPEED:
                    why = (f" (the ISO 10218-1 reduced speed while a person shares the cell; only a cell "
                           f"without people, envelope.collaborative = false, may go up to the UR5's rated "
                           f"{UR5_RATED_TCP_SPEED} m/s)")
                raise ConfigError(f"envelope.{name}: expected a number in (0, {top}], got {v!r}{why}")
        if not self.collaborative and self.max_tcp_speed > ISO_10218_REDUCED_SPEED:
            import warnings

            warnings.warn(f"envelope.max_tcp_speed = {self.max_tcp_speed} m/s is above the collaborative "
                          f"{ISO_10218_REDUCED_SPEED} m/s: no person may be in the cell", stacklevel=3)
        for axis, (a, b) in enumerate(zip(lo, hi)):
            bound = (-MAX_WORKSPACE_XY, MAX_WORKSPACE_XY) if axis < 2 else (-0.05, MAX_WORKSPACE_Z)
            if a < bound[0] or b > bound[1]:
                raise ConfigError(f"envelope.workspace_min/max: the {'xyz'[axis]} range {a}..{b} m reaches beyond "
                                  f"the arm ({bound[0]}..{bound[1]} m)")
        for name in ("start_tolerance", "tool_radius", "person_pad", "torso_depth", "gripper_min_width",
                     "person_motion_tolerance"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise ConfigError(f"envelope.{name}: expected a number >= 0, got {v!r}")
        if self.start_tolerance > MAX_START_TOLERANCE:
            raise ConfigError(f"envelope.start_tolerance: {self.start_tolerance} m; at most {MAX_START_TOLERANCE} m "
                              "(a plan is checked from where the arm is)")
        if self.person_pad < MIN_PERSON_PAD:
            raise ConfigError(f"envelope.person_pad: {self.person_pad} m; at least {MIN_PERSON_PAD} m around the operator")
        if self.person_motion_tolerance > self.person_pad:
            raise ConfigError("envelope.person_motion_tolerance: must not exceed envelope.person_pad")
        if not 0 < self.gripper_max_width <= 0.3 or self.gripper_min_width >= self.gripper_max_width:
            raise ConfigError("envelope.gripper_max_width: expected min < max <= 0.3 m "
                              f"(got {self.gripper_min_width}..{self.gripper_max_width})")


@dataclass(frozen=True)
class EnvelopeVerdict:
    """``ok`` iff ``reasons`` is empty; ``steps`` are the plan steps concerned (-1: the plan as a whole)."""

    ok: bool
    reasons: tuple[str, ...] = ()
    steps: tuple[int, ...] = ()
    seconds: float = 0.0

    def to_dict(self) -> dict:
        return {"ok": self.ok, "reasons": list(self.reasons), "steps": list(self.steps)}


#: The head as a ball (m): its radius, and how far its centre lies behind the eyes.
HEAD_RADIUS = 0.10
HEAD_CENTRE_BEHIND_EYES = 0.08
#: How far (m, horizontally) the nose must lie ahead of the eyes for the face's direction to count.
FACE_DIRECTION_MIN_M = 0.015
#: The face's direction counts while it is within this many degrees of the torso's forward (a head
#: turned further, towards the shoulder line, gets the box grown on every side). A seated person
#: turns the head 30° and more to follow the arm or an object handed to them.
FACE_TURN_MAX_DEG = 60.0


def face_offset(joints: dict) -> np.ndarray | None:
    """The nose's horizontal offset (m, base frame) from the eyes' midpoint, or None."""
    eyes = [np.asarray(joints[n], float) for n in ("left_eye", "right_eye")
            if n in joints and np.all(np.isfinite(joints[n]))]
    nose = joints.get("nose")
    if not eyes or nose is None or not np.all(np.isfinite(nose)):
        return None
    v = np.asarray(nose, float) - np.mean(eyes, axis=0)
    v[2] = 0.0
    return v


def person_keep_out(joints: dict, pad: float, torso_depth: float = 0.5, facing: np.ndarray | None = None) -> list[Box]:
    """Keep-out boxes around the operator's torso and head from a base-frame skeleton's joints.

    Torso: the box of both shoulders reaching ``torso_depth`` below them. Head: the head itself, a
    ball of :data:`HEAD_RADIUS` whose centre lies :data:`HEAD_CENTRE_BEHIND_EYES` behind the eyes
    (away from the nose, in the horizontal plane): the face's front is where the nose is, and the
    back of the head reaches behind it. The face's direction counts when the nose lies at least
    :data:`FACE_DIRECTION_MIN_M` ahead of the eyes and across the shoulder line (within 60° of
    the torso's forward); otherwise (no nose, a turned head, noise) the box of the face points is
    grown by the radius on every side. ``facing``: the nose's offset from the eyes averaged over
    recent frames (:func:`face_offset`; one frame's is used when None), since a single skeleton's
    joint noise is of the size of that offset. Both padded by ``pad``, so ``pad`` is the margin kept
    in front of the face. Arms are left out on purpose: the operator points across the
    table, and the torso pad covers the upper arm at rest.
    """
    boxes = []
    sh = [np.asarray(joints[n], float) for n in ("left_shoulder", "right_shoulder")
          if n in joints and np.all(np.isfinite(joints[n]))]
    if sh:
        pts = np.vstack(sh)
        lo, hi = pts.min(axis=0), pts.max(axis=0)
        lo = lo.copy()
        lo[2] -= torso_depth
        boxes.append(Box(tuple(lo - pad - 0.01), tuple(hi + pad + 0.01), "operator torso"))
    face = {n: np.asarray(joints[n], float) for n in ("nose", "left_eye", "right_eye")
            if n in joints and np.all(np.isfinite(joints[n]))}
    if face:
        eyes = [face[n] for n in ("left_eye", "right_eye") if n in face]
        back = None
        forward = np.array(facing, float) if facing is not None else face_offset(joints)
        if eyes and forward is not None:
            forward[2] = 0.0
            n = np.linalg.norm(forward)
            if n >= FACE_DIRECTION_MIN_M:
                forward /= n
                # The shoulders must agree (a face turned from the torso, or skeleton noise, keeps
                # the box grown on every side).
                if len(sh) == 2:
                    across = (sh[1] - sh[0]) * [1.0, 1.0, 0.0]
                    # within FACE_TURN_MAX_DEG of the torso's forward (or back): away from the shoulder line
                    agrees = (np.linalg.norm(across) > 1e-3 and abs(forward @ across) / np.linalg.norm(across)
                              < math.sin(math.radians(FACE_TURN_MAX_DEG)))
                else:
                    agrees = False
                back = -forward if agrees else None
        if back is not None:
            centre = np.mean(eyes, axis=0) + HEAD_CENTRE_BEHIND_EYES * back
            r = HEAD_RADIUS + pad
            lo, hi = centre - r, centre + r
            pts = np.vstack(list(face.values()))  # the face points stay inside, whatever the skeleton's noise
            lo, hi = np.minimum(lo, pts.min(axis=0) - pad), np.maximum(hi, pts.max(axis=0) + pad)
        else:
            pts = np.vstack(list(face.values()))
            lo, hi = pts.min(axis=0) - HEAD_RADIUS - pad, pts.max(axis=0) + HEAD_RADIUS + pad
        boxes.append(Box(tuple(lo), tuple(hi), "operator head"))
    return boxes


def _segment_hits(p0: np.ndarray, p1: np.ndarray, box: Box) -> bool:
    return segment_hits_box(p0, p1, np.asarray(box.min), np.asarray(box.max)) is not None


def check_envelope(plan: Plan, start_tcp, current_tcp, config: EnvelopeConfig, home_tcp,
                   keep_out: Sequence[Box] = (),
                   reach: Callable[[Plan], list[tuple[int, str]]] | None = None,
                   body_reach: float = 0.0) -> EnvelopeVerdict:
    """Check ``plan`` (starting at ``start_tcp``, the arm being at ``current_tcp``) against the envelope.

    ``keep_out``: extra boxes (the operator's) besides the configured ones; ``reach``: the robot's own
    kinematic check, run only when everything else passed (it is the slow part); ``body_reach``: how
    far (m) what the gripper carries reaches from the TCP — every keep-out box is grown by
    ``max(tool_radius, body_reach)``, so a long carried object cannot reach into one unseen. Never
    raises on a bad plan: every defect is a reason in the verdict.
    """
    import time

    t0 = time.perf_counter()
    reasons: list[str] = []
    steps: list[int] = []

    def refuse(i: int, why: str) -> None:
        reasons.append(f"step {i}: {why}" if i >= 0 else why)
        steps.append(i)

    start = np.asarray(start_tcp, float)
    here = np.asarray(current_tcp, float)
    if start.shape != (3,) or not np.all(np.isfinite(start)):
        refuse(-1, f"start TCP {start.tolist()} is not 3 finite numbers")
    elif here.shape != (3,) or not np.all(np.isfinite(here)):
        refuse(-1, f"the arm's TCP {here.tolist()} is not known (not 3 finite numbers)")
    else:
        gap = float(np.linalg.norm(here - start))
        if gap > config.start_tolerance:
            refuse(-1, f"the plan starts {gap * 1000:.0f} mm from where the arm is "
                       f"(tolerance {config.start_tolerance * 1000:.0f} mm); plan again from here")
    ws_lo, ws_hi = np.asarray(config.workspace_min), np.asarray(config.workspace_max)
    grow = max(config.tool_radius, float(body_reach) if math.isfinite(body_reach) else math.inf)
    boxes = [b.padded(grow) for b in (*config.keep_out, *keep_out)]
    tcp = start
    for i, step in enumerate(plan.steps):
        if isinstance(step, (Move, Home)):
            goal = np.asarray(step.position if isinstance(step, Move) else home_tcp, float)
            numbers = [*goal] + ([step.yaw_deg, step.tilt_deg] if isinstance(step, Move) else [])
            if not all(math.isfinite(v) for v in numbers):
                refuse(i, f"waypoint {list(numbers)} is not finite (NaN or infinity)")
                tcp = None
                continue
            if isinstance(step, Move) and step.speed is not None:
                if not math.isfinite(step.speed) or step.speed <= 0:
                    refuse(i, f"speed {step.speed} m/s is not a positive number")
                elif step.speed > config.max_tcp_speed + 1e-9:
                    refuse(i, f"speed {step.speed:.3f} m/s exceeds the cap {config.max_tcp_speed:.3f} m/s")
            if np.any(goal < ws_lo) or np.any(goal > ws_hi):
                refuse(i, f"waypoint {np.round(goal, 3).tolist()} is outside the workspace "
                          f"{list(config.workspace_min)}..{list(config.workspace_max)}")
            if tcp is not None and np.all(np.isfinite(tcp)):
                for b in boxes:
                    if _segment_hits(tcp, goal, b):
                        refuse(i, f"the TCP path to {np.round(goal, 3).tolist()} enters the {b.name} box")
            tcp = goal
        elif isinstance(step, Grasp):
            if not math.isfinite(step.width):
                refuse(i, f"gripper width {step.width} is not finite")
            elif not config.gripper_min_width <= step.width <= config.gripper_max_width + 1e-9:
                refuse(i, f"gripper width {step.width * 1000:.1f} mm outside the gripper's range "
                          f"{config.gripper_min_width * 1000:.0f}..{config.gripper_max_width * 1000:.0f} mm")
        elif isinstance(step, Pour):
            if not math.isfinite(step.angle_deg):
                refuse(i, f"pour angle {step.angle_deg} is not finite")
            elif tcp is not None:
                for b in boxes:
                    if b.contains(tcp):
                        refuse(i, f"the pour at {np.round(tcp, 3).tolist()} is inside the {b.name} box")
    if not reasons and reach is not None:
        for i, why in reach(plan):
            refuse(i, f"unreachable: {why}")
    return EnvelopeVerdict(not reasons, tuple(reasons), tuple(steps), time.perf_counter() - t0)


@dataclass
class Envelope:
    """The envelope a robot enforces: its configuration and the operator's current keep-out boxes
    (updated from every skeleton the live loop sees; thread-safe)."""

    config: EnvelopeConfig = field(default_factory=EnvelopeConfig)

    #: Weight of the newest skeleton in the running mean of the face's direction: about the last
    #: 0.7 s at 30 frames/s. The nose leads the eyes by only ~2 cm, the size of one frame's joint
    #: noise; a lag is safe, since the face points themselves are inside the head box, padded, in
    #: every frame (the direction only places the back of the head).
    FACING_SMOOTHING = 0.05

    def __post_init__(self) -> None:
        self._lock = threading.Lock()
        self._joints: dict | None = None
        self._facing: np.ndarray | None = None

    def set_person(self, joints: dict | None) -> None:
        """Joints of the operator's skeleton in the base frame (None: nobody in view, no boxes).
        The boxes follow the newest joints; only the face's direction is averaged over frames."""
        offset = None if joints is None else face_offset(joints)
        with self._lock:
            self._joints = None if joints is None else dict(joints)
            if offset is None:
                self._facing = None
            elif self._facing is None:
                self._facing = offset
            else:
                a = self.FACING_SMOOTHING
                self._facing = (1 - a) * self._facing + a * offset

    def person_boxes_for(self, moving: bool = False) -> tuple[Box, ...]:
        with self._lock:
            joints, facing = self._joints, self._facing
        if joints is None:
            return ()
        pad = self.config.person_pad - (self.config.person_motion_tolerance if moving else 0.0)
        return tuple(person_keep_out(joints, pad, self.config.torso_depth, facing))

    @property
    def person_boxes(self) -> tuple[Box, ...]:
        return self.person_boxes_for(False)

    def check(self, plan: Plan, start_tcp, current_tcp, home_tcp, reach=None, moving: bool = False,
              body_reach: float = 0.0) -> EnvelopeVerdict:
        """``moving``: the plan is already running (the operator's pad shrinks by the motion tolerance);
        ``body_reach``: see :func:`check_envelope`."""
        return check_envelope(plan, start_tcp, current_tcp, self.config, home_tcp, self.person_boxes_for(moving), reach,
                              body_reach)

    def cap_speed(self, speed: float | None, robot_speed: float | None = None) -> float:
        """The TCP speed (m/s) a robot commands: see :func:`commanded_speed`."""
        return commanded_speed(speed, robot_speed, self.config.max_tcp_speed)


def commanded_speed(requested: float | None, robot_speed: float | None, cap: float) -> float:
    """The one rule for the TCP speed (m/s) a robot commands: what the plan asks (else the robot's
    own speed), never above the robot's speed nor the envelope's ``cap``; slower requests are kept."""
    limits = [cap] + ([float(robot_speed)] if robot_speed is not None else [])
    v = float(requested) if requested is not None else min(limits)
    return min([v] + limits)
