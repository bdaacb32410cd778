"""One interaction loop, for the demo and the live cell alike.

:class:`InteractionLoop` takes a clock, the stage backends (:class:`~nvp_hri.app.stages.Stages`)
and observers, and owns the interaction:

1. **perceive** — a camera frame, segmented without classes with the robot's own links and what it
   holds filtered out, Γ built in the base frame; the held object is put back into Γ from where the
   arm carries it (:mod:`nvp_hri.app.carried`);
2. **listen and watch** — every tick a frame, the operator's skeleton, the pointing tracker; every
   utterance the listener delivers goes to the intent fuser, which locks the target that was
   pointed at when the approval word was said; "stop" is always heard;
3. **plan** — the planner, the swept-volume cross-check, the robot's kinematic check and the safety
   envelope (the operator's torso and head are keep-out boxes); a refusal goes back to the planner,
   ``plan_attempts`` times;
4. **execute** — on the robot's worker thread while the loop watches for a stop: the stop word or
   button, Ctrl-C, no camera frame for ``camera_timeout_s``, no operator for ``person_timeout_s``,
   the operator's padded body in the plan's path;
5. **track** what the gripper holds for the next command.

``nvp-hri demo`` is this loop on a :class:`SimClock` (simulated seconds, as fast as the CPU goes)
with the simulated cell's backends and a scoring observer; ``nvp-hri run`` is the same loop on the
:class:`WallClock` with the backends a cell file names. Observers get the
:mod:`~nvp_hri.app.events` of the run. Times are seconds on the loop's clock; positions metres in
the robot's base frame.
"""

from __future__ import annotations

import queue
import time
from dataclasses import dataclass, field, replace

import numpy as np

from ..errors import (
    CameraError,
    EndOfStream,
    ExecutionError,
    FrameTimeout,
    NvpHriError,
    PerceptionError,
    PlanRejected,
    StageUnavailable,
    StaleFrame,
)
from ..intent import IntentFuser
from ..language.grammar import Utterance, parse_utterance
from ..perception.scene_builder import build_scene
from ..planning import PlanRequest, plan_and_check
from ..posture.pointing import AimProfile, TargetTracker, TrackerConfig, aim_summary, resolve_choice
from ..robots.base import body_reach, pose_of
from ..safety.crosscheck import CrossCheckConfig, shared_arm
from ..safety.envelope import Envelope
from .carried import after_plan
from .events import EventBus, sequence_state
from .stages import Stages


# -- clocks ---------------------------------------------------------------------------------------------
class WallClock:
    """Seconds since the loop was made, on the wall clock; waiting sleeps."""

    simulated = False

    def __init__(self) -> None:
        self._t0 = time.perf_counter()

    def now(self) -> float:
        return time.perf_counter() - self._t0

    def sleep(self, seconds: float) -> None:
        time.sleep(max(0.0, seconds))

    def ran(self, robot_seconds: float) -> None:
        """A motion of ``robot_seconds`` just ended: the wall clock has seen it pass already."""


class SimClock:
    """Simulated seconds: a tick's wait advances the clock by the tick, and an arm's motion by its
    duration in robot time, so a run takes as long as the CPU needs. ``realtime`` > 0 also paces
    the ticks on the wall clock (1 = real time), so a person can follow a run in the operator view."""

    simulated = True

    def __init__(self, realtime: float = 0.0) -> None:
        self.realtime = float(realtime)
        self._t = 0.0
        self._wall = time.perf_counter()

    def now(self) -> float:
        return self._t

    def sleep(self, seconds: float) -> None:
        self._t += max(0.0, seconds)
        if self.realtime > 0:
            self._wall += seconds / self.realtime
            time.sleep(max(0.0, self._wall - time.perf_counter()))

    def ran(self, robot_seconds: float) -> None:
        self._t += max(0.0, robot_seconds)
        self._wall = time.perf_counter()


# -- configuration and the report ------------------------------------------------------------------------
@dataclass(frozen=True)
class LoopConfig:
    """The loop's settings (the cell file's ``[live]`` and ``[pointing]`` tables)."""

    home_tcp: tuple[float, float, float] = (0.22, 0.0, 0.48)
    gripper_max_width: float = 0.085  # m; wider objects stay obstacles
    pointing: TrackerConfig = field(default_factory=TrackerConfig)
    plan_attempts: int = 4  # plans per command (cross-check feedback in between) before giving up
    tick_s: float = 1 / 30  # s between camera frames while listening
    camera_timeout_s: float = 1.0  # no new frame for this long during motion: stop
    person_timeout_s: float = 1.0  # no operator for this long during motion: stop
    max_commands: int = 0  # 0: until the listener has nothing more to say
    #: End the run at the first command that does not complete (a scripted trial: the rest of the
    #: script no longer makes sense); the live cell goes on listening.
    end_on_failure: bool = False
    #: The operator's torso and head as keep-out boxes of the envelope and the cross-check (from
    #: every skeleton). Off only for the scripted demo, whose seated figure and hand-over pose lie
    #: inside the head's box (see docs/live-loop.md); the live cell always keeps it.
    person_keep_out: bool = True
    workspace_min: tuple[float, float, float] = (-1.0, -1.0, -0.05)
    workspace_max: tuple[float, float, float] = (1.0, 1.0, 1.1)
    #: The language of the prompts the loop speaks (a language pack's code; each utterance is parsed
    #: in the language it says it is in).
    language: str = "en"
    #: Recogniser confidence below which the fusion asks "is that right?" (``[live] confirm_below``).
    confirm_below: float = 0.6

    @classmethod
    def from_cell(cls, cell_file) -> LoopConfig:
        lv, env = cell_file.live, cell_file.envelope
        return cls(tuple(cell_file.home_tcp), env.gripper_max_width, cell_file.pointing or TrackerConfig(),
                   lv.plan_attempts, lv.tick_s, lv.camera_timeout_s, lv.person_timeout_s, lv.max_commands,
                   workspace_min=tuple(env.workspace_min), workspace_max=tuple(env.workspace_max),
                   language=getattr(cell_file, "language", "en"), confirm_below=lv.confirm_below)


@dataclass
class CommandRecord:
    """One finished command sequence and what became of it."""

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
class LoopReport:
    commands: list = field(default_factory=list)
    stops: list = field(default_factory=list)  # (t, reason)
    prompts: list = field(default_factory=list)
    incomplete: int = 0
    ended: str | None = None  # why the loop ended on its own (end of a recording, of the script, a failure)
    failure: str | None = None  # the command that did not complete, when the loop ended on it (end_on_failure)

    @property
    def ok(self) -> bool:
        return all(c.result is not None and c.result.get("ok") for c in self.commands) and not self.incomplete

    def to_dict(self) -> dict:
        return {"ok": self.ok, "commands": [c.to_dict() for c in self.commands], "incomplete": self.incomplete,
                "stops": [{"t": round(t, 3), "reason": r} for t, r in self.stops], "prompts": self.prompts,
                "ended": self.ended, "failure": self.failure}


class _Ended(Exception):
    """The loop's input ended (a recording's last frame, a lost camera): not a fault."""


def _ms(seconds: float) -> float:
    return round(seconds * 1000.0, 3)


def attempt_summary(a) -> dict:
    """One planning attempt as JSON: passed or not, seconds, the cross-check's collisions and problems."""
    d = {"ok": bool(a.verdict and a.verdict.ok), "seconds": round(a.seconds, 6)}
    if a.verdict is not None:
        d["collisions"] = [c.to_dict() for c in a.verdict.collisions]
        d["problems"] = list(a.verdict.problems)
    if a.error:
        d["error"] = a.error
    return d


# -- the loop -----------------------------------------------------------------------------------------------
class InteractionLoop:
    """Runs the interaction (see the module docstring) until the listener has nothing more to say,
    the camera's stream ends, ``max_commands``, a failure (``end_on_failure``) or Ctrl-C.

    ``stages``: the backends; ``clock``: :class:`WallClock` or :class:`SimClock`; ``envelope``: the
    safety envelope the robot runs in (the robot's own when None); ``observers``: called with every
    event; ``log``: a stream for progress lines (None: silent); ``run_info``: fields of the
    ``run_start`` event (scenario, seed, participant, ...); ``outcome``: called with the report and
    the error that ended the run (or None) before ``run_end``, while the backends are still open;
    the fields it returns replace ``run_end``'s (a scripted run's judged success)."""

    def __init__(self, stages: Stages, config: LoopConfig | None = None, clock=None, envelope: Envelope | None = None,
                 observers=(), log=None, run_info: dict | None = None, outcome=None):
        self.stages = stages
        self.config = config or LoopConfig()
        self.clock = clock or WallClock()
        self.envelope = envelope if envelope is not None else stages.robot.envelope
        self.events = observers if isinstance(observers, EventBus) else EventBus(observers)
        self.log = log
        self.run_info = dict(run_info or {})
        self.outcome = outcome
        self.check = CrossCheckConfig(home_tcp=self.config.home_tcp, workspace_min=self.config.workspace_min,
                                      workspace_max=self.config.workspace_max)
        self.report = LoopReport()
        self._inbox: queue.SimpleQueue = queue.SimpleQueue()
        self._status = None
        self._sequence = -1  # the command sequence being listened to (0, 1, ...)
        self._listened_s = 0.0  # seconds of command sequences (pointing and speaking) that finished
        #: How this operator aims (ray "mixture"): kept over the session, sharpened by every target
        #: the arm acted on without a fault; save it with the operator's profile (nvp-hri run --aim-profile).
        self.aim_profile = AimProfile()
        self._tracker: TargetTracker | None = None
        # The whole-arm model of the cross-check (~0.25 s to build) is made now, not on the
        # operator's first command.
        shared_arm(self.config.gripper_max_width)

    # -- outside input ---------------------------------------------------------------------------
    def command(self, word: str) -> None:
        """A word from outside the speech stage (the operator view's buttons: confirm, cancel, stop),
        heard at the next tick as if spoken; thread-safe. A stop halts the arm at once."""
        word = str(word)
        if word == "stop":
            self.stages.robot.stop()
        self._inbox.put(word)

    def say(self, text: str) -> None:
        self.report.prompts.append(text)
        self.stages.speaker.say(text)

    def _message(self, key: str, detail) -> str:
        """The loop's own prompt ``key`` in the operator's language (``detail``: what the stage said;
        it is also logged, since a language pack may leave it out of the spoken prompt)."""
        from ..language.packs import language_pack

        self.info(f"{key}: {detail}")
        return language_pack(self.config.language).message(key, detail=detail)

    def info(self, text: str) -> None:
        if self.log is not None:
            print(f"[{self.clock.now():7.2f} s] {text}", file=self.log, flush=True)

    def _note(self, status: str) -> None:
        """Log a status line once, until it changes."""
        if status != self._status:
            self._status = status
            self.info(status)

    # -- the run -----------------------------------------------------------------------------------
    def run(self) -> LoopReport:
        """Run the loop until it ends (see the class docstring); the report of its commands."""
        st, cfg = self.stages, self.config
        carried = None  # what the gripper holds (app.carried.Carried), where it is now
        error = None
        while not self._inbox.empty():  # words pressed before the run do not carry over
            self._inbox.get_nowait()
        st.robot.connect()
        st.camera.open()
        self.events.emit("run_start", self.clock.now(), **self.run_info)
        self._emit_aim()
        try:
            while not cfg.max_commands or len(self.report.commands) < cfg.max_commands:
                if not st.speech.more():
                    self._end(st.speech.ended)
                    break
                try:
                    frame, scene, carried_index = self.perceive(carried)
                except _Ended as end:
                    self._end(str(end))
                    break
                except StageUnavailable as exc:  # a node of the distributed form: wait for it, say why
                    self._wait_for(str(exc))
                    continue
                self._waiting = None
                st.speech.listen(self.clock.now())
                self._sequence += 1
                self.info(f"scene: {len(scene.objects)} objects; listening")
                try:
                    heard = self._listen(frame, scene, carried_index)
                except _Ended as end:
                    self._end(str(end))
                    break
                if heard is None:
                    if cfg.end_on_failure:
                        self._end("the command sequence never completed", failure=True)
                        break
                    continue
                intent, t_finish_wall = heard
                rec = CommandRecord(self.clock.now(), intent.to_dict())
                self.report.commands.append(rec)
                try:
                    state = st.robot.state()
                except StageUnavailable as exc:  # the robot node is gone: nothing to plan for
                    rec.refused = f"StageUnavailable: {exc}"
                    self.events.emit("waiting", self.clock.now(), reason=str(exc))
                    self.say(self._message("loop.unreachable", exc))
                    continue
                if carried_index is not None:
                    state = replace(state, held=carried_index)
                checked = self._plan(intent, scene, state, rec)
                result = self._execute(checked, rec, t_finish_wall) if checked is not None else None
                if result is not None and result.ok:
                    self._confirmed(intent)
                if result is None or not result.ok:
                    if cfg.end_on_failure:
                        self._end(rec.refused or f"execution failed: {result.failure}", failure=True)
                        break
                    if result is None:
                        continue
                now = st.robot.state()
                carried = after_plan(carried, checked.plan, scene, state, self.check.home_tcp,
                                     now.held is not None, pose_of(now))
        except KeyboardInterrupt:
            st.robot.stop()
            self.report.stops.append((self.clock.now(), "Ctrl-C"))
            raise
        except NvpHriError as exc:
            error = exc
            raise
        finally:
            try:
                end = {"success": self.report.ok, "failure": self.report.failure or self.report.ended,
                       "commands": len(self.report.commands), "incomplete": self.report.incomplete,
                       "interaction_s": round(self._listened_s, 3)}
                if self.outcome is not None:
                    end.update(self.outcome(self.report, error))
                self.events.emit("run_end", self.clock.now(), **end)
            finally:
                st.close()
        return self.report

    def _confirmed(self, intent) -> None:
        """The arm did what the operator asked: each target they locked is evidence of how they aim."""
        if self._tracker is None:
            return
        confirmed = False
        for step in intent.steps:
            if step.target is not None and step.approved_at is not None:
                self._tracker.confirm(step.approved_at, step.target)
                confirmed = True
        if confirmed:
            self._emit_aim()

    def _emit_aim(self) -> None:
        """'aim': how the tracker reads this operator now (the view shows it, the records keep it)."""
        self.events.emit("aim", self.clock.now(), **aim_summary(self.config.pointing, self.aim_profile))

    _waiting: str | None = None
    _camera_gone: StageUnavailable | None = None

    def _wait_for(self, why: str) -> None:
        """A stage is not there (another process that is gone): nothing is perceived, planned or
        moved; the operator is told once, the loop tries again in half a second."""
        if why != self._waiting:
            self._waiting = why
            self.events.emit("waiting", self.clock.now(), reason=why)
            self.say(self._message("loop.waiting", why))
        self.clock.sleep(0.5)

    def _end(self, why: str, failure: bool = False) -> None:
        self.report.ended = why
        if failure:
            self.report.failure = f"segment {self._sequence}: {why}"
        self.info(f"{why}; the loop ends")

    # -- 1. perceive ---------------------------------------------------------------------------------
    def _read(self):
        """The next camera frame, or None for a tick without one (a stale frame, a timeout); the
        end of a recording or a lost camera ends the loop (:class:`_Ended`)."""
        try:
            frame = self.stages.camera.read()
        except (StaleFrame, FrameTimeout) as exc:
            self._note(f"camera: {exc}; frame skipped")
            return None
        except StageUnavailable as exc:  # the camera node is gone: no frame (perceive waits for it)
            self._note(f"camera: {exc}")
            self._camera_gone = exc
            return None
        except EndOfStream as exc:
            raise _Ended(f"camera: {exc}") from None
        except CameraError as exc:
            raise _Ended(f"camera lost: {exc}") from None
        self._camera_gone = None
        return frame

    def perceive(self, carried):
        """(frame, Γ, the held object's Γ index or None) from the next usable frame."""
        st = self.stages
        frame = None
        for _ in range(10):
            frame = self._read()
            if frame is not None or self._camera_gone is not None:
                break
        if frame is None and self._camera_gone is not None:
            raise self._camera_gone  # run() waits for the node and says so
        if frame is None:
            raise _Ended("camera: no usable frame for the scene")
        exclude = st.self_filter()
        if carried is not None:
            exclude.append(carried.exclude_box())
        t0 = time.perf_counter()
        masks = st.segmenter.segment(frame, exclude_boxes=exclude)
        t1 = time.perf_counter()
        scene = build_scene(frame, masks, self.config.gripper_max_width, st.segmenter.table_height)
        t2 = time.perf_counter()
        carried_index = None
        if carried is not None:
            scene, carried_index = carried.into(scene)
        self.events.emit("scene", self.clock.now(), {"frame": frame, "scene": scene, "masks": masks},
                         segment=len(self.report.commands), gamma=[o.to_dict() for o in scene.objects],
                         carried=carried_index, segmentation_ms=_ms(t1 - t0), scene_ms=_ms(t2 - t1))
        return frame, scene, carried_index

    def _operator(self, frame):
        """The operator's skeleton (base frame, stamped on the loop's clock) or None."""
        choice = self.stages.pose.operator(frame)
        skel = choice.skeleton
        if skel is None or choice.people > 1:
            self._note(f"pose: {choice.status}")
        return None if skel is None else replace(skel, timestamp=frame.timestamp)

    # -- 2. listen and watch ------------------------------------------------------------------------
    def _listen(self, frame, scene, carried_index):
        """Watch and listen until a command sequence finishes: (intent, wall time of the finish) or
        None when the listener says the sequence is over without one."""
        st, clock, tick = self.stages, self.clock, self.config.tick_s
        tracker = self._tracker = TargetTracker(scene, self.config.pointing, profile=self.aim_profile)
        fuser = IntentFuser(None, holding=carried_index is not None, language=self.config.language,
                            confirm_below=self.config.confirm_below)

        def taken() -> frozenset:
            return fuser.in_hand(carried_index)

        fuser.target_at = lambda when, action: tracker.target_at(when, action, taken())
        colours: dict = {}
        scene_frame = frame  # the frame Γ's masks were cut from

        def choose(question, choice, action):
            """ "The left one", "the red one", "number two": the answer to "which one?"."""
            if not colours:
                from ..feedback.tts import object_colours

                colours.update(object_colours(scene, scene_frame))
            chosen = resolve_choice(question, scene, choice, action, colours)
            return None if chosen in taken() else chosen

        fuser.choose = choose

        def awaited_action() -> str | None:
            return next((s.action for s in fuser.current().steps if s.needs_target and s.approved_at is None), None)

        shown, shown_for, t_listen = None, None, clock.now()
        pointing = (None, None)  # the last skeleton with a pointing ray, and that ray
        # Ticks on a fixed schedule (each one ``tick`` after the last, not after the work of the
        # last): a sleep of "tick minus the work" overshoots a little every time, and a loop that
        # drifts behind a 30 FPS camera loses a frame every few seconds. A late tick starts the
        # schedule afresh rather than hurrying to catch up.
        next_tick = time.perf_counter() + tick
        while True:
            fresh = self._read()
            now = clock.now()
            if fresh is not None:
                frame = fresh
                skeleton = self._operator(frame)
                if skeleton is not None:
                    t0 = time.perf_counter()
                    estimate = tracker.update(skeleton)
                    target_ms = _ms(time.perf_counter() - t0)
                    if self.config.person_keep_out:
                        self.envelope.set_person(skeleton.joints)
                    self._note(f"pointing: {tracker.status}")
                    if tracker.last_ray is not None:
                        pointing = (skeleton, tracker.last_ray)
                    if self.events:
                        action = awaited_action()
                        if action is not None:
                            shown_now = tracker.target_at(now, action, taken())
                            if not isinstance(shown_now, (int, np.integer)):
                                shown_now = None  # two candidates too close to call: nothing is highlighted
                            elif shown_now is not None:
                                shown_now = int(shown_now)
                        else:
                            shown_now = estimate.target
                        if (shown_now, action) != (shown, shown_for):  # a new highlight, or one for a new action
                            self.events.emit("target", now, target=shown_now, previous=shown, action=action)
                            shown, shown_for = shown_now, action
                        self.events.emit("frame", now, {"skeleton": skeleton, "ray": tracker.last_ray},
                                         target=shown, action=action, state=sequence_state(fuser.current(), shown),
                                         target_ms=target_ms)
            said = [(u, "speech") for u in st.speech.poll(now)]
            while not self._inbox.empty():
                said.append((Utterance(self._inbox.get_nowait(), now, now + 0.3), "button"))
            for utt, source in said:
                done = self._hear(fuser, utt, source)
                if done is not None:
                    st.robot.resume()  # a new finished command resumes after a stop
                    self._listened_s += clock.now() - t_listen
                    self.events.emit("intent", clock.now(), {"intent_obj": done, "skeleton": pointing[0],
                                                             "ray": pointing[1]},
                                     intent=done.to_dict(), listened_s=round(clock.now() - t_listen, 3))
                    return done, time.perf_counter()
            if st.speech.exhausted(now):
                if fuser.current().steps:
                    self.report.incomplete += 1
                    self.report.prompts.extend(fuser.current().missing)
                    self.info("the command sequence never completed")
                return None
            if clock.simulated:
                clock.sleep(tick)
                continue
            wait = next_tick - time.perf_counter()
            if wait > 0:
                clock.sleep(wait)
                next_tick += tick
            else:
                next_tick = time.perf_counter() + tick

    def _hear(self, fuser, utt: Utterance, source: str):
        """Feed one utterance to the fuser; the intent if it finished a command sequence."""
        self.info(f"heard: {utt.text!r}")
        approved_before = [s.approved_at for s in fuser.current().steps]
        t0 = time.perf_counter()
        updates = fuser.feed_utterance(utt)
        parse_ms = _ms(time.perf_counter() - t0)
        self.events.emit("utterance", utt.t_end, text=utt.text, t_start=utt.t_start, t_end=utt.t_end, source=source,
                         confidence=round(utt.confidence, 3), unsure=next((e.unsure for e in updates if e.unsure), None),
                         state=updates[-1].state if updates else None,
                         prompt=next((e.prompt for e in reversed(updates) if e.prompt), None), parse_fuse_ms=parse_ms)
        for update in updates:
            if update.prompt:
                self.say(update.prompt)
        if any(e.stop for e in updates):
            self.stages.robot.stop()  # always heard, wins over everything
            self.report.stops.append((utt.t_end, f"stop {'button' if source == 'button' else 'word'} while listening"))
            self.events.emit("stop", utt.t_end)
        asked = next((e.ambiguous for e in updates if e.ambiguous), None)
        if asked:
            self.events.emit("ambiguous", utt.t_end, candidates=list(asked))
            return None  # nothing was locked: the operator is asked to point again
        for k, s in enumerate(fuser.current().steps):
            if s.approved_at is not None and (k >= len(approved_before) or approved_before[k] is None):
                self.events.emit("approval", utt.t_end, action=s.action, target=s.target)
        return next((e.intent for e in updates if e.intent is not None), None)

    # -- 3. plan ----------------------------------------------------------------------------------------
    def _plan(self, intent, scene, state, rec: CommandRecord):
        st = self.stages

        def refusals(plan, verdict):
            reach = st.robot.check_reachable(plan, scene)
            if reach:
                return reach
            v = self.envelope.check(plan, state.tcp, state.tcp, st.robot.home_tcp, body_reach=body_reach(verdict))
            return [(max(i, 0), why) for i, why in zip(v.steps, v.reasons)]

        t0 = time.perf_counter()
        try:
            keep_out = (*self.envelope.config.keep_out, *self.envelope.person_boxes)
            outcome = plan_and_check(st.planner, PlanRequest(intent, scene, state), self.check,
                                     self.config.plan_attempts, refusals, fallback=st.fallback, keep_out=keep_out)
        except PlanRejected as exc:
            rec.refused, rec.attempts = f"PlanRejected: {exc}", len(exc.attempts)
            self.events.emit("plan", self.clock.now(), attempts=[attempt_summary(a) for a in exc.attempts], ok=False,
                             plan=None, refused=str(exc), plan_ms=_ms(time.perf_counter() - t0))
            self.say(self._message("loop.unsafe", exc))
            return None
        rec.plan, rec.attempts = outcome.checked.plan.to_dict(), len(outcome.attempts)
        self.events.emit("plan", self.clock.now(), {"verdict": outcome.checked.verdict, "scene": scene},
                         attempts=[attempt_summary(a) for a in outcome.attempts], ok=True, plan=rec.plan,
                         plan_ms=_ms(time.perf_counter() - t0), note=outcome.note)
        return outcome.checked

    # -- 4. execute --------------------------------------------------------------------------------------
    def _execute(self, checked, rec: CommandRecord, t_finish_wall: float):
        st, cfg, clock = self.stages, self.config, self.clock
        try:
            run = st.robot.start(checked)
        except (ExecutionError, StageUnavailable) as exc:
            rec.refused = f"{type(exc).__name__}: {exc}"
            self.info(f"the robot refused the plan: {exc}")
            self.say(self._message("loop.refused", exc))
            return None
        self.info(f"executing {len(checked.plan.steps)} steps on {st.robot.name}")
        self.events.emit("execution_start", clock.now(), steps=len(checked.plan.steps))
        t_start = clock.now()
        last_frame = last_person = t_start
        frame_every = cfg.camera_timeout_s / 3.0
        frame = None
        try:
            while not run.done:
                now = clock.now()
                reason = None
                for utt in st.speech.poll(now):
                    self.info(f"heard: {utt.text!r}")
                    if any(e.kind == "stop" for e in parse_utterance(utt)):
                        reason = "stop word"
                while not self._inbox.empty():
                    if self._inbox.get_nowait() == "stop":
                        reason = "stop button"
                if reason is None and now - last_frame >= frame_every:
                    try:
                        frame = st.camera.read_watch()
                        last_frame = clock.now()
                    except (StaleFrame, FrameTimeout):
                        pass  # no new frame this time: the camera timeout below decides
                    except NvpHriError as exc:
                        reason = f"camera lost ({exc})"
                if reason is None and clock.now() - last_frame > cfg.camera_timeout_s:
                    reason = f"no camera frame for {cfg.camera_timeout_s:.1f} s"
                if reason is None and frame is not None:
                    try:
                        person = self._operator(frame)
                    except PerceptionError:
                        person = None
                    frame = None  # a frame is looked at once
                    if person is not None:
                        last_person = clock.now()
                        if self.config.person_keep_out:
                            self.envelope.set_person(person.joints)
                            reason = self._person_in_the_way(checked)
                if reason is None and clock.now() - last_person > cfg.person_timeout_s:
                    reason = f"operator out of view for {cfg.person_timeout_s:.1f} s"
                if reason is not None and rec.stop_reason is None:
                    st.robot.stop()
                    rec.stop_reason = reason
                    self.report.stops.append((now, reason))
                    self.events.emit("stop", now, reason=reason)
                    self.info(f"stop: {reason}")
                run.wait(cfg.tick_s)
        except KeyboardInterrupt:
            st.robot.stop()
            rec.stop_reason = "Ctrl-C"
            run.wait(5.0)
            raise
        result = run.wait()
        clock.ran(result.duration_s)
        rec.result = result.to_dict()
        first_ms = (_ms(result.first_command_wall - t_finish_wall) if result.first_command_wall is not None else None)
        self.events.emit("execution", clock.now(), result=rec.result, finish_to_first_command_ms=first_ms)
        self.info(f"done: {'ok' if result.ok else result.failure}")
        if not result.ok and not result.stopped:
            self.say(self._message("loop.arm_stopped", result.failure))
        return result

    def _person_in_the_way(self, checked) -> str | None:
        """The operator (padded) now overlaps the plan's path: conservative, the whole plan counts."""
        start = checked.start_tcp
        verdict = self.envelope.check(checked.plan, start, start, self.stages.robot.home_tcp, moving=True,
                                      body_reach=body_reach(checked.verdict))
        hits = [r for r in verdict.reasons if "operator" in r]
        return f"operator in the arm's path ({hits[0]})" if hits else None
