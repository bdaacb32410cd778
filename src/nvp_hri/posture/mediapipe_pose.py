"""The ``mediapipe`` pose backend: MediaPipe Pose (BlazePose) 2D landmarks + aligned depth → 3D.

``mediapipe==0.10.21`` ships ``pose_landmark_full.tflite`` (``model_complexity=1``) inside its wheel,
so the default works offline. The lite (0) and heavy (2) models are not in the wheel and MediaPipe
would download them on first use; here they are refused unless ``model_path`` names the file
(``pose_landmark_lite.tflite`` / ``pose_landmark_heavy.tflite``, e.g. from npm's ``@mediapipe/pose``
package: ``npm pack @mediapipe/pose``). The file is then installed where MediaPipe looks for it
(its ``modules/pose_landmark/`` folder), which is what its own downloader would have done.

MediaPipe's Pose solution follows one person; several people need a backend that returns several
skeletons (e.g. ``skeleton`` from a mocap system) and :func:`nvp_hri.posture.pose.choose_person`.
"""

from __future__ import annotations

import shutil
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import ConfigError, DependencyMissing
from ..perception.frame import RGBDFrame
from .lifting import LiftConfig, lift_landmarks, pixel_at_depth
from .pose import PoseEstimator
from .skeleton import Skeleton

#: BlazePose landmark index of each joint this package uses ("left" is the person's left).
LANDMARKS = {"nose": 0, "left_eye": 2, "right_eye": 5, "left_shoulder": 11, "right_shoulder": 12,
             "left_elbow": 13, "right_elbow": 14, "left_wrist": 15, "right_wrist": 16,
             "left_index": 19, "right_index": 20}
MODEL_FILES = {0: "pose_landmark_lite.tflite", 1: "pose_landmark_full.tflite", 2: "pose_landmark_heavy.tflite"}
BUNDLED_COMPLEXITY = 1
#: Where the pointing arm's "index" landmark comes from: Pose's own, or the hand model's fingertip.
FINGERTIPS = ("pose", "hand")
#: A fingertip's own depth is taken when it is this close to the hand's (m); else the hand's.
TIP_DEPTH_M = 0.15


@dataclass(frozen=True)
class Landmarks2D:
    """One person's landmarks: ``pixels`` (33, 2) float (u = column, v = row), ``visibility`` (33,)."""

    pixels: np.ndarray
    visibility: np.ndarray

    def of(self, name: str) -> tuple[np.ndarray, float]:
        i = LANDMARKS[name]
        return self.pixels[i], float(self.visibility[i])


def _mediapipe():
    try:
        import mediapipe
    except ImportError as exc:
        raise DependencyMissing("the mediapipe pose backend needs `pip install mediapipe==0.10.21` "
                                f"(and numpy<2): {exc}") from None
    return mediapipe


def _install_model(model_complexity: int, model_path: str | Path | None) -> None:
    """Make sure MediaPipe finds the landmark model for ``model_complexity`` without downloading it."""
    mp = _mediapipe()
    name = MODEL_FILES[model_complexity]
    where = Path(mp.__file__).parent / "modules" / "pose_landmark" / name
    if model_path is None:
        if where.exists():
            return
        raise ConfigError(
            f"model_complexity={model_complexity} needs {name}, which mediapipe does not ship (only "
            f"model_complexity={BUNDLED_COMPLEXITY} is bundled) and would download; use model_complexity="
            f"{BUNDLED_COMPLEXITY}, or pass the model file (pose model_path=..., e.g. from `npm pack "
            "@mediapipe/pose`)")
    src = Path(model_path)
    if not src.is_file():
        raise ConfigError(f"pose model_path: {src} is not a file (expected {name})")
    with open(src, "rb") as fh:
        head = fh.read(8)
    if head[4:8] != b"TFL3":
        raise ConfigError(f"pose model_path: {src} is not a TensorFlow Lite model (expected {name})")
    if where.exists() and where.stat().st_size == src.stat().st_size and where.read_bytes() == src.read_bytes():
        return
    try:
        shutil.copyfile(src, where)
    except OSError as exc:
        raise ConfigError(f"pose model_path: cannot install {src} as {where} where mediapipe reads it: {exc}") from None


class MediaPipePose(PoseEstimator):
    """MediaPipe Pose on the RGB image, each landmark lifted with the aligned depth (camera frame).

    ``static_image_mode=False`` (video) runs the person detector only when tracking is lost, which is
    what makes camera rate reachable; use True for unrelated still images. ``fingertip="hand"``:
    the pointing arm's "index" landmark is the index fingertip that MediaPipe Hands finds on a crop
    around that hand (:mod:`nvp_hri.posture.fingertip`; ``fingertip_complexity`` 0 or 1), where it
    finds one; ``"pose"`` (default): Pose's own, which lies near the knuckles. The pointing arm is the
    one whose wrist is farther from its shoulder in the image; the tip's depth is the hand's (the
    pose index's, else the wrist's) unless the depth at the tip itself is within ``TIP_DEPTH_M`` of it.
    """

    name = "mediapipe"

    def __init__(self, model_complexity: int = BUNDLED_COMPLEXITY, model_path: str | Path | None = None,
                 static_image_mode: bool = False, min_detection_confidence: float = 0.5,
                 min_tracking_confidence: float = 0.5, lift: LiftConfig | None = None, fingertip: str = "pose",
                 fingertip_complexity: int = 0):
        if model_complexity not in MODEL_FILES:
            raise ConfigError(f"pose model_complexity must be 0, 1 or 2, got {model_complexity!r}")
        if model_complexity == BUNDLED_COMPLEXITY and model_path is not None:
            raise ConfigError(f"pose model_path is for model_complexity 0 or 2; {BUNDLED_COMPLEXITY} uses the "
                              "model inside the mediapipe wheel")
        for field in ("min_detection_confidence", "min_tracking_confidence"):
            if not 0.0 <= float(locals()[field]) <= 1.0:
                raise ConfigError(f"pose {field} must be in [0, 1]")
        if fingertip not in FINGERTIPS:
            raise ConfigError(f"pose fingertip: expected one of {', '.join(FINGERTIPS)}, got {fingertip!r}")
        _install_model(model_complexity, model_path)
        mp = _mediapipe()
        self._fingertip = None
        if fingertip == "hand":
            from .fingertip import HandFingertip

            self._fingertip = HandFingertip(fingertip_complexity, static_image_mode=static_image_mode)
        #: The last fingertip the hand model found (None: none, or ``fingertip="pose"``).
        self.last_fingertip = None
        self.lift = lift or LiftConfig()
        self._pose = mp.solutions.pose.Pose(static_image_mode=static_image_mode, model_complexity=model_complexity,
                                            smooth_landmarks=True, enable_segmentation=False,
                                            min_detection_confidence=min_detection_confidence,
                                            min_tracking_confidence=min_tracking_confidence)
        self.last_landmarks: Landmarks2D | None = None

    def detect(self, rgb: np.ndarray) -> Landmarks2D | None:
        """2D landmarks of the person in an (H, W, 3) uint8 RGB image, or None if nobody is found."""
        if not isinstance(rgb, np.ndarray) or rgb.dtype != np.uint8 or rgb.ndim != 3 or rgb.shape[2] != 3:
            raise ConfigError("MediaPipePose.detect: expected an (H, W, 3) uint8 RGB image")
        result = self._pose.process(np.ascontiguousarray(rgb))
        if result.pose_landmarks is None:
            self.last_landmarks = None
            return None
        h, w = rgb.shape[:2]
        lm = result.pose_landmarks.landmark
        pixels = np.array([[p.x * w, p.y * h] for p in lm])
        vis = np.array([p.visibility for p in lm])
        # A landmark the model extrapolates outside the image is not seen: out of frame, not visible.
        inside = (pixels[:, 0] >= 0) & (pixels[:, 0] < w) & (pixels[:, 1] >= 0) & (pixels[:, 1] < h)
        self.last_landmarks = Landmarks2D(pixels, np.where(inside, vis, 0.0))
        return self.last_landmarks

    def pointing_side(self, marks: Landmarks2D) -> str | None:
        """The arm whose wrist is farther from its shoulder in the image (both visible), or None."""
        best, reach = None, -1.0
        for side in ("right", "left"):
            (s, vs), (w, vw), (_, vi) = marks.of(f"{side}_shoulder"), marks.of(f"{side}_wrist"), marks.of(f"{side}_index")
            if min(vs, vw, vi) >= self.lift.min_visibility and float(np.linalg.norm(w - s)) > reach:
                best, reach = side, float(np.linalg.norm(w - s))
        return best

    def estimate(self, frame: RGBDFrame) -> list[Skeleton]:
        marks = self.detect(frame.rgb)
        if marks is None:
            return []
        names = list(LANDMARKS)
        idx = [LANDMARKS[n] for n in names]
        pts = lift_landmarks(marks.pixels[idx], marks.visibility[idx], frame.depth, frame.intrinsics, self.lift,
                             frame.distortion)
        joints = {n: p for n, p in zip(names, pts) if np.all(np.isfinite(p))}
        self.last_fingertip = None
        side = self.pointing_side(marks) if self._fingertip is not None else None
        if side is not None:
            tip = self._fingertip.find(frame.rgb, marks.of(f"{side}_wrist")[0], marks.of(f"{side}_index")[0])
            hand = joints.get(f"{side}_index", joints.get(f"{side}_wrist"))
            if tip is not None and hand is not None:
                self.last_fingertip = tip
                joints[f"{side}_index"] = self._lift_tip(tip.pixel, float(hand[2]), frame)
        return [Skeleton(joints, "camera", frame.timestamp)]

    def _lift_tip(self, pixel: np.ndarray, hand_z: float, frame: RGBDFrame) -> np.ndarray:
        """The fingertip in the camera frame: at its own depth when that is the hand's (a finger is
        thin, and the depth at its tip is often the wall behind), else at the hand's depth."""
        (own,) = lift_landmarks(pixel[None], np.ones(1), frame.depth, frame.intrinsics, self.lift, frame.distortion)
        if np.all(np.isfinite(own)) and abs(own[2] - hand_z) <= TIP_DEPTH_M:
            return own
        return pixel_at_depth(float(pixel[0]), float(pixel[1]), hand_z, frame.intrinsics, frame.distortion)

    def close(self) -> None:
        if self._pose is not None:
            self._pose.close()
            self._pose = None
        if self._fingertip is not None:
            self._fingertip.close()
            self._fingertip = None
