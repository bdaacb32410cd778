"""The deterministic planner: rules, no model. It writes the plan the paper asks of its LLM —
restate the scene, set a safe height, then the actions — and repairs it from cross-check feedback:

* a collision while travelling raises the safe height above the obstacle that was hit;
* a collision while descending to a grasp turns the gripper 90° (if the object fits that way);
* a collision while lowering onto a support shifts the drop point away from the obstacle;
* a collision while pouring lifts the pour.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from ..actions import Grasp, Home, Move, Plan, Pour, Release, Step
from ..errors import PlanningError
from ..intent import Intent
from ..safety.crosscheck import CrossCheckConfig, MovingBody, Verdict, tool_rotation
from ..scene import Scene, SceneObject, why_not_graspable
from .base import Planner, PlannerConfig, PlanRequest


@dataclass(frozen=True)
class _Adjust:
    extra_height: float = 0.0
    flipped: frozenset = frozenset()  # grasp targets whose yaw is turned by 90 deg
    place_shift: tuple = ()  # ((support index, dx, dy), ...)
    pour_raise: float = 0.0
    pour_flipped: bool = False  # tilt the other way (the robot could not reach the first way)


@dataclass
class _Builder:
    scene: Scene
    cfg: PlannerConfig
    check: CrossCheckConfig
    adj: _Adjust
    speed: float | None
    tcp: np.ndarray
    yaw: float
    held: int | None
    rel_lo: np.ndarray | None = None  # held object's box relative to the TCP (base axes, untilted)
    rel_hi: np.ndarray | None = None
    safe: float = 0.0
    steps: list = field(default_factory=list)
    roles: list = field(default_factory=list)

    def add(self, step: Step, role: tuple) -> None:
        self.steps.append(step)
        self.roles.append(role)
        if isinstance(step, Move):
            self.tcp = np.asarray(step.position, dtype=float)
            self.yaw = step.yaw_deg
        elif isinstance(step, Home):
            self.tcp = np.asarray(self.check.home_tcp, dtype=float)

    def move(self, xyz, role: tuple, yaw: float | None = None) -> None:
        self.add(Move(tuple(round(float(v), 4) for v in xyz), self.yaw if yaw is None else yaw, 0.0, self.speed), role)

    def travel(self, xy, z: float, yaw: float | None = None) -> None:
        """Rise to the safe height, cross at it (turning the gripper on the way), then stop above xy."""
        cruise = max(self.safe, z)
        if self.tcp[2] < cruise - 1e-6:
            self.move([self.tcp[0], self.tcp[1], cruise], ("lift",))
        self.move([xy[0], xy[1], cruise], ("travel",), yaw)
        # Below the cruise height the caller descends from here, with a role of its own.


def grasp_yaw(o: SceneObject, flipped: bool, max_opening: float) -> tuple[float, int]:
    """Yaw (deg) closing the fingers across the narrower horizontal extent, and that axis (0=x, 1=y);
    ``flipped`` closes across the other extent instead, when the object fits that way too."""
    axis = 0 if o.size[0] <= o.size[1] else 1
    if flipped and o.size[1 - axis] <= max_opening:
        axis = 1 - axis
    return (90.0 if axis == 0 else 0.0), axis


class GrammarPlanner(Planner):
    """Rule-based planner for the paper's actions: pick, place, pour, give, drop, move, home."""

    name = "grammar"

    def __init__(self, config: PlannerConfig | None = None, check: CrossCheckConfig | None = None):
        self.config = config or PlannerConfig()
        self.check = check or CrossCheckConfig()
        self.fingertip = self.check.tool_z_range[1]  # how far the fingertips reach below the TCP (m)

    # -- public ---------------------------------------------------------------------------------
    def plan(self, request: PlanRequest, feedback: list[Verdict]) -> Plan:
        adj = _Adjust()
        for verdict in feedback:
            _, roles = self._build(request, adj)
            adj = self._repair(request.scene, adj, verdict, roles)
        plan, _ = self._build(request, adj)
        return plan

    # -- geometry -------------------------------------------------------------------------------
    def _grasp_z(self, o: SceneObject, table: float) -> float:
        depth = min(self.config.grasp_depth, 0.5 * o.size[2])
        floor = table + self.fingertip + self.check.clearance + 0.004
        return max(o.top - depth, floor)

    def _safe_height(self, request: PlanRequest, adj: _Adjust) -> float:
        scene, intent = request.scene, request.intent
        carried = {s.target for s in intent.steps if s.action in ("pick", "give") and s.target is not None}
        if request.state.held is not None:
            carried.add(request.state.held)
        hang = self.fingertip
        for idx in carried:
            if idx in scene:
                o = scene.get(idx)
                below = (request.state.tcp[2] if idx == request.state.held else self._grasp_z(o, scene.table_height)) - o.box_min[2]
                hang = max(hang, below)
        tops = [o.top for o in scene.objects if o.index not in carried]
        tallest = max(tops, default=scene.table_height)
        # Before it is grasped, the empty gripper also crosses above what it is going to pick.
        to_pick = [scene.get(i).top + self.fingertip for i in carried
                   if i in scene and i != request.state.held]
        height = max([tallest + hang] + to_pick)
        return round(height + self.config.travel_margin + adj.extra_height, 4)

    # -- building ---------------------------------------------------------------------------------
    def _build(self, request: PlanRequest, adj: _Adjust) -> tuple[Plan, list]:
        scene, intent, state = request.scene, request.intent, request.state
        if not intent.complete:
            raise PlanningError(f"the intent is incomplete: {'; '.join(intent.missing) or 'not finished'}")
        speed = self.config.speeds.get(intent.metrics.speed) if intent.metrics.speed else None
        b = _Builder(scene, self.config, self.check, adj, speed, np.asarray(state.tcp, dtype=float),
                     float(state.yaw_deg), state.held)
        if state.held is not None:
            o = self._object(scene, state.held, "held")
            b.rel_lo, b.rel_hi = o.box_min - b.tcp, o.box_max - b.tcp
        b.safe = self._safe_height(request, adj)
        for k, step in enumerate(intent.steps):
            handler = getattr(self, f"_{step.action}", None)
            if handler is None:
                raise PlanningError(f"step {k}: the grammar planner has no rule for '{step.action}'")
            handler(b, step, intent)
        summary = self._summary(request, b)
        plan = Plan(tuple(b.steps), b.safe, state.held, summary, self.name)
        return plan, b.roles

    @staticmethod
    def _object(scene: Scene, index: int | None, what: str) -> SceneObject:
        if index is None or index not in scene:
            raise PlanningError(f"the {what} object {index} is not in the scene")
        return scene.get(index)

    def _pick(self, b: _Builder, step, intent: Intent) -> None:
        if b.held is not None:
            raise PlanningError(f"cannot pick object {step.target}: the gripper already holds object {b.held}")
        o = self._object(b.scene, step.target, "target")
        if not o.graspable:
            raise PlanningError(why_not_graspable(o, b.scene.gripper_max_opening))
        yaw, axis = grasp_yaw(o, o.index in b.adj.flipped, b.scene.gripper_max_opening)
        width = min(o.size[axis] + self.config.grasp_clearance, b.scene.gripper_max_opening)
        if o.size[axis] > b.scene.gripper_max_opening:
            raise PlanningError(f"object {o.index} does not fit the gripper across base {'xy'[axis]}")
        gz = self._grasp_z(o, b.scene.table_height)
        centre = o.box_center
        b.travel(centre[:2], gz, yaw)
        b.move([centre[0], centre[1], gz], ("descend_grasp", o.index))
        b.add(Grasp(o.index, round(float(width), 4)), ("grasp", o.index))
        b.rel_lo, b.rel_hi = o.box_min - b.tcp, o.box_max - b.tcp
        b.held = o.index
        b.move([b.tcp[0], b.tcp[1], b.safe], ("lift",))

    def _hang(self, b: _Builder) -> float:
        return float(-b.rel_lo[2])

    def _place(self, b: _Builder, step, intent: Intent) -> None:
        if b.held is None:
            raise PlanningError("nothing is held to put down")
        support = self._object(b.scene, step.target, "support")
        shift = next(((dx, dy) for i, dx, dy in b.adj.place_shift if i == support.index), (0.0, 0.0))
        # Centre the held box (not the TCP) over the support.
        offset = (b.rel_lo[:2] + b.rel_hi[:2]) / 2
        xy = support.box_center[:2] - offset + np.asarray(shift)
        z = support.top + self._hang(b) + self.config.place_drop
        b.travel(xy, z)
        b.move([xy[0], xy[1], z], ("descend_place", support.index))
        b.add(Release(), ("release",))
        b.held, b.rel_lo, b.rel_hi = None, None, None
        b.move([b.tcp[0], b.tcp[1], b.safe], ("lift",))

    def _pour(self, b: _Builder, step, intent: Intent) -> None:
        if b.held is None:
            raise PlanningError("nothing is held to pour from")
        bowl = self._object(b.scene, step.target, "container")
        # Tilt so the tool points back towards the robot's centre line: the UR wrist then stays on the
        # outside and above, instead of swinging down into what stands beside the container.
        sign = -1.0 if bowl.box_center[1] > 0 else 1.0
        angle = float(intent.metrics.angle_deg or 90.0) * (-sign if b.adj.pour_flipped else sign)
        body = MovingBody(self.check)
        zero = np.zeros(3)
        body.grasp(b.rel_lo, b.rel_hi, zero, b.yaw, 0.0)
        lo, hi = body.held.min(axis=0), body.held.max(axis=0)
        mouth_tool = np.array([(lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, lo[2]])
        mouth = tool_rotation(b.yaw, angle) @ mouth_tool
        ext_lo, _ = body.extent(b.yaw, 0.0, b.yaw, angle)
        xy = bowl.box_center[:2] - mouth[:2]
        z = max(bowl.top + self.config.pour_clearance - ext_lo[2], bowl.top + 0.02 - mouth[2]) + b.adj.pour_raise
        b.travel(xy, z)
        if b.tcp[2] > z + 1e-6:
            b.move([xy[0], xy[1], z], ("pour", bowl.index))
        b.add(Pour(bowl.index, round(angle, 2)), ("pour", bowl.index))

    def _give(self, b: _Builder, step, intent: Intent) -> None:
        if b.held is None:
            if step.target is None:
                raise PlanningError("nothing is held to hand over, and no object was pointed at")
            self._pick(b, step, intent)
        hx, hy, hz = self.config.handover_tcp
        z = max(hz, b.scene.table_height + self._hang(b) + 0.05)
        b.travel([hx, hy], z)
        if b.tcp[2] > z + 1e-6:
            b.move([hx, hy, z], ("handover",))

    def _drop(self, b: _Builder, step, intent: Intent) -> None:
        if b.held is None:
            raise PlanningError("nothing is held to drop")
        x, y = self.config.drop_zone
        # Let go just above the table there: a release in mid-air is refused by the cross-check.
        z = b.scene.table_height + self._hang(b) + self.config.place_drop
        b.travel([x, y], z)
        b.move([x, y, z], ("descend_drop",))
        b.add(Release(), ("release",))
        b.held, b.rel_lo, b.rel_hi = None, None, None
        b.move([b.tcp[0], b.tcp[1], b.safe], ("lift",))

    def _home(self, b: _Builder, step, intent: Intent) -> None:
        if b.tcp[2] < b.safe - 1e-6:
            b.move([b.tcp[0], b.tcp[1], b.safe], ("lift",))
        b.add(Home(), ("home",))

    def _move(self, b: _Builder, step, intent: Intent) -> None:
        if step.target is not None:
            o = self._object(b.scene, step.target, "target")
            b.travel(o.box_center[:2], b.safe)
            return
        if step.direction is None:
            raise PlanningError("move needs a direction or a pointed target")
        dist = float(intent.metrics.distance_m or 0.10)
        goal = b.tcp + np.asarray(step.direction, dtype=float) * dist
        floor = b.scene.table_height + (self._hang(b) if b.held is not None else self.fingertip) + 0.02
        goal[2] = max(goal[2], floor)
        b.move(goal, ("move",))

    def _summary(self, request: PlanRequest, b: _Builder) -> dict:
        scene = request.scene
        carried = [s.target for s in request.intent.steps if s.action in ("pick", "give") and s.target is not None]
        if request.state.held is not None:
            carried.insert(0, request.state.held)

        def describe(o: SceneObject) -> dict:
            return {"index": o.index, "position": [round(float(v), 3) for v in o.box_center],
                    "width": round(float(o.size[0]), 3), "height": round(float(o.size[1]), 3),
                    "thickness": round(float(o.size[2]), 3)}

        return {"carried": [describe(scene.get(i)) for i in carried if i in scene],
                "obstacles": [describe(o) for o in scene.objects if o.index not in carried],
                "safe_height": b.safe}

    # -- repair -----------------------------------------------------------------------------------
    def _repair(self, scene: Scene, adj: _Adjust, verdict: Verdict, roles: list) -> _Adjust:
        if verdict.unreachable:
            # The robot refused a pose: pour the other way round, then higher; elsewhere travel higher.
            i = verdict.unreachable[0]
            near_pour = any(r[0] == "pour" for r in roles[i:i + 2])
            if near_pour and not adj.pour_flipped:
                return replace(adj, pour_flipped=True)
            if near_pour:
                return replace(adj, pour_raise=adj.pour_raise + 0.05)
            return replace(adj, extra_height=adj.extra_height + 0.05)
        if not verdict.collisions and verdict.problems:
            raise PlanningError("the plan breaks a rule the grammar planner cannot repair: " + "; ".join(verdict.problems))
        extra, flipped, shifts, pour_raise = adj.extra_height, set(adj.flipped), dict(
            ((i, (dx, dy)) for i, dx, dy in adj.place_shift)), adj.pour_raise
        for c in verdict.collisions:
            role = roles[c.step] if c.step < len(roles) else ("travel",)
            kind = role[0]
            if kind == "descend_grasp" and role[1] not in flipped:
                flipped.add(role[1])
            elif kind == "descend_place" and c.obstacle >= 0:
                support = scene.get(role[1])
                away = support.box_center[:2] - scene.get(c.obstacle).box_center[:2]
                away = away / (np.linalg.norm(away) + 1e-9) * 0.02
                dx, dy = shifts.get(role[1], (0.0, 0.0))
                shifts[role[1]] = (dx + away[0], dy + away[1])
            elif kind == "pour":
                pour_raise += 0.04
            else:
                extra += 0.05
        return replace(adj, extra_height=extra, flipped=frozenset(flipped),
                       place_shift=tuple((i, dx, dy) for i, (dx, dy) in shifts.items()), pour_raise=pour_raise)
