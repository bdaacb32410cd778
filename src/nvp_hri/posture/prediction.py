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

import time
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


def _check_stride(stride) -> None:
    if isinstance(stride, bool) or not isinstance(stride, int) or not 1 <= stride <= 8:
        raise ConfigError(f"pose stride: expected an integer in 1..8, got {stride!r}")


class StridedPose:
    """The pose stage with the model on every ``stride``-th frame (``stride`` 1: every frame) and
    :class:`JointPredictor` between. ``runs`` / ``predicted``: frames of each kind so far."""

    def __init__(self, inner, stride: int = 2, predict: str = "velocity", max_gap_s: float = 0.2):
        _check_stride(stride)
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


class ThreadedPose:
    """The pose stage with the model on a thread of its own: every ``stride``-th frame is handed to
    it (the newest one, when it is still busy with the last), and every frame the loop asks about
    gets the joints :class:`JointPredictor` predicts at that frame's time from the latest runs. The
    stride leaves the cores to the rest of the loop (speech, the view, records). The loop's thread never waits for the model
    (MediaPipe releases the GIL while it infers, so the two share the cores), except when there is
    nothing to predict from — the first frame, after nobody was in view, or a run more than
    ``max_gap_s`` old —: then it waits for the run in progress, at most ``wait_s``. A run's answer is
    at most about one model run old (~20 ms here), which the velocity prediction carries forward.

    The wrapped stage is called on the worker thread only. An error it raises is raised again on the
    loop's thread, at the next frame. ``runs`` / ``predicted``: frames of each kind so far.
    """

    def __init__(self, inner, stride: int = 2, predict: str = "velocity", max_gap_s: float = 0.2,
                 wait_s: float = 1.0):
        import threading

        if not 0 < wait_s <= 30:
            raise ConfigError(f"pose thread: wait_s must be in (0, 30] s, got {wait_s!r}")
        _check_stride(stride)
        self.inner, self.stride = inner, stride
        self._frames = 0
        self.name = getattr(inner, "name", "?")
        self.predictor = JointPredictor(predict, max_gap_s)
        self.wait_s = float(wait_s)
        self.runs = self.predicted = 0
        self._cv = threading.Condition()
        self._todo = None  # the frame the worker takes next (the newest; an older one is dropped)
        self._busy = False
        self._done: list = []  # (frame timestamp, PersonChoice or the exception it raised), oldest first
        self._closed = False
        self._status = "no frame yet"
        self._thread = threading.Thread(target=self._work, name="nvp-hri pose", daemon=True)
        self._thread.start()

    def _work(self) -> None:
        while True:
            with self._cv:
                while self._todo is None and not self._closed:
                    self._cv.wait()
                if self._closed:
                    return
                frame, self._todo, self._busy = self._todo, None, True
            try:
                result = self.inner.operator(frame)
            except Exception as exc:  # handed to the loop's thread, raised there
                result = exc
            with self._cv:
                self._done.append((frame.timestamp, result))
                self._busy = False
                self._cv.notify_all()

    def _take(self) -> PersonChoice | None:
        """Feed the finished runs to the predictor (the caller holds the lock); the newest run's choice."""
        latest = None
        for t, result in self._done:
            if isinstance(result, Exception):
                self._done = []
                raise result
            self.runs += 1
            self._status = result.status
            skel = result.skeleton
            self.predictor.observe(None if skel is None else replace(skel, timestamp=t))
            latest = result
        self._done = []
        return latest

    def operator(self, frame) -> PersonChoice:
        """As the wrapped stage's ``operator``: the joints predicted at this frame's time."""
        with self._cv:
            if self._closed:
                raise ConfigError("ThreadedPose: used after close()")
            latest = self._take()
            k, self._frames = self._frames, self._frames + 1
            skel = self.predictor.predict(frame.timestamp)
            if k % self.stride == 0 or skel is None:
                self._todo = frame
                self._cv.notify_all()
            if skel is None:  # nothing to predict from: wait for the run that has this frame or an older one
                deadline = self.wait_s
                while (self._busy or self._todo is not None) and not self._done and deadline > 0:
                    t0 = time.monotonic()
                    self._cv.wait(deadline)
                    deadline -= time.monotonic() - t0
                latest = self._take() or latest
                skel = self.predictor.predict(frame.timestamp)
        if skel is None:
            return latest if latest is not None else PersonChoice(None, None, 0, self._status)
        self.predicted += 1
        return PersonChoice(skel, 0, 1, self._status)

    def close(self) -> None:
        with self._cv:
            self._closed = True
            self._cv.notify_all()
        self._thread.join(5.0)
        self.inner.close()
