"""The planner's prompt, in the paper's three parts, built from code rather than kept as a string:

* **action constraints** — the action language (:mod:`nvp_hri.actions`): each action and
  its fields, read off the step dataclasses, and nothing else allowed;
* **trajectory constraints** — units, axes, the workspace, how high to travel, how to grasp, place
  and pour, from the same :class:`PlannerConfig` and :class:`CrossCheckConfig` the rest of the
  system uses;
* **example tasks** — worked intents → replies, produced by running the grammar planner (and the
  cross-check) on small fixed scenes, so the examples can never drift from the language.

The scene goes in as Γ of every object; the intent as its actions, targets and metrics; the robot's
state as its TCP, yaw and what it holds. Only the fused intent reaches the model, never the words
the operator said.
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass

import numpy as np

from ...actions import ACTIONS, Grasp, Home, Move, Pour, Release
from ...intent import Intent, IntentStep, Metrics
from ...safety.crosscheck import CrossCheckConfig, Verdict
from ...scene import Scene, SceneObject
from ..base import PlannerConfig, PlanRequest, RobotState
from .reply import expected_manipulated, reply_from_plan

STEP_CLASSES = {"move": Move, "grasp": Grasp, "release": Release, "pour": Pour, "home": Home}

MEANING = {
    "move": "straight-line TCP motion to position, the gripper pointing down, turned by yaw_deg about base z "
            "(0: the fingers close along base y, 90: along base x) and tilted by tilt_deg about base x",
    "grasp": "close the gripper on object target (its Γ index); width is the opening before closing",
    "release": "open the gripper and let go of the held object",
    "pour": "tilt the held object by angle_deg about base x over object target, then back",
    "home": "straight-line TCP motion to the home position",
}

FIELDS = {
    "position": "[x, y, z] metres, base frame",
    "yaw_deg": "degrees",
    "tilt_deg": "degrees, 0 unless pouring",
    "speed": "m/s or null for the default",
    "target": "Γ index of an object in the scene",
    "width": "metres, wider than the object, at most the gripper's opening",
    "angle_deg": "degrees; the sign picks the direction",
}


def _r(v, n: int = 3) -> list[float]:
    return [round(float(x), n) for x in v]


def action_constraints() -> str:
    lines = ["# Action constraints",
             "A plan is a list of steps executed in order. The only actions allowed are:"]
    for name in ACTIONS:
        fields = [f.name for f in dataclasses.fields(STEP_CLASSES[name]) if f.name != "action"]
        args = ", ".join(f"{f} ({FIELDS[f]})" for f in fields)
        lines.append(f"- {name}: {MEANING[name]}." + (f" Fields: {args}." if args else " No fields."))
    lines.append("Every step has exactly the fields of its action. No other action, field or text is allowed.")
    return "\n".join(lines)


def trajectory_constraints(cfg: PlannerConfig, check: CrossCheckConfig) -> str:
    lo, hi = check.workspace_min, check.workspace_max
    fingertip = check.tool_z_range[1]
    return "\n".join([
        "# Trajectory constraints",
        "- Units: metres, degrees, seconds. Frame: the robot base; x forward, y left, z up; the table top is "
        "at the scene's table_height.",
        f"- Workspace: every position within x {lo[0]}..{hi[0]}, y {lo[1]}..{hi[1]}, z {lo[2]}..{hi[2]}.",
        "- Every motion is a straight line of the tool centre point (TCP). The fingertips reach "
        f"{fingertip} m below the TCP; a held object hangs below the TCP by (TCP z - the object's bottom).",
        "- Obstacles are every object except the manipulated one. Their boxes are Γ: center and size "
        "[w along x, h along y, d along z]; top = center z + d/2.",
        f"- Safe height: at least the top of the tallest obstacle + how far the fingertips or the held object "
        f"hang below the TCP + {cfg.travel_margin} m. Between objects, rise straight up to the safe height, "
        "cross at it, then go straight down.",
        f"- Grasp: above the object's centre, turn the gripper so the fingers close across its narrower side "
        f"(yaw 90 if it is narrower along x, 0 if along y), go down until the TCP is {cfg.grasp_depth} m below "
        f"its top (at most half its height), grasp with width = that side + {cfg.grasp_clearance} m, then rise.",
        f"- Place: carry the object over the support's centre, lower it until its bottom is {cfg.place_drop} m "
        "above the support's top, release, rise.",
        f"- Pour: hold the object so its mouth is over the container, its lowest point {cfg.pour_clearance} m "
        "above the container's top; pour with the intent's angle.",
        f"- Give: carry the object to the hand-over TCP {list(cfg.handover_tcp)}. Drop: release above "
        f"{list(cfg.drop_zone)} (x, y). Home: the home TCP is {list(check.home_tcp)}.",
        "- A cross-check sweeps the gripper and the held object along every motion; any contact rejects the plan.",
    ])


def reply_format(max_steps: int) -> str:
    return "\n".join([
        "# Reply",
        "Reply with one JSON object and nothing else. First restate the scene: \"manipulated\" (Γ index of "
        "the object the plan carries, null if none), \"obstacles\" (Γ indices of the other objects), "
        "\"safe_height\" (metres). Then \"steps\": the actions, at most "
        f"{max_steps}.",
    ])


def render_request(request: PlanRequest) -> str:
    """The task as the model reads it: Γ of every object, the robot's state, the intent."""
    scene, state, intent = request.scene, request.state, request.intent

    def gamma(o: SceneObject) -> dict:
        return {"index": o.index, "center": _r(o.box_center), "size": _r(o.size), "top": round(o.top, 3),
                "graspable": bool(o.graspable)}

    held = "nothing" if state.held is None else f"object {state.held}"
    steps = []
    for s in intent.steps:
        d = {"action": s.action, "target": s.target}
        if s.direction is not None:
            d["direction"] = _r(s.direction, 2)
        steps.append(d)
    metrics = {k: v for k, v in dataclasses.asdict(intent.metrics).items() if v is not None}
    sc = {"table_height": scene.table_height, "gripper_max_opening": scene.gripper_max_opening,
          "objects": [gamma(o) for o in scene.objects]}
    compact = {"separators": (",", ":")}
    return "\n".join([
        "Scene Γ: " + json.dumps(sc, **compact),
        f"Robot: TCP at {_r(state.tcp)}, yaw {round(float(state.yaw_deg), 1)} deg, holding {held}.",
        "Intent: " + json.dumps({"actions": steps, "metrics": metrics}, **compact),
    ])


def feedback_message(verdict: Verdict, request: PlanRequest, earlier: list[Verdict] | None = None) -> str:
    """Why the last reply failed — which step, which obstacle, where — and what to send back."""
    scene = request.scene
    lines = []
    reply_errors = [p for p in verdict.problems if p.startswith("reply rejected: ")]
    if reply_errors:
        lines.append("Your reply was rejected: " + "; ".join(p[len("reply rejected: "):] for p in reply_errors))
    elif verdict.collisions or verdict.problems:
        lines.append("The cross-check rejected your plan:")
    for c in verdict.collisions[:6]:
        where = "({:.3f}, {:.3f}, {:.3f})".format(*c.point)
        if c.obstacle >= 0 and c.obstacle in scene:
            o = scene.get(c.obstacle)
            lines.append(f"- step {c.step} hits object {c.obstacle} (center {_r(o.box_center)}, size {_r(o.size)}, "
                         f"top z = {o.top:.3f}) with the TCP at {where}.")
        else:
            lines.append(f"- step {c.step} goes into the table with the TCP at {where}.")
    for p in verdict.problems:
        if not p.startswith("reply rejected: "):
            lines.append(f"- {p}.")
    if earlier:
        seen = "; ".join(r for v in earlier for r in v.reasons()[:2])
        if seen:
            lines.append(f"Earlier attempts failed too: {seen[:600]}.")
    lines.append("Write the whole corrected plan as one JSON object in the same format.")
    return "\n".join(lines)


# -- worked examples -----------------------------------------------------------------------------------

def _obj(i: int, centre, size, graspable: bool) -> SceneObject:
    c = np.asarray(centre, float)
    return SceneObject(i, c, np.asarray(size, float), graspable, c)


def _example_requests(check: CrossCheckConfig) -> list[PlanRequest]:
    home = RobotState(tuple(check.home_tcp))

    def intent(steps, angle=None):
        return Intent(tuple(IntentStep(a, t, t is not None, 1.0 if t is not None else None) for a, t in steps),
                      Metrics(angle_deg=angle), True)

    place = Scene((_obj(0, [0.40, -0.20, 0.045], [0.07, 0.09, 0.09], True),
                   _obj(1, [0.45, 0.00, 0.10], [0.08, 0.10, 0.20], False),
                   _obj(2, [0.50, 0.20, 0.007], [0.20, 0.20, 0.014], False)), 0.085)
    pour = Scene((_obj(0, [0.55, 0.22, 0.03], [0.16, 0.16, 0.06], False),
                  _obj(1, [0.50, -0.05, 0.12], [0.10, 0.12, 0.24], False),
                  _obj(2, [0.45, -0.25, 0.05], [0.08, 0.06, 0.10], True)), 0.085)
    return [PlanRequest(intent([("pick", 0), ("place", 2)]), place, home),
            PlanRequest(intent([("pick", 2), ("pour", 0)], angle=90.0), pour, home)]


@dataclass(frozen=True)
class Example:
    request: PlanRequest
    reply: dict


def worked_examples(cfg: PlannerConfig, check: CrossCheckConfig, n: int = 2) -> list[Example]:
    """Example tasks solved by the grammar planner; each reply passed the cross-check and this
    module's own validation, so what the model is shown to copy is a plan the system accepts."""
    from ..base import plan_and_check
    from ..grammar import GrammarPlanner
    from .reply import parse_reply

    planner = GrammarPlanner(cfg, check)
    out = []
    for request in _example_requests(check)[:n]:
        plan = plan_and_check(planner, request, check).checked.plan
        reply = reply_from_plan(plan, request)
        parse_reply(json.dumps(reply), request, "example", cfg, check)  # the example is itself a valid reply
        assert reply["scene"]["manipulated"] == expected_manipulated(request)
        out.append(Example(request, reply))
    return out


class PromptBuilder:
    """Messages for one request: system (action + trajectory constraints, reply format), the worked
    examples as user/assistant turns, then the task. The examples sit before the task so that a
    local model's prompt cache keeps them across requests."""

    def __init__(self, cfg: PlannerConfig, check: CrossCheckConfig, n_examples: int = 2, max_steps: int = 24):
        self.cfg, self.check, self.max_steps = cfg, check, max_steps
        self.system = "\n\n".join([
            "You plan motions for a robot arm with a parallel gripper, from a scene, the robot's state and "
            "the operator's intent.",
            action_constraints(), trajectory_constraints(cfg, check), reply_format(max_steps)])
        self.examples = worked_examples(cfg, check, n_examples) if n_examples else []

    def messages(self, request: PlanRequest) -> list[dict]:
        msgs = [{"role": "system", "content": self.system}]
        for ex in self.examples:
            msgs.append({"role": "user", "content": "# Example task\n" + render_request(ex.request)})
            msgs.append({"role": "assistant", "content": json.dumps(ex.reply, separators=(",", ":"))})
        msgs.append({"role": "user", "content": "# Task\n" + render_request(request)})
        return msgs
