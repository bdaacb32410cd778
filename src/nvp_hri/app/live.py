"""``nvp-hri run --config cell.toml``: the live loop on whatever backends the cell file names.

One small interface per stage, so a backend plugs in by its registry name:

* camera — ``open()``, ``close()``, ``read() -> RGBDFrame`` (``nvp_hri.perception.cameras.CAMERAS``);
* pose — ``estimate(frame) -> list[Skeleton]`` (``nvp_hri.posture.pose.POSE_ESTIMATORS``);
* speech — ``poll(now) -> list[Utterance]`` of utterances finished by ``now``
  (``nvp_hri.speech.RECOGNIZERS``; a recogniser with another shape gets an adapter here);
* speaker — ``say(text)`` (``nvp_hri.feedback.tts.SPEAKERS``);
* segmenter, planner, robot — their registries.

A backend class is built with ``from_cell(cell_file)`` when it has one, else with the keyword
arguments of the stage's ``[stage.options]`` table. For the simulated cell the loop provides its
own: camera ``sim`` (the cell's renderer), pose ``skeleton`` (the simulated operator's skeleton at
the loop's clock), asr ``text`` (the scenario's utterances at their times), all on one
:class:`SimWorld`.

The loop: perceive the scene (the robot's own links and what it holds filtered out) → watch the
skeleton and listen until a command sequence finishes → plan, cross-check, robot's kinematic and
envelope check (refusals go back to the planner) → execute on a worker thread while watching for a
stop: the stop word, Ctrl-C, no camera frame for ``live.camera_timeout_s``, no operator for
``live.person_timeout_s``, or the operator's padded torso or head reaching into the plan's path
each call ``robot.stop()``. The operator's torso and head (from every
skeleton) are keep-out boxes of the envelope. Clock: seconds since the loop started (wall time).
"""

from __future__ import annotations

import json
import queue
import sys
import time
from dataclasses import dataclass, field, replace

import numpy as np

from ..errors import ConfigError, NvpHriError, PlanRejected

DESCRIPTION = "run the live loop on the backends a cell file names"


# -- the simulated cell's stage backends --------------------------------------------------------------
class SimWorld:
    """The simulated cell, its operator and the scenario's script, shared by the sim backends. The
    operator starts the next command sequence when the system listens (the arm is idle)."""

    def __init__(self, cell_file):
        from ..app.scenarios import load_scenarios
        from ..app.session import DemoSession
        from ..robots.sim import SimRobot
        from ..sim.cell import CellConfig, SimCell
        from ..sim.operator import OperatorConfig, SimulatedOperator

        sim = cell_file.sim
        scenarios = load_scenarios(sim.scenarios_file)
        if sim.scenario not in scenarios:
            raise ConfigError(f"{cell_file.source}: sim.scenario: unknown scenario {sim.scenario!r}; "
                              f"known: {', '.join(scenarios)}")
        self.scenario = scenarios[sim.scenario]
        self.config = CellConfig(home_tcp=cell_file.home_tcp)
        self.cell = SimCell(self.config, sim.seed)
        rng = np.random.default_rng([sim.seed, sum(map(ord, sim.scenario))])
        self.operator = SimulatedOperator(self.config.T_base_cam, rng, OperatorConfig(sigma_deg=sim.sigma_deg))
        self.roles = DemoSession._roles(self.scenario, self.cell, rng)
        #: The cell's arm; it is the robot when robot = "sim", else it stays home (its links are still filtered).
        self.arm = SimRobot(self.cell, realtime=sim.realtime)
        self.arm.connect()
        self._segment = -1
        self._t0: float | None = None
        self._fired: set[int] = set()
        self._pointing: str | None = None
        self._pointed_at = 0.0

    def close(self) -> None:
        self.arm.disconnect()
        self.cell.close()

    @property
    def cues(self):
        return self.scenario.segments[self._segment] if 0 <= self._segment < len(self.scenario.segments) else ()

    def more(self) -> bool:
        """Whether the script has another command sequence."""
        return self._segment + 1 < len(self.scenario.segments)

    def listen(self, now: float) -> bool:
        """The system listens from ``now``: the operator starts the next sequence. False: script over."""
        self._segment += 1
        self._t0, self._fired, self._pointing = now, set(), None
        return self._segment < len(self.scenario.segments)

    def exhausted(self, now: float) -> bool:
        """Everything of this sequence has been said, a second ago."""
        if self._t0 is None:
            return True
        end = max((c.at + (c.dur if c.say else 0.0) for c in self.cues), default=0.0)
        return now - self._t0 > end + 1.0

    def aim(self, now: float):
        """Where the operator points at ``now`` (base frame) or None (arm down); a new gesture flag."""
        t = now - (self._t0 or 0.0)
        new = False
        for k, c in enumerate(self.cues):
            if c.point is not None and c.at <= t and ("p", k) not in self._fired:
                self._fired.add(("p", k))
                self._pointing, self._pointed_at, new = (None if c.point == "none" else c.point), now, True
        if self._pointing is None:
            return None, new
        lo, hi = self.cell.aabb(self.roles[self._pointing].body)
        return (lo + hi) / 2, new

    def utterances(self, now: float):
        from ..language.grammar import Utterance

        t = now - (self._t0 or 0.0)
        out = []
        for k, c in enumerate(self.cues):
            if c.say and ("s", k) not in self._fired and c.at + c.dur <= t:
                self._fired.add(("s", k))
                out.append(Utterance(c.say, self._t0 + c.at, self._t0 + c.at + c.dur))
        return out


class SimCamera:
    """The cell's RGB-D renderer (TinyRenderer; about 0.2 s a frame on a 2-core CPU)."""

    def __init__(self, world: SimWorld, clock):
        self.world, self.clock = world, clock

    def open(self) -> None: ...

    def close(self) -> None: ...

    def read(self):
        from ..perception.frame import RGBDFrame

        rgb, depth, _ = self.world.cell.render()
        cfg = self.world.config
        return RGBDFrame(rgb, depth, cfg.intrinsics, cfg.T_base_cam, self.clock())

    def read_watch(self):
        """A 160×120 frame for watching while the arm moves: PyBullet holds the interpreter while it
        renders, and a full frame (~200 ms) would hold up the simulated arm's control loop."""
        from ..perception.frame import RGBDFrame

        cell = self.world.cell
        full = cell.config
        cell.config = replace(full, image_width=160, image_height=120)
        try:
            rgb, depth, _ = cell.render()
            return RGBDFrame(rgb, depth, cell.config.intrinsics, full.T_base_cam, self.clock())
        finally:
            cell.config = full


class SimSkeletonPose:
    """The simulated operator's skeleton (camera frame) at the loop's clock, whatever the image."""

    def __init__(self, world: SimWorld, clock):
        self.world, self.clock = world, clock

    def estimate(self, frame) -> list:
        now = self.clock()
        aim, new = self.world.aim(now)
        return [self.world.operator.skeleton(now, aim, new_gesture=new)]


class ScriptedSpeech:
    """The scenario's utterances, each delivered once its end time has passed."""

    def __init__(self, world: SimWorld):
        self.world = world

    def poll(self, now: float) -> list:
        return self.world.utterances(now)


class TimedTextSpeech:
    """``asr = "text"`` beside a real camera: the timed text of ``[asr.options] file`` (``T_START T_END
    words`` lines or JSON lines, as :func:`nvp_hri.speech.text.read_text_stream` reads them; relative
    paths from the cell file's folder). Times are seconds from the moment the loop first listens
    (after the first scene), put on the loop's clock; each utterance is delivered once its end passed."""

    def __init__(self, file, base_dir="."):
        from pathlib import Path

        from ..speech.text import TextRecognizer, read_text_stream

        path = Path(file)
        if not path.is_absolute():
            path = Path(base_dir) / path
        self._items = sorted(read_text_stream(path), key=lambda i: i.t_end)
        self._recognizer = TextRecognizer()
        self._t0: float | None = None
        self._last_end = -float("inf")

    @classmethod
    def from_cell(cls, cell_file) -> TimedTextSpeech:
        from pathlib import Path

        opts = dict(cell_file.options.get("asr", {}))
        if "file" not in opts:
            raise ConfigError(f"{cell_file.source}: asr.options.file: asr = \"text\" beside a real camera needs "
                              "a file of timed text ('T_START T_END words' lines)")
        return cls(opts.pop("file"), Path(cell_file.source).parent, **opts)

    def listen(self, now: float) -> None:
        if self._t0 is None:
            self._t0 = now

    def poll(self, now: float) -> list:
        from ..speech.base import TimedText

        out = []
        while self._t0 is not None and self._items and self._t0 + self._items[0].t_end <= now:
            item = self._items.pop(0)
            timed = TimedText(item.text, self._t0 + item.t_start, self._t0 + item.t_end)
            self._last_end = timed.t_end
            out += [r.utterance for r in self._recognizer.accept(timed) if r.utterance is not None]
        return out

    def exhausted(self, now: float) -> bool:
        """Everything has been said, a second ago: nothing more will be heard."""
        return self._t0 is not None and not self._items and now - self._last_end > 1.0


class PrintSpeaker:
    def __init__(self, stream=None):
        self.stream = stream or sys.stderr

    def say(self, text: str) -> None:
        print(f"robot says: {text}", file=self.stream, flush=True)


class SilentSpeaker:
    def say(self, text: str) -> None: ...


def _build_stage(stage: str, cell_file, **sim_kwargs):
    """A non-simulated backend from its stage registry, by ``from_cell`` or ``[stage.options]``."""
    from ..config import stage_registry
    from ..registry import resolve_backend

    name = getattr(cell_file.backends, stage)
    cls = resolve_backend(stage_registry(stage), stage, name)
    if hasattr(cls, "from_cell"):
        return cls.from_cell(cell_file)
    return cls(**cell_file.options.get(stage, {}))


# -- the loop -----------------------------------------------------------------------------------------
class _Ended(Exception):
    """The loop's input ended (a recording's last frame, the timed text, a lost camera): not a fault."""

    partial = False  # a command sequence had begun


@dataclass
class CommandRecord:
    t_finish: float
    intent: dict
    plan: dict | None = None
    attempts: int = 0
    result: dict | None = None
    refused: str | None = None
    stop_reason: str | None = None

    def to_dict(self) -> dict:
        return {"t_finish": round(self.t_finish, 3), "intent": self.intent, "plan": self.plan, "attempts": self.attempts,
                "result": self.result, "refused": self.refused, "stop_reason": self.stop_reason}


@dataclass
class LiveReport:
    commands: list = field(default_factory=list)
    stops: list = field(default_factory=list)  # (t, reason)
    prompts: list = field(default_factory=list)
    incomplete: int = 0
    ended: str | None = None  # why the loop ended on its own (end of a recording, of the timed text, camera lost)

    @property
    def ok(self) -> bool:
        return all(c.result is not None and c.result.get("ok") for c in self.commands) and not self.incomplete

    def to_dict(self) -> dict:
        return {"ok": self.ok, "commands": [c.to_dict() for c in self.commands], "incomplete": self.incomplete,
                "stops": [{"t": round(t, 3), "reason": r} for t, r in self.stops], "prompts": self.prompts,
                "ended": self.ended}


class LiveLoop:
    """Builds every stage from a cell file and runs the loop (see the module docstring)."""

    def __init__(self, cell_file, log=None, events=None):
        from ..perception.segmentation import build_segmenter
        from ..planning import build_planner
        from ..safety.crosscheck import CrossCheckConfig, shared_arm
        from ..safety.envelope import Envelope
        from .events import EventBus

        self.cell_file = cell_file
        self.log = log or sys.stderr
        #: Observers (records, operator view, 3D log): the events of nvp_hri.app.events.
        self.events = events if events is not None else EventBus()
        self._status = None
        self._t0 = time.perf_counter()
        b = cell_file.backends
        self.world = SimWorld(cell_file) if b.camera == "sim" else None
        clock = self.clock
        self.envelope = Envelope(cell_file.envelope)
        self.check = CrossCheckConfig(home_tcp=cell_file.home_tcp, workspace_min=cell_file.envelope.workspace_min,
                                      workspace_max=cell_file.envelope.workspace_max)
        try:
            self.camera = SimCamera(self.world, clock) if b.camera == "sim" else _build_stage("camera", cell_file)
            self.pose = (SimSkeletonPose(self.world, clock) if b.pose == "skeleton" and self.world
                         else _build_stage("pose", cell_file))
            self.speech = (ScriptedSpeech(self.world) if b.asr == "text" and self.world
                           else TimedTextSpeech.from_cell(cell_file) if b.asr == "text" else _build_stage("asr", cell_file))
            if not hasattr(self.speech, "poll"):
                raise ConfigError(f"{cell_file.source}: backends.asr: {b.asr!r} has no poll(now) for the live loop "
                                  "(a streaming recogniser needs its audio source attached)")
            self.speaker = (PrintSpeaker(self.log) if b.tts == "print" else SilentSpeaker() if b.tts == "none"
                            else _build_stage("tts", cell_file))
            self.segmenter = build_segmenter(b.segmenter, **cell_file.options.get("segmenter", {}))
            self.planner = build_planner(b.planner, check=self.check, **cell_file.options.get("planner", {}))
            self.robot = self._build_robot()
            # The whole-arm model of the cross-check (~0.25 s to build) is made now, not on the
            # operator's first command.
            shared_arm(cell_file.envelope.gripper_max_width)
        except BaseException:
            self.close()
            raise
        self.report = LiveReport()
        self._inbox = queue.Queue()

    def clock(self) -> float:
        return time.perf_counter() - self._t0

    def _build_robot(self):
        cf, b = self.cell_file, self.cell_file.backends
        if b.robot == "sim":
            arm = self.world.arm
            arm.envelope = self.envelope
            return arm
        from ..registry import resolve_backend
        from ..robots.base import ROBOTS

        cls = resolve_backend(ROBOTS, "robot", b.robot)
        if b.robot == "dry-run":
            return cls(config=cf.robot, envelope=self.envelope, home_tcp=cf.home_tcp, record=cf.record,
                       stream=self.log, realtime=cf.sim.realtime if self.world else 1.0)
        if b.robot == "ur":
            return cls(config=cf.robot, envelope=self.envelope, home_tcp=cf.home_tcp)
        if hasattr(cls, "from_cell"):
            return cls.from_cell(cf)
        return cls(envelope=self.envelope, **cf.options.get("robot", {}))

    def close(self) -> None:
        for name in ("robot", "camera"):
            dev = getattr(self, name, None)
            if dev is not None and dev is not getattr(self.world, "arm", None):
                try:
                    (dev.disconnect if name == "robot" else dev.close)()
                except NvpHriError:
                    pass
        for name in ("pose", "speech"):  # MediaPipe's graph; the microphone and its thread (idempotent)
            stage = getattr(self, name, None)
            if hasattr(stage, "close"):
                stage.close()
        if self.world is not None:
            self.world.close()

    def say(self, text: str) -> None:
        self.report.prompts.append(text)
        self.speaker.say(text)

    def info(self, text: str) -> None:
        print(f"[{self.clock():7.2f} s] {text}", file=self.log, flush=True)

    # -- stages -----------------------------------------------------------------------------------
    def _self_filter(self, carried) -> list:
        source = self.robot if hasattr(self.robot, "self_filter_boxes") else getattr(self.world, "arm", None)
        boxes = source.self_filter_boxes() if source is not None else []
        if carried is not None:
            boxes.append(carried.exclude_box())
        return boxes

    def command(self, word: str) -> None:
        """A word from outside the speech stage (the operator view's buttons: confirm, cancel, stop),
        heard at the next tick as if spoken; thread-safe."""
        self._inbox.put(str(word))

    def _read(self):
        """The next camera frame, or None for a tick without one (a stale frame, a timeout); the
        end of a recording or a lost camera ends the loop (:class:`_Ended`)."""
        from ..errors import CameraError, EndOfStream, FrameTimeout, StaleFrame

        try:
            return self.camera.read()
        except (StaleFrame, FrameTimeout) as exc:
            self._note(f"camera: {exc}; frame skipped")
            return None
        except EndOfStream as exc:
            raise _Ended(f"camera: {exc}") from None
        except CameraError as exc:
            raise _Ended(f"camera lost: {exc}") from None

    def _note(self, status: str) -> None:
        """Log a status line once, until it changes."""
        if status != self._status:
            self._status = status
            self.info(status)

    def _operator(self, frame, now):
        """The operator's skeleton (base frame, stamped ``now`` on the loop's clock) or None, with the
        pose backend's person choice when it has one (``PoseEstimator.operator``)."""
        if hasattr(self.pose, "operator"):
            choice = self.pose.operator(frame)
            skel = choice.skeleton
            if skel is None or choice.people > 1:
                self._note(f"pose: {choice.status}")
        else:
            people = self.pose.estimate(frame)[:1]
            skel = people[0].to_base(frame.T_base_cam) if people else None
        return None if skel is None else replace(skel, timestamp=now)

    def perceive(self, carried):
        from ..perception.scene_builder import build_scene

        frame = None
        for _ in range(10):
            frame = self._read()
            if frame is not None:
                break
        if frame is None:
            raise _Ended("camera: no usable frame for the scene")
        masks = self.segmenter.segment(frame, exclude_boxes=self._self_filter(carried))
        opening = self.cell_file.envelope.gripper_max_width
        scene = build_scene(frame, masks, opening, self.segmenter.table_height)
        carried_index = None
        if carried is not None:
            scene, carried_index = carried.into(scene)
        self.events.emit("scene", self.clock(), {"frame": frame, "scene": scene}, segment=len(self.report.commands),
                         gamma=[o.to_dict() for o in scene.objects])
        return frame, scene, carried_index

    def run(self) -> LiveReport:
        """Run until the script ends (simulated cell), the recording or the timed text ends,
        ``live.max_commands`` or Ctrl-C."""
        cf = self.cell_file
        from ..robots.base import pose_of
        from .carried import after_plan

        carried = None  # what the gripper holds (app.carried.Carried), where it is now
        self.robot.connect()
        if hasattr(self.camera, "open"):
            self.camera.open()
        self.events.emit("run_start", 0.0, scenario=cf.sim.scenario if self.world else None,
                         seed=cf.sim.seed if self.world else None)
        try:
            while not cf.live.max_commands or len(self.report.commands) < cf.live.max_commands:
                if self.world is not None and not self.world.more():
                    break
                try:
                    frame, scene, carried_index = self.perceive(carried)
                    if self.world is not None:
                        self.world.listen(self.clock())  # the operator starts once the system listens
                    if hasattr(self.speech, "listen"):
                        self.speech.listen(self.clock())
                    self.info(f"scene: {len(scene.objects)} objects; listening")
                    heard = self._listen(frame, scene, carried_index)
                except _Ended as end:
                    self.report.ended = str(end)
                    if end.partial:
                        self.report.incomplete += 1
                    self.info(f"{end}; the loop ends" + ("; the command sequence never completed" if end.partial else ""))
                    break
                if heard is None:
                    if self.world is not None:
                        self.report.incomplete += 1
                        self.info("the command sequence never completed")
                    continue
                intent, skeleton = heard
                rec = CommandRecord(self.clock(), intent.to_dict())
                self.report.commands.append(rec)
                state = self.robot.state()
                if carried_index is not None:
                    state = replace(state, held=carried_index)
                checked = self._plan(intent, scene, state, rec)
                if checked is None:
                    continue
                result = self._execute(checked, rec)
                if result is None:
                    continue
                carried = after_plan(carried, checked.plan, scene, state, self.robot.home_tcp,
                                     self.robot.state().held is not None, pose_of(self.robot.state()))
        except KeyboardInterrupt:
            self.robot.stop()
            self.report.stops.append((self.clock(), "Ctrl-C"))
            raise
        finally:
            self.events.emit("run_end", self.clock(), success=self.report.ok, failure=self.report.ended,
                             commands=len(self.report.commands), incomplete=self.report.incomplete)
            self.close()
        return self.report

    def _listen(self, frame, scene, carried_index):
        from ..intent import IntentFuser
        from ..language.grammar import Utterance
        from ..posture.pointing import TargetTracker
        from .events import sequence_state

        tracker = TargetTracker(scene, self.cell_file.pointing)
        fuser = IntentFuser(None, holding=carried_index is not None)

        def taken() -> frozenset:
            return fuser.in_hand(carried_index)

        fuser.target_at = lambda when, action: tracker.target_at(when, action, taken())
        skeleton = None
        tick = self.cell_file.live.tick_s
        heard_any = False
        shown = None
        try:
            while True:
                tick_start = self.clock()
                fresh = frame
                if self.world is None:  # a real camera: a new frame every tick (the simulated pose needs none)
                    fresh = self._read()
                now = self.clock()  # after the read, which waits for the camera's next frame
                if fresh is not None:
                    frame = fresh
                    skel = self._operator(frame, now)
                    if skel is not None:
                        skeleton = skel
                        estimate = tracker.update(skeleton)
                        self.envelope.set_person(skeleton.joints)
                        if self.world is None:
                            self._note(f"pointing: {tracker.status}")
                        if self.events:
                            if estimate.target != shown:
                                self.events.emit("target", now, target=estimate.target, previous=shown, action=None)
                                shown = estimate.target
                            self.events.emit("frame", now, {"skeleton": skeleton, "ray": tracker.last_ray}, target=shown, action=None,
                                             state=sequence_state(fuser.current(), shown))
                said = [(u, "speech") for u in self.speech.poll(now)]
                while not self._inbox.empty():
                    said.append((Utterance(self._inbox.get_nowait(), now, now + 0.3), "button"))
                for utt, source in said:
                    heard_any = True
                    self.info(f"heard: {utt.text!r}")
                    updates = fuser.feed_utterance(utt)
                    self.events.emit("utterance", utt.t_end, text=utt.text, t_start=utt.t_start, t_end=utt.t_end,
                                     source=source, state=updates[-1].state if updates else None,
                                     prompt=next((e.prompt for e in reversed(updates) if e.prompt), None))
                    for update in updates:
                        if update.prompt:
                            self.say(update.prompt)
                        if update.stop:
                            self.robot.stop()
                            self.report.stops.append((now, "stop word while listening"))
                            self.events.emit("stop", now)
                        if update.intent is not None:
                            self.robot.resume()
                            self.events.emit("intent", now, {"intent_obj": update.intent},
                                             intent=update.intent.to_dict())
                            return update.intent, skeleton
                if self.world is not None and self.world.exhausted(now):
                    return None
                if self.world is None and hasattr(self.speech, "exhausted") and self.speech.exhausted(now):
                    raise _Ended("speech: the timed text is over")
                time.sleep(max(0.0, tick - (self.clock() - tick_start)))
        except _Ended as end:
            end.partial = heard_any and bool(fuser.current().steps)
            raise

    def _plan(self, intent, scene, state, rec: CommandRecord):
        from ..planning import PlanRequest, plan_and_check

        def refusals(plan):
            reach = self.robot.check_reachable(plan, scene)
            if reach:
                return reach
            v = self.envelope.check(plan, state.tcp, state.tcp, self.robot.home_tcp)
            return [(max(i, 0), why) for i, why in zip(v.steps, v.reasons)]

        try:
            keep_out = (*self.envelope.config.keep_out, *self.envelope.person_boxes)
            outcome = plan_and_check(self.planner, PlanRequest(intent, scene, state), self.check, self.cell_file.live.plan_attempts, refusals,
                                     keep_out=keep_out)
        except PlanRejected as exc:
            rec.refused, rec.attempts = str(exc), len(exc.attempts)
            self.events.emit("plan", self.clock(), attempts=rec.attempts, ok=False, plan=None, refused=rec.refused)
            self.say(f"I cannot do that safely: {exc}")
            return None
        rec.plan, rec.attempts = outcome.checked.plan.to_dict(), len(outcome.attempts)
        self.events.emit("plan", self.clock(), {"verdict": outcome.checked.verdict, "scene": scene},
                         attempts=rec.attempts, ok=True, plan=rec.plan)
        return outcome.checked

    def _execute(self, checked, rec: CommandRecord):
        from ..errors import ExecutionError, FrameTimeout, StaleFrame

        cf = self.cell_file
        try:
            run = self.robot.start(checked)
        except ExecutionError as exc:
            rec.refused = str(exc)
            self.say(f"I will not move: {exc}")
            return None
        self.info(f"executing {len(checked.plan.steps)} steps on {self.robot.name}")
        self.events.emit("execution_start", self.clock(), steps=len(checked.plan.steps))
        last_frame = last_person = self.clock()
        frame_every = cf.live.camera_timeout_s / 3.0
        frame = None
        try:
            while not run.done:
                now = self.clock()
                reason = None
                for utt in self.speech.poll(now):
                    self.info(f"heard: {utt.text!r}")
                    from ..language.grammar import parse_utterance

                    if any(e.kind == "stop" for e in parse_utterance(utt)):
                        reason = "stop word"
                while not self._inbox.empty():
                    if self._inbox.get_nowait() == "stop":
                        reason = "stop button"
                if reason is None and now - last_frame >= frame_every:
                    try:
                        frame = getattr(self.camera, "read_watch", self.camera.read)()
                        last_frame = self.clock()
                    except (StaleFrame, FrameTimeout):
                        pass  # no new frame this time: the camera timeout below decides
                    except NvpHriError as exc:
                        reason = f"camera lost ({exc})"
                if reason is None and self.clock() - last_frame > cf.live.camera_timeout_s:
                    reason = f"no camera frame for {cf.live.camera_timeout_s:.1f} s"
                if reason is None and frame is not None:
                    person = self._operator(frame, now)
                    if self.world is None:
                        frame = None  # a real frame is looked at once (the simulated operator moves per call)
                    if person is not None:
                        last_person = self.clock()
                        self.envelope.set_person(person.joints)
                        reason = self._person_in_the_way(checked)
                if reason is None and self.clock() - last_person > cf.live.person_timeout_s:
                    reason = f"operator out of view for {cf.live.person_timeout_s:.1f} s"
                if reason is not None and not self.robot.stop_requested:
                    self.robot.stop()
                    rec.stop_reason = reason
                    self.report.stops.append((now, reason))
                    self.info(f"stop: {reason}")
                run.wait(cf.live.tick_s)
        except KeyboardInterrupt:
            self.robot.stop()
            rec.stop_reason = "Ctrl-C"
            run.wait(5.0)
            raise
        result = run.wait()
        rec.result = result.to_dict()
        self.events.emit("execution", self.clock(), result=rec.result)
        self.info(f"done: {'ok' if result.ok else result.failure}")
        if not result.ok and not result.stopped:
            self.say(f"the arm stopped: {result.failure}")
        return result

    def _person_in_the_way(self, checked) -> str | None:
        """The operator (padded) now overlaps the plan's path: conservative, the whole plan counts."""
        from ..robots.base import body_reach

        start = checked.start_tcp
        verdict = self.envelope.check(checked.plan, start, start, self.robot.home_tcp, moving=True,
                                      body_reach=body_reach(checked.verdict))
        hits = [r for r in verdict.reasons if "operator" in r]
        return f"operator in the arm's path ({hits[0]})" if hits else None

# -- command line -----------------------------------------------------------------------------------
def register(subparsers) -> None:
    p = subparsers.add_parser("run", help=DESCRIPTION, description=__doc__.split("\n\n")[0])
    p.add_argument("--config", required=True, help="the cell file (TOML), e.g. examples/cell-sim.toml")
    p.add_argument("--robot-host", default=None, help="the UR's address (overrides robot.host)")
    p.add_argument("--robot", default=None, help="robot backend (overrides backends.robot): sim, ur, dry-run")
    p.add_argument("--json", default=None, help="also write the run's report to this file")
    from ..feedback.options import add_feedback_arguments

    add_feedback_arguments(p, speak_default=True)
    p.add_argument("--quiet", dest="speak", action="store_false", help="no spoken feedback (as tts = \"none\")")
    p.set_defaults(func=cmd_run)


def _choose_speech_output(args, cell):
    """Which speaker ``nvp-hri run`` uses; sets ``args.speak``/``args.speaker`` for the feedback
    options and returns the cell with the loop's own speaker (``print`` or ``none``)."""
    # Spoken feedback: the cell's tts (espeak: the events spoken, as in the demo; print: the prompts on
    # stderr), espeak when the file names none; --quiet or tts = "none": silent. Without espeak-ng,
    # espeak falls back to print.
    import shutil
    import tomllib

    with open(args.config, "rb") as fh:
        named = "tts" in (tomllib.load(fh).get("backends") or {})
    tts = cell.backends.tts if named else "espeak"  # by default the loop speaks, where espeak-ng is
    tts = tts if args.speak else "none"
    if tts == "espeak" and not shutil.which("espeak-ng"):
        if named:
            print("nvp-hri: espeak-ng is not installed (apt-get install espeak-ng); printing what would be said",
                  file=sys.stderr)
        tts = "print"
    args.speak, args.speaker = tts not in ("print", "none"), tts
    return replace(cell, backends=replace(cell.backends, tts=tts if tts in ("print", "none") else "none"))


def cmd_run(args) -> int:
    from ..config import load_cell, parse_cell

    cell = load_cell(args.config)
    if args.robot or args.robot_host:
        import tomllib

        with open(args.config, "rb") as fh:
            data = tomllib.load(fh)
        if args.robot:
            data.setdefault("backends", {})["robot"] = args.robot
        if args.robot_host:
            data.setdefault("robot", {})["host"] = args.robot_host
        cell = parse_cell(data, args.config)
    from ..feedback.options import open_feedback
    from .events import EventBus

    cell = _choose_speech_output(args, cell)
    feedback = open_feedback(args)
    try:
        loop = LiveLoop(cell, events=EventBus(feedback.observers))
        feedback.connect(loop.command)
        report = loop.run()
    finally:
        feedback.close()
    out = report.to_dict()
    print(json.dumps(out, indent=2))
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(out, fh, indent=2)
    return 0 if report.ok else 1
