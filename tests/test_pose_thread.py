"""The pose model on a thread of its own (nvp_hri.posture.prediction.ThreadedPose): the loop gets
the joints predicted at each frame's time from the latest runs and never waits, except when there is
nothing to predict from."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest

from nvp_hri.errors import ConfigError, PerceptionError
from nvp_hri.posture.pose import PersonChoice
from nvp_hri.posture.prediction import ThreadedPose
from nvp_hri.posture.skeleton import Skeleton


class Frame:
    def __init__(self, t):
        self.timestamp = t


class SlowModel:
    """A pose stage whose model takes ``run_s`` a frame: a wrist moving along +x at 1 m/s."""

    name = "slow"

    def __init__(self, run_s=0.05, nobody_after=None, fail_at=None):
        self.run_s, self.nobody_after, self.fail_at = run_s, nobody_after, fail_at
        self.seen, self.threads, self.closed = [], set(), False

    def operator(self, frame):
        self.threads.add(threading.current_thread().name)
        time.sleep(self.run_s)
        self.seen.append(frame.timestamp)
        if self.fail_at is not None and frame.timestamp >= self.fail_at:
            raise PerceptionError("the model broke")
        if self.nobody_after is not None and frame.timestamp >= self.nobody_after:
            return PersonChoice(None, None, 0, "nobody in view")
        return PersonChoice(Skeleton({"right_wrist": np.array([frame.timestamp, 0.0, 1.0])}, "camera",
                                     frame.timestamp), 0, 1, "one person")

    def close(self):
        self.closed = True


def test_frames_get_predicted_joints_at_their_own_time_without_waiting_for_the_model():
    model = SlowModel(run_s=0.05)
    pose = ThreadedPose(model, stride=1)  # handed every frame: the model runs whenever it is free
    t0 = time.monotonic()
    first = pose.operator(Frame(0.0))  # nothing to predict from: waits for this frame's run
    assert first.skeleton is not None and time.monotonic() - t0 >= 0.045
    waits, xs = [], []
    for k in range(1, 30):  # 30 FPS, the model at 20 FPS: most frames are predicted
        t = k / 30.0
        while time.monotonic() - t0 < t:
            time.sleep(0.001)
        s = time.monotonic()
        choice = pose.operator(Frame(t))
        waits.append(time.monotonic() - s)
        xs.append((t, choice.skeleton.joints["right_wrist"][0], choice.skeleton.timestamp))
    pose.close()
    assert model.closed and model.threads == {"nvp-hri pose"}  # the model only ever ran on its thread
    assert np.median(waits) < 0.01  # the loop did not wait for the 50 ms model
    assert pose.runs < 29 and pose.predicted == 30  # the model skipped frames; every frame got joints
    for t, x, ts in xs[3:]:  # the wrist where it is at the frame's time (it moves at 1 m/s), within a run
        assert ts == t and abs(x - t) < 0.06


def test_nobody_in_view_waits_for_the_model_and_an_error_reaches_the_loop():
    pose = ThreadedPose(SlowModel(run_s=0.01, nobody_after=0.1), stride=1)
    assert pose.operator(Frame(0.0)).skeleton is not None
    time.sleep(0.05)
    assert pose.operator(Frame(0.05)).skeleton is not None
    time.sleep(0.05)
    pose.operator(Frame(0.1))
    time.sleep(0.05)
    gone = pose.operator(Frame(0.2))
    assert gone.skeleton is None and gone.status == "nobody in view"
    pose.close()
    broken = ThreadedPose(SlowModel(run_s=0.01, fail_at=0.0), stride=1)
    with pytest.raises(PerceptionError, match="the model broke"):
        broken.operator(Frame(0.0))
    broken.close()
    with pytest.raises(ConfigError, match="after close"):
        broken.operator(Frame(1.0))


def test_a_stride_hands_the_model_every_nth_frame():
    model = SlowModel(run_s=0.002)
    pose = ThreadedPose(model, stride=3)
    for k in range(12):
        pose.operator(Frame(k / 30.0))
        time.sleep(0.02)  # the model is free again before the next frame
    pose.close()
    assert model.seen == [k / 30.0 for k in range(0, 12, 3)]


def test_cell_file_pose_thread():
    from nvp_hri.config import parse_cell

    assert parse_cell({"live": {"pose_thread": True}}, "c.toml").live.thread_for("mediapipe") is True
    with pytest.raises(ConfigError, match="live.pose_thread: expected true or false"):
        parse_cell({"live": {"pose_thread": "yes"}}, "c.toml")
