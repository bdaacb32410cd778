"""``nvp-hri bench``: per-stage medians over repeated runs in the simulated cell (wall time, this CPU).

Stages: render (simulator, not part of the chain), segmentation, scene (Γ), target selection per
frame, parse + fusion per utterance, plan + cross-check (with its re-plan loop), the cross-check
alone, the robot's kinematic check of the waypoints, and end to end from the finish word to the
first robot command (plan, cross-check, kinematic check, first motion command).
"""

from __future__ import annotations

import importlib
import json
import statistics
import sys
import time

import numpy as np

from ..errors import NvpHriError
from ..intent import Intent, IntentFuser, IntentStep, Metrics
from ..language.grammar import Utterance
from ..perception.frame import RGBDFrame
from ..perception.scene_builder import build_scene
from ..perception.segmentation import SEGMENTERS, build_segmenter
from ..planning import PlanRequest, build_planner, plan_and_check
from ..posture.pointing import TargetTracker
from ..robots.sim import SimRobot
from ..safety.crosscheck import CrossCheckConfig, cross_check
from ..sim.cell import CellConfig, SimCell
from ..sim.operator import SimulatedOperator

GOALS_MS = {"target_per_frame": 1.0, "plan_and_check": 10.0, "finish_to_first_command": 250.0}


def _median(xs):
    return round(statistics.median(xs), 3) if xs else None


# Bench sections beside their stage. Each module defines ``SECTION`` (its name), optionally
# ``add_arguments(parser)``, and ``run(args) -> dict`` which prints its own table to stdout and
# returns JSON-able figures. Modules import nothing heavy at module level.
SECTION_MODULES: tuple[str, ...] = (
    "nvp_hri.robots.bench",
    "nvp_hri.feedback.bench",
    "nvp_hri.perception.bench",
    "nvp_hri.posture.bench",
    "nvp_hri.speech.bench",
    "nvp_hri.planning.bench",
    "nvp_hri.safety.bench",
)


def _section_modules():
    return [importlib.import_module(m) for m in SECTION_MODULES]


def add_bench_arguments(parser) -> None:
    names = ["core"] + [m.SECTION for m in _section_modules()]
    parser.add_argument("--only", nargs="+", choices=names, default=None, metavar="SECTION",
                        help=f"run only these sections (of: {', '.join(names)})")
    for module in _section_modules():
        if hasattr(module, "add_arguments"):
            module.add_arguments(parser)


def run_bench(args) -> int:
    only = getattr(args, "only", None)
    out: dict = {"cpu_cores": _cores(), "repeat": max(1, args.repeat)}
    if only is None or "core" in only:
        out["core"] = bench_core(args)
    for module in _section_modules():
        if only is None or module.SECTION in only:
            print(f"\n== {module.SECTION} ==", flush=True)
            out[module.SECTION] = module.run(args)
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(out, fh, indent=2)
    return 0


def bench_core(args) -> dict:
    """The chain in the simulated cell: per-stage medians (ms)."""
    repeat = max(1, args.repeat)
    cfg = CellConfig()
    times: dict[str, list[float]] = {k: [] for k in
                                     ("render", "segmentation", "scene", "target_per_frame", "parse_fuse",
                                      "plan_and_check", "cross_check", "robot_reach_check",
                                      "finish_to_first_command")}
    per_backend: dict[str, list[float]] = {}
    print(f"benchmarking {repeat} scenes at {cfg.image_width}x{cfg.image_height} ...", file=sys.stderr)
    check = CrossCheckConfig(home_tcp=cfg.home_tcp)
    planner = build_planner("grammar")
    segmenters = {name: build_segmenter(name) for name in SEGMENTERS if _available(name)}
    for seed in range(repeat):
        with SimCell(cfg, seed) as cell:
            t0 = time.perf_counter()
            rgb, depth, _ = cell.render()
            times["render"].append(time.perf_counter() - t0)
            frame = RGBDFrame(rgb, depth, cfg.intrinsics, cfg.T_base_cam)
            for name, seg in segmenters.items():
                t0 = time.perf_counter()
                masks = seg.segment(frame)
                per_backend.setdefault(name, []).append(time.perf_counter() - t0)
            seg = segmenters["geometric"]
            t0 = time.perf_counter()
            masks = seg.segment(frame)
            times["segmentation"].append(time.perf_counter() - t0)
            t0 = time.perf_counter()
            scene = build_scene(frame, masks, cfg.gripper_max_opening, seg.table_height)
            times["scene"].append(time.perf_counter() - t0)
            if not scene.objects:
                continue
            graspable = [o for o in scene.objects if o.graspable]
            wide = [o for o in scene.objects if not o.graspable]
            if not graspable or not wide:
                continue
            operator = SimulatedOperator(cfg.T_base_cam, np.random.default_rng(seed))
            tracker = TargetTracker(scene)
            goal = graspable[seed % len(graspable)].box_center
            for k in range(30):
                skel = operator.skeleton(k / 30.0, goal, new_gesture=k == 0).to_base(cfg.T_base_cam)
                t0 = time.perf_counter()
                tracker.update(skel)
                times["target_per_frame"].append(time.perf_counter() - t0)
            fuser = IntentFuser(tracker.target_at)
            for i, text in enumerate(["pick this and pour it there", "confirm", "confirm", "ninety degrees", "done"]):
                t0 = time.perf_counter()
                fuser.feed_utterance(Utterance(text, 0.2 + 0.1 * i, 0.25 + 0.1 * i))
                times["parse_fuse"].append(time.perf_counter() - t0)
            # Planning on the paper's two intents (S1: pick; S3: pick and pour into a wide container),
            # with targets from the scene so every repetition plans something.
            robot = SimRobot(cell)
            robot.connect()
            cup, bowl = graspable[seed % len(graspable)].index, wide[seed % len(wide)].index
            for steps in ((("pick", cup),), (("pick", cup), ("pour", bowl))):
                intent = Intent(tuple(IntentStep(a, t, True, 0.0) for a, t in steps), Metrics(angle_deg=90.0), True)
                request = PlanRequest(intent, scene, robot.state())
                t0 = time.perf_counter()
                try:
                    outcome = plan_and_check(planner, request, check)
                except NvpHriError:
                    continue
                times["plan_and_check"].append(time.perf_counter() - t0)
                t0 = time.perf_counter()
                cross_check(outcome.checked.plan, scene, robot.state().tcp, check)
                times["cross_check"].append(time.perf_counter() - t0)
                t0 = time.perf_counter()
                robot.check_reachable(outcome.checked.plan, scene)
                times["robot_reach_check"].append(time.perf_counter() - t0)
            # End to end as the session does it (plan, cross-check, the robot's own check, first
            # motion command), once per scene: execution changes the world.
            t_finish = time.perf_counter()
            try:
                outcome = plan_and_check(planner, request, check,
                                         reachability=lambda p, _v, robot=robot, scene=scene: robot.check_reachable(p, scene))
            except NvpHriError:
                continue
            result = robot.execute(outcome.checked)
            times["finish_to_first_command"].append(result.first_command_wall - t_finish)
    medians = {k: _median([v * 1000 for v in vs]) for k, vs in times.items()}
    out = {"image": [cfg.image_width, cfg.image_height],
           "median_ms": medians, "goals_ms": GOALS_MS,
           "segmenters_median_ms": {k: _median([v * 1000 for v in vs]) for k, vs in per_backend.items()}}
    print(f"\n{'stage':<26} {'median ms':>10} {'goal ms':>8}")
    print("-" * 46)
    for k, v in medians.items():
        goal = GOALS_MS.get(k)
        print(f"{k:<26} {v if v is not None else float('nan'):>10.3f} {goal if goal else '':>8}")
    print("\nsegmentation backends (median ms): " +
          ", ".join(f"{k} {v}" for k, v in out["segmenters_median_ms"].items()))
    return out


def _available(name: str) -> bool:
    try:
        build_segmenter(name)
        return True
    except Exception:
        return False


def _cores() -> int:
    import os
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1
