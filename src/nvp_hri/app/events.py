"""What an interaction loop tells its observers (records, operator view, 3D log, spoken feedback).

The interaction loop (:class:`~nvp_hri.app.loop.InteractionLoop`, in the demo and the live cell) calls every
observer with an :class:`Event` as things happen. Observers must be quick and must not raise; an
observer that fails is reported once on stderr and dropped, so feedback can never stop the robot's
loop.

Event kinds and their ``data`` (JSON-able fields; times are seconds on the session clock):

===============  ===============================================================================
``run_start``    ``scenario``, ``seed`` (simulation), ``participant`` (dict or None)
``aim``          how the tracker reads the operator, at the start and after each command that
                 confirmed targets (:func:`~nvp_hri.posture.pointing.aim_summary`): ``ray``,
                 ``confirmed``, ``weights``, ``leading``, ``offset_deg``, ``margin_deg``, ``text``
``scene``        ``segment`` (commands so far), ``gamma`` (list of Γ dicts), ``carried`` (the held
                 object's Γ index or None), ``segmentation_ms``, ``scene_ms``; live objects:
                 ``frame`` (RGBDFrame), ``scene`` (Scene), ``masks``
``frame``        one camera frame with the operator in view: ``target`` (the highlighted Γ index or
                 None), ``action`` (the action waiting for a target or None), ``state``,
                 ``target_ms`` (the tracker's update); live objects: ``skeleton`` (base frame),
                 ``ray`` (the tracker's PointingRay of this frame, or None)
``target``       the highlighted target changed: ``target``, ``previous``, ``action``
``utterance``    ``text``, ``t_start``, ``t_end``, ``source`` ("speech", "button"), ``state``,
                 ``prompt``, ``parse_fuse_ms``
``approval``     ``action``, ``target`` (the slot the approval word locked)
``ambiguous``    ``candidates``: the approval found two objects too close to call ("which one?")
``stop``         a stop word or button while listening; during motion with ``reason``
``intent``       ``intent`` (Intent.to_dict()), ``listened_s``; live objects: ``intent_obj``,
                 ``skeleton`` and ``ray`` of the last frame with a pointing ray
``plan``         ``attempts`` (verdict per attempt), ``ok``, ``plan`` (Plan.to_dict() or None),
                 ``plan_ms``, ``note`` or ``refused``; live objects: ``verdict`` (of the plan that
                 will run), ``scene``
``execution_start`` ``steps``
``execution``    ``result`` (ExecutionResult.to_dict()), ``finish_to_first_command_ms``
``waiting``      ``reason``: a stage in another process is gone or does not answer (the loop waits;
                 nothing moves)
``run_end``      ``success``, ``failure``, ``commands``, ``incomplete``, ``interaction_s``; a scored
                 run (the demo) adds ``target_correct``, ``targets``, ``corrections``, ``latency_ms``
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
