"""Whether a scripted run did what its scenario asked, judged from the simulator's state.

The simulator's ground truth (where each object really is, what the gripper really holds, the
execution events of the simulated arm) is read here and only here, to score a run; no stage of the
chain sees it. Base frame, metres.
"""

from __future__ import annotations

import numpy as np


def judge_run(scenario, cell, robot, roles, events, planner_cfg) -> tuple[bool, list[dict]]:
    """Every success criterion of ``scenario`` and "no contact": (all passed, one dict per criterion
    with ``criterion``, ``ok``, ``why``). ``events``: the simulated arm's execution events."""
    criteria = []
    for crit in scenario.success:
        (kind, arg), = crit.items()
        ok, why = judge(kind, arg, cell, robot, roles, events, planner_cfg)
        criteria.append({"criterion": {kind: arg}, "ok": bool(ok), "why": why})
    contacts = [e for e in events if e["type"] == "contact"]
    if contacts:
        criteria.append({"criterion": "no contact", "ok": False, "why": str(contacts[0])})
    return all(c["ok"] for c in criteria), criteria


def judge(kind: str, arg, cell, robot, roles, events, planner_cfg) -> tuple[bool, str]:
    """Judge one success criterion from the simulator's state and the execution events."""
    if kind == "home":
        err = float(np.linalg.norm(robot.tcp_position() - np.asarray(cell.config.home_tcp)))
        return err < 0.01, f"TCP {err * 1000:.1f} mm from home"
    if kind == "free":
        grasps = [e for e in events if e["type"] == "grasp" and e.get("ok")]
        ok = robot.held_body is None and not grasps
        return ok, "nothing was grasped" if ok else f"{len(grasps)} grasp(s) happened"
    if kind == "held":
        o = roles[arg]
        return robot.held_body == o.body, f"{o.name} {'is' if robot.held_body == o.body else 'is not'} in the gripper"
    if kind == "on":
        o, s = roles[arg[0]], roles[arg[1]]
        lo, hi = cell.aabb(o.body)
        slo, shi = cell.aabb(s.body)
        c = (lo + hi) / 2
        on = (robot.held_body != o.body and slo[0] <= c[0] <= shi[0] and slo[1] <= c[1] <= shi[1]
              and shi[2] - 0.01 <= lo[2] <= shi[2] + 0.03)
        return on, f"{o.name} bottom at z={lo[2]:.3f}, centre ({c[0]:.3f}, {c[1]:.3f}); {s.name} top {shi[2]:.3f}"
    if kind == "poured":
        o, b = roles[arg[0]], roles[arg[1]]
        pours = [e for e in events if e["type"] == "pour" and e.get("body") == o.body]
        good = [e for e in pours if e["over_body"] == b.body and abs(e["tilt_deg"] - e["commanded_deg"]) <= 5.0]
        why = (f"{o.name} tilted {pours[-1]['tilt_deg']:.0f}° (commanded {pours[-1]['commanded_deg']:.0f}°), "
               f"mouth over {'the ' + b.name if pours[-1]['over_body'] == b.body else 'something else'}"
               if pours else f"{o.name} was never poured")
        return bool(good), why
    if kind == "dropped":
        o = roles[arg]
        lo, hi = cell.aabb(o.body)
        c = (lo + hi) / 2
        d = float(np.linalg.norm(c[:2] - np.asarray(planner_cfg.drop_zone)))
        ok = robot.held_body != o.body and d < 0.15 and lo[2] < 0.03
        return ok, f"{o.name} rests {d * 100:.0f} cm from the drop zone"
    if kind == "handed":
        o = roles[arg]
        d = float(np.linalg.norm(robot.tcp_position()[:2] - np.asarray(planner_cfg.handover_tcp[:2])))
        ok = robot.held_body == o.body and d < 0.03
        return ok, f"{o.name} {'held' if robot.held_body == o.body else 'not held'}, {d * 100:.0f} cm from the hand-over pose"
    return False, f"unknown criterion {kind}"
