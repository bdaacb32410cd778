"""The action language: the only actions a plan may contain (the paper's *action constraints*).

A plan is a list of steps executed in order by the tool centre point (TCP) of the gripper:

==========  ==========================================================================================
action      meaning
==========  ==========================================================================================
``move``    straight-line TCP motion to ``position`` = [x, y, z] (metres, robot base frame), with the
            gripper pointing down, turned by ``yaw_deg`` about base z (0: fingers close along base y,
            90: along base x) and tilted by ``tilt_deg`` about base x (pouring); optional ``speed``
            (m/s, capped by the robot's limit).
``grasp``   close the gripper to hold scene object ``target`` (its Γ index); ``width`` is the opening
            (metres) the fingers take *before* closing: it must exceed the object's width.
``release`` open the gripper and let go of the held object.
``pour``    tilt the held object by ``angle_deg`` about base x over object ``target`` and back; the
            sign picks the direction (right-hand rule about +x), the magnitude is the pour angle.
``home``    straight-line TCP motion to the home position, gripper down, no tilt.
==========  ==========================================================================================

Trajectory constraints: metres and degrees; base frame axes; every motion is a straight TCP line
(that is what the cross-check sweeps and what the robot executes); the planner travels between
objects at the plan's ``safe_height``, and the cross-check is what guarantees clearance.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field
from typing import Any, Union

from .errors import PlanValidationError

MAX_STEPS = 40
#: The farthest a plan's position, height or width may be from the robot base (m): far beyond any arm.
MAX_METRES = 100.0


def _finite(value: Any, where: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise PlanValidationError(f"{where}: expected a number, got {value!r}")
    try:
        value = float(value)
    except OverflowError:
        raise PlanValidationError(f"{where}: {value} is out of range") from None
    if not math.isfinite(value):
        raise PlanValidationError(f"{where}: must be finite, got {value}")
    return value


def _metres(value: Any, where: str) -> float:
    """A finite length or coordinate within ±MAX_METRES (1e308 would overflow the motion's lengths)."""
    value = _finite(value, where)
    if abs(value) > MAX_METRES:
        raise PlanValidationError(f"{where}: {value:g} m is beyond ±{MAX_METRES:g} m of the robot base")
    return value


def _position(value: Any, where: str) -> tuple[float, float, float]:
    if not isinstance(value, (list, tuple)) or len(value) != 3:
        raise PlanValidationError(f"{where}: expected [x, y, z] in metres, got {value!r}")
    return tuple(_metres(v, f"{where}[{i}]") for i, v in enumerate(value))  # type: ignore[return-value]


def _index(value: Any, where: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < 0:
        raise PlanValidationError(f"{where}: expected an object index (integer >= 0), got {value!r}")
    return value


@dataclass(frozen=True)
class Move:
    position: tuple[float, float, float]
    yaw_deg: float = 0.0
    tilt_deg: float = 0.0
    speed: float | None = None
    action: str = field(default="move", init=False)


@dataclass(frozen=True)
class Grasp:
    target: int
    width: float
    action: str = field(default="grasp", init=False)


@dataclass(frozen=True)
class Release:
    action: str = field(default="release", init=False)


@dataclass(frozen=True)
class Pour:
    target: int
    angle_deg: float
    action: str = field(default="pour", init=False)


@dataclass(frozen=True)
class Home:
    action: str = field(default="home", init=False)


Step = Union[Move, Grasp, Release, Pour, Home]
ACTIONS = ("move", "grasp", "release", "pour", "home")


@dataclass(frozen=True)
class Plan:
    """A plan in the action language, with the scene restatement the paper's planner writes first.

    ``safe_height``: z (metres, base frame) at or above which the TCP travels between objects.
    ``carried``: Γ index of the object held when the plan starts (None: the gripper is empty).
    ``scene_summary``: free-form restatement (carried object, obstacles), kept for records.
    """

    steps: tuple[Step, ...]
    safe_height: float
    carried: int | None = None
    scene_summary: dict = field(default_factory=dict)
    planner: str = "grammar"

    def to_dict(self) -> dict:
        steps = []
        for s in self.steps:
            d = asdict(s)
            steps.append({"action": d.pop("action"), **{k: (list(v) if isinstance(v, tuple) else v)
                                                          for k, v in d.items() if v is not None}})
        return {"planner": self.planner, "scene_summary": self.scene_summary,
                "safe_height": self.safe_height, "carried": self.carried, "steps": steps}

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), indent=2)

    @classmethod
    def from_dict(cls, data: Any) -> Plan:
        """Validate a plan from JSON-like data; any defect raises PlanValidationError naming the field."""
        if not isinstance(data, dict):
            raise PlanValidationError("plan: expected a JSON object")
        steps_in = data.get("steps")
        if not isinstance(steps_in, list) or not steps_in:
            raise PlanValidationError("plan.steps: expected a non-empty list of steps")
        if len(steps_in) > MAX_STEPS:
            raise PlanValidationError(f"plan.steps: {len(steps_in)} steps, at most {MAX_STEPS} allowed")
        steps: list[Step] = []
        for i, raw in enumerate(steps_in):
            where = f"plan.steps[{i}]"
            if not isinstance(raw, dict):
                raise PlanValidationError(f"{where}: expected an object with an 'action'")
            action = raw.get("action")
            allowed = {"move": {"position", "yaw_deg", "tilt_deg", "speed"}, "grasp": {"target", "width"},
                       "release": set(), "pour": {"target", "angle_deg"}, "home": set()}
            if not isinstance(action, str) or action not in allowed:
                raise PlanValidationError(f"{where}.action: unknown action {action!r}; allowed: {', '.join(ACTIONS)}")
            extra = set(raw) - allowed[action] - {"action"}
            if extra:
                raise PlanValidationError(f"{where}: unexpected field(s) {sorted(extra)} for '{action}'")
            if action == "move":
                speed = raw.get("speed")
                step: Step = Move(_position(raw.get("position"), f"{where}.position"),
                                  _finite(raw.get("yaw_deg", 0.0), f"{where}.yaw_deg"),
                                  _finite(raw.get("tilt_deg", 0.0), f"{where}.tilt_deg"),
                                  None if speed is None else _finite(speed, f"{where}.speed"))
                if not -360.0 <= step.yaw_deg <= 360.0:
                    raise PlanValidationError(f"{where}.yaw_deg: {step.yaw_deg} outside -360..360")
                if not -180.0 <= step.tilt_deg <= 180.0:
                    raise PlanValidationError(f"{where}.tilt_deg: {step.tilt_deg} outside -180..180")
                if step.speed is not None and step.speed <= 0:
                    raise PlanValidationError(f"{where}.speed: must be > 0 m/s")
            elif action == "grasp":
                step = Grasp(_index(raw.get("target"), f"{where}.target"), _metres(raw.get("width"), f"{where}.width"))
                if step.width <= 0:
                    raise PlanValidationError(f"{where}.width: must be > 0 m")
            elif action == "pour":
                step = Pour(_index(raw.get("target"), f"{where}.target"),
                            _finite(raw.get("angle_deg"), f"{where}.angle_deg"))
                if not 0.0 < abs(step.angle_deg) <= 180.0:
                    raise PlanValidationError(f"{where}.angle_deg: |{step.angle_deg}| outside (0, 180]")
            elif action == "release":
                step = Release()
            else:
                step = Home()
            steps.append(step)
        safe = _metres(data.get("safe_height"), "plan.safe_height")
        carried = data.get("carried")
        if carried is not None:
            carried = _index(carried, "plan.carried")
        summary = data.get("scene_summary") or {}
        if not isinstance(summary, dict):
            raise PlanValidationError("plan.scene_summary: expected an object")
        planner = data.get("planner", "external")
        return cls(tuple(steps), safe, carried, summary, str(planner))


@dataclass(frozen=True)
class RobotState:
    """Where the arm is when the plan starts, as the robot reports it: TCP (metres, base frame),
    gripper yaw and tilt (deg, as in a ``move``), the held Γ index, the six
    joint angles (rad, shoulder pan → wrist 3) and the exact orientation when the robot knows them."""

    tcp: tuple[float, float, float]
    yaw_deg: float = 0.0
    held: int | None = None
    tilt_deg: float = 0.0
    joints: tuple[float, ...] | None = None
    quat: tuple[float, float, float, float] | None = None  # exact orientation (x, y, z, w), if known
