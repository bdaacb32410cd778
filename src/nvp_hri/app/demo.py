"""``nvp-hri demo``: the interaction loop (:mod:`nvp_hri.app.loop`) in the simulated cell, scored.

A run is one scenario on one seed: a fresh :class:`~nvp_hri.sim.world.SimWorld` (the seed lays out
the table and draws the operator's aim), the loop on a :class:`~nvp_hri.app.loop.SimClock` with the
world's backends — rendered RGB-D camera, the simulated operator's skeleton and script, the
simulated UR5 — and the real chain in between (segmentation, Γ, pointing, fusion, planning,
cross-check). A :class:`RunScorer` observes the run: which Γ index the operator meant against the
one locked, planning attempts, stage latencies, perception quality; the scenario's success criteria
are judged from the simulator's state (:mod:`nvp_hri.sim.judge`). ``nvp-hri demo`` runs scenarios
over seeds and prints a summary table (JSON records on request).
"""

from __future__ import annotations

import json
import sys
import time
from collections import defaultdict
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from ..errors import InputFileError, NvpHriError
from ..feedback.options import open_feedback
from ..files import check_output_file
from ..perception.scoring import centroid_errors, score_segmentation
from ..perception.segmentation import build_segmenter
from ..planning import build_planner
from ..posture.pointing import TrackerConfig
from ..safety.crosscheck import CrossCheckConfig
from ..sim.cell import CellConfig
from ..sim.judge import judge_run
from ..sim.operator import OperatorConfig
from ..sim.scenarios import Scenario, load_scenarios
from ..sim.script import NoObjectForRole
from ..sim.world import SimWorld, WorldConfig
from .loop import InteractionLoop, LoopConfig, SimClock
from .stages import Stages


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
    #: The operator's keep-out boxes, as the live loop keeps them. Off by default here, as before the
    #: loop was one; with it the 160-run demo succeeds in 159 runs instead of 160 (a hand-over seed
    #: whose fixed pose meets the operator's head box; docs/live-loop.md).
    person_keep_out: bool = False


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


class RunScorer:
    """Observes one scripted run and fills its :class:`RunRecord` (the ground truth it reads is the
    simulated world's, never an input of the chain)."""

    def __init__(self, world: SimWorld, record: RunRecord, camera, planner_config):
        self.world, self.rec, self.camera, self.planner_config = world, record, camera, planner_config
        self.robot_events: list = []

    def _lat(self, key: str, value) -> None:
        if value is not None:
            self.rec.latency_ms.setdefault(key, []).append(value)

    def __call__(self, event) -> None:
        rec, d = self.rec, event.data
        if event.kind == "scene":
            self._lat("segmentation", d.get("segmentation_ms"))
            self._lat("scene", d.get("scene_ms"))
            if not rec.perception:
                self._score_perception(event.objects["scene"], event.objects["masks"])
        elif event.kind == "frame":
            self._lat("target_per_frame", d.get("target_ms"))
        elif event.kind == "utterance":
            self._lat("parse_fuse", d.get("parse_fuse_ms"))
        elif event.kind == "stop":
            rec.stops += 1
        elif event.kind == "intent":
            script = self.world.script
            intent = event.objects["intent_obj"]
            intended = script.intended[-1] if script.intended else {}
            slots = script.slots[-1] if script.slots else []
            for slot, role in zip([s for s in intent.steps if s.needs_target], slots):
                rec.targets.append({"segment": script.segment, "action": slot.action, "chosen": slot.target,
                                    "intended": intended.get(role), "role": role,
                                    "correct": bool(slot.target is not None and slot.target == intended.get(role))})
            rec.interaction_s += float(d.get("listened_s", 0.0))
        elif event.kind == "plan":
            rec.attempts.append(d.get("attempts", []))
            self._lat("plan_check_reach", d.get("plan_ms"))
        elif event.kind == "execution":
            rec.executions.append(d["result"])
            self.robot_events.extend(d["result"].get("events", ()))
            self._lat("finish_to_first_command", d.get("finish_to_first_command_ms"))

    def finish(self, report, error) -> dict:
        """The loop's run is over (the world still open): judge it; the ``run_end`` fields."""
        rec, world = self.rec, self.world
        rec.prompts = list(report.prompts)
        rec.corrections = world.script.corrections
        rec.failure = f"{type(error).__name__}: {error}" if error is not None else report.failure
        if rec.failure is None:
            rec.success, rec.criteria = judge_run(world.scenario, world.cell, world.arm, world.roles,
                                                  self.robot_events, self.planner_config)
            if not rec.success:
                rec.failure = "; ".join(c["why"] for c in rec.criteria if not c["ok"])
        for key, values in list(rec.latency_ms.items()):
            if isinstance(values, list):
                rec.latency_ms[key] = float(np.median(values)) if values else None
        return {"success": rec.success, "failure": rec.failure, "interaction_s": round(rec.interaction_s, 3),
                "target_correct": rec.target_correct, "targets": rec.targets, "corrections": rec.corrections,
                "latency_ms": rec.latency_ms}

    def _score_perception(self, scene, masks) -> None:
        cell = self.world.cell
        gt = self.camera.last_body_ids
        score = score_segmentation(masks, gt, {o.body: o.name for o in cell.objects})
        errors = [e["error"] for e in centroid_errors(scene, cell, gt).values()]
        self.rec.perception = {"objects": len(scene.objects), "mean_iou": score.get("mean_iou"),
                               "missed": score.get("misses"), "spurious": score.get("spurious"),
                               "centroid_error_m": float(np.mean(errors)) if errors else None}


class DemoSession:
    """Runs scenarios, each in a fresh simulated world (see the module docstring).

    ``observers`` get every :class:`~nvp_hri.app.events.Event` of a run (records, operator view,
    3D log, speech); :meth:`command` injects a word as if it were heard (the view's buttons);
    ``out_dir``: a picture per executed command. ``planner``/``fallback``: built planners (e.g. an
    LLM and the grammar planner to take over when its attempts are spent); default:
    ``config.planner`` built by name, no fallback. ``aim_profile``: one operator's
    :class:`~nvp_hri.posture.pointing.AimProfile`, kept and sharpened over every run of this session
    (one participant doing several tasks); None: each run meets a new operator."""

    def __init__(self, config: DemoConfig | None = None, out_dir: str | Path | None = None, observers=(),
                 planner=None, fallback=None, aim_profile=None):
        self.config = config or DemoConfig()
        self.observers = list(observers)
        self.out_dir = Path(out_dir) if out_dir else None
        self.segmenter = build_segmenter(self.config.segmenter)
        self.check = CrossCheckConfig(home_tcp=self.config.cell.home_tcp)
        self.planner = planner if planner is not None else build_planner(self.config.planner, check=self.check)
        self.fallback = fallback
        self.aim_profile = aim_profile
        self._loop: InteractionLoop | None = None

    def command(self, word: str) -> None:
        """Hear ``word`` ("confirm", "cancel", "stop", ...) now; safe from another thread. A stop
        halts the arm at once, mid-motion included."""
        loop = self._loop
        if loop is not None:
            loop.command(word)

    def run(self, scenario: Scenario, seed: int) -> RunRecord:
        """One scripted run of ``scenario`` on ``seed``, scored and judged."""
        from ..feedback.tts import SilentSpeaker
        from ..perception.cameras.sim import SimCamera
        from ..posture.pose import SkeletonSource

        cfg = self.config
        rec = RunRecord(scenario.name, seed)
        try:
            world = SimWorld(scenario, seed, WorldConfig(cfg.cell, cfg.operator, cfg.realtime))
        except NoObjectForRole as exc:  # the run fails; a cell that cannot be laid out at all raises
            rec.failure = f"{type(exc).__name__}: {exc}"
            return rec
        clock = SimClock(cfg.realtime)
        camera = SimCamera(world.cell, clock=clock.now)
        stages = Stages(camera, SkeletonSource(world.script.skeleton), world.script, SilentSpeaker(), self.segmenter,
                        self.planner, world.arm, fallback=self.fallback, self_filter=world.arm.self_filter_boxes,
                        world=world)
        scorer = RunScorer(world, rec, camera, self.planner.config)
        observers = [world.script.observe, scorer]
        images = None
        if self.out_dir is not None:
            from ..feedback.images import InteractionImages

            images = InteractionImages(self.out_dir, cfg.tracker.ray)
            observers.append(images)
        loop_config = LoopConfig(tuple(cfg.cell.home_tcp), cfg.cell.gripper_max_opening, cfg.tracker,
                                 cfg.max_attempts, end_on_failure=True, person_keep_out=cfg.person_keep_out,
                                 language=scenario.language)
        self._loop = loop = InteractionLoop(stages, loop_config, clock, observers=[*observers, *self.observers],
                                            run_info={"scenario": scenario.name, "seed": seed},
                                            outcome=scorer.finish)
        if self.aim_profile is not None:
            loop.aim_profile = self.aim_profile
        try:
            loop.run()
        except NvpHriError:
            pass  # the scorer has the failure
        finally:
            self._loop = None
        if images is not None:
            rec.images = list(images.saved)
        return rec


def run_demo(args) -> int:
    scenarios = load_scenarios(args.scenarios_file, getattr(args, "language", "en"))
    names = args.scenario or list(scenarios)
    unknown = [n for n in names if n not in scenarios]
    if unknown:
        raise InputFileError(f"unknown scenario(s) {unknown}; known: {', '.join(scenarios)}")
    if args.json:  # checked before the runs, so their results are never lost to a bad path
        check_output_file(args.json, "--json")
    config = DemoConfig()
    config = replace(config, operator=replace(config.operator, sigma_deg=args.sigma,
                                              uses_feedback=not args.no_feedback),
                     realtime=getattr(args, "realtime", 0.0))
    if getattr(args, "pointing", "default") == "paper":  # the paper's ray, on an operator who aims the forearm
        from ..posture.pointing import TrackerConfig
        config = replace(config, tracker=TrackerConfig.paper(),
                         operator=replace(config.operator, aim_line="forearm"))
    planner = fallback = None
    if getattr(args, "planner", "grammar") != "grammar":  # an LLM plans; the cross-check still decides
        from ..planning.options import planner_from_args
        from ..safety.crosscheck import CrossCheckConfig
        planner, fallback = planner_from_args(args, CrossCheckConfig(home_tcp=config.cell.home_tcp))
        config = replace(config, planner=args.planner)
    feedback = open_feedback(args)  # records, operator view, 3D log, speech: only what was asked for
    session = DemoSession(config, out_dir=args.out or None, observers=feedback.observers,
                          planner=planner, fallback=fallback)
    feedback.connect(session.command)
    records = []
    total = len(names) * args.seeds
    t_start = time.perf_counter()
    for name in names:
        for seed in range(args.seed, args.seed + args.seeds):
            rec = session.run(scenarios[name], seed)
            records.append(rec)
            mark = "ok " if rec.success else "FAIL"
            print(f"[{len(records):>3}/{total}] {mark} {name:<26} seed {seed:<3} "
                  f"targets {'right' if rec.target_correct else 'WRONG'}"
                  + (f"  — {rec.failure}" if rec.failure else ""), file=sys.stderr, flush=True)
    feedback.close()
    print_summary(records, sys.stderr)
    print(f"{len(records)} runs in {time.perf_counter() - t_start:.1f} s"
          + (f"; images in {args.out}/" if args.out else ""), file=sys.stderr)
    if args.json:
        with open(args.json, "w") as fh:
            json.dump([r.to_dict() for r in records], fh, indent=1)
    return 0 if all(r.success for r in records) else 1


def print_summary(records, stream) -> None:
    by = defaultdict(list)
    for r in records:
        by[r.scenario].append(r)
    header = (f"{'scenario':<26} {'runs':>4} {'success':>8} {'target acc':>10} {'re-aims':>7} {'attempts':>8} "
              f"{'mIoU':>6} {'cent cm':>7} {'talk s':>6} {'fin→cmd ms':>10}")
    print("\n" + header, file=stream)
    print("-" * len(header), file=stream)
    for name, rs in by.items():
        succ = np.mean([r.success for r in rs]) * 100
        slots = [t["correct"] for r in rs for t in r.targets]
        acc = f"{np.mean(slots) * 100:.1f}%" if slots else "n/a"
        att = [len(a) for r in rs for a in r.attempts]
        ious = [r.perception.get("mean_iou") for r in rs if r.perception.get("mean_iou") is not None]
        lat = [r.latency_ms.get("finish_to_first_command") for r in rs if r.latency_ms.get("finish_to_first_command")]
        reaims = np.mean([r.corrections for r in rs])
        cerr = [r.perception.get("centroid_error_m") for r in rs if r.perception.get("centroid_error_m") is not None]
        talk = np.mean([r.interaction_s for r in rs])
        print(f"{name:<26} {len(rs):>4} {succ:>7.1f}% {acc:>10} {reaims:>7.2f} {np.mean(att) if att else 0:>8.2f} "
              f"{np.mean(ious) if ious else 0:>6.3f} {np.mean(cerr) * 100 if cerr else 0:>7.2f} {talk:>6.1f} {np.median(lat) if lat else 0:>10.1f}", file=stream)
    failures = [r for r in records if not r.success]
    if failures:
        print("\nfailures:", file=stream)
        for r in failures:
            print(f"  {r.scenario} seed {r.seed}: {r.failure}", file=stream)
