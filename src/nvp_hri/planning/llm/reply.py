"""The reply an LLM planner must give, its JSON schema, and the validation every reply goes through.

The reply first restates the relevant scene (the paper's "structural representation" of the
manipulated object and the obstacles, and the safe height it sets), then lists the actions::

    {"scene": {"manipulated": 0, "obstacles": [1, 2], "safe_height": 0.42},
     "steps": [{"action": "move", "position": [0.45, -0.1, 0.42], "yaw_deg": 90, "tilt_deg": 0,
                "speed": null}, {"action": "grasp", "target": 0, "width": 0.09}, ...]}

The schema goes to the server as constrained output where the server has it; the reply is then
validated here anyway, independently of what the server promised: JSON syntax (no NaN/Infinity),
the pydantic models below (strict types, no extra keys, bounded lengths), the scene (targets that
exist, the manipulated object, positions inside the workspace), the action language
(:meth:`Plan.from_dict`) and the intent (the plan must do what was asked). Any defect raises
:class:`ReplyRejected` with a reason precise enough to send back to the model. Model output is
only ever parsed as JSON data — never evaluated.
"""

from __future__ import annotations

import copy
import json
import math
from typing import Annotated, Any, Literal, Union

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from ...actions import MAX_STEPS, Grasp, Home, Move, Plan, Pour, Release
from ...errors import PlanValidationError, ReplyRejected
from ...safety.crosscheck import CrossCheckConfig
from ..base import PlannerConfig, PlanRequest

MAX_REPLY_CHARS = 24_000  # longer than any plan of MAX_STEPS steps; more is refused unread
MAX_OBSTACLES = 64
_MAX_ERRORS = 4  # reasons quoted per rejection


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True, allow_inf_nan=False)


class MoveStep(_Strict):
    action: Literal["move"]
    position: list[float] = Field(min_length=3, max_length=3,
                                  description="TCP goal [x, y, z], metres, robot base frame")
    yaw_deg: float = Field(ge=-360, le=360, description="gripper turn about base z, degrees")
    tilt_deg: float = Field(ge=-180, le=180, description="gripper tilt about base x, degrees (0: pointing down)")
    speed: float | None = Field(default=None, gt=0, le=2.0, description="m/s; null: the robot's default")


class GraspStep(_Strict):
    action: Literal["grasp"]
    target: int = Field(ge=0, description="Γ index of the object to hold")
    width: float = Field(gt=0, le=0.5, description="opening before closing, metres")


class ReleaseStep(_Strict):
    action: Literal["release"]


class PourStep(_Strict):
    action: Literal["pour"]
    target: int = Field(ge=0, description="Γ index of the container")
    angle_deg: float = Field(ge=-180, le=180, description="tilt about base x, degrees; the sign is the direction")


class HomeStep(_Strict):
    action: Literal["home"]


StepModel = Annotated[Union[MoveStep, GraspStep, ReleaseStep, PourStep, HomeStep], Field(discriminator="action")]


class SceneRestatement(_Strict):
    manipulated: int | None = Field(ge=0, description="Γ index of the object the plan carries, null if none")
    obstacles: list[int] = Field(max_length=MAX_OBSTACLES, description="Γ indices of the obstacles")
    safe_height: float = Field(description="z (metres) at which the TCP travels between objects")


class Reply(_Strict):
    scene: SceneRestatement
    steps: list[StepModel] = Field(min_length=1, max_length=MAX_STEPS)


# -- schema ------------------------------------------------------------------------------------------

def _strictify(node: Any) -> Any:
    """Rewrite pydantic's schema into the subset that OpenAI's strict structured output and
    llama.cpp's grammar converter both accept: anyOf (not oneOf), enum (not const), every property
    required (nullable where optional), no defaults, no discriminator keyword."""
    if isinstance(node, list):
        return [_strictify(x) for x in node]
    if not isinstance(node, dict):
        return node
    out = {}
    for key, value in node.items():
        if key in ("discriminator", "default", "title"):
            continue
        if key == "oneOf":
            key = "anyOf"
        if key == "const":
            out["enum"] = [value]
            continue
        if key == "properties":
            out[key] = {k: _strictify(v) for k, v in value.items()}
            continue
        out[key] = _strictify(value)
    if out.get("type") == "object" and "properties" in out:
        out["required"] = list(out["properties"])
        out["additionalProperties"] = False
    return out


_BASE_SCHEMA = None


def reply_schema(indices: list[int] | None = None, max_steps: int = MAX_STEPS) -> dict:
    """The JSON schema of a reply. With ``indices`` (the scene's Γ indices), every target is
    restricted to them, so constrained decoding cannot even write a nonexistent object."""
    global _BASE_SCHEMA
    if _BASE_SCHEMA is None:
        _BASE_SCHEMA = _strictify(Reply.model_json_schema())
    schema = copy.deepcopy(_BASE_SCHEMA)
    schema["properties"]["steps"]["maxItems"] = int(min(max_steps, MAX_STEPS))
    if indices is not None:
        enum = sorted(int(i) for i in indices)
        defs = schema["$defs"]
        for name in ("GraspStep", "PourStep"):
            defs[name]["properties"]["target"] = {"type": "integer", "enum": enum}
        scene = defs["SceneRestatement"]["properties"]
        scene["manipulated"] = {"anyOf": [{"type": "integer", "enum": enum}, {"type": "null"}]}
        scene["obstacles"]["items"] = {"type": "integer", "enum": enum}
    return schema


# -- parsing -----------------------------------------------------------------------------------------

def _no_constant(name: str):
    raise ValueError(f"{name} is not a number JSON allows")


def _strip_fence(text: str) -> str:
    t = text.strip()
    if t.startswith("```") and t.endswith("```") and t.count("```") == 2:
        t = t[3:-3]
        if t.lower().startswith("json"):
            t = t[4:]
    return t.strip()


def load_json(text: Any) -> Any:
    """Parse the reply's text as JSON data; anything else is a ReplyRejected saying why."""
    if text is None or (isinstance(text, str) and not text.strip()):
        raise ReplyRejected("empty reply: the model returned no content")
    if not isinstance(text, str):
        raise ReplyRejected(f"reply is {type(text).__name__}, not text")
    if len(text) > MAX_REPLY_CHARS:
        raise ReplyRejected(f"reply is {len(text)} characters long, more than the {MAX_REPLY_CHARS} allowed")
    body = _strip_fence(text)
    try:
        return json.loads(body, parse_constant=_no_constant)
    except json.JSONDecodeError as exc:
        at_end = exc.pos >= len(body.rstrip()) - 1
        hint = " (the reply is truncated)" if at_end else ""
        raise ReplyRejected(f"reply is not valid JSON: {exc.msg} at character {exc.pos}{hint}") from None
    except RecursionError:
        raise ReplyRejected("reply is nested too deeply to be a plan") from None
    except ValueError as exc:  # NaN/Infinity, or an integer with thousands of digits
        raise ReplyRejected(f"reply is not valid JSON: {exc}") from None


def _loc(loc: tuple) -> str:
    out = ""
    for part in loc:
        if isinstance(part, int):
            out += f"[{part}]"
        elif part in ("move", "grasp", "release", "pour", "home"):
            continue  # the discriminator's branch name, not a field
        else:
            out += f".{part}" if out else str(part)
    return out or "reply"


def _short(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def validate_shape(data: Any) -> Reply:
    """The pydantic models (types, keys, bounds); raises ReplyRejected listing the first errors."""
    try:
        return Reply.model_validate(data)
    except ValidationError as exc:
        errors = exc.errors(include_url=False)
        parts = []
        for e in errors[:_MAX_ERRORS]:
            where = _loc(tuple(e.get("loc", ())))
            got = f" (got {_short(e['input'])})" if "input" in e and e.get("type") != "missing" else ""
            parts.append(f"{where}: {e['msg']}{got}")
        more = f"; and {len(errors) - _MAX_ERRORS} more" if len(errors) > _MAX_ERRORS else ""
        raise ReplyRejected("reply does not match the plan schema: " + "; ".join(parts) + more) from None


def expected_manipulated(request: PlanRequest) -> int | None:
    """The object the plan carries: the one held now, else the first one the intent picks or gives."""
    if request.state.held is not None:
        return request.state.held
    for s in request.intent.steps:
        if s.action in ("pick", "give") and s.target is not None:
            return s.target
    return None


def _scene_problems(reply: Reply, request: PlanRequest, check: CrossCheckConfig) -> list[str]:
    scene = request.scene
    problems: list[str] = []
    known = [o.index for o in scene.objects]
    r = reply.scene
    want = expected_manipulated(request)
    if r.manipulated != want:
        said = "none" if r.manipulated is None else f"object {r.manipulated}"
        truth = "none (the gripper is empty and nothing is picked)" if want is None else f"object {want}"
        problems.append(f"scene.manipulated: you restated {said}, but the manipulated object is {truth}")
    for k, i in enumerate(r.obstacles):
        if i not in scene:
            problems.append(f"scene.obstacles[{k}]: object {i} does not exist (objects: {known})")
        elif i == want:
            problems.append(f"scene.obstacles[{k}]: object {i} is the manipulated object, not an obstacle")
    lo, hi = check.workspace_min[2], check.workspace_max[2]
    if not lo <= r.safe_height <= hi:
        problems.append(f"scene.safe_height: {r.safe_height} m is outside the workspace's z range {lo}..{hi} m")
    ws_lo, ws_hi = np.asarray(check.workspace_min), np.asarray(check.workspace_max)
    for k, step in enumerate(reply.steps):
        where = f"steps[{k}]"
        if isinstance(step, MoveStep):
            p = np.asarray(step.position)
            for axis in range(3):
                if not ws_lo[axis] <= p[axis] <= ws_hi[axis]:
                    problems.append(f"{where}.position[{axis}]: {'xyz'[axis]} = {p[axis]} m is outside the workspace "
                                    f"{ws_lo[axis]}..{ws_hi[axis]} m")
        elif isinstance(step, (GraspStep, PourStep)) and step.target not in scene:
            problems.append(f"{where}.target: object {step.target} does not exist (objects: {known})")
        if isinstance(step, GraspStep) and step.width > scene.gripper_max_opening + 1e-9:
            problems.append(f"{where}.width: {step.width} m is more than the gripper opens "
                            f"({scene.gripper_max_opening} m)")
    return problems


def _to_plan(reply: Reply, request: PlanRequest, planner: str) -> Plan:
    steps = []
    for s in reply.steps:
        d = s.model_dump()
        if d.get("speed", 0) is None:
            d.pop("speed")
        steps.append(d)
    summary = {"manipulated": reply.scene.manipulated, "obstacles": list(reply.scene.obstacles),
               "safe_height": reply.scene.safe_height}
    data = {"steps": steps, "safe_height": reply.scene.safe_height, "carried": request.state.held,
            "scene_summary": summary, "planner": planner}
    try:
        return Plan.from_dict(data)
    except PlanValidationError as exc:
        raise ReplyRejected(f"the plan breaks the action language: {exc}") from None


def _near(a, b, tol: float) -> bool:
    return float(np.linalg.norm(np.asarray(a, float) - np.asarray(b, float))) <= tol


def intent_problems(plan: Plan, request: PlanRequest, cfg: PlannerConfig, check: CrossCheckConfig) -> list[str]:
    """What the plan does against what the intent asks: the grasps, releases, pours and home in
    order, each on the right object and at the right place. A collision-free plan that does
    something else (or nothing) is not a valid plan."""
    scene, intent, state = request.scene, request.intent, request.state
    tcp = np.asarray(state.tcp, float)
    held = state.held
    events: list[tuple] = []  # (kind, step index, data...)
    for k, step in enumerate(plan.steps):
        if isinstance(step, Move):
            tcp = np.asarray(step.position, float)
            events.append(("at", k, tcp.copy(), held))
        elif isinstance(step, Home):
            tcp = np.asarray(check.home_tcp, float)
            events.append(("home", k))
        elif isinstance(step, Grasp):
            events.append(("grasp", k, step.target))
            held = step.target
        elif isinstance(step, Release):
            events.append(("release", k, tcp.copy(), held))
            held = None
        elif isinstance(step, Pour):
            events.append(("pour", k, step.target, step.angle_deg))
    actions = [e for e in events if e[0] != "at"]
    problems: list[str] = []
    wanted: list[tuple] = []
    holding = state.held
    for s in intent.steps:
        if s.action == "pick":
            wanted.append(("grasp", s.target))
            holding = s.target
        elif s.action == "give":
            if holding is None:
                wanted.append(("grasp", s.target))
                holding = s.target
        elif s.action == "place":
            wanted.append(("release", s.target))
            holding = None
        elif s.action == "pour":
            wanted.append(("pour", s.target))
        elif s.action == "drop":
            wanted.append(("release", "drop"))
            holding = None
        elif s.action == "home":
            wanted.append(("home",))
    did = [e[0] for e in actions]
    if did != [w[0] for w in wanted]:
        asked = ", ".join(f"{s.action}" + (f" {s.target}" if s.target is not None else "") for s in intent.steps)
        done = ", ".join(e[0] + (f" {e[2]}" if e[0] in ("grasp", "pour") else "") for e in actions) or "nothing"
        need = ", ".join(w[0] for w in wanted) or "no grasp, release, pour or home"
        return [f"the intent is '{asked}', which needs the steps {need} in that order; the plan does {done}"]
    angle = abs(float(intent.metrics.angle_deg or 90.0))
    for w, e in zip(wanted, actions):
        k = e[1]
        if w[0] == "grasp" and e[2] != w[1]:
            problems.append(f"step {k}: grasps object {e[2]}, but the intent picks object {w[1]}")
        elif w[0] == "pour":
            if e[2] != w[1]:
                problems.append(f"step {k}: pours over object {e[2]}, but the intent pours into object {w[1]}")
            if abs(abs(e[3]) - angle) > 10.0:
                problems.append(f"step {k}: pours at {abs(e[3]):.0f} deg, but the intent asks for {angle:.0f} deg")
        elif w[0] == "release" and w[1] == "drop":
            if not _near(e[2][:2], cfg.drop_zone, 0.06):
                problems.append(f"step {k}: drops with the TCP at ({e[2][0]:.3f}, {e[2][1]:.3f}) m, not over the "
                                f"drop zone ({cfg.drop_zone[0]}, {cfg.drop_zone[1]}) m")
        elif w[0] == "release":
            support = scene.get(w[1]) if w[1] in scene else None
            if support is not None and e[3] is not None and e[3] in scene:
                carried = scene.get(e[3])
                # The carried box is centred under the TCP as it was at the grasp; compare footprints.
                lo, hi = support.box_min[:2], support.box_max[:2]
                if np.any(e[2][:2] < lo) or np.any(e[2][:2] > hi):
                    problems.append(f"step {k}: releases object {carried.index} with the TCP at "
                                    f"({e[2][0]:.3f}, {e[2][1]:.3f}) m, not over object {support.index} "
                                    f"(x {lo[0]:.3f}..{hi[0]:.3f}, y {lo[1]:.3f}..{hi[1]:.3f})")
    for s in intent.steps:
        if s.action == "give":
            hx, hy, hz = cfg.handover_tcp
            if not any(e[0] == "at" and e[3] is not None and _near(e[2][:2], (hx, hy), 0.05) for e in events):
                problems.append(f"the intent hands the object over, but the plan never brings it to the hand-over "
                                f"pose ({hx}, {hy}, {hz}) m")
        elif s.action == "move" and s.target is not None and s.target in scene:
            goal = scene.get(s.target).box_center[:2]
            if not _near(tcp[:2], goal, 0.03):
                problems.append(f"the intent moves to object {s.target}, but the plan ends with the TCP at "
                                f"({tcp[0]:.3f}, {tcp[1]:.3f}) m, not above it ({goal[0]:.3f}, {goal[1]:.3f})")
        elif s.action == "move" and s.direction is not None:
            dist = float(intent.metrics.distance_m or 0.10)
            moved = float(np.dot(tcp - np.asarray(state.tcp, float), np.asarray(s.direction, float)))
            if moved < 0.5 * dist:
                problems.append(f"the intent moves {dist:.2f} m along {list(s.direction)}, but the plan moves "
                                f"{moved:.3f} m that way")
    return problems


def parse_reply(text: Any, request: PlanRequest, planner: str = "llm", config: PlannerConfig | None = None,
                check: CrossCheckConfig | None = None, max_steps: int = MAX_STEPS) -> Plan:
    """Turn a model's reply into a Plan for ``request``, or raise ReplyRejected with every reason found.

    ``plan.carried`` comes from the robot's state, never from the reply."""
    cfg = config or PlannerConfig()
    check = check or CrossCheckConfig()
    data = load_json(text)
    if isinstance(data, dict) and isinstance(data.get("steps"), list) and len(data["steps"]) > max_steps:
        raise ReplyRejected(f"steps: {len(data['steps'])} steps, at most {max_steps} allowed")
    reply = validate_shape(data)
    problems = _scene_problems(reply, request, check)
    if problems:
        raise ReplyRejected("; ".join(problems[:_MAX_ERRORS * 2]))
    plan = _to_plan(reply, request, planner)
    problems = intent_problems(plan, request, cfg, check)
    if problems:
        raise ReplyRejected("; ".join(problems))
    return plan


def reply_from_plan(plan: Plan, request: PlanRequest) -> dict:
    """A plan as the reply the model is asked to write (used for the prompt's worked examples)."""
    want = expected_manipulated(request)
    steps = []
    for s in plan.to_dict()["steps"]:
        if s["action"] == "move":
            s = {"action": "move", "position": [round(float(v), 3) for v in s["position"]],
                 "yaw_deg": round(float(s.get("yaw_deg", 0.0)), 1), "tilt_deg": round(float(s.get("tilt_deg", 0.0)), 1),
                 "speed": s.get("speed")}
        steps.append(s)
    obstacles = [o.index for o in request.scene.objects if o.index != want]
    safe = plan.safe_height
    return {"scene": {"manipulated": want, "obstacles": obstacles,
                      "safe_height": round(float(safe), 3) if math.isfinite(safe) else safe},
            "steps": steps}
