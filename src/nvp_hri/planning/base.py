"""Planner interface, the request it answers, and the plan → cross-check → re-plan loop."""

from __future__ import annotations

import time
from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from ..actions import Plan, RobotState
from ..errors import ConfigError, PlanningError, PlanRejected, ReplyRejected
from ..intent import Intent
from ..registry import build_backend
from ..safety import crosscheck as _crosscheck
from ..scene import Scene

if TYPE_CHECKING:
    from ..safety.crosscheck import CheckedPlan, CrossCheckConfig, Verdict


@dataclass(frozen=True)
class PlannerConfig:
    """Trajectory constraints shared by planners (metres, m/s, base frame)."""

    travel_margin: float = 0.05  # safe height above the tallest obstacle (plus what hangs below the TCP)
    grasp_depth: float = 0.035  # how far below an object's top the TCP closes (at most half its height)
    grasp_clearance: float = 0.02  # opening beyond the object's width before closing
    place_drop: float = 0.012  # carried object's bottom above the support when released
    pour_clearance: float = 0.05  # lowest point of the tilted object above the container's top
    handover_tcp: tuple[float, float, float] = (0.72, 0.30, 0.30)  # in front of the operator
    drop_zone: tuple[float, float] = (0.12, -0.50)  # where "drop"/"throw" lets go (a bin's place)
    speeds: dict = field(default_factory=lambda: {"slow": 0.10, "normal": 0.25, "fast": 0.25})

    def __post_init__(self) -> None:
        for name in ("travel_margin", "grasp_depth", "grasp_clearance",
                     "place_drop", "pour_clearance"):
            if getattr(self, name) < 0:
                raise ConfigError(f"PlannerConfig.{name} must be >= 0 m")


@dataclass(frozen=True)
class PlanRequest:
    intent: Intent
    scene: Scene
    state: RobotState


class Planner(ABC):
    """Turns an intent into a plan in the action language; ``feedback`` holds the verdicts of the
    previous attempts for this request (empty on the first try), so a planner can repair its plan."""

    name: str = "planner"

    @abstractmethod
    def plan(self, request: PlanRequest, feedback: list[Verdict]) -> Plan: ...


PLANNERS: dict[str, str] = {
    "grammar": "nvp_hri.planning.grammar:GrammarPlanner",
    "openai": "nvp_hri.planning.llm.openai_backend:OpenAIPlanner",
    "local": "nvp_hri.planning.llm.local:LocalPlanner",
}


def build_planner(name: str, **kwargs) -> Planner:
    """Build a planner by registered name; the backend module is imported only here."""
    return build_backend(PLANNERS, "planner", name, **kwargs)


@dataclass
class Attempt:
    plan: Plan | None
    verdict: Verdict | None
    error: str | None
    seconds: float

    def to_dict(self) -> dict:
        return {"plan": self.plan.to_dict() if self.plan else None,
                "verdict": self.verdict.to_dict() if self.verdict else None,
                "error": self.error, "seconds": round(self.seconds, 6)}


@dataclass
class PlanOutcome:
    """``planner``: the name of the planner whose plan passed; ``note`` says when a fallback ran."""

    checked: CheckedPlan
    attempts: list[Attempt]
    planner: str = ""
    note: str | None = None


def plan_and_check(planner: Planner, request: PlanRequest, check: CrossCheckConfig,
                   max_attempts: int = 4,
                   reachability: Callable[[Plan, Verdict], list[tuple[int, str]]] | None = None,
                   fallback: Planner | None = None, keep_out=()) -> PlanOutcome:
    """Plan, cross-check, and feed failures back until a plan passes or the budget is spent.

    ``reachability``: the robot's own checks of a plan that passed the cross-check, given the plan
    and its verdict (IK of every waypoint, joint limits, the safety envelope with what the held
    object sweeps); its refusals go back to the planner like collisions do.
    A reply the planner rejected itself (:class:`ReplyRejected`: malformed, outside the language)
    uses up an attempt and goes back to the planner as a verdict with that reason.
    ``fallback``: a planner that gets its own ``max_attempts`` once ``planner``'s are spent; the
    outcome's ``planner`` and ``note`` then say that it was the fallback's plan that passed.
    ``keep_out``: boxes the whole arm must stay out of (the operator's, from the envelope).
    Raises PlanRejected (with every attempt's verdict) when no attempt passes: nothing moves then.
    """
    try:
        outcome = _plan_loop(planner, request, check, max_attempts, reachability, keep_out)
    except PlanRejected as exc:
        if fallback is None:
            raise
        try:
            outcome = _plan_loop(fallback, request, check, max_attempts, reachability, keep_out)
        except PlanRejected as exc2:
            raise PlanRejected(f"{exc}; then the {fallback.name} planner: {exc2}", exc.verdicts + exc2.verdicts,
                               exc.attempts + exc2.attempts) from None
        outcome.attempts = exc.attempts + outcome.attempts
        outcome.note = f"{exc} — the {fallback.name} planner's plan ran instead"
    return outcome


def _plan_loop(planner: Planner, request: PlanRequest, check: CrossCheckConfig, max_attempts: int,
               reachability: Callable[[Plan, Verdict], list[tuple[int, str]]] | None, keep_out=()) -> PlanOutcome:
    if max_attempts < 1:
        raise ConfigError("plan_and_check: max_attempts must be >= 1")
    attempts: list[Attempt] = []
    verdicts: list[Verdict] = []
    for _ in range(max_attempts):
        t0 = time.perf_counter()
        try:
            plan = planner.plan(request, verdicts)
        except ReplyRejected as exc:
            attempts.append(Attempt(None, None, str(exc), time.perf_counter() - t0))
            verdicts.append(_crosscheck.Verdict(False, problems=(f"reply rejected: {exc}",)))
            continue
        except PlanningError as exc:
            attempts.append(Attempt(None, None, str(exc), time.perf_counter() - t0))
            break  # the planner itself says it cannot do this intent: retrying changes nothing
        state = request.state
        verdict = _crosscheck.cross_check(plan, request.scene, np.asarray(state.tcp), check, state.yaw_deg,
                                          start_tilt_deg=state.tilt_deg, start_quat=state.quat, held=state.held,
                                          start_joints=state.joints, keep_out=keep_out)
        if verdict.ok and reachability is not None:
            refused = reachability(plan, verdict)
            if refused:
                verdict = _crosscheck.Verdict(False, (), tuple(f"step {i}: {why}" for i, why in refused), verdict.segments,
                                              tuple(i for i, _ in refused), verdict.start, verdict.held, verdict.motions)
        attempts.append(Attempt(plan, verdict, None, time.perf_counter() - t0))
        if verdict.ok:
            return PlanOutcome(_crosscheck.approve(plan, verdict, request.scene), attempts,
                               planner.name)
        verdicts.append(verdict)
    reasons = attempts[-1].error or "; ".join(attempts[-1].verdict.reasons()[:4])
    raise PlanRejected(f"the {planner.name} planner found no safe plan after {len(attempts)} attempt(s): {reasons}",
                       verdicts, attempts)
