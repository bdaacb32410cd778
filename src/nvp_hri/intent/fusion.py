"""Fuse timed command events with pointing into an :class:`Intent` (the paper's H(I_a, I_t, lambda)).

The target of a step is the object pointed at when the approval word was said, not when the action
word was said: the operator says "pick this", moves the arm onto the object, then says "confirm".
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from ..errors import ConfigError, InputFileError
from ..language.grammar import CommandEvent, Utterance, parse_utterance
from ..language.vocabulary import ACTIONS, SPEEDS

ACTIONS_NEEDING_TARGET = frozenset({"pick", "place", "pour"})
STATES = ("idle", "awaiting_target", "awaiting_finish", "stopped")

_NEXT = object()  # prompt sentinel: tell the user the next missing part
#: Recogniser confidence below which the fusion asks "is that right?" before it applies the words.
CONFIRM_BELOW = 0.6


@dataclass(frozen=True)
class IntentStep:
    """One action of a command; ``direction`` is a unit vector in the base frame (only for "move")."""

    action: str
    target: int | None
    needs_target: bool
    approved_at: float | None  # seconds, session clock: when the approval word bound the target
    direction: tuple[float, float, float] | None = None


@dataclass(frozen=True)
class Metrics:
    """Metric references of a command: pour tilt in degrees, speed name, move distance in metres."""

    angle_deg: float | None = None
    speed: str | None = None
    distance_m: float | None = None


@dataclass(frozen=True)
class Intent:
    """A fused command; ``t_finish`` is the session time (s) of the finish word, None until finished."""

    steps: tuple[IntentStep, ...]
    metrics: Metrics
    complete: bool
    missing: tuple[str, ...] = ()
    t_finish: float | None = None

    def to_dict(self) -> dict:
        """JSON-able dict; :meth:`from_dict` reads it back."""
        return {
            "steps": [
                {
                    "action": s.action,
                    "target": s.target,
                    "needs_target": s.needs_target,
                    "approved_at": s.approved_at,
                    "direction": None if s.direction is None else list(s.direction),
                }
                for s in self.steps
            ],
            "metrics": {"angle_deg": self.metrics.angle_deg, "speed": self.metrics.speed,
                        "distance_m": self.metrics.distance_m},
            "complete": self.complete,
            "missing": list(self.missing),
            "t_finish": self.t_finish,
        }

    @classmethod
    def from_dict(cls, d: Any) -> Intent:
        """Validate and build; a bad field raises :class:`InputFileError` that names it.

        The message starts with the field path, e.g. "intent.steps[1].action: unknown action 'fly'".

        Required: ``steps``, ``metrics``, ``complete`` and each step's ``action``; other keys may be
        left out (None / empty), unknown keys are refused so that typos do not pass silently.
        """
        # "prompts" is what `nvp-hri parse` adds beside the intent: read, not used, so its output composes.
        _keys(d, "intent", {"steps", "metrics", "complete"}, {"missing", "t_finish", "prompts"})
        if not isinstance(d["steps"], list):
            raise InputFileError("intent.steps: expected a list of steps")
        steps = tuple(_step_from_dict(s, f"intent.steps[{k}]") for k, s in enumerate(d["steps"]))
        m = d["metrics"]
        _keys(m, "intent.metrics", set(), {"angle_deg", "speed", "distance_m"})
        angle = _number(m.get("angle_deg"), "intent.metrics.angle_deg")
        if angle is not None and not 0 < angle <= 180:
            raise InputFileError(f"intent.metrics.angle_deg: {angle} is outside (0, 180] degrees")
        speed = m.get("speed")
        if speed is not None and (not isinstance(speed, str) or speed not in SPEEDS):
            raise InputFileError(f"intent.metrics.speed: unknown speed {speed!r} (one of {sorted(SPEEDS)})")
        distance = _number(m.get("distance_m"), "intent.metrics.distance_m")
        if distance is not None and distance <= 0:
            raise InputFileError(f"intent.metrics.distance_m: {distance} must be a positive length in metres")
        if not isinstance(d["complete"], bool):
            raise InputFileError("intent.complete: expected true or false")
        missing = d.get("missing") or []
        if not isinstance(missing, list) or not all(isinstance(x, str) for x in missing):
            raise InputFileError("intent.missing: expected a list of strings")
        if d["complete"] and (missing or not steps):
            raise InputFileError("intent.complete: true, but the intent has no steps or lists missing parts")
        return cls(steps, Metrics(angle, speed, distance), d["complete"], tuple(missing),
                   _number(d.get("t_finish"), "intent.t_finish"))


def _keys(d: Any, where: str, required: set[str], optional: set[str]) -> None:
    if not isinstance(d, dict):
        raise InputFileError(f"{where}: expected an object")
    absent, unknown = sorted(required - d.keys()), sorted(d.keys() - required - optional)
    if absent:
        raise InputFileError(f"{where}.{absent[0]}: missing")
    if unknown:
        raise InputFileError(f"{where}.{unknown[0]}: unknown field")


def _number(value: Any, where: str) -> float | None:
    if value is None:
        return None
    try:
        ok = not isinstance(value, bool) and isinstance(value, (int, float)) and math.isfinite(value)
    except OverflowError:  # an integer too large for a float
        ok = False
    if not ok:
        raise InputFileError(f"{where}: expected a finite number, got {str(value)[:40]!r}")
    return float(value)


def _step_from_dict(s: Any, where: str) -> IntentStep:
    _keys(s, where, {"action"}, {"target", "needs_target", "approved_at", "direction"})
    if not isinstance(s["action"], str) or s["action"] not in ACTIONS:
        raise InputFileError(f"{where}.action: unknown action {s['action']!r} (one of {sorted(ACTIONS)})")
    target = s.get("target")
    if target is not None and (isinstance(target, bool) or not isinstance(target, int) or target < 0):
        raise InputFileError(f"{where}.target: expected a scene object index >= 0 or null, got {target!r}")
    needs = s.get("needs_target", s["action"] in ACTIONS_NEEDING_TARGET or target is not None)
    if not isinstance(needs, bool):
        raise InputFileError(f"{where}.needs_target: expected true or false")
    direction = s.get("direction")
    if direction is not None:
        if not isinstance(direction, (list, tuple)) or len(direction) != 3:
            raise InputFileError(f"{where}.direction: expected [x, y, z] or null")
        direction = tuple(_number(c, f"{where}.direction") for c in direction)
        if abs(math.hypot(*direction) - 1.0) > 1e-3:
            raise InputFileError(f"{where}.direction: {list(direction)} is not a unit vector")
    approved_at = _number(s.get("approved_at"), f"{where}.approved_at")
    return IntentStep(s["action"], target, needs, approved_at, direction)


@dataclass(frozen=True)
class FusionUpdate:
    """What one event changed. ``stop`` True: the caller must halt the robot now."""

    state: str  # one of STATES
    prompt: str | None
    intent: Intent | None  # set only when a finish word completed a valid intent
    stop: bool = False
    cancelled: bool = False
    #: the candidates when the approval could not tell which object was meant (the prompt asks)
    ambiguous: tuple[int, ...] = ()
    #: the words of an utterance heard with too little confidence: held, not applied, until the
    #: person says yes (the prompt asks "is that right?")
    unsure: str | None = None


@dataclass
class _Step:
    action: str
    pointed: bool = False  # a deictic word asked for a target (matters for the optional-target actions)
    target: int | None = None
    approved_at: float | None = None
    direction: tuple[float, float, float] | None = None


@dataclass
class _Metrics:
    angle_deg: float | None = None
    speed: str | None = None
    distance_m: float | None = None


class IntentFuser:
    """Stateful fusion of command events with a pointing oracle.

    ``target_at(t, action)`` returns the index of the object pointed at at time ``t`` (seconds) for
    ``action``, or None, or an object with ``candidates`` and ``question`` when two objects are too
    close to call (:class:`nvp_hri.posture.pointing.AmbiguousTarget`): the approval then binds
    nothing and the question is the prompt; ``target_at=None`` means no camera: approvals bind slots by time only and
    their targets stay None. ``holding`` (settable) says the robot already holds an object.

    ``choose(question, choice, action)`` (settable) answers "which one?" by voice: given the
    pending :class:`~nvp_hri.posture.pointing.AmbiguousTarget`, a choice event's value ("left",
    "right", "nearer", "farther", a colour word, ("number", N)) and the step's action, it returns the
    object meant, or None when the answer does not pick one out. The answer binds the step as the
    approval would have, at the approval's time; pointing again and confirming still works.

    Ask, don't drop: an utterance whose ``confidence`` is below ``confirm_below`` is held and asked
    about ("I heard 'pick this' — is that right?"). A sure yes (an approval word) applies it as it
    was said, its approval at the time it was said; a sure no ("no", "cancel", "never mind") drops
    it alone; anything else drops it and is taken as said (saying the command again is the
    repeat). A stop is never held. So a low-confidence approval never locks a target by itself.

    ``language``: the language pack whose prompts the fuser speaks (None: English); each utterance is
    parsed by the pack it names.
    """

    def __init__(
        self,
        target_at: Callable[[float, str], int | None] | None = None,
        *,
        holding: bool = False,
        default_pour_angle_deg: float = 90.0,
        default_move_distance_m: float = 0.10,
        max_steps: int = 4,
        confirm_below: float = CONFIRM_BELOW,
        language: str | None = None,
    ) -> None:
        if not 0 < default_pour_angle_deg <= 180:
            raise ConfigError("IntentFuser.default_pour_angle_deg must be in (0, 180] degrees")
        if not default_move_distance_m > 0:
            raise ConfigError("IntentFuser.default_move_distance_m must be a positive length in metres")
        if max_steps < 1:
            raise ConfigError("IntentFuser.max_steps must be >= 1")
        self.target_at = target_at
        self.holding = holding
        self.default_pour_angle_deg = float(default_pour_angle_deg)
        self.default_move_distance_m = float(default_move_distance_m)
        self.max_steps = max_steps
        if not 0 <= confirm_below <= 1:
            raise ConfigError("IntentFuser.confirm_below must be a confidence in [0, 1]")
        self.confirm_below = float(confirm_below)
        from ..language.packs import language_pack

        self.pack = language_pack(language)  # its prompts; utterances are parsed by their own pack
        self.choose: Callable[[Any, Any, str], int | None] | None = None
        self.reset()

    def reset(self) -> None:
        """Forget the sequence so far (``holding`` is the caller's and is kept)."""
        self._steps: list[_Step] = []
        self._metrics = _Metrics()
        self._stopped = False
        self._asked: tuple[int, Any, float] | None = None  # (step, question, approval time) awaiting "which one"
        self._unsure: Utterance | None = None  # heard with low confidence, awaiting yes / no

    # -- requirements -------------------------------------------------------------------------
    def _held_before(self, k: int) -> bool:
        held = self.holding
        for step in self._steps[:k]:
            if step.action == "pick":
                held = True
            elif step.action in ("place", "give", "drop"):
                held = False  # pour keeps the container in hand; home and move do not change the grip
        return held

    def _needs_target(self, k: int) -> bool:
        step = self._steps[k]
        if step.action in ACTIONS_NEEDING_TARGET:
            return True
        if step.action == "give":
            return step.pointed or not self._held_before(k)
        return step.action == "move" and step.pointed

    def _missing(self) -> list[str]:
        if not self._steps:
            return [self.pack.message("no_action")]
        missing = []
        for k, step in enumerate(self._steps):
            if step.action in ("place", "pour") and not self._held_before(k):
                verb = self.pack.message(f"verb.{step.action}")
                missing.append(self.pack.message("hold_first", action=step.action, verb=verb))
            if self._needs_target(k) and step.approved_at is None:
                missing.append(self.pack.message(f"slot.{step.action}"))
            elif step.action == "move" and step.direction is None and not self._needs_target(k):
                missing.append(self.pack.message("no_direction"))
        return missing

    def _state(self) -> str:
        if not self._steps:
            return "stopped" if self._stopped else "idle"
        waiting = any(self._needs_target(k) and s.approved_at is None for k, s in enumerate(self._steps))
        return "awaiting_target" if waiting else "awaiting_finish"

    def _update(self, prompt: Any = _NEXT, **kw: Any) -> FusionUpdate:
        if prompt is _NEXT:
            missing = self._missing() if self._steps else []
            prompt = _sentence(missing[0]) if missing else None
        return FusionUpdate(self._state(), prompt, kw.pop("intent", None), **kw)

    def current(self) -> Intent:
        """The intent so far; ``complete`` is False (only :meth:`feed` of a finish word completes one)."""
        return self._intent(False, None)

    def in_hand(self, carried: int | None = None) -> frozenset:
        """Γ indices that are, or will be, in the gripper (picked or handed over in this sequence,
        plus ``carried``): such an object cannot also be where the next action goes."""
        taken = {s.target for s in self._steps if s.action in ("pick", "give")}
        taken.add(carried)
        return frozenset(taken - {None})

    def _intent(self, complete: bool, t_finish: float | None) -> Intent:
        steps = tuple(
            IntentStep(s.action, s.target, self._needs_target(k), s.approved_at, s.direction)
            for k, s in enumerate(self._steps)
        )
        m = self._metrics
        angle = m.angle_deg
        if angle is None and any(s.action == "pour" for s in steps):
            angle = self.default_pour_angle_deg
        distance = m.distance_m
        if distance is None and any(s.action == "move" and s.direction is not None for s in steps):
            distance = self.default_move_distance_m
        missing = () if complete else tuple(self._missing())
        return Intent(steps, Metrics(angle, m.speed, distance), complete, missing, t_finish)

    # -- events -------------------------------------------------------------------------------
    def feed(self, event: CommandEvent) -> FusionUpdate:
        """Apply one event and say what to tell the user."""
        kind = event.kind
        if kind == "stop":
            self.reset()
            self._stopped = True
            return self._update(self.pack.message("stopping"), stop=True)
        if kind == "cancel":
            self.reset()
            return self._update(self.pack.message("cancelled"), cancelled=True)
        if kind == "action":
            if len(self._steps) >= self.max_steps:
                return self._update(self.pack.message("too_many", n=self.max_steps, words=event.words))
            self._stopped = False
            self._steps.append(_Step(str(event.value)))
            return self._update()
        if not self._steps and kind in ("deictic", "approval", "direction", "finish"):
            return self._update(_sentence(self.pack.message("no_action")))
        if kind == "deictic":
            return self._deictic(event)
        if kind == "approval":
            return self._approve(event)
        if kind == "direction":
            return self._direction(event)
        if kind == "metric":
            return self._metric(event)
        if kind == "finish":
            return self._finish(event)
        if kind == "choice":
            return self._choice(event)
        return self._update()  # connectors: steps chain on action words anyway

    def feed_utterance(self, utt: Utterance) -> list[FusionUpdate]:
        """Parse and feed ``utt``; a stop anywhere in it wins and nothing else of it is applied."""
        events = parse_utterance(utt)
        stops = [e for e in events if e.kind == "stop"]
        if stops:
            self._unsure = None
            return [self.feed(stops[0])]
        sure = utt.confidence >= self.confirm_below
        if self._unsure is not None and events:
            kinds = {e.kind for e in events}
            if kinds <= {"approval", "cancel"} and not sure:
                return [self._update(self.pack.message("unsure_again", question=self._question(self._unsure)),
                                     unsure=self._unsure.text)]
            held, self._unsure = self._unsure, None
            if kinds == {"approval"}:
                return [self.feed(e) for e in parse_utterance(held)] or [self._update()]
            if kinds == {"cancel"}:
                return [self._update(self.pack.message("dropped", text=held.text))]
            # anything else: the held words are dropped and these are taken as said
        if events and not sure:
            self._unsure = utt
            return [self._update(self._question(utt), unsure=utt.text)]
        return [self.feed(e) for e in events]

    def _question(self, utt: Utterance) -> str:
        return self.pack.message("unsure", text=utt.text)

    @property
    def unsure(self) -> str | None:
        """The words held for a yes / no, or None."""
        return None if self._unsure is None else self._unsure.text

    def _deictic(self, event: CommandEvent) -> FusionUpdate:
        k = len(self._steps) - 1
        step = self._steps[k]
        # "it" names a new object only as the first step's object ("pick it up"); later it is the
        # carried object ("put it there", "pour it").
        first_object = k == 0 and (step.action == "pick"
                                   or (step.action == "give" and not self._held_before(0)))
        if step.action not in ("home", "drop") and (event.value != "it" or first_object):
            step.pointed = True
        return self._update()

    def _approve(self, event: CommandEvent) -> FusionUpdate:
        waiting = [k for k, s in enumerate(self._steps) if self._needs_target(k) and s.approved_at is None]
        if not waiting:
            return self._update(self.pack.message("nothing_to_confirm"))
        step = self._steps[waiting[0]]
        if self.target_at is not None:
            target = self.target_at(event.t, step.action)
            if target is None:
                return self._update(self.pack.message("not_seen"))
            if not isinstance(target, numbers.Integral):  # two candidates too close to call: ask
                self._asked = (waiting[0], target, event.t)
                return self._update(self._which(target), ambiguous=tuple(target.candidates))
            step.target = int(target)
        step.approved_at = event.t
        self._asked = None
        return self._update()

    def _which(self, question) -> str:
        """The "which one?" question in this fuser's language (the tracker asks it in English)."""
        axis = getattr(question, "axis", None)
        return self.pack.message(f"which.{axis}") if axis else question.question

    def _choice(self, event: CommandEvent) -> FusionUpdate:
        """ "The left one", "the red one", "number two": the answer to a pending "which one?"."""
        if self._asked is None:  # "pour it into the blue one": nothing was asked, nothing to answer
            return self._update()
        k, question, t = self._asked
        if k >= len(self._steps) or self.choose is None:
            self._asked = None
            return self._update()
        step = self._steps[k]
        chosen = self.choose(question, event.value, step.action)
        if chosen is None:
            return self._update(self.pack.message("which_unclear", words=event.words, question=self._which(question)))
        step.target, step.approved_at = int(chosen), t
        self._asked = None
        return self._update()

    def _direction(self, event: CommandEvent) -> FusionUpdate:
        step = self._steps[-1]
        if step.action != "move":
            return self._update()
        new = tuple(float(c) for c in event.value)
        if step.direction is not None:  # "move up and left" combines into a diagonal
            summed = tuple(a + b for a, b in zip(step.direction, new))
            norm = math.hypot(*summed)
            if norm > 1e-9:
                new = tuple(c / norm for c in summed)
        step.direction = new
        return self._update()

    def _metric(self, event: CommandEvent) -> FusionUpdate:
        if event.unit == "speed":
            self._metrics.speed = str(event.value)
        elif event.unit == "deg":
            if not 0 < float(event.value) <= 180:
                return self._update(self.pack.message("bad_angle", words=event.words))
            self._metrics.angle_deg = float(event.value)
        elif event.unit == "m":
            if not float(event.value) > 0:
                return self._update(self.pack.message("bad_distance", words=event.words))
            self._metrics.distance_m = float(event.value)
        return self._update()

    def _finish(self, event: CommandEvent) -> FusionUpdate:
        missing = self._missing()
        if missing:
            return self._update(self.pack.message("not_yet", missing="; ".join(missing)))
        intent = self._intent(True, event.t)
        self.reset()
        return self._update(None, intent=intent)


def _sentence(text: str) -> str:
    return text[0].upper() + text[1:] + ("" if text.endswith(".") else ".")  # Hangul has no case: unchanged
