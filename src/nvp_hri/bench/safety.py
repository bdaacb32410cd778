"""``nvp-hri bench --only safety``: the cross-check, judged by the simulated arm that executes.

Γ is built from the cell's ground truth (every object's PyBullet AABB, cut at the table top as a
depth camera would see it), so perception error does not enter: what is measured is the check
against the world it was given.

* **Random plans, checked then executed.** For plan ``k`` of seed ``S``: the cell of seed
  ``S * 1000 + k // plans_per_cell`` (re-staged to its saved object poses before every plan), a
  random start pose the arm is first brought to with a checked plan from home (over the start at
  0.5 m, then down; a start the check refuses, or the arm cannot reach, is *skipped*), and a random
  plan of 2–13 steps from there: moves with random yaw / tilt (near-180° turns included, tilt
  100 → −100), moves skimming 0–3 cm over an object, grasps of graspable objects with a vertical
  descent (some sloppy: off-vertical, across the wide side, or at an odd yaw), releases (onto the
  table or an object, 0–15 mm above it or up to 6 mm too low, or in mid-air), pours over wide
  objects, home. A pick or place is never cut short by the step budget. Each plan is cross-checked
  from the robot's true state (TCP, orientation, joints, what it holds).
  A plan that passes is sealed and executed; any protective stop (a contact of an arm link or the
  held object with anything) is a **contact among passed plans** — the check let it through; the
  goal is 0. A plan refused for collisions only is executed anyway, *without the robot's admission
  check* (bench-only, see :func:`_execute_refused`), to judge the refusal: no contact over the whole
  plan is a **false alarm**; a contact at a step before the first one the check flagged is a
  **miss inside a refused plan**. For those runs the closest approach to what the check flagged,
  during the flagged steps, sorts the false alarms: a slanted descent onto the grasp target (exempt
  only when vertical, by design), within the clearance, within twice it, or farther (the swept
  boxes' over-approximation).
* **Cost per plan**: a 13-step plan of the grammar planner (pick, place on the plate, pick, home),
  in a ground-truth Γ, from home: the whole check's median and p90 (ms) over rounds of repeats, the
  split from ``verdict.timings`` (swept boxes, kinematics, arm links), *cold* (a fresh ArmModel: its
  build plus the first check, which loads the obstacles), *warm* on the same Γ, warm with a new Γ
  every call (the arm model reloads its obstacle bodies, as for every new command), and the box
  pass alone. Goal ≤ 20 ms median (warm).
* **Scaling**: the same plan with 10 / 100 / 1000 extra low boxes (0.5–3 cm tall, 15 cm from the
  TCP path), median ms with and without the whole-arm part.

Every figure is wall time on this CPU; the ranges printed are min–max of the per-round medians.
Reproduce one random plan with ``python -m nvp_hri.bench.safety SEED K [PLANS_PER_CELL]`` (prints
the plan, the verdict and what the arm did).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import statistics
import sys
import time

import numpy as np

SECTION = "safety"
GOAL_MS = 20.0
MAX_STEPS = 13
HOME_TCP = (0.22, 0.0, 0.48)  # CellConfig().home_tcp


#: One line for ``--help``: what the section does and how long it takes.
HELP = ("safety section: the cross-check judged by the simulated arm — random plans checked then executed "
        "(contacts among passed plans, false alarms), cost per 13-step plan, scaling with obstacles; "
        "about 1.5 min on 2 cores with the defaults (N=200), +~0.2 s per extra plan")


def add_arguments(parser) -> None:
    g = parser.add_argument_group("safety section", HELP)
    g.add_argument("--safety-plans", type=int, default=200, metavar="N",
                   help="random plans checked then executed in the simulated cell (default 200)")
    g.add_argument("--safety-seed", type=int, default=0, help="seed of the random plans and their cells")
    g.add_argument("--safety-plans-per-cell", type=int, default=10,
                   help="plans per simulated cell (re-staged between plans; default 10)")
    g.add_argument("--safety-repeat", type=int, default=20,
                   help="checks per round for the cost figures (scaling: half as many; default 20)")
    g.add_argument("--safety-rounds", type=int, default=3,
                   help="rounds of --safety-repeat checks; the ranges printed are over rounds (default 3)")
    g.add_argument("--safety-obstacles", type=int, nargs="*", default=[10, 100, 1000], metavar="N",
                   help="obstacle counts for the scaling figures (default 10 100 1000)")
    g.add_argument("--safety-log", default=None,
                   help="append one JSON line per random plan to this file (plan, verdict, what the arm did)")


# -- the world -------------------------------------------------------------------------------------
def ground_truth_scene(cell):
    """Γ from the cell's ground truth: each object's AABB (base frame), index = its place in cell.objects."""
    from ..scene import Scene, SceneObject, fits_gripper

    opening = cell.config.gripper_max_opening
    objs = []
    for i, o in enumerate(cell.objects):
        lo, hi = cell.aabb(o.body)
        lo, hi = np.asarray(lo, float), np.asarray(hi, float)
        # Nothing below the table top, as a depth camera sees it: some meshes' AABBs (the teddy's
        # convex pieces, the collision margin) reach up to 15 mm into the table, and a held box
        # reaching below the table counts as a table collision on every lift.
        lo[2] = max(lo[2], 0.0)
        c, size = (lo + hi) / 2, hi - lo
        objs.append(SceneObject(i, c, size, fits_gripper(size, opening), c))
    return Scene(tuple(objs), opening, 0.0)


class _Stage:
    """A cell with its objects' poses saved, and the robot put back at home, empty, for each plan."""

    def __init__(self, seed: int):
        from ..robots.sim import SimRobot
        from ..sim.cell import CellConfig, SimCell

        self.cell = SimCell(CellConfig(), seed)
        self.seed = seed
        p = self.cell.p
        self.poses = {o.body: p.getBasePositionAndOrientation(o.body) for o in self.cell.objects}
        self.robot = SimRobot(self.cell)
        self.robot.connect()
        self.scene = ground_truth_scene(self.cell)

    def restore(self) -> None:
        p, robot = self.cell.p, self.robot
        for body, (pos, orn) in self.poses.items():
            p.resetBasePositionAndOrientation(body, pos, orn)
            p.resetBaseVelocity(body, [0, 0, 0], [0, 0, 0])
        robot.reset()  # home, empty, fingers open

    def close(self) -> None:
        self.cell.close()


def _contact(result) -> dict | None:
    return next((e for e in result.events if e.get("type") == "contact"), None)


# -- random start and plan ---------------------------------------------------------------------------
def random_start(rng) -> tuple[tuple[float, float, float], float, float]:
    xyz = (float(rng.uniform(0.25, 0.7)), float(rng.uniform(-0.4, 0.4)), float(rng.uniform(0.15, 0.5)))
    yaw = float(rng.uniform(-180, 180))
    tilt = float(rng.uniform(-60, 60)) if rng.random() < 0.3 else 0.0
    return xyz, yaw, tilt


def start_plan(xyz, yaw, tilt):
    """From home: over the start at 0.5 m turning the tool, then straight down to it."""
    from ..actions import Move, Plan

    x, y, z = xyz
    steps = (Move((x, y, max(z, 0.5)), yaw, tilt),) + ((Move((x, y, z), yaw, tilt),) if z < 0.5 - 1e-6 else ())
    return Plan(steps, 0.5)


def random_plan(rng, scene, start_xyz, start_yaw: float, start_tilt: float, gripper_opening: float):
    """A random plan of 2..13 steps from the given start (see the module docstring)."""
    from ..actions import Grasp, Home, Move, Plan, Pour, Release
    from ..planning.grammar import grasp_yaw

    n_steps = int(rng.integers(2, MAX_STEPS + 1))
    steps: list = []
    pos = np.asarray(start_xyz, float)
    yaw, tilt = float(start_yaw), float(start_tilt)
    held: int | None = None
    hang = 0.0  # how far the held box reaches below the TCP (m)
    boxes = {o.index: (o.box_min.copy(), o.box_max.copy()) for o in scene.objects}
    graspable = [o.index for o in scene.objects if o.graspable]
    wide = [o.index for o in scene.objects if not o.graspable]

    def move(xyz, y=None, t=None):
        nonlocal pos, yaw, tilt
        pos = np.asarray(xyz, float)
        yaw = yaw if y is None else float(y)
        tilt = tilt if t is None else float(t)
        speed = float(rng.choice([0.1, 0.25])) if rng.random() < 0.1 else None
        steps.append(Move(tuple(round(float(v), 4) for v in pos), round(yaw, 2), round(tilt, 2), speed))

    def random_orientation():
        r = rng.random()
        if r < 0.35:
            return yaw, tilt
        if r < 0.6:
            return float(rng.uniform(-180, 180)), 0.0
        if r < 0.75:  # a near-180° turn of the tool: tilt 100 -> -100, or yaw by ~180
            if abs(tilt) > 60:
                return yaw, -tilt
            if rng.random() < 0.5:
                return yaw, float(rng.choice([-1, 1]) * rng.uniform(90, 110))
            return yaw + float(rng.choice([-1, 1]) * rng.uniform(165, 190)), tilt
        return float(rng.uniform(-180, 180)), float(rng.uniform(-110, 110))

    # Composite actions (a pick is 4 steps, a place 4, a pour 2) are never cut: a descent without its
    # grasp is refused by design (the target is exempt only when the grasp follows), which says
    # nothing about the check. When one does not fit in the steps left, a single step comes instead.
    while len(steps) < n_steps:
        left = n_steps - len(steps)
        r = rng.random()
        if held is None and graspable and r < 0.35 and left >= 4:  # pick
            i = int(rng.choice(graspable))
            o = scene.get(i)
            lo, hi = boxes[i]
            c, size = (lo + hi) / 2, hi - lo
            gyaw, axis = grasp_yaw(o, False, gripper_opening)
            u = rng.random()
            if u < 0.1:
                gyaw, axis = gyaw + 90.0, 1 - axis  # across the wide side: a width problem, mostly
            elif u < 0.2:
                gyaw += float(rng.uniform(-45, 45))  # an odd yaw: the fingers close across a diagonal
            width = min(float(size[axis]) + 0.01, gripper_opening)
            gz = max(float(hi[2]) - min(0.03, 0.5 * float(size[2])), 0.034)
            above = float(hi[2]) + float(rng.uniform(0.05, 0.15))
            move([c[0], c[1], max(above, pos[2]) if rng.random() < 0.5 else above], gyaw, 0.0)
            off = rng.normal(0, 0.01, 2) if rng.random() < 0.1 else np.zeros(2)  # a sloppy, slanted descent
            move([c[0] + off[0], c[1] + off[1], gz])
            steps.append(Grasp(i, round(width, 4)))
            held, hang = i, gz - float(lo[2])
            move([pos[0], pos[1], gz + float(rng.uniform(0.1, 0.25))])
        elif held is not None and r < 0.3 and (left >= 4 or rng.random() < 0.25):  # release
            if left < 4 or rng.random() < 0.25:
                steps.append(Release())  # wherever it is: mid-air, mostly
            else:
                if wide and rng.random() < 0.3:  # onto an object
                    j = int(rng.choice(wide))
                    slo, shi = boxes[j]
                    xy, floor = (slo[:2] + shi[:2]) / 2, float(shi[2])
                else:  # onto the table
                    xy, floor = np.array([rng.uniform(0.3, 0.7), rng.uniform(-0.4, 0.4)]), 0.0
                # Released 0-15 mm above the support, sometimes up to 6 mm too low (a planner's or
                # the table height's error): pressing into the support is a contact.
                z = floor + hang + (float(rng.uniform(0.0, 0.015)) if rng.random() < 0.8
                                    else float(rng.uniform(-0.006, 0.0)))
                move([xy[0], xy[1], z + float(rng.uniform(0.08, 0.2))], None, 0.0)
                move([xy[0], xy[1], z])
                steps.append(Release())
                rel = (pos - np.array([0, 0, hang]))
                half = (boxes[held][1] - boxes[held][0]) / 2
                boxes[held] = (np.array([rel[0] - half[0], rel[1] - half[1], floor]),
                               np.array([rel[0] + half[0], rel[1] + half[1], floor + 2 * half[2]]))
                move([pos[0], pos[1], z + float(rng.uniform(0.1, 0.2))])
            held = None
        elif held is not None and wide and r < 0.5 and left >= 2:  # pour
            j = int(rng.choice(wide))
            slo, shi = boxes[j]
            xy = (slo[:2] + shi[:2]) / 2 + rng.normal(0, 0.03, 2)
            move([xy[0], xy[1], float(shi[2]) + hang + float(rng.uniform(0.05, 0.15))], None, 0.0)
            sign = -1.0 if xy[1] > 0 else 1.0
            steps.append(Pour(j, round(float(sign * rng.uniform(60, 120)), 1)))
        elif r < 0.58:  # skim: just over an object (the fingertips or the held box 0-3 cm above it)
            o = scene.get(int(rng.choice([o.index for o in scene.objects])))
            lo, hi = boxes[o.index]
            xy = (lo[:2] + hi[:2]) / 2 + rng.uniform(-0.5, 0.5, 2) * (hi[:2] - lo[:2])
            reach = max(0.025, hang) if held is not None else 0.025  # tool_z_range[1]: the fingertips
            y = yaw if rng.random() < 0.7 else float(rng.uniform(-180, 180))
            z = float(hi[2]) + reach + float(rng.uniform(0.0, 0.03))
            if left >= 2 and rng.random() < 0.7:  # from straight above, mostly: else straight from here
                move([xy[0], xy[1], max(pos[2], z + float(rng.uniform(0.1, 0.2)))], y, 0.0)
            move([xy[0], xy[1], z], y, 0.0)
        elif r < 0.9:  # move
            y, t = random_orientation()
            move([rng.uniform(0.25, 0.7), rng.uniform(-0.4, 0.4), rng.uniform(0.12, 0.5)], y, t)
        else:
            steps.append(Home())
            pos, tilt = np.asarray(HOME_TCP, float), 0.0
    return Plan(tuple(steps), 0.3)


# -- one random plan ---------------------------------------------------------------------------------
def _flagged_clearance_probe(robot, verdict) -> dict:
    """Record, after every control sub-step of a step the check flagged, the smallest distance
    (m, up to 5 cm) between the arm (base link aside) or what it holds and the obstacle flagged at
    that step (bench-only instrumentation, through the sim's ``substep_probe``). Returns
    {(step, Γ index or -1 for the table): distance}, filled in as the plan runs."""
    from ..safety.crosscheck import TABLE

    cell, p = robot.cell, robot.p
    base = cell.link_index["base_link"]
    flagged: dict[int, set[int]] = {}
    for c in verdict.collisions:
        flagged.setdefault(c.step, set()).add(c.obstacle)
    record: dict[tuple[int, int], float] = {(s, o): 0.05 for s, obs in flagged.items() for o in obs}

    def probe(i):
        movers = [cell.robot] + ([robot.held_body] if robot.held_body is not None else [])
        for index in flagged.get(i, ()):
            other = cell.table if index == TABLE else cell.objects[index].body
            if other in movers:
                continue
            for body in movers:
                for cp in p.getClosestPoints(body, other, 0.05):
                    if body == cell.robot and cp[3] == base:
                        continue
                    record[(i, index)] = min(record[(i, index)], float(cp[8]))

    robot.substep_probe = probe
    return record


def _execute_refused(robot, plan, verdict, scene):
    """BENCH ONLY: run a plan the cross-check refused for collisions, to see whether it would really
    touch. The verdict is rewritten as passing only to build a CheckedPlan, and the simulated robot's
    admission (``execute``: seal, start state, envelope) is bypassed with ``SimRobot.run_unadmitted``.
    Nothing outside this bench may do this; in the system a refused plan never reaches a robot."""
    from ..safety.crosscheck import approve

    forced = approve(plan, dataclasses.replace(verdict, ok=True, collisions=()), scene)
    record = _flagged_clearance_probe(robot, verdict)
    try:
        result = robot.run_unadmitted(forced)
    finally:
        robot.substep_probe = None
    return result, record


def run_one(stage: _Stage, seed: int, k: int, check) -> dict:
    """Plan ``k`` of seed ``seed`` in ``stage`` (restored first): a JSON-able record of what happened."""
    from ..errors import NvpHriError
    from ..safety.crosscheck import approve, cross_check

    stage.restore()
    robot, scene = stage.robot, stage.scene
    rng = np.random.default_rng([seed, k])
    xyz, yaw, tilt = random_start(rng)
    rec: dict = {"seed": seed, "k": k, "cell_seed": stage.seed, "start": [round(v, 4) for v in (*xyz, yaw, tilt)]}

    def check_now(plan):
        st = robot.state()
        return cross_check(plan, scene, st.tcp, check, st.yaw_deg, start_tilt_deg=st.tilt_deg, start_quat=st.quat,
                           held=st.held, start_joints=st.joints)

    # Bring the arm to the random start with a checked plan from home.
    setup = start_plan(xyz, yaw, tilt)
    v0 = check_now(setup)
    if not v0.ok:
        rec["outcome"] = "skipped"
        rec["why"] = v0.reasons()[:2]
        return rec
    try:
        r0 = robot.execute(approve(setup, v0, scene))
    except NvpHriError as exc:
        rec.update(outcome="skipped", why=[f"setup refused by the robot: {exc}"], setup_refused_by_robot=True)
        return rec
    if not r0.ok:
        rec.update(outcome="skipped", why=[r0.failure], setup_failed=True)
        if _contact(r0):
            rec["setup_contact"] = _contact(r0)
        return rec
    plan = random_plan(rng, scene, xyz, yaw, tilt, scene.gripper_max_opening)
    rec["plan"] = plan.to_dict()["steps"]
    t0 = time.perf_counter()
    verdict = check_now(plan)
    rec["check_ms"] = round((time.perf_counter() - t0) * 1000, 3)
    rec["verdict"] = verdict.to_dict()
    if verdict.ok:
        rec["outcome"] = "passed"
        try:
            result = robot.execute(approve(plan, verdict, scene))
        except NvpHriError as exc:  # the robot's own admission refused it (envelope, reachability)
            rec["robot_refused"] = str(exc)
            return rec
        rec["executed_ok"] = result.ok
        if not result.ok:
            rec["failure"] = result.failure
        c = _contact(result)
        if c:
            rec["contact"] = c
        return rec
    if verdict.unreachable:
        rec["outcome"] = "refused_unreachable"
    elif verdict.problems:
        rec["outcome"] = "refused_problem"
    else:
        rec["outcome"] = "refused_collision"
        result, clearance = _execute_refused(robot, plan, verdict, scene)
        rec["executed_ok"] = result.ok
        rec["flagged_clearance_m"] = [[s, o, round(d, 4)] for (s, o), d in sorted(clearance.items())]
        if result.ok and not _contact(result):
            rec["false_alarm_kind"] = _false_alarm_kind(plan, verdict, clearance, check.clearance)
        if not result.ok:
            rec["failure"] = result.failure
        c = _contact(result)
        first_flagged = min(col.step for col in verdict.collisions)
        if c:
            rec["contact"] = c
            rec["contact_before_flagged"] = c["step"] < first_flagged
        rec["judged"] = ("true" if c else "false_alarm" if result.ok else "inconclusive")
    return rec


def _false_alarm_kind(plan, verdict, clearance: dict, margin: float) -> str:
    """Why a collision refusal may have come without a contact: "grasp_descent" (every flagged pair
    is a slanted descent onto the object grasped next: exempt only when vertical, by design),
    "within_clearance" (the arm came within the check's clearance of what it flagged),
    "within_2x_clearance", or "coarse" (it kept farther away: the swept boxes' over-approximation)."""
    from ..actions import Grasp

    steps = plan.steps

    def by_design(s: int, o: int) -> bool:
        nxt = steps[s + 1] if s + 1 < len(steps) else None
        return isinstance(nxt, Grasp) and nxt.target == o

    rest = [d for (s, o), d in clearance.items() if not by_design(s, o)]
    if not rest:
        return "grasp_descent"
    d = min(rest)
    return "within_clearance" if d < margin else "within_2x_clearance" if d < 2 * margin else "coarse"


def random_plans(n: int, seed: int, per_cell: int, log: str | None = None) -> tuple[dict, list[dict]]:
    from ..safety.crosscheck import CrossCheckConfig
    from ..sim.cell import CellConfig

    check = CrossCheckConfig(home_tcp=CellConfig().home_tcp)
    per_cell = max(1, per_cell)
    records: list[dict] = []
    stage: _Stage | None = None
    t_start = time.perf_counter()
    fh = open(log, "a") if log else None
    try:
        for k in range(n):
            cell_seed = seed * 1000 + k // per_cell
            if stage is None or stage.seed != cell_seed:
                if stage is not None:
                    stage.close()
                stage = _Stage(cell_seed)
            rec = run_one(stage, seed, k, check)
            records.append(rec)
            if fh:
                fh.write(json.dumps(rec) + "\n")
                fh.flush()
            if (k + 1) % 50 == 0:
                print(f"  {k + 1}/{n} plans, {time.perf_counter() - t_start:.0f} s", file=sys.stderr, flush=True)
    finally:
        if stage is not None:
            stage.close()
        if fh:
            fh.close()
    return _summarise(records, time.perf_counter() - t_start), records


def _summarise(records: list[dict], wall: float) -> dict:
    def count(pred):
        return sum(1 for r in records if pred(r))

    passed = [r for r in records if r["outcome"] == "passed"]
    coll = [r for r in records if r["outcome"] == "refused_collision"]
    false_alarms = [r for r in coll if r.get("judged") == "false_alarm"]
    checked = len(records) - count(lambda r: r["outcome"] == "skipped")
    kinds = ("grasp_descent", "within_clearance", "within_2x_clearance", "coarse")
    fa_kinds = {k: sum(1 for r in false_alarms if r.get("false_alarm_kind") == k) for k in kinds}
    fa_coarse_who = {"gripper_or_held_box": 0, "arm_link": 0}
    for r in false_alarms:
        if r.get("false_alarm_kind") == "coarse":
            links = [c.get("link") for c in r["verdict"]["collisions"]]
            fa_coarse_who["arm_link" if all(links) else "gripper_or_held_box"] += 1
    contacts = [{"seed": r["seed"], "k": r["k"], "contact": r["contact"]} for r in passed if r.get("contact")]
    misses = [{"seed": r["seed"], "k": r["k"], "contact": r["contact"]} for r in coll if r.get("contact_before_flagged")]
    out = {
        "plans": len(records),
        "skipped": count(lambda r: r["outcome"] == "skipped"),
        "setup_contacts": count(lambda r: "setup_contact" in r),
        "checked": checked,
        "passed": len(passed),
        "refused_collision": len(coll),
        "refused_problem": count(lambda r: r["outcome"] == "refused_problem"),
        "refused_unreachable": count(lambda r: r["outcome"] == "refused_unreachable"),
        "contacts_among_passed": len(contacts),
        "passed_robot_refused": count(lambda r: "robot_refused" in r),
        "passed_failed_other": count(lambda r: r["outcome"] == "passed" and r.get("executed_ok") is False
                                     and not r.get("contact")),
        "collision_refusals_confirmed": count(lambda r: r.get("judged") == "true"),
        "false_alarms": len(false_alarms),
        "inconclusive": count(lambda r: r.get("judged") == "inconclusive"),
        "false_alarm_rate": round(len(false_alarms) / len(coll), 4) if coll else None,
        "false_alarms_per_100_plans": round(100 * len(false_alarms) / checked, 2) if checked else None,
        "false_alarm_kinds": fa_kinds,
        "false_alarm_coarse_by": fa_coarse_who,
        "misses_inside_refused": len(misses),
        "contacts": contacts,
        "misses": misses,
        "check_ms_median": _med([r["check_ms"] for r in records if "check_ms" in r]),
        "wall_s": round(wall, 1),
    }
    out["failures_among_passed"] = [{"seed": r["seed"], "k": r["k"], "failure": r.get("failure") or r.get("robot_refused")}
                                    for r in passed if r.get("robot_refused") or r.get("executed_ok") is False]
    return out


# -- cost and scaling --------------------------------------------------------------------------------
def _med(xs) -> float | None:
    return round(statistics.median(xs), 3) if xs else None


def _p90(xs) -> float | None:
    return round(float(np.percentile(xs, 90)), 3) if xs else None


def pick_place_plan(seed: int = 1, tries: int = 30):
    """A 13-step plan of the grammar planner (pick A, place it on a wide object, pick C, home) that
    passes in the ground-truth Γ of a cell, searching cells from ``seed``. Returns (plan, scene, cell seed)."""
    from ..actions import RobotState
    from ..errors import NvpHriError
    from ..intent import Intent, IntentStep, Metrics
    from ..planning import PlanRequest, build_planner, plan_and_check
    from ..safety.crosscheck import CrossCheckConfig
    from ..sim.cell import CellConfig, SimCell

    cfg = CellConfig()
    check = CrossCheckConfig(home_tcp=cfg.home_tcp)
    planner = build_planner("grammar", check=check)
    for s in range(seed, seed + tries):
        with SimCell(cfg, s) as cell:
            scene = ground_truth_scene(cell)
            plate = [i for i, o in enumerate(cell.objects) if o.kind == "plate"]
            small = [o.index for o in scene.objects if o.graspable]
            if len(small) < 2 or not plate:
                continue
            intent = Intent((IntentStep("pick", small[0], True, 0.0), IntentStep("place", plate[0], True, 0.0),
                             IntentStep("pick", small[1], True, 0.0), IntentStep("home", None, False, 0.0)),
                            Metrics(), True)
            state = RobotState(tuple(cfg.home_tcp), 0.0, None)
            try:
                out = plan_and_check(planner, PlanRequest(intent, scene, state), check)
            except NvpHriError:
                continue
            if len(out.checked.plan.steps) == 13:
                return out.checked.plan, scene, s
    raise RuntimeError(f"no cell from seed {seed} gave a passing 13-step pick-place-pick-home plan")


def _jitter(scene, rng, amount: float = 1e-4):
    """The same Γ with every box moved by a fraction of a millimetre: a new scene to the arm model."""
    from ..scene import Scene, SceneObject

    objs = []
    for o in scene.objects:
        c = o.box_center + np.append(rng.uniform(-amount, amount, 2), 0.0)
        objs.append(SceneObject(o.index, c, o.size, o.graspable, c))
    return Scene(tuple(objs), scene.gripper_max_opening, scene.table_height)


def _time_checks(plan, scene_for, cfg, arm, q_home, repeat: int, rounds: int) -> dict:
    """Rounds of ``repeat`` checks: total ms median / p90, range of round medians, the split."""
    from ..safety.crosscheck import cross_check

    totals, rmeds = [], []
    split: dict[str, list[float]] = {"boxes_s": [], "kinematics_s": [], "arm_s": []}
    ok = None
    collisions = 0
    for r in range(rounds):
        this = []
        for k in range(repeat):
            scene = scene_for(r * repeat + k)
            t0 = time.perf_counter()
            v = cross_check(plan, scene, None, cfg, 0.0, start_joints=q_home, arm=arm)
            this.append((time.perf_counter() - t0) * 1000)
            for key in split:
                split[key].append(v.timings.get(key, 0.0) * 1000)
            ok, collisions = v.ok, len(v.collisions)
        totals += this
        rmeds.append(statistics.median(this))
    return {"median_ms": _med(totals), "p90_ms": _p90(totals),
            "range_ms": [round(min(rmeds), 3), round(max(rmeds), 3)],
            "split_median_ms": {k.removesuffix("_s"): _med(v) for k, v in split.items()},
            "n": len(totals), "ok": ok, "collisions": collisions}


def cost(repeat: int, rounds: int) -> dict:
    from ..safety.arm import ArmModel
    from ..safety.crosscheck import CrossCheckConfig, cross_check
    from ..sim.cell import CellConfig

    plan, scene, cell_seed = pick_place_plan()
    cfg = CrossCheckConfig(home_tcp=CellConfig().home_tcp)
    t0 = time.perf_counter()
    arm = ArmModel(scene.gripper_max_opening)
    t_build = time.perf_counter() - t0
    q_home = arm.home_joints(cfg.home_tcp)
    try:
        t0 = time.perf_counter()
        v = cross_check(plan, scene, None, cfg, 0.0, start_joints=q_home, arm=arm)
        t_first = time.perf_counter() - t0
        rng = np.random.default_rng(0)
        jittered = [_jitter(scene, rng) for _ in range(repeat * rounds)]
        out = {"plan_steps": len(plan.steps), "cell_seed": cell_seed, "motions": sum(1 for m in v.motions
                                                                                   if hasattr(m, "start")),
               "objects": len(scene.objects), "verdict_ok": v.ok,
               "cold": {"arm_model_build_ms": round(t_build * 1000, 1), "first_check_ms": round(t_first * 1000, 1),
                        "total_ms": round((t_build + t_first) * 1000, 1)},
               "warm_same_scene": _time_checks(plan, lambda i: scene, cfg, arm, q_home, repeat, rounds),
               "warm_new_scene": _time_checks(plan, lambda i: jittered[i], cfg, arm, q_home, repeat, rounds),
               "boxes_only": _time_checks(plan, lambda i: scene, dataclasses.replace(cfg, whole_arm=False), arm,
                                          q_home, repeat, rounds),
               "goal_ms": GOAL_MS}
        out["scaling"] = {}
        return out, (plan, scene, cfg, arm, q_home)
    except BaseException:
        arm.close()
        raise


def obstacle_scene(scene, plan, cfg, n: int, seed: int = 0):
    """``scene`` plus ``n`` low boxes (0.5–3 cm tall) on the table, kept 15 cm (xy) from every TCP
    segment of the plan and 25 cm from the robot's base, not overlapping anything."""
    from ..safety.crosscheck import cross_check
    from ..scene import Scene, SceneObject

    rng = np.random.default_rng([seed, n])
    v = cross_check(plan, scene, None, dataclasses.replace(cfg, whole_arm=False))
    segs = [(np.asarray(s.start[:2]), np.asarray(s.end[:2])) for s in v.segments]
    taken = [(o.box_min[:2], o.box_max[:2]) for o in scene.objects]
    objs = list(scene.objects)
    idx = max(o.index for o in objs) + 1
    tries = 0
    while len(objs) < len(scene.objects) + n and tries < 200 * n:
        tries += 1
        size = np.array([rng.uniform(0.01, 0.04), rng.uniform(0.01, 0.04), rng.uniform(0.005, 0.03)])
        xy = np.array([rng.uniform(-0.6, 0.95), rng.uniform(-0.8, 0.8)])
        if np.linalg.norm(xy) < 0.25:
            continue
        if any(_dist_point_segment(xy, a, b) < 0.15 for a, b in segs):
            continue
        lo, hi = xy - size[:2] / 2, xy + size[:2] / 2
        if any(np.all(lo < thi + 0.002) and np.all(hi > tlo - 0.002) for tlo, thi in taken):
            continue
        taken.append((lo, hi))
        c = np.array([xy[0], xy[1], size[2] / 2])
        objs.append(SceneObject(idx, c, size, False, c))
        idx += 1
    return Scene(tuple(objs), scene.gripper_max_opening, scene.table_height)


def _dist_point_segment(p, a, b) -> float:
    d = b - a
    L = float(d @ d)
    t = 0.0 if L < 1e-12 else float(np.clip((p - a) @ d / L, 0.0, 1.0))
    return float(np.linalg.norm(p - (a + t * d)))


def scaling(ctx, counts, repeat: int, rounds: int) -> dict:
    from ..safety.crosscheck import cross_check

    plan, scene, cfg, arm, q_home = ctx
    out = {}
    for n in counts:
        big = obstacle_scene(scene, plan, cfg, n)
        t0 = time.perf_counter()
        cross_check(plan, big, None, cfg, 0.0, start_joints=q_home, arm=arm)
        first = (time.perf_counter() - t0) * 1000
        row = {"obstacles": len(big.objects) - len(scene.objects), "first_call_ms": round(first, 1)}
        for name, c in (("whole_arm", cfg), ("boxes_only", dataclasses.replace(cfg, whole_arm=False))):
            row[name] = _time_checks(plan, lambda i, big=big: big, c, arm, q_home, repeat, rounds)
        out[str(n)] = row
    return out


# -- the section -------------------------------------------------------------------------------------
def run(args) -> dict:
    n = max(0, getattr(args, "safety_plans", 200))
    seed = getattr(args, "safety_seed", 0)
    per_cell = getattr(args, "safety_plans_per_cell", 10)
    repeat = max(1, getattr(args, "safety_repeat", 20))
    rounds = max(1, getattr(args, "safety_rounds", 3))
    counts = getattr(args, "safety_obstacles", [10, 100, 1000]) or []
    print(f"safety: cost of a 13-step plan ({rounds} x {repeat} checks), scaling {counts}, "
          f"then {n} random plans checked and executed ...", file=sys.stderr, flush=True)
    out: dict = {}
    c, ctx = cost(repeat, rounds)
    try:
        c["scaling"] = scaling(ctx, counts, max(1, repeat // 2), rounds)
    finally:
        ctx[3].close()
    out["cost"] = c
    summary, _ = random_plans(n, seed, per_cell, getattr(args, "safety_log", None))
    out["random_plans"] = summary
    _print(out)
    return out


def _fmt(t: dict) -> str:
    return f"{t['median_ms']:>8.2f} {t['p90_ms']:>8.2f}   {t['range_ms'][0]:.2f}–{t['range_ms'][1]:.2f}"


def _print(out: dict) -> None:
    c = out["cost"]
    print(f"\ncross-check of a {c['plan_steps']}-step plan ({c['motions']} motions, {c['objects']} objects, "
          f"cell {c['cell_seed']}, verdict ok={c['verdict_ok']})")
    print(f"{'':<26} {'median':>8} {'p90':>8}   range of round medians (ms)")
    print("-" * 76)
    for key, label in (("warm_same_scene", "warm, same Γ"), ("warm_new_scene", "warm, new Γ each call"),
                       ("boxes_only", "swept boxes only")):
        t = c[key]
        s = t["split_median_ms"]
        print(f"{label:<26} {_fmt(t)}   [boxes {s['boxes']:.2f}, kin {s['kinematics']:.2f}, arm {s['arm']:.2f}]")
    cold = c["cold"]
    print(f"{'cold (ArmModel + 1st)':<26} {cold['total_ms']:>8.1f}             "
          f"(build {cold['arm_model_build_ms']:.1f} + first check {cold['first_check_ms']:.1f})")
    print(f"goal: median ≤ {GOAL_MS:.0f} ms warm")
    if c.get("scaling"):
        print(f"\n{'obstacles':>10} {'whole arm (ms)':>16} {'range':>14} {'boxes only (ms)':>16} {'range':>14}"
              f" {'1st call':>9} {'hits':>5}")
        print("-" * 92)
        for row in c["scaling"].values():
            w, b = row["whole_arm"], row["boxes_only"]
            print(f"{row['obstacles']:>10} {w['median_ms']:>16.2f} {w['range_ms'][0]:>6.2f}–{w['range_ms'][1]:<7.2f}"
                  f" {b['median_ms']:>16.2f} {b['range_ms'][0]:>6.2f}–{b['range_ms'][1]:<7.2f}"
                  f" {row['first_call_ms']:>9.1f} {w['collisions']:>5}")
    r = out["random_plans"]
    print(f"\nrandom plans (checked, then executed in the simulated cell; {r['wall_s']} s)")
    print("-" * 60)
    rows = [("plans generated", r["plans"]), ("skipped (start not reached)", r["skipped"]),
            ("checked", r["checked"]), ("passed", r["passed"]),
            ("  contacts among passed (goal 0)", r["contacts_among_passed"]),
            ("  robot refused / failed otherwise", f"{r['passed_robot_refused']} / {r['passed_failed_other']}"),
            ("refused: collision", r["refused_collision"]),
            ("  confirmed by a contact", r["collision_refusals_confirmed"]),
            ("  false alarms (no contact)", r["false_alarms"]),
            ("  inconclusive (failed otherwise)", r["inconclusive"]),
            ("  contact before the flagged step", r["misses_inside_refused"]),
            ("refused: problem", r["refused_problem"]), ("refused: unreachable", r["refused_unreachable"]),
            ("false-alarm rate", r["false_alarm_rate"]), ("false alarms per 100 plans", r["false_alarms_per_100_plans"]),
            ("setup moves with a contact (goal 0)", r["setup_contacts"]),
            ("check median ms", r["check_ms_median"])]
    for label, v in rows:
        print(f"{label:<40} {v if v is not None else '-':>10}")
    fa = r["false_alarm_kinds"]
    print(f"false alarms by closest approach to what was flagged: slanted grasp descent {fa['grasp_descent']}, "
          f"within the clearance {fa['within_clearance']}, within 2x {fa['within_2x_clearance']}, "
          f"farther {fa['coarse']} (gripper/held box {r['false_alarm_coarse_by']['gripper_or_held_box']}, "
          f"arm link {r['false_alarm_coarse_by']['arm_link']})")
    for c in r["contacts"] + r["misses"]:
        print(f"  CONTACT seed {c['seed']} plan {c['k']}: {c['contact']}")


def replay(seed: int, k: int, per_cell: int = 10) -> dict:
    """Plan ``k`` of seed ``seed`` again, alone (the cell is re-staged before every plan, so the
    result does not depend on the plans before it)."""
    from ..safety.crosscheck import CrossCheckConfig
    from ..sim.cell import CellConfig

    stage = _Stage(seed * 1000 + k // max(1, per_cell))
    try:
        return run_one(stage, seed, k, CrossCheckConfig(home_tcp=CellConfig().home_tcp))
    finally:
        stage.close()


if __name__ == "__main__":  # python -m nvp_hri.bench.safety SEED K [PLANS_PER_CELL]
    a = argparse.ArgumentParser(description="replay one random plan of the safety bench")
    a.add_argument("seed", type=int)
    a.add_argument("k", type=int)
    a.add_argument("per_cell", type=int, nargs="?", default=10)
    ns = a.parse_args()
    print(json.dumps(replay(ns.seed, ns.k, ns.per_cell), indent=2))
