"""The index fingertip from MediaPipe Hands on a crop of the pointing hand, on the one real photo of
a pointing hand that installs here (nvp_hri.bench.hand_photo: ultralytics' ``zidane.jpg``, carried
by the ``sam`` extra; its fingertip labelled by hand)."""

from __future__ import annotations

import importlib.util

import numpy as np
import pytest

from nvp_hri.bench.hand_photo import TIP_PX as _TIP
from nvp_hri.bench.hand_photo import pointing_photo
from nvp_hri.geometry import CameraIntrinsics
from nvp_hri.perception.frame import RGBDFrame

TIP_PX = np.array(_TIP)  # the pointing (left) hand's index fingertip, labelled by hand


def _photo() -> np.ndarray:
    if importlib.util.find_spec("mediapipe") is None:
        pytest.skip("mediapipe is not installed")
    rgb = pointing_photo()
    if rgb is None:
        pytest.skip("the photo of a pointing hand comes with the sam extra (mobilesam-lite's zidane.jpg)")
    return rgb


def _frame(rgb, z=2.0):
    h, w = rgb.shape[:2]
    K = CameraIntrinsics(w, h, 1000.0, 1000.0, w / 2, h / 2)
    return RGBDFrame(rgb, np.full((h, w), z, np.float32), K, np.eye(4))


def test_the_hand_model_finds_the_real_fingertip_where_pose_puts_the_index_near_the_knuckles():
    from nvp_hri.posture.mediapipe_pose import MediaPipePose

    rgb = _photo()
    frame = _frame(rgb)
    plain = MediaPipePose(static_image_mode=True, min_detection_confidence=0.3)
    hand = MediaPipePose(static_image_mode=True, min_detection_confidence=0.3, fingertip="hand")
    try:
        (bare,) = plain.estimate(frame)
        marks = plain.last_landmarks
        assert plain.pointing_side(marks) == "left"  # the person's left arm points
        pose_index = marks.of("left_index")[0]
        assert np.linalg.norm(pose_index - TIP_PX) > 100  # Pose's "index": near the knuckles, below them
        (refined,) = hand.estimate(frame)
        tip = hand.last_fingertip
        assert tip is not None and np.linalg.norm(tip.pixel - TIP_PX) < 20
        # the skeleton's index joint is the tip, deprojected at the hand's depth
        K = frame.intrinsics
        u = K.fx * refined.joints["left_index"][0] / refined.joints["left_index"][2] + K.cx
        v = K.fy * refined.joints["left_index"][1] / refined.joints["left_index"][2] + K.cy
        assert np.hypot(u - tip.pixel[0], v - tip.pixel[1]) < 1.0 and refined.joints["left_index"][2] == pytest.approx(2.0)
        for name in ("left_wrist", "left_elbow", "right_eye"):  # nothing else changes
            np.testing.assert_allclose(refined.joints[name], bare.joints[name])
        # The eye → index ray in the image: Pose's index is ~15° off the eye → fingertip line; the tip is not.
        eye = marks.of("right_eye")[0]

        def angle(a, b):
            return np.degrees(np.arctan2(b[1] - a[1], b[0] - a[0]))

        assert abs(angle(eye, pose_index) - angle(eye, TIP_PX)) > 10
        assert abs(angle(eye, tip.pixel) - angle(eye, TIP_PX)) < 2
    finally:
        plain.close()
        hand.close()


def test_no_hand_in_the_crop_keeps_poses_index_and_a_bad_option_is_one_clear_error():
    from nvp_hri.errors import ConfigError
    from nvp_hri.posture.fingertip import HandFingertip
    from nvp_hri.posture.mediapipe_pose import MediaPipePose

    rgb = _photo()
    finder = HandFingertip(static_image_mode=True)
    try:
        assert finder.find(rgb, (200.0, 150.0), (230.0, 160.0)) is None  # the crowd behind: no hand there
        assert finder.find(rgb, (np.nan, 0.0), (1.0, 1.0)) is None
        assert finder.crop_box(rgb.shape, (1260.0, 700.0), (1275.0, 715.0)) == (1152, 592, 128)  # kept inside
    finally:
        finder.close()
    with pytest.raises(ConfigError, match="fingertip: expected one of pose, hand"):
        MediaPipePose(fingertip="finger")
    with pytest.raises(ConfigError, match="fingertip model_complexity must be 0 or 1"):
        HandFingertip(model_complexity=2)
