"""``nvp-hri bench --only planner``: the paper's planning experiment on random scenes.

Scenes are synthetic Γ layouts (not rendered, not segmented: planning only ever sees Γ): a cup to
pick, a plate to put it on or a bowl to pour into, a tall box standing on the line between them
(in the way of any low path), and up to two more objects elsewhere. For each scene the planner
gets the intent "pick the cup and put it on the plate" or "... pour it into the bowl" from home.

A plan counts as good when it passes the planner's own validation (for an LLM: JSON, schema,
action language, targets, workspace, and that it does what the intent asks) and the cross-check.
Reported per planner: good on the first try, good within the feedback loop's budget, attempts per
plan, and the wall time per model call. The robot's kinematic check is not part of this bench.
"""

from __future__ import annotations

import json
import statistics
import sys
import time

import numpy as np

SECTION = "planner"


def add_arguments(parser) -> None:
    from ..planning.options import add_planner_arguments

    add_planner_arguments(parser, default="grammar")
    parser.add_argument("--planner-scenes", type=int, default=100, help="random scenes for the planner section")
    parser.add_argument("--planner-attempts", type=int, default=4, help="attempts per plan (first try + feedback)")
    parser.add_argument("--planner-seed", type=int, default=0, help="first scene seed")
    parser.add_argument("--planner-log", default=None,
                        help="append one JSON line per scene to this file (kept if the run is cut short)")


def random_scene(seed: int):
    """One synthetic layout (see the module docstring) and its intent; the same seed, the same scene."""
    from ..intent import Intent, IntentStep, Metrics
    from ..scene import Scene, SceneObject, fits_gripper

    rng = np.random.default_rng(seed)
    opening = 0.085

    def box(i, centre, size):
        c, s = np.asarray(centre, float), np.asarray(size, float)
        return SceneObject(i, c, s, fits_gripper(s, opening), c)

    def free(objs, cx, cy, sx, sy, gap=0.03) -> bool:
        return all(abs(cx - o.box_center[0]) > (sx + o.size[0]) / 2 + gap or
                   abs(cy - o.box_center[1]) > (sy + o.size[1]) / 2 + gap for o in objs)

    while True:
        cup_size = [rng.uniform(0.05, 0.075), rng.uniform(0.05, 0.09), rng.uniform(0.07, 0.12)]
        cup_xy = [rng.uniform(0.35, 0.62), rng.uniform(-0.40, -0.12)]
        pour = bool(rng.random() < 0.5)
        if pour:
            w = rng.uniform(0.13, 0.18)
            tgt_size = [w, w, rng.uniform(0.05, 0.075)]
        else:
            w = rng.uniform(0.17, 0.22)
            tgt_size = [w, w, 0.014]
        tgt_xy = [rng.uniform(0.38, 0.62), rng.uniform(0.15, 0.40)]
        t = rng.uniform(0.4, 0.6)
        mid = np.asarray(cup_xy) * (1 - t) + np.asarray(tgt_xy) * t + rng.normal(0, 0.01, 2)
        wall = [rng.uniform(0.06, 0.12), rng.uniform(0.06, 0.12), rng.uniform(0.15, 0.30)]
        objs: list = []
        order = rng.permutation(3)
        parts = [(cup_xy, cup_size), (tgt_xy, tgt_size), (mid, wall)]
        for k in order:
            xy, size = parts[k]
            if not free(objs, xy[0], xy[1], size[0], size[1]):
                break
            objs.append(box(len(objs), [xy[0], xy[1], size[2] / 2], size))
        if len(objs) < 3:
            continue
        cup = objs[list(order).index(0)]
        tgt = objs[list(order).index(1)]
        block = objs[list(order).index(2)]
        if not cup.graspable or not _crosses(cup.box_center[:2], tgt.box_center[:2], block):
            continue
        for _ in range(int(rng.integers(0, 3))):
            size = [rng.uniform(0.05, 0.2), rng.uniform(0.05, 0.2), rng.uniform(0.02, 0.2)]
            xy = [rng.uniform(0.25, 0.75), rng.uniform(-0.55, 0.55)]
            if free(objs, xy[0], xy[1], size[0], size[1]):
                objs.append(box(len(objs), [xy[0], xy[1], size[2] / 2], size))
        scene = Scene(tuple(objs), opening)
        steps = (IntentStep("pick", cup.index, True, 1.0), IntentStep("pour" if pour else "place", tgt.index, True, 2.0))
        intent = Intent(steps, Metrics(angle_deg=90.0 if pour else None), True)
        return scene, intent


def _crosses(a, b, o) -> bool:
    """Whether the straight line a → b (x, y) passes over the footprint of box ``o``."""
    from ..safety.crosscheck import segment_hits_box

    lo, hi = o.box_min.copy(), o.box_max.copy()
    lo[2], hi[2] = -1.0, 1.0
    return segment_hits_box(np.array([a[0], a[1], 0.0]), np.array([b[0], b[1], 0.0]), lo, hi) is not None


def _pct(k: int, n: int) -> str:
    return f"{100.0 * k / n:.1f}%" if n else "n/a"


def _run_one(planner, fallback, scene, intent, check, attempts):
    from ..errors import PlanRejected
    from ..planning.base import PlanRequest, RobotState, plan_and_check
    from ..planning.llm.reply import intent_problems

    request = PlanRequest(intent, scene, RobotState(tuple(check.home_tcp)))
    t0 = time.perf_counter()
    try:
        outcome = plan_and_check(planner, request, check, attempts, fallback=fallback)
        tried, ok, ran = outcome.attempts, True, outcome.planner
        # Every planner is held to the same bar: the plan must also do what the intent asks.
        if intent_problems(outcome.checked.plan, request, planner.config, check):
            ok = False
    except PlanRejected as exc:
        tried, ok, ran = exc.attempts, False, None
    own = [a for a in tried if a.plan is None or a.plan.planner == planner.name]
    first = own[0] if own else None
    first_ok = bool(first is not None and first.verdict is not None and first.verdict.ok)
    kinds = []
    for a in own:
        if a.verdict is None:
            kinds.append("rejected")
        elif a.verdict.ok:
            kinds.append("ok")
        elif a.verdict.collisions:
            kinds.append("collision")
        else:
            kinds.append("problem")
    reasons = [(a.error or "; ".join(a.verdict.reasons()[:2]) or "ok")[:300] for a in own]
    return {"ok": ok and ran == planner.name, "first_ok": first_ok, "attempts": len(own), "ran": ran,
            "kinds": kinds, "reasons": reasons, "seconds": time.perf_counter() - t0,
            "last_reason": (own[-1].error or "; ".join(own[-1].verdict.reasons()[:2])) if own and not ok else None}


def _summarise(name: str, rows: list[dict], calls: list[float]) -> dict:
    n = len(rows)
    good = [r for r in rows if r["ok"]]
    kinds = [k for r in rows for k in r["kinds"]]
    out = {"scenes": n,
           "first_try_ok": round(sum(r["first_ok"] for r in rows) / n, 4) if n else None,
           "after_feedback_ok": round(len(good) / n, 4) if n else None,
           "mean_attempts": round(statistics.mean(r["attempts"] for r in rows), 3) if n else None,
           "mean_attempts_when_ok": round(statistics.mean(r["attempts"] for r in good), 3) if good else None,
           "attempt_outcomes": {k: kinds.count(k) for k in ("ok", "rejected", "collision", "problem")},
           "fallback_ran": sum(1 for r in rows if r["ran"] not in (None, name))}
    if calls:
        cs = sorted(calls)
        out["call_s"] = {"median": round(statistics.median(cs), 3), "p90": round(cs[int(0.9 * (len(cs) - 1))], 3),
                         "max": round(cs[-1], 3), "calls": len(cs)}
    return out


def run(args) -> dict:
    from ..planning.base import build_planner
    from ..planning.options import planner_from_args
    from ..safety.crosscheck import CrossCheckConfig

    n = max(1, int(args.planner_scenes))
    attempts = max(1, int(args.planner_attempts))
    check = CrossCheckConfig()
    names = ["grammar"] + ([args.planner] if args.planner != "grammar" else [])
    planners = {"grammar": (build_planner("grammar", check=check), None)}
    if args.planner != "grammar":
        planners[args.planner] = planner_from_args(args, check)
    rows: dict[str, list] = {k: [] for k in names}
    log = open(args.planner_log, "a") if args.planner_log else None
    print(f"planner bench: {n} synthetic Γ scenes (seeds {args.planner_seed}..{args.planner_seed + n - 1}), "
          f"{attempts} attempts per plan, planners: {', '.join(names)}", file=sys.stderr, flush=True)
    try:
        for k in range(n):
            seed = args.planner_seed + k
            scene, intent = random_scene(seed)
            line = {"seed": seed, "intent": [(s.action, s.target) for s in intent.steps]}
            for name in names:
                planner, fallback = planners[name]
                ncalls = len(getattr(planner, "calls", []))
                r = _run_one(planner, fallback, scene, intent, check, attempts)
                r["calls_s"] = [round(c.seconds, 3) for c in getattr(planner, "calls", [])[ncalls:]]
                rows[name].append(r)
                line[name] = r
            if log:
                log.write(json.dumps(line) + "\n")
                log.flush()
            if name != "grammar":
                r = rows[name][-1]
                print(f"  [{k + 1:>3}/{n}] seed {seed:<4} {name}: {'ok ' if r['ok'] else 'FAIL'} "
                      f"attempts {r['attempts']} ({', '.join(r['kinds'])}) {r['seconds']:.1f} s", file=sys.stderr,
                      flush=True)
    except KeyboardInterrupt:
        print("planner bench: interrupted; summarising the scenes done", file=sys.stderr)
    finally:
        if log:
            log.close()
    out = {"scenes": "synthetic Γ layouts: cup, plate or bowl, a tall box between them, 0-2 others",
           "attempts_budget": attempts}
    header = f"{'planner':<10} {'scenes':>6} {'1st try ok':>10} {'after fb ok':>11} {'attempts':>8} {'call med s':>10} {'call p90 s':>10}"
    print(header)
    print("-" * len(header))
    for name in names:
        calls = [c for r in rows[name] for c in r.get("calls_s", [])]
        s = _summarise(name, rows[name], calls if name != "grammar" else [r["seconds"] for r in rows[name]])
        out[name] = s
        cs = s.get("call_s", {})
        print(f"{name:<10} {s['scenes']:>6} {_pct(round(s['first_try_ok'] * s['scenes']), s['scenes']):>10} "
              f"{_pct(round(s['after_feedback_ok'] * s['scenes']), s['scenes']):>11} {s['mean_attempts']:>8} "
              f"{cs.get('median', '-'):>10} {cs.get('p90', '-'):>10}")
    return out
