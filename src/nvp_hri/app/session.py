"""One interaction run in the simulated cell, through the real chain:

rendered RGB-D frame → zero-shot segmentation → Γ (base frame) → per-frame pointing target →
target locked at the approval word → intent fusion → plan → swept-volume cross-check (re-plan on
failure) → execution on the simulated UR5 → success judged from the simulator's state.

The simulator's ground truth (object identities, masks) is read only to choose what the operator
intends and to score the run; no stage of the chain sees it.
"""

from __future__ import annotations

import queue
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from ..errors import NvpHriError, PlanRejected
from ..intent import IntentFuser
from ..language.grammar import Utterance, parse_utterance
from ..perception.frame import RGBDFrame
from ..perception.scene_builder import build_scene
from ..perception.scoring import centroid_errors, score_segmentation
from ..perception.segmentation import build_segmenter
from ..planning import PlanRequest, build_planner, plan_and_check
from ..posture.pointing import TargetTracker, TrackerConfig
from ..robots.sim import SimRobot
from ..safety.crosscheck import CrossCheckConfig
from ..scene import Scene
from ..sim.cell import CellConfig, SimCell
from ..sim.operator import OperatorConfig, SimulatedOperator
from .carried import Carried, after_plan
from .events import EventBus, sequence_state
from .scenarios import Cue, Scenario

CAMERA_FPS = 30.0


@dataclass(frozen=True)
class DemoConfig:
    cell: CellConfig = field(default_factory=CellConfig)
    operator: OperatorConfig = field(default_factory=OperatorConfig)
    tracker: TrackerConfig = field(default_factory=TrackerConfig)  # TrackerConfig.paper(): the paper's ray
    segmenter: str = "geometric"
    planner: str = "grammar"
    max_attempts: int = 4
    #: Pace the operator and the arm to the wall clock (1 = real time, 0 = as fast as the CPU goes),
    #: so a person can follow a run in the operator view and press its buttons in time.
    realtime: float = 0.0


@dataclass
class RunRecord:
    scenario: str
    seed: int
    success: bool = False
    failure: str | None = None
    targets: list = field(default_factory=list)  # per locked slot: chosen vs intended Γ index
    attempts: list = field(default_factory=list)  # per intent: [{"ok", "collisions", "problems"}...]
    executions: list = field(default_factory=list)
    criteria: list = field(default_factory=list)
    prompts: list = field(default_factory=list)
    latency_ms: dict = field(default_factory=dict)
    perception: dict = field(default_factory=dict)
    images: list = field(default_factory=list)
    corrections: int = 0  # times the operator re-aimed after seeing the wrong object highlighted
    stops: int = 0  # stop words heard
    interaction_s: float = 0.0  # seconds of command sequences (pointing and speaking), without robot motion

    @property
    def target_correct(self) -> bool:
        return all(t["correct"] for t in self.targets)

    def to_dict(self) -> dict:
        return {"scenario": self.scenario, "seed": self.seed, "success": self.success, "failure": self.failure,
                "targets": self.targets, "target_correct": self.target_correct, "plan_attempts": self.attempts,
                "executions": self.executions, "criteria": self.criteria, "prompts": self.prompts,
                "latency_ms": self.latency_ms, "perception": self.perception, "images": self.images,
                "corrections": self.corrections, "stops": self.stops, "interaction_s": round(self.interaction_s, 3)}


def _ms(seconds: float) -> float:
    return round(seconds * 1000.0, 3)


class DemoSession:
    """Runs scenarios in a fresh simulated cell per run (the seed fixes layout, noise and operator).

    ``observers`` get every :class:`~nvp_hri.app.events.Event` of a run (records, operator view,
    3D log, speech); :meth:`command` injects a word as if it were heard (the view's buttons).
    """

    def __init__(self, config: DemoConfig | None = None, out_dir: str | Path | None = None, observers=(),
                 planner=None, fallback=None):
        """``planner``/``fallback``: built planners (e.g. an LLM and the grammar planner to take over
        when its attempts are spent); default: ``config.planner`` built by name, no fallback."""
        self.config = config or DemoConfig()
        self.events = EventBus(observers)
        self._inbox: queue.SimpleQueue = queue.SimpleQueue()
        self._robot: SimRobot | None = None
        self._clock = 0.0
        self.out_dir = Path(out_dir) if out_dir else None
        self.segmenter = build_segmenter(self.config.segmenter)
        self.check = CrossCheckConfig(home_tcp=self.config.cell.home_tcp)
        self.planner = planner if planner is not None else build_planner(self.config.planner, check=self.check)
        self.fallback = fallback

    def command(self, word: str) -> None:
        """Hear ``word`` ("confirm", "cancel", "stop", ...) now; safe from another thread. A stop
        halts the arm at once, mid-motion included."""
        if word == "stop" and self._robot is not None:
            self._robot.stop()
        self._inbox.put(word)

    # -- helpers ----------------------------------------------------------------------------------
    @staticmethod
    def _roles(scenario: Scenario, cell: SimCell, rng: np.random.Generator) -> dict:
        chosen: dict = {}
        opening = cell.config.gripper_max_opening
        _, _, gt = cell.render()
        ids, counts = np.unique(gt, return_counts=True)
        visible = {int(i) for i, n in zip(ids, counts) if n >= 250}  # the operator points at what the camera sees
        objects = [o for o in cell.objects if o.body in visible]
        for role, kind in scenario.roles.items():
            if kind == "unknown":
                pool = [o for o in objects if o.kind == "unknown"
                        and min((cell.aabb(o.body)[1] - cell.aabb(o.body)[0])[:2]) <= opening - 0.005]
            else:
                kind_ = "cup" if kind == "other cup" else kind
                pool = [o for o in objects if o.kind == kind_]
            pool = [o for o in pool if o not in chosen.values()]
            if not pool:
                raise NvpHriError(f"seed {cell.seed}: no {kind} on the table for role {role}")
            chosen[role] = pool[int(rng.integers(len(pool)))]
        return chosen

    def _perceive(self, cell: SimCell, robot: SimRobot, carried: Carried | None, rec: RunRecord,
                  t: float) -> tuple[Scene, RGBDFrame, list]:
        rgb, depth, gt = cell.render()
        frame = RGBDFrame(rgb, depth, cell.config.intrinsics, cell.config.T_base_cam, t)
        # Robot self-filter: the arm's own links, and whatever it holds, are not part of the scene.
        exclude = robot.self_filter_boxes()
        if carried is not None:
            exclude.append(carried.exclude_box())
        t0 = time.perf_counter()
        masks = self.segmenter.segment(frame, exclude_boxes=exclude)
        t1 = time.perf_counter()
        scene = build_scene(frame, masks, cell.config.gripper_max_opening, self.segmenter.table_height)
        t2 = time.perf_counter()
        if carried is not None:
            scene, _ = carried.into(scene)
        self.events.emit("scene", t, {"frame": frame, "scene": scene}, gamma=[o.to_dict() for o in scene.objects])
        rec.latency_ms.setdefault("segmentation", []).append(_ms(t1 - t0))
        rec.latency_ms.setdefault("scene", []).append(_ms(t2 - t1))
        if not rec.perception:
            score = score_segmentation(masks, gt, {o.body: o.name for o in cell.objects})
            errors = [e["error"] for e in centroid_errors(scene, cell, gt).values()]
            rec.perception = {"objects": len(scene.objects), "mean_iou": score.get("mean_iou"),
                              "missed": score.get("misses"), "spurious": score.get("spurious"),
                              "centroid_error_m": float(np.mean(errors)) if errors else None}
        return scene, frame, masks

    @staticmethod
    def _intended_index(scene: Scene, cell: SimCell, obj) -> int | None:
        """The Γ index whose box centre is nearest the intended object's true centre (scoring only)."""
        lo, hi = cell.aabb(obj.body)
        c = (lo + hi) / 2
        best = min(scene.objects, key=lambda o: np.linalg.norm(o.box_center[:2] - c[:2]), default=None)
        if best is None or np.linalg.norm(best.box_center[:2] - c[:2]) > 0.06:
            return None
        return best.index

    # -- one run ----------------------------------------------------------------------------------
    def run(self, scenario: Scenario, seed: int) -> RunRecord:
        rec = RunRecord(scenario.name, seed)
        cfg = self.config
        with SimCell(cfg.cell, seed) as cell:
            rng = np.random.default_rng([seed, sum(map(ord, scenario.name))])
            operator = SimulatedOperator(cfg.cell.T_base_cam, rng, cfg.operator)
            robot = SimRobot(cell, realtime=cfg.realtime)
            robot.connect()
            self._robot = robot
            while not self._inbox.empty():  # words pressed between runs do not carry over
                self._inbox.get_nowait()
            self.events.emit("run_start", 0.0, scenario=scenario.name, seed=seed)
            try:
                roles = self._roles(scenario, cell, rng)
                self._run_segments(scenario, cell, robot, operator, roles, rec)
            except NvpHriError as exc:
                rec.failure = rec.failure or f"{type(exc).__name__}: {exc}"
            finally:
                self._robot = None
                robot.disconnect()
            if rec.failure is None:
                self._judge(scenario, cell, robot, roles, rec)
        for key, values in list(rec.latency_ms.items()):
            if isinstance(values, list):
                rec.latency_ms[key] = float(np.median(values)) if values else None
        self.events.emit("run_end", self._clock, success=rec.success, failure=rec.failure,
                         interaction_s=round(rec.interaction_s, 3), target_correct=rec.target_correct,
                         targets=rec.targets, corrections=rec.corrections, latency_ms=rec.latency_ms)
        return rec

    def _run_segments(self, scenario, cell, robot, operator, roles, rec: RunRecord) -> None:
        carried: Carried | None = None  # what the gripper holds, where it is now (base frame)
        clock = self._clock = 0.0
        self._events: list = []
        for seg_i, cues in enumerate(scenario.segments):
            scene, frame, masks = self._perceive(cell, robot, carried, rec, clock)
            carried_index = scene.objects[-1].index if carried is not None else None
            intended = {role: self._intended_index(scene, cell, o) for role, o in roles.items()}
            for role, o in roles.items():
                if carried_index is not None and o.body == robot.held_body:
                    intended[role] = carried_index
            intent, slots, skeleton, t_finish, duration = self._listen_and_watch(
                cues, scene, cell, operator, robot, roles, rec, clock, carried_index, intended)
            if intent is None:
                raise NvpHriError(f"segment {seg_i}: the command sequence never completed")
            bound = [s for s in intent.steps if s.needs_target]
            for slot, role in zip(bound, slots):
                rec.targets.append({"segment": seg_i, "action": slot.action, "chosen": slot.target,
                                    "intended": intended.get(role), "role": role,
                                    "correct": bool(slot.target is not None and slot.target == intended.get(role))})
            state = robot.state()
            if carried_index is not None:
                state = replace(state, held=carried_index)
            t0 = time.perf_counter()
            try:
                outcome = plan_and_check(self.planner, PlanRequest(intent, scene, state), self.check,
                                         self.config.max_attempts,
                                         lambda plan, scene=scene: robot.check_reachable(plan, scene),
                                         fallback=self.fallback)
            except PlanRejected as exc:
                rec.attempts.append([_attempt_summary(a) for a in exc.attempts])
                self.events.emit("plan", clock + duration, attempts=rec.attempts[-1], ok=False, plan=None)
                raise
            rec.attempts.append([_attempt_summary(a) for a in outcome.attempts])
            self.events.emit("plan", clock + duration, {"verdict": outcome.checked.verdict, "scene": scene},
                             attempts=rec.attempts[-1], ok=True, plan=outcome.checked.plan.to_dict())
            self.events.emit("execution_start", clock + duration, steps=len(outcome.checked.plan.steps))
            rec.latency_ms.setdefault("plan_check_reach", []).append(_ms(time.perf_counter() - t0))
            result = robot.execute(outcome.checked)
            rec.latency_ms.setdefault("finish_to_first_command", []).append(
                _ms(result.first_command_wall - t_finish))
            rec.executions.append(result.to_dict())
            self.events.emit("execution", clock + duration + result.duration_s, result=rec.executions[-1])
            self._save_image(frame, scene, skeleton, intent, outcome.checked.verdict, seg_i, rec)
            self._events.extend(result.events)
            rec.interaction_s += duration
            clock += duration + result.duration_s
            self._clock = clock
            if not result.ok:
                raise NvpHriError(f"segment {seg_i}: execution failed: {result.failure}")
            # The arm knows what it holds and where: the next perception excludes it and uses this.
            carried = after_plan(carried, outcome.checked.plan, scene, state, self.check.home_tcp,
                                 robot.held_body is not None, robot.pose())

    def _listen_and_watch(self, cues, scene, cell, operator, robot, roles, rec, clock, carried_index, intended):
        """Play one command sequence at camera rate: the operator's skeleton every frame (target per
        frame), each utterance fed to the fuser when it ends. An operator who watches the feedback
        re-aims when the highlighted object is not the one meant, which delays the rest of the
        sequence. Returns (intent or None, the role pointed at for each approval, the last pointing
        skeleton, wall time of the finish word, the sequence's duration in seconds)."""
        ocfg = operator.cfg
        cues = list(cues)  # a "which one?" question adds a repeated approval
        tracker = TargetTracker(scene, self.config.tracker)
        fuser = IntentFuser(None, holding=carried_index is not None)

        def taken() -> frozenset:
            return fuser.in_hand(carried_index)

        fuser.target_at = lambda when, action: tracker.target_at(when, action, taken())

        def awaited_action() -> str | None:
            steps = fuser.current().steps
            return next((s.action for s in steps if s.needs_target and s.approved_at is None), None)

        delay = 0.0  # added to every cue still to come, by the operator's corrections
        fired: set[int] = set()
        point_log: list[tuple[float, str | None]] = []
        point_role, point_since, prev_point = None, 0.0, None
        next_check, corrections, approved = 0.0, 0, False
        questions = 0  # "which one?" questions answered by pointing again
        slots, last_skel, target_times = [], None, []
        duration = max(c.at + (c.dur if c.say else 0.0) for c in cues) + 0.2
        frame_i = 0
        shown_before = None
        wall0 = time.perf_counter()

        def hear(utt: Utterance, said: float, source: str):
            """Feed one utterance said at ``said`` (s from the sequence start). Returns the intent if it
            finished, and the candidates when the system asked "which one?" instead of locking a target."""
            nonlocal approved
            approved_before = [s.approved_at for s in fuser.current().steps]
            t0 = time.perf_counter()
            updates = fuser.feed_utterance(utt)
            rec.latency_ms.setdefault("parse_fuse", []).append(_ms(time.perf_counter() - t0))
            rec.prompts.extend(e.prompt for e in updates if e.prompt)
            self.events.emit("utterance", utt.t_end, text=utt.text, t_start=utt.t_start, t_end=utt.t_end,
                             source=source, state=updates[-1].state if updates else None,
                             prompt=next((e.prompt for e in reversed(updates) if e.prompt), None))
            if any(e.stop for e in updates):
                robot.stop()  # always heard, wins over everything; a new finished command resumes
                rec.stops += 1
                self.events.emit("stop", utt.t_end)
            asked = next((e.ambiguous for e in updates if e.ambiguous), None)
            if asked:
                self.events.emit("ambiguous", utt.t_end, candidates=list(asked))
                return None, asked  # nothing was locked: the operator is asked to point again
            if any(e.kind == "approval" for e in parse_utterance(utt)):
                # An approval heard now may have been said while pointing at the previous object.
                approved = approved or not point_log or point_log[-1][0] <= said
                slots.append(next((r for pt, r in reversed(point_log) if pt <= said), None))
            for k, s in enumerate(fuser.current().steps):
                if s.approved_at is not None and (k >= len(approved_before) or approved_before[k] is None):
                    self.events.emit("approval", utt.t_end, action=s.action, target=s.target)
            return next((e.intent for e in updates if e.intent is not None), None), None

        def finished(done):
            robot.resume()
            rec.latency_ms.setdefault("target_per_frame", []).extend(_ms(x) for x in target_times)
            self.events.emit("intent", clock + t, {"intent_obj": done}, intent=done.to_dict())
            return done, slots, last_skel, time.perf_counter(), duration + delay

        while frame_i / CAMERA_FPS <= duration + delay:
            t = frame_i / CAMERA_FPS
            frame_i += 1
            if self.config.realtime > 0:
                time.sleep(max(0.0, wall0 + t / self.config.realtime - time.perf_counter()))
            for k, c in enumerate(cues):
                if c.point is not None and k not in fired and c.at + delay <= t:
                    fired.add(k)
                    prev_point = self._role_point(cell, roles, point_role)
                    point_role = None if c.point == "none" else c.point
                    point_since, corrections, approved = t, 0, False
                    next_check = t + ocfg.reach_time_s + ocfg.reaction_s
                    operator.elbow_raise, operator.aim_offset = 0.0, np.zeros(3)
                    point_log.append((t, point_role))
            aim = self._role_point(cell, roles, point_role)
            new_gesture = t == point_since
            if aim is not None and prev_point is not None and t - point_since < ocfg.reach_time_s:
                aim = prev_point + (t - point_since) / ocfg.reach_time_s * (aim - prev_point)
            if ocfg.uses_feedback and aim is not None and not approved and t >= next_check:
                # The operator keeps an eye on the highlight until the approval word is out.
                action = awaited_action()
                shown = tracker.target_at(clock + t, action, taken()) if action else None
                next_check = t + 1.0 / CAMERA_FPS
                if action and shown != intended.get(point_role) and corrections < ocfg.max_corrections:
                    corrections += 1
                    rec.corrections += 1
                    delay += ocfg.reaim_s
                    operator.elbow_raise = min(1.0, 0.4 * corrections)  # point again, arm higher,
                    if shown is not None and shown in scene:  # and a little away from the wrong one
                        operator.correct_away_from(self._role_point(cell, roles, point_role),
                                                   scene.get(shown).box_center)
                    point_since, prev_point, new_gesture = t, None, True
                    next_check = t + ocfg.reach_time_s + ocfg.reaction_s
            skel = operator.skeleton(clock + t, aim, new_gesture=new_gesture)
            skel_base = skel.to_base(cell.config.T_base_cam) if aim is not None or self.events else None
            if aim is not None:
                t0 = time.perf_counter()
                tracker.update(skel_base)
                target_times.append(time.perf_counter() - t0)
                last_skel = skel
            if self.events:
                action = awaited_action()
                shown = tracker.target_at(clock + t, action, taken()) if action and aim is not None else None
                if shown is not None and not isinstance(shown, (int, np.integer)):
                    shown = None  # two candidates too close to call: nothing is highlighted
                if shown != shown_before:
                    self.events.emit("target", clock + t, target=shown, previous=shown_before, action=action)
                    shown_before = shown
                self.events.emit("frame", clock + t, {"skeleton": skel_base, "ray": tracker.last_ray}, target=shown, action=action,
                                 state=sequence_state(fuser.current(), shown))
            while not self._inbox.empty():  # a word from the operator view's buttons
                word = self._inbox.get_nowait()
                done, _ = hear(Utterance(word, clock + t, clock + t + 0.3), t, "button")
                if done is not None:
                    return finished(done)
            for k, c in enumerate(cues):
                if not c.say or k in fired or c.at + delay + c.dur > t:
                    continue
                fired.add(k)
                utt = Utterance(c.say, clock + c.at + delay, clock + c.at + delay + c.dur)
                done, asked = hear(utt, c.at + delay, "speech")
                if asked and questions < ocfg.max_corrections:
                    # Asked "which one?": point again, away from the other candidate, and confirm again.
                    questions += 1
                    rec.corrections += 1
                    said = c.at + delay  # point again at what the approval was about, then go on
                    meant_role = next((r for pt, r in reversed(point_log) if pt <= said), point_role)
                    fired -= {j for j, cj in enumerate(cues) if cj.point is not None and cj.at + delay >= said}
                    point_role = meant_role
                    point_log.append((t, point_role))
                    other = next((k for k in asked if k != intended.get(point_role) and k in scene), None)
                    if other is not None:
                        operator.correct_away_from(self._role_point(cell, roles, point_role),
                                                   scene.get(other).box_center)
                    operator.elbow_raise = min(1.0, 0.4 * questions)
                    point_since, prev_point = frame_i / CAMERA_FPS, None  # a new gesture from the next frame
                    again = ocfg.reach_time_s + ocfg.reaction_s
                    delay += again + c.dur
                    cues.append(Cue(t + again - delay, c.say, c.dur))
                    next_check = t + again
                    continue
                if done is not None:
                    return finished(done)
        rec.prompts.extend(fuser.current().missing)
        return None, slots, last_skel, None, duration + delay

    @staticmethod
    def _role_point(cell, roles, role):
        if role is None:
            return None
        lo, hi = cell.aabb(roles[role].body)
        return (lo + hi) / 2

    # -- judging -------------------------------------------------------------------------------
    def _judge(self, scenario, cell, robot, roles, rec: RunRecord) -> None:
        ok_all = True
        for crit in scenario.success:
            (kind, arg), = crit.items()
            ok, why = judge(kind, arg, cell, robot, roles, self._events, self.planner.config)
            rec.criteria.append({"criterion": {kind: arg}, "ok": bool(ok), "why": why})
            ok_all = ok_all and bool(ok)
        contacts = [e for e in self._events if e["type"] == "contact"]
        if contacts:
            ok_all = False
            rec.criteria.append({"criterion": "no contact", "ok": False, "why": str(contacts[0])})
        rec.success = ok_all
        if not ok_all:
            rec.failure = "; ".join(c["why"] for c in rec.criteria if not c["ok"])

    def _save_image(self, frame, scene, skeleton, intent, verdict, seg_i, rec) -> None:
        if self.out_dir is None:
            return
        from ..feedback.draw import draw_interaction
        self.out_dir.mkdir(parents=True, exist_ok=True)
        path = self.out_dir / f"{rec.scenario}_seed{rec.seed}_seg{seg_i}.png"
        from ..errors import PerceptionError

        ray = None
        if skeleton is not None:
            try:  # the ray the tracker makes (its arm, its eye), not one drawn anew
                ray = TargetTracker(scene, self.config.tracker).ray_of(skeleton.to_base(frame.T_base_cam)
                                                                       if skeleton.frame == "camera" else skeleton)
            except PerceptionError:
                ray = None
        draw_interaction(frame, scene, skeleton, intent, verdict, ray=ray, ray_kind=self.config.tracker.ray).save(path)
        rec.images.append(str(path))


def _attempt_summary(a) -> dict:
    d = {"ok": bool(a.verdict and a.verdict.ok), "seconds": round(a.seconds, 6)}
    if a.verdict is not None:
        d["collisions"] = [c.to_dict() for c in a.verdict.collisions]
        d["problems"] = list(a.verdict.problems)
    if a.error:
        d["error"] = a.error
    return d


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
