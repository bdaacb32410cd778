"""Stage 6: the cross-check of a plan against the scene before anything moves."""

from .crosscheck import CheckedPlan, Collision, CrossCheckConfig, Verdict, approve, cross_check

__all__ = ["CheckedPlan", "Collision", "CrossCheckConfig", "Verdict", "approve", "cross_check"]
