"""Stage 5: planning in the action language (the paper's action and trajectory constraints)."""

from ..actions import ACTIONS, Grasp, Home, Move, Plan, Pour, Release
from .base import (
                   PLANNERS,
                   Attempt,
                   Planner,
                   PlannerConfig,
                   PlanOutcome,
                   PlanRequest,
                   RobotState,
                   build_planner,
                   plan_and_check,
)

__all__ = ["ACTIONS", "PLANNERS", "Attempt", "Grasp", "Home", "Move", "Plan", "PlanOutcome", "PlanRequest",
           "Planner", "PlannerConfig", "Pour", "Release", "RobotState", "build_planner", "plan_and_check"]
