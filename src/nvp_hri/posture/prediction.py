"""Pose on fewer frames: run the pose model on every ``stride``-th camera frame and predict the
operator's joints on the frames between.

MediaPipe Pose is most of the pointing loop's time per frame (docs/pointing.md#speed-the-model-on-fewer-frames). People's
arms move slowly next to 30 FPS, and the tracker locks the target from a weighted mean over
~0.5 s of frames, so a skeleton predicted from the last two pose runs serves the frames between
them. ``predict="velocity"`` extrapolates each joint at its velocity between the last two runs;
``"hold"`` repeats the last run's joints. Either way a prediction is never made further than
``max_gap_s`` past the last run: then the model runs on the frame whatever the stride says.

The skeletons handed on carry the frame's timestamp, as a model run on that frame would.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from ..errors import ConfigError
from .pose import PersonChoice
from .skeleton import Skeleton

PREDICTIONS = ("velocity", "hold")


@dataclass
class JointPredictor:
    """Each joint's position (the skeletons' frame, metres) at a time (s) near the last observation."""

    predict_mode: str = "velocity"
    max_gap_s: float = 0.2

    def __post_init__(self) -> None:
        if self.predict_mode not in PREDICTIONS:
            raise ConfigError(f"pose prediction: expected one of {', '.join(PREDICTIONS)}, got {self.predict_mode!r}")
        if not 0 < self.max_gap_s <= 2.0:
            raise ConfigError(f"pose prediction: max_gap_s must be in (0, 2] s, got {self.max_gap_s!r}")
        self._last: Skeleton | None = None
        self._before: Skeleton | None = None

    def observe(self, skeleton: Skeleton | None) -> None:
        """A skeleton the model gave (None: nobody in view, which ends the prediction)."""
        if skeleton is None:
            self._last = self._before = None
            return
        if self._last is not None and skeleton.frame != self._last.frame:
            raise ConfigError("JointPredictor: skeletons in different frames")
        self._before, self._last = self._last, skeleton

    def predict(self, t: float) -> Skeleton | None:
        """The skeleton at ``t``; None when there is no observation within ``max_gap_s`` before it."""
        last = self._last
        if last is None or not 0.0 <= t - last.timestamp <= self.max_gap_s:
            return None
        joints = dict(last.joints)
        before = self._before
        dt_obs = 0.0 if before is None else last.timestamp - before.timestamp
        if self.predict_mode == "velocity" and before is not None and 0.0 < dt_obs <= self.max_gap_s:
            ahead = (t - last.timestamp) / dt_obs
            for name, p in last.joints.items():
                q = before.joints.get(name)
                if q is not None and np.all(np.isfinite(q)) and np.all(np.isfinite(p)):
                    joints[name] = p + ahead * (p - q)
        return Skeleton(joints, last.frame, t)


class StridedPose:
    """The pose stage with the model on every ``stride``-th frame (``stride`` 1: every frame) and
    :class:`JointPredictor` between. ``runs`` / ``predicted``: frames of each kind so far."""

    def __init__(self, inner, stride: int = 2, predict: str = "velocity", max_gap_s: float = 0.2):
        if isinstance(stride, bool) or not isinstance(stride, int) or not 1 <= stride <= 8:
            raise ConfigError(f"pose stride: expected an integer in 1..8, got {stride!r}")
        self.inner, self.stride = inner, stride
        self.name = getattr(inner, "name", "?")
        self.predictor = JointPredictor(predict, max_gap_s)
        self.runs = self.predicted = 0
        self._frames = 0
        self._status = "no frame yet"

    def operator(self, frame) -> PersonChoice:
        """As the wrapped stage's ``operator``: the model's answer on its frames, a prediction between."""
        k, self._frames = self._frames, self._frames + 1
        if k % self.stride:
            skel = self.predictor.predict(frame.timestamp)
            if skel is not None:
                self.predicted += 1
                return PersonChoice(skel, 0, 1, f"{self._status} (predicted between pose runs)")
        choice = self.inner.operator(frame)
        self.runs += 1
        self._status = choice.status
        skel = choice.skeleton
        # The model's skeleton at the frame's time: the predictor's clock is the frames'.
        self.predictor.observe(None if skel is None else replace(skel, timestamp=frame.timestamp))
        if skel is None:
            self._frames = 0  # nobody in view: the model runs on the next frame, not a stride later
        return choice

    def close(self) -> None:
        self.inner.close()
