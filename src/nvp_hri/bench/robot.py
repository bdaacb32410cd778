"""``nvp-hri bench --only robot``: the execution stage in the simulated cell.

* **stop → standstill** per phase of a plan (approach, grasp, transport, pour, release, home): the
  simulated UR5 runs a pick–pour–place–home plan on its worker thread at real-time pace; once the
  phase is reached (earlier phases are run faster), ``stop()`` comes from the main thread after a
  random delay, and the time until the arm stands still is taken (the executor sees the stop at its
  next 5 mm / 2° sub-step, then brakes along the checked line at 10 m/s², like ``stopL``). Goal ≤ 200 ms.
* **envelope check** of that plan: the geometric part alone, and with the robot's IK of every waypoint.
* **execution step**: wall time of one control sub-step (IK + limits + contact query), unpaced.
"""

from __future__ import annotations

import statistics
import sys
import time
from dataclasses import replace

import numpy as np

SECTION = "robot"
PHASES = ("approach", "grasp", "transport", "pour", "release", "home")
GOAL_STOP_MS = 200.0


def add_arguments(parser) -> None:
    parser.add_argument("--robot-repeat", type=int, default=3,
                        help="robot section: stops measured per phase (each in a fresh cell)")


def every_phase_plan(cell, robot):
    """Pick a cup, pour into a bowl, place on the plate, go home: a sealed plan with every phase
    (None when this layout gives no collision-free one)."""
    from ..intent import Intent, IntentStep, Metrics
    from ..perception.frame import RGBDFrame
    from ..perception.scene_builder import build_scene
    from ..perception.segmentation import build_segmenter
    from ..planning import Home, PlanRequest, build_planner, plan_and_check
    from ..safety.crosscheck import CrossCheckConfig, approve, cross_check

    cfg = cell.config
    rgb, depth, _ = cell.render()
    frame = RGBDFrame(rgb, depth, cfg.intrinsics, cfg.T_base_cam)
    seg = build_segmenter("geometric")
    scene = build_scene(frame, seg.segment(frame, exclude_boxes=robot.self_filter_boxes()),
                        cfg.gripper_max_opening, seg.table_height)

    def index(kind):
        o = next(o for o in cell.objects if o.kind == kind)
        lo, hi = cell.aabb(o.body)
        return min(scene.objects, key=lambda s: np.linalg.norm(s.box_center[:2] - (lo + hi)[:2] / 2)).index

    intent = Intent(tuple(IntentStep(a, index(k), True, 0.0) for a, k in
                          (("pick", "cup"), ("pour", "bowl"), ("place", "plate"))), Metrics(angle_deg=90.0), True)
    check = CrossCheckConfig(home_tcp=cfg.home_tcp)
    out = plan_and_check(build_planner("grammar", check=check), PlanRequest(intent, scene, robot.state()), check,
                         reachability=lambda p, _verdict: robot.check_reachable(p, scene))
    plan = replace(out.checked.plan, steps=out.checked.plan.steps + (Home(),))
    verdict = cross_check(plan, scene, robot.state().tcp, check)
    if not verdict.ok:
        return None
    return approve(plan, verdict, scene, robot.state().tcp)


def _stop_once(seed: int, phase: str, rng) -> float | None:
    from ..robots.sim import SimRobot
    from ..sim.cell import CellConfig, SimCell

    with SimCell(CellConfig(), seed) as cell:
        robot = SimRobot(cell, realtime=20.0)
        robot.connect()
        checked = every_phase_plan(cell, robot)
        if checked is None:
            return None
        run = robot.start(checked)
        while robot.phase != phase and not run.done:
            time.sleep(0.0005)
        if run.done:
            return None
        robot.realtime = 1.0
        time.sleep(float(rng.uniform(0.0, 0.15)))
        robot.stop()
        result = run.wait(10.0)
        if result is None or not result.stopped:
            return None
        return (result.standstill_wall - result.stop_requested_wall) * 1000.0


def run(args) -> dict:
    from ..robots.sim import SimRobot
    from ..sim.cell import CellConfig, SimCell

    repeat = max(1, getattr(args, "robot_repeat", 3))
    rng = np.random.default_rng(0)
    stops: dict[str, list[float]] = {p: [] for p in PHASES}
    print(f"robot: {repeat} stops per phase at real-time pace ...", file=sys.stderr)
    for phase in PHASES:
        for k in range(repeat):
            ms = _stop_once(1 + k % 3, phase, rng)
            if ms is not None:
                stops[phase].append(ms)
    envelope_ms, envelope_reach_ms, step_ms = [], [], []
    with SimCell(CellConfig(), 1) as cell:
        robot = SimRobot(cell)
        robot.connect()
        checked = every_phase_plan(cell, robot)
        here = robot.state().tcp
        for _ in range(max(3, repeat)):
            t0 = time.perf_counter()
            robot.envelope.check(checked.plan, here, here, robot.home_tcp)
            envelope_ms.append((time.perf_counter() - t0) * 1000)
            t0 = time.perf_counter()
            robot.envelope.check(checked.plan, here, here, robot.home_tcp, reach=robot.check_reachable)
            envelope_reach_ms.append((time.perf_counter() - t0) * 1000)
        n0 = robot.control_steps
        t0 = time.perf_counter()
        result = robot.execute(checked)
        wall = time.perf_counter() - t0
        steps = robot.control_steps - n0
        if steps:
            step_ms.append(wall / steps * 1000)
    med = {p: round(statistics.median(v), 2) if v else None for p, v in stops.items()}
    worst = {p: round(max(v), 2) if v else None for p, v in stops.items()}
    out = {"stop_to_standstill_ms": {"median": med, "max": worst, "n": {p: len(v) for p, v in stops.items()},
                                     "goal": GOAL_STOP_MS},
           "envelope_check_ms": round(statistics.median(envelope_ms), 3),
           "envelope_check_with_ik_ms": round(statistics.median(envelope_reach_ms), 3),
           "execution_step_ms": round(step_ms[0], 3) if step_ms else None,
           "execution": {"ok": result.ok, "control_steps": steps, "wall_s": round(wall, 3),
                         "robot_time_s": round(result.duration_s, 3)}}
    print(f"\n{'stop -> standstill (ms)':<26} {'median':>8} {'max':>8} {'n':>3}   goal {GOAL_STOP_MS:.0f}")
    print("-" * 56)
    for p in PHASES:
        m, w = med[p], worst[p]
        print(f"{p:<26} {m if m is not None else float('nan'):>8.1f} {w if w is not None else float('nan'):>8.1f} "
              f"{len(stops[p]):>3}")
    print(f"\nenvelope check (geometry)      {out['envelope_check_ms']:.3f} ms")
    print(f"envelope check (+ IK, limits)  {out['envelope_check_with_ik_ms']:.3f} ms")
    print(f"execution step (IK + contacts) {out['execution_step_ms']} ms "
          f"({steps} steps, {wall:.2f} s wall for {result.duration_s:.1f} s of robot time)")
    return out
