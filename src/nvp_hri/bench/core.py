"""Bench section ``core``: the chain in the simulated cell (wall time on this machine).

**Through the loop** — ``--repeat`` seeds of S1 (pick), S3 (pick, pour into a bowl) and "add water
and pass" (two commands: pour, then hand over), run by :class:`~nvp_hri.app.demo.DemoSession`, i.e.
the :class:`~nvp_hri.app.loop.InteractionLoop` with everything that runs beside it. *Finish word →
first robot command* is read from the loop's own ``execution`` events (plan, cross-check, the
robot's kinematic check, first motion command): **cold** is the first command of each run, on a
fresh world and robot, as a user's first command is; **warm** the later commands of a run; **first
of the process** the very first command this process made (these runs go first, before the
per-stage part warms anything).

**Stage by stage** — ``--repeat`` random layouts: render (the simulator, not part of the chain),
segmentation (every available segmenter beside the default), Γ, target selection per frame, parse
and fusion per utterance, plan + cross-check (with its re-plan loop), the cross-check alone, and the
robot's kinematic check (analytic IK along the motions the controller makes).

Times are medians with the 10th–90th percentile range (ms); this machine is shared, so compare
ratios within one run rather than figures across runs.
"""

from __future__ import annotations

import sys
import time

SECTION = "core"
GOALS_MS = {"target_per_frame": 1.0, "plan_and_check": 10.0, "finish_to_first_command_cold": 250.0}
LOOP_SCENARIOS = ("S1", "S3", "add_water_and_pass")


def summary(values_ms: list[float]) -> dict:
    """Median, 10th and 90th percentile and count of ``values_ms`` (None where empty)."""
    import numpy as np

    if not values_ms:
        return {"median": None, "p10": None, "p90": None, "n": 0}
    a = np.asarray(values_ms, float)
    return {"median": round(float(np.median(a)), 3), "p10": round(float(np.percentile(a, 10)), 3),
            "p90": round(float(np.percentile(a, 90)), 3), "n": int(a.size)}


class _FirstCommands:
    """An observer of the loop: finish → first command of each execution, and the loop's own stage
    timings, per run (:meth:`next_run` between runs)."""

    def __init__(self):
        self.runs: list[list[float]] = []
        self.in_loop: dict[str, list[float]] = {"segmentation": [], "target_per_frame": [], "parse_fuse": [],
                                                "plan_check_reach": []}

    def next_run(self) -> None:
        self.runs.append([])

    def __call__(self, event) -> None:
        d = event.data
        if event.kind == "execution" and d.get("finish_to_first_command_ms") is not None:
            self.runs[-1].append(float(d["finish_to_first_command_ms"]))
        keys = {"scene": ("segmentation", "segmentation_ms"), "frame": ("target_per_frame", "target_ms"),
                "utterance": ("parse_fuse", "parse_fuse_ms"), "plan": ("plan_check_reach", "plan_ms")}
        if event.kind in keys and d.get(keys[event.kind][1]) is not None:
            self.in_loop[keys[event.kind][0]].append(float(d[keys[event.kind][1]]))


def bench_loop(repeat: int) -> dict:
    """Finish word → first robot command through the interaction loop (see the module docstring)."""
    from ..app.demo import DemoSession
    from ..sim.scenarios import load_scenarios

    scenarios = load_scenarios()
    watch = _FirstCommands()
    session = DemoSession(observers=[watch])
    ok = total = 0
    t0 = time.perf_counter()
    for seed in range(repeat):
        for name in LOOP_SCENARIOS:
            watch.next_run()
            ok += session.run(scenarios[name], seed).success
            total += 1
    firsts = [r[0] for r in watch.runs if r]
    return {"runs": total, "succeeded": ok, "wall_s": round(time.perf_counter() - t0, 1),
            "finish_to_first_command_ms": {
                "cold": summary(firsts), "warm": summary([v for r in watch.runs for v in r[1:]]),
                "first_of_process": firsts[0] if firsts else None},
            "in_loop_ms": {k: summary(v) for k, v in watch.in_loop.items()}}


def bench_stages(repeat: int) -> dict:
    """Each stage alone on ``repeat`` random layouts (see the module docstring)."""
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

    cfg = CellConfig()
    times: dict[str, list[float]] = {k: [] for k in
                                     ("render", "segmentation", "scene", "target_per_frame", "parse_fuse",
                                      "plan_and_check", "cross_check", "robot_reach_check")}
    segmenters = {}
    for name in SEGMENTERS:
        try:
            segmenters[name] = build_segmenter(name)
        except NvpHriError as exc:  # an extra that is not installed, or weights not given
            print(f"  segmenter {name}: not timed ({exc})", file=sys.stderr)
    per_backend: dict[str, list[float]] = {name: [] for name in segmenters}
    check = CrossCheckConfig(home_tcp=cfg.home_tcp)
    planner = build_planner("grammar")

    def timed(key: str, fn, *a, **kw):
        t0 = time.perf_counter()
        value = fn(*a, **kw)
        times[key].append((time.perf_counter() - t0) * 1000.0)
        return value

    for seed in range(repeat):
        with SimCell(cfg, seed) as cell:
            rgb, depth, _ = timed("render", cell.render)
            frame = RGBDFrame(rgb, depth, cfg.intrinsics, cfg.T_base_cam)
            for name, seg in segmenters.items():
                t0 = time.perf_counter()
                seg.segment(frame)
                per_backend[name].append((time.perf_counter() - t0) * 1000.0)
            seg = segmenters["geometric"]
            masks = timed("segmentation", seg.segment, frame)
            scene = timed("scene", build_scene, frame, masks, cfg.gripper_max_opening, seg.table_height)
            graspable = [o for o in scene.objects if o.graspable]
            wide = [o for o in scene.objects if not o.graspable]
            if not graspable or not wide:
                continue
            operator = SimulatedOperator(cfg.T_base_cam, np.random.default_rng(seed))
            tracker = TargetTracker(scene)
            goal = graspable[seed % len(graspable)].box_center
            for k in range(30):
                skel = operator.skeleton(k / 30.0, goal, new_gesture=k == 0).to_base(cfg.T_base_cam)
                timed("target_per_frame", tracker.update, skel)
            fuser = IntentFuser(tracker.target_at)
            for i, text in enumerate(["pick this and pour it there", "confirm", "confirm", "ninety degrees", "done"]):
                timed("parse_fuse", fuser.feed_utterance, Utterance(text, 0.2 + 0.1 * i, 0.25 + 0.1 * i))
            robot = SimRobot(cell)
            robot.connect()
            cup, bowl = graspable[seed % len(graspable)].index, wide[seed % len(wide)].index
            for steps in ((("pick", cup),), (("pick", cup), ("pour", bowl))):
                intent = Intent(tuple(IntentStep(a, t, True, 0.0) for a, t in steps), Metrics(angle_deg=90.0), True)
                try:
                    outcome = timed("plan_and_check", plan_and_check, planner,
                                    PlanRequest(intent, scene, robot.state()), check)
                except NvpHriError:
                    continue
                timed("cross_check", cross_check, outcome.checked.plan, scene, robot.state().tcp, check)
                timed("robot_reach_check", robot.check_reachable, outcome.checked.plan, scene)
            robot.disconnect()
    return {"image": [cfg.image_width, cfg.image_height], "layouts": repeat,
            "stages_ms": {k: summary(v) for k, v in times.items()},
            "segmenters_ms": {k: summary(v) for k, v in per_backend.items()}}


def run(args) -> dict:
    repeat = max(1, args.repeat)
    print(f"core: {repeat} seeds of {', '.join(LOOP_SCENARIOS)} through the interaction loop, then {repeat} "
          f"layouts stage by stage ...", file=sys.stderr, flush=True)
    out = {"loop": bench_loop(repeat), **bench_stages(repeat), "goals_ms": GOALS_MS}
    print(markdown(out))
    return out


def _row(name: str, s: dict, goal=None) -> list:
    rng = f"{s['p10']:.3g}–{s['p90']:.3g}" if s.get("p10") is not None else None
    return [name, s.get("median"), rng, s.get("n"), goal]


def markdown(figures: dict) -> str:
    """The core section as two tables (the loop's finish → first command, and each stage)."""
    from .report import table

    loop, goals = figures["loop"], figures.get("goals_ms", {})
    f = loop["finish_to_first_command_ms"]
    rows = [_row("finish → first command, cold (first of a run)", f["cold"], goals.get("finish_to_first_command_cold")),
            _row("finish → first command, warm (later in a run)", f["warm"])]
    rows += [_row(f"in the loop: {k}", v, goals.get(k)) for k, v in loop["in_loop_ms"].items()]
    first = f.get("first_of_process")
    text = (f"Through the interaction loop: {loop['runs']} runs of {', '.join(LOOP_SCENARIOS)} "
            f"({loop['succeeded']} succeeded, {loop['wall_s']} s); the process's first command: "
            f"{first if first is not None else '–'} ms.\n\n"
            + table(["figure", "median ms", "p10–p90 ms", "n", "goal ms"], rows))
    stage_rows = [_row(k, v, goals.get(k)) for k, v in figures["stages_ms"].items()]
    stage_rows += [_row(f"segmenter {k}", v) for k, v in figures["segmenters_ms"].items()]
    w, h = figures["image"]
    return text + (f"\nStage by stage on {figures['layouts']} layouts at {w}×{h}:\n\n"
                   + table(["stage", "median ms", "p10–p90 ms", "n", "goal ms"], stage_rows))
