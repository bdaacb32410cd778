"""The simulated operator's part of a scenario: when to point at what, what to say, and how a person
who watches the feedback reacts to it.

An :class:`OperatorScript` plays one scenario in a :class:`~nvp_hri.sim.cell.SimCell` on the
interaction loop's clock. It is three things to the loop, all on the same script:

* a **pose source** — :meth:`skeleton` is the operator's 3D skeleton (camera frame) at a frame's
  time, for the ``skeleton`` pose backend;
* a **listener** — :meth:`listen` / :meth:`poll` / :meth:`exhausted`, the speech stage's
  interface: the scenario's utterances, each delivered once its end time has passed;
* an **observer** of the loop's events (:meth:`observe`), as a person looks at the operator view:
  it sees Γ and what is highlighted, and re-aims when the highlight has not been the object meant
  for a reaction time (``OperatorConfig.reaction_s``; a one-frame flicker goes unanswered, as it
  would by a person), or points again when the system asks "which one?".

Times are seconds on the loop's clock; a command sequence's cues are relative to the moment the loop
starts listening. The cell's ground truth is read here to decide what the operator means (the roles,
the aim points) and to score which Γ index was meant; no stage of the chain reads it.
"""

from __future__ import annotations

import numpy as np

from ..errors import NvpHriError
from ..language.grammar import Utterance, parse_utterance
from ..scene import Scene
from .scenarios import Cue, Scenario

#: The simulated camera's frame rate (Hz): the operator's skeleton is sampled at this rate.
CAMERA_FPS = 30.0


class NoObjectForRole(NvpHriError):
    """The layout has no visible object of the kind a scenario's role needs."""


def choose_roles(scenario: Scenario, cell, rng: np.random.Generator) -> dict:
    """The object (:class:`~nvp_hri.sim.cell.SimObject`) the operator means for each of the
    scenario's roles, drawn from what the camera sees (≥ 250 px) and, for an unknown object, what
    the gripper can open around."""
    chosen: dict = {}
    opening = cell.config.gripper_max_opening
    _, _, gt = cell.render()
    ids, counts = np.unique(gt, return_counts=True)
    visible = {int(i) for i, n in zip(ids, counts) if n >= 250}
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
            raise NoObjectForRole(f"seed {cell.seed}: no {kind} on the table for role {role}")
        chosen[role] = pool[int(rng.integers(len(pool)))]
    return chosen


def intended_index(scene: Scene, cell, obj, max_offset_m: float = 0.06) -> int | None:
    """The Γ index whose box centre is nearest (in x, y) the true centre of the cell's object
    ``obj``, or None when none is within ``max_offset_m`` (scoring only)."""
    lo, hi = cell.aabb(obj.body)
    c = (lo + hi) / 2
    best = min(scene.objects, key=lambda o: np.linalg.norm(o.box_center[:2] - c[:2]), default=None)
    if best is None or np.linalg.norm(best.box_center[:2] - c[:2]) > max_offset_m:
        return None
    return best.index


class OperatorScript:
    """One scenario played by a :class:`~nvp_hri.sim.operator.SimulatedOperator` (see the module
    docstring). ``arm``: the cell's simulated arm (what it holds decides which Γ index a held
    object's role has)."""

    def __init__(self, cell, scenario: Scenario, operator, roles: dict, arm=None, tick_s: float = 1 / CAMERA_FPS):
        self.cell, self.scenario, self.operator, self.roles, self.arm = cell, scenario, operator, roles, arm
        self.tick_s = float(tick_s)
        self.segment = -1
        #: Re-aims after seeing the wrong highlight, and re-pointings after "which one?", over the run.
        self.corrections = 0
        #: Per command sequence: the role pointed at when each approval word was said.
        self.slots: list[list[str | None]] = []
        #: Per command sequence: the Γ index each role means in that sequence's scene.
        self.intended: list[dict] = []
        self._begin(0.0)
        self.segment = -1

    # -- the listener's interface -----------------------------------------------------------------
    def more(self) -> bool:
        """Whether the script has another command sequence."""
        return self.segment + 1 < len(self.scenario.segments)

    #: Why nothing more will be said, once :meth:`more` is False.
    ended = "the operator's script is over"

    def listen(self, now: float) -> None:
        """The system listens from ``now``: the operator starts the next command sequence."""
        if not self.more():
            return
        self.segment += 1
        self._begin(now)
        self.slots.append([])
        self.intended.append(dict(self._intended))

    def exhausted(self, now: float) -> bool:
        """Everything of this sequence has been said and done (its last cue ended 0.2 s ago)."""
        return now - self._t0 > self._duration + self._delay

    def poll(self, now: float) -> list[Utterance]:
        """The utterances whose end has passed by ``now``, each once."""
        self._now = now
        t = now - self._t0
        out = []
        for k, c in enumerate(self._cues):
            if not c.say or k in self._fired or c.at + self._delay + c.dur > t:
                continue
            self._fired.add(k)
            said = c.at + self._delay
            self._last_said = (c, said)
            lang = self.scenario.language
            if any(e.kind == "approval" for e in parse_utterance(Utterance(c.say, 0.0, c.dur, language=lang))):
                # An approval heard now may have been said while pointing at the previous object.
                self._approved_before = self._approved
                self._approved = self._approved or not self._point_log or self._point_log[-1][0] <= said
                self.slots[-1].append(self._role_at(said))
            out.append(Utterance(c.say, self._t0 + said, self._t0 + said + c.dur, language=lang))
        return out

    def close(self) -> None: ...

    # -- the pose source ------------------------------------------------------------------------------
    def skeleton(self, frame):
        """The operator's skeleton (camera frame) at ``frame.timestamp`` on the loop's clock."""
        now = frame.timestamp
        op, ocfg = self.operator, self.operator.cfg
        t = now - self._t0
        new_gesture = self._new_gesture_next
        self._new_gesture_next = False
        for k, c in enumerate(self._cues):
            if c.point is not None and k not in self._fired and c.at + self._delay <= t:
                self._fired.add(k)
                self._prev_point = self._aim_of(self._point_role)
                self._point_role = None if c.point == "none" else c.point
                self._point_since, self._gesture_corrections, self._approved = t, 0, False
                self._next_check = t + ocfg.reach_time_s + ocfg.reaction_s
                op.elbow_raise, op.aim_offset = 0.0, np.zeros(3)
                self._point_log.append((t, self._point_role))
                new_gesture = True
        aim = self._aim_of(self._point_role)
        if aim is not None and self._prev_point is not None and t - self._point_since < ocfg.reach_time_s:
            aim = self._prev_point + (t - self._point_since) / ocfg.reach_time_s * (aim - self._prev_point)
        # What the operator has been shown: a person reacts to a highlight that stayed wrong (another
        # object, or none) for a reaction time, not to a single 33 ms frame.
        action, shown = self._seen
        meant = self._intended.get(self._point_role)
        if not action or shown == meant:
            self._wrong_since = None
        elif self._wrong_since is None:
            self._wrong_since = t
        if ocfg.uses_feedback and aim is not None and not self._approved and t >= self._next_check:
            # The operator keeps an eye on the highlight until the approval word is out.
            self._next_check = t + self.tick_s
            wrong_for = t - self._wrong_since if self._wrong_since is not None else -1.0
            if wrong_for >= ocfg.reaction_s - 1e-9 and self._gesture_corrections < ocfg.max_corrections:
                self._gesture_corrections += 1
                self.corrections += 1
                self._delay += ocfg.reaim_s
                op.elbow_raise = min(1.0, 0.4 * self._gesture_corrections)  # point again, arm higher,
                if shown is not None and self._scene is not None and shown in self._scene:
                    op.correct_away_from(self._aim_of(self._point_role), self._scene.get(shown).box_center)
                self._point_since, self._prev_point, new_gesture = t, None, True
                self._next_check, self._wrong_since = t + ocfg.reach_time_s + ocfg.reaction_s, None
        return op.skeleton(now, aim, new_gesture=new_gesture)

    # -- the observer ---------------------------------------------------------------------------------
    def observe(self, event) -> None:
        """What the operator sees of the loop: Γ, the highlight, a "which one?" question."""
        if event.kind == "scene":
            self._scene = event.objects.get("scene")
            self._intended = self._meant(self._scene, event.data.get("carried"))
        elif event.kind == "frame":
            self._seen = (event.data.get("action"), event.data.get("target"))
        elif event.kind == "ambiguous":
            self._asked(list(event.data.get("candidates", ())))

    def _asked(self, candidates: list) -> None:
        """Asked "which one?" after an approval: point again at what it was about, away from the
        other candidate, and say the approval again."""
        ocfg = self.operator.cfg
        if self._questions >= ocfg.max_corrections or self._last_said is None:
            return
        c, said = self._last_said
        if self.slots and self.slots[-1]:
            self.slots[-1].pop()  # nothing was locked by that approval
        self._approved = self._approved_before
        self._questions += 1
        self.corrections += 1
        t = self._now - self._t0
        self._point_role = self._role_at(said) or self._point_role
        self._fired -= {j for j, cj in enumerate(self._cues) if cj.point is not None and cj.at + self._delay >= said}
        self._point_log.append((t, self._point_role))
        meant = self._intended.get(self._point_role)
        other = next((k for k in candidates if k != meant and self._scene is not None and k in self._scene), None)
        if other is not None:
            self.operator.correct_away_from(self._aim_of(self._point_role), self._scene.get(other).box_center)
        self.operator.elbow_raise = min(1.0, 0.4 * self._questions)
        self._point_since, self._prev_point = t + self.tick_s, None  # a new gesture from the next frame
        self._new_gesture_next = True
        again = ocfg.reach_time_s + ocfg.reaction_s
        self._delay += again + c.dur
        self._cues.append(Cue(t + again - self._delay, c.say, c.dur))
        self._next_check = t + again

    # -- helpers --------------------------------------------------------------------------------------
    def _begin(self, now: float) -> None:
        cues = self.scenario.segments[self.segment] if 0 <= self.segment < len(self.scenario.segments) else ()
        self._t0, self._now = now, now
        self._cues = list(cues)  # a "which one?" question adds a repeated approval
        self._duration = max((c.at + (c.dur if c.say else 0.0) for c in cues), default=0.0) + 0.2
        self._delay = 0.0  # added to every cue still to come, by the operator's corrections
        self._fired: set[int] = set()
        self._point_log: list[tuple[float, str | None]] = []
        self._point_role, self._point_since, self._prev_point = None, 0.0, None
        self._next_check, self._gesture_corrections = 0.0, 0
        self._approved = self._approved_before = False
        self._questions = 0
        self._last_said = None
        self._new_gesture_next = False
        self._seen: tuple = (None, None)
        self._wrong_since: float | None = None  # since when (s, sequence time) the highlight is wrong
        if not hasattr(self, "_scene"):
            self._scene, self._intended = None, {}

    def _meant(self, scene: Scene | None, carried: int | None) -> dict:
        if scene is None:
            return {}
        held = getattr(self.arm, "held_body", None)
        return {role: carried if carried is not None and o.body == held else intended_index(scene, self.cell, o)
                for role, o in self.roles.items()}

    def _role_at(self, said: float) -> str | None:
        return next((r for pt, r in reversed(self._point_log) if pt <= said), None)

    def _aim_of(self, role: str | None):
        if role is None:
            return None
        lo, hi = self.cell.aabb(self.roles[role].body)
        return (lo + hi) / 2
