"""What an interaction loop tells its observers (records, operator view, 3D log, spoken feedback).

A loop (the simulated :class:`~nvp_hri.app.session.DemoSession`, or the live loop) calls every
observer with an :class:`Event` as things happen. Observers must be quick and must not raise; an
observer that fails is reported once on stderr and dropped, so feedback can never stop the robot's
loop.

Event kinds and their ``data`` (JSON-able fields; times are seconds on the session clock):

===============  ===============================================================================
``run_start``    ``scenario``, ``seed`` (simulation), ``participant`` (dict or None)
``scene``        ``segment``, ``gamma`` (list of Γ dicts); live objects: ``frame`` (RGBDFrame),
                 ``scene`` (Scene)
``frame``        one camera frame: ``target`` (the highlighted Γ index or None), ``action``
                 (the action waiting for a target or None), ``state``; live objects: ``skeleton``
                 (base frame), ``ray`` (the tracker's PointingRay of this frame, or None)
``target``       the highlighted target changed: ``target``, ``previous``, ``action``
``utterance``    ``text``, ``t_start``, ``t_end``, ``source`` ("speech", "button"), ``state``,
                 ``prompt``
``approval``     ``action``, ``target`` (the slot the approval word locked)
``stop``         a stop word or button
``intent``       ``intent`` (Intent.to_dict()); live objects: ``intent_obj``
``plan``         ``attempts`` (verdict per attempt), ``ok``, ``plan`` (Plan.to_dict() or None);
                 live objects: ``verdict`` (Verdict of the plan that will run)
``execution_start`` ``steps``
``execution``    ``result`` (ExecutionResult.to_dict())
``run_end``      ``success``, ``failure``, ``interaction_s``, ``target_correct``, ``latency_ms``
===============  ===============================================================================

``state`` is the command sequence's: ``action`` (waiting for an action word), ``target`` (an
action needs an object and none is highlighted), ``approval`` (one is highlighted: say
"confirm"), ``finish`` (say "done"), ``executing``, ``idle``.
"""

from __future__ import annotations

import sys
from collections.abc import Callable
from dataclasses import dataclass, field

STATES = ("action", "target", "approval", "finish", "executing", "idle")


@dataclass(frozen=True)
class Event:
    kind: str
    t: float  # seconds on the session clock
    data: dict = field(default_factory=dict)  # JSON-able
    objects: dict = field(default_factory=dict, repr=False)  # live Python objects (frames, scenes...)


Observer = Callable[[Event], None]


class EventBus:
    """Calls every observer in turn; an observer that raises is reported once and dropped."""

    def __init__(self, observers=()):
        self.observers: list[Observer] = list(observers)

    def __bool__(self) -> bool:
        return bool(self.observers)

    def add(self, observer: Observer) -> None:
        self.observers.append(observer)

    def emit(self, kind: str, t: float, objects: dict | None = None, **data) -> None:
        if not self.observers:
            return
        event = Event(kind, float(t), data, objects or {})
        for obs in list(self.observers):
            try:
                obs(event)
            except Exception as exc:  # feedback must never stop the loop
                print(f"nvp-hri: observer {obs!r} failed on {kind!r} and is switched off: "
                      f"{type(exc).__name__}: {exc}", file=sys.stderr)
                self.observers.remove(obs)


def sequence_state(intent, highlighted: int | None) -> str:
    """The state of the command sequence from the intent so far and the highlighted target."""
    if intent is None or not intent.steps:
        return "action"
    if any(s.needs_target and s.approved_at is None for s in intent.steps):
        return "approval" if highlighted is not None else "target"
    return "finish"
