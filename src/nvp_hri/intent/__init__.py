"""Fusion of verbal command events with pointing into an executable intent."""

from .fusion import (
    ACTIONS_NEEDING_TARGET,
    STATES,
    FusionUpdate,
    Intent,
    IntentFuser,
    IntentStep,
    Metrics,
)

__all__ = [
    "ACTIONS_NEEDING_TARGET", "STATES", "FusionUpdate", "Intent", "IntentFuser", "IntentStep", "Metrics",
]
