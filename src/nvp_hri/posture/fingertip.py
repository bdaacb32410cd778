"""The real index fingertip: MediaPipe Hands' landmark model on a crop around the pointing hand.

MediaPipe Pose's "index" landmark lies near the knuckles, not at the tip: on the one real photo of a
pointing hand that installs here (ultralytics' ``zidane.jpg``, carried by the ``sam`` extra's
package) it is 154 px from the fingertip, and the eye → index ray is 15° off the eye → fingertip one
in the image. The hand landmark model that the mediapipe wheel bundles (``hand_landmark_full`` /
``_lite`` with its palm detector) finds the tip within 6–11 px on a crop around the pose's hand
(docs/pointing.md). :class:`HandFingertip` runs it on that crop only, in video mode (the palm
detector runs when tracking is lost); :class:`~nvp_hri.posture.mediapipe_pose.MediaPipePose` uses it
with ``fingertip="hand"``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import ConfigError

#: MediaPipe Hands' landmark indices.
HAND_WRIST, HAND_INDEX_TIP = 0, 8


@dataclass(frozen=True)
class Fingertip:
    """The index fingertip found by the hand model: ``pixel`` (u, v) in the full image, ``score``
    the hand's handedness score (0..1), ``crop`` (u0, v0, side) the square it was found in."""

    pixel: np.ndarray
    score: float
    crop: tuple[int, int, int]


class HandFingertip:
    """The hand landmark model on a square crop around the pointing hand, from the pose's wrist and
    index landmarks (pixels): centred on the index landmark, ``crop_scale`` × the wrist–index distance
    on each side (at least ``min_half_px``). ``model_complexity`` 1 (``hand_landmark_full``, the
    default) or 0 (``_lite``), both in the mediapipe wheel. A hand found more than ``max_wrist_px``
    plus the crop's half from the pose's wrist is another hand, and is not taken."""

    def __init__(self, model_complexity: int = 1, crop_scale: float = 2.0, min_half_px: int = 64,
                 min_detection_confidence: float = 0.5, static_image_mode: bool = False):
        from .mediapipe_pose import _mediapipe

        if model_complexity not in (0, 1):
            raise ConfigError(f"fingertip model_complexity must be 0 or 1 (both in the wheel), got {model_complexity!r}")
        if not 0.5 <= crop_scale <= 8 or not 16 <= min_half_px <= 1024:
            raise ConfigError("fingertip: crop_scale must be in [0.5, 8] and min_half_px in [16, 1024]")
        mp = _mediapipe()
        self.crop_scale, self.min_half_px = float(crop_scale), int(min_half_px)
        self._hands = mp.solutions.hands.Hands(static_image_mode=static_image_mode, max_num_hands=1,
                                               model_complexity=model_complexity,
                                               min_detection_confidence=min_detection_confidence)

    def crop_box(self, shape, wrist_px, index_px) -> tuple[int, int, int] | None:
        """(u0, v0, side) of the square crop in an image of ``shape`` (None: nothing of it inside)."""
        h, w = shape[:2]
        wrist, index = np.asarray(wrist_px, float), np.asarray(index_px, float)
        if not (np.all(np.isfinite(wrist)) and np.all(np.isfinite(index))):
            return None
        half = int(max(self.min_half_px, self.crop_scale * float(np.linalg.norm(index - wrist))))
        side = min(2 * half, h, w)
        u0 = int(np.clip(round(index[0]) - side // 2, 0, w - side))
        v0 = int(np.clip(round(index[1]) - side // 2, 0, h - side))
        return u0, v0, side

    def find(self, rgb: np.ndarray, wrist_px, index_px) -> Fingertip | None:
        """The index fingertip near the pose's hand in ``rgb`` ((H, W, 3) uint8), or None."""
        box = self.crop_box(rgb.shape, wrist_px, index_px)
        if box is None:
            return None
        u0, v0, side = box
        result = self._hands.process(np.ascontiguousarray(rgb[v0:v0 + side, u0:u0 + side]))
        if not result.multi_hand_landmarks:
            return None
        marks = result.multi_hand_landmarks[0].landmark
        to_full = np.array([u0, v0], float)
        tip = np.array([marks[HAND_INDEX_TIP].x, marks[HAND_INDEX_TIP].y]) * side + to_full
        wrist = np.array([marks[HAND_WRIST].x, marks[HAND_WRIST].y]) * side + to_full
        if np.linalg.norm(wrist - np.asarray(wrist_px, float)) > side / 2:
            return None  # a hand in the crop, but not this arm's
        score = float(result.multi_handedness[0].classification[0].score) if result.multi_handedness else 1.0
        return Fingertip(tip, score, box)

    def close(self) -> None:
        if self._hands is not None:
            self._hands.close()
            self._hands = None
