"""The simulated operator: a seated person across the table who points and speaks.

No pose model sees a rendered stick figure, so the operator hands over a 3D upper-body skeleton in
the *camera* frame (as a pose model + aligned depth would), pointing at the intended object with a
human error: the forearm direction is perturbed by σ = ``sigma_deg`` once per gesture (the aim
error), plus ``tremor_deg`` per frame, and every joint gets ``joint_noise_m`` of noise per frame.
Speech arrives as timed text utterances (the speech stage feeds audio into the same seam).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..geometry import invert_transform, perturb_direction, transform_points
from ..posture.skeleton import Skeleton


@dataclass(frozen=True)
class OperatorConfig:
    """Where the operator sits (base frame, metres) and how well they point."""

    seat: tuple[float, float] = (1.08, 0.18)  # pelvis under the sternum, across the table from the robot
    shoulder_height: float = 0.32  # above the table top
    shoulder_width: float = 0.38
    upper_arm: float = 0.29
    forearm: float = 0.26
    sigma_deg: float = 5.0
    tremor_deg: float = 0.7
    joint_noise_m: float = 0.01
    reach_time_s: float = 0.35  # time to move the arm onto a new target
    #: Watch the feedback screen: when the highlighted object is not the one meant, re-aim (a new
    #: gesture, so a new aim error) before saying the approval word, as the paper's users did.
    uses_feedback: bool = True
    reaction_s: float = 0.25  # from the arm's arrival to judging the highlight
    reaim_s: float = 0.5  # how much a correction delays the rest of the sequence
    max_corrections: int = 3


class SimulatedOperator:
    def __init__(self, T_base_cam: np.ndarray, rng: np.random.Generator, config: OperatorConfig | None = None):
        self.cfg = config or OperatorConfig()
        self.T_cam_base = invert_transform(T_base_cam)
        self.rng = rng
        self._aim: tuple | None = None  # (target point, biased direction perturbation seed)
        #: 0 = elbow down by the side; 1 = upper arm raised towards the target. People raise the arm
        #: to point "over" a nearer object that keeps getting highlighted instead of theirs.
        self.elbow_raise = 0.0
        #: Where the operator aims relative to the object meant (base frame, metres): after seeing
        #: a neighbour highlighted, people point "a bit further away from it".
        self.aim_offset = np.zeros(3)

    def _rest(self) -> dict:
        c = self.cfg
        x, y = c.seat
        z = c.shoulder_height
        # Facing -x (towards the robot): the operator's right is base +y.
        rs = np.array([x, y + c.shoulder_width / 2, z])
        ls = np.array([x, y - c.shoulder_width / 2, z])
        return {
            "nose": np.array([x - 0.10, y, z + 0.22]), "right_eye": np.array([x - 0.08, y + 0.03, z + 0.26]),
            "left_eye": np.array([x - 0.08, y - 0.03, z + 0.26]), "right_shoulder": rs, "left_shoulder": ls,
            "left_elbow": ls + [-0.05, 0.0, -0.28], "left_wrist": ls + [-0.30, 0.02, -0.28],
            "left_index": ls + [-0.38, 0.02, -0.28],
        }

    def correct_away_from(self, meant: np.ndarray, shown: np.ndarray, gain: float = 0.4,
                          limit: float = 0.08) -> None:
        """Shift the aim away from the wrongly highlighted object (horizontally, at most ``limit`` m)."""
        away = np.asarray(meant, float) - np.asarray(shown, float)
        away[2] = 0.0
        self.aim_offset = self.aim_offset + gain * away
        n = np.linalg.norm(self.aim_offset)
        if n > limit:
            self.aim_offset *= limit / n

    def skeleton(self, t: float, target: np.ndarray | None, new_gesture: bool) -> Skeleton:
        """The skeleton at time ``t`` (s) pointing at ``target`` (base frame) or resting (None)."""
        c = self.cfg
        j = self._rest()
        rs = j["right_shoulder"]
        if target is None:
            j["right_elbow"] = rs + [-0.05, 0.0, -0.28]
            j["right_wrist"] = rs + [-0.30, -0.02, -0.28]
            j["right_index"] = rs + [-0.38, -0.02, -0.28]
        else:
            target = np.asarray(target, float) + self.aim_offset
            if new_gesture or self._aim is None:
                self._aim = (target, self.rng.normal(size=3))
            to_target = target - rs
            to_target /= np.linalg.norm(to_target)
            upper = to_target * 0.8 + np.array([0.0, 0.0, -0.6 * (1.0 - self.elbow_raise)])
            elbow = rs + c.upper_arm * upper / np.linalg.norm(upper)
            aim = target - elbow
            # The aim error is fixed for a gesture; the tremor changes every frame.
            gesture_rng = np.random.default_rng(np.abs(self._aim[1] * 1e6).astype(np.int64))
            d = perturb_direction(aim, c.sigma_deg, gesture_rng)
            d = perturb_direction(d, c.tremor_deg, self.rng)
            j["right_elbow"] = elbow
            j["right_wrist"] = elbow + c.forearm * d
            j["right_index"] = elbow + (c.forearm + 0.09) * d
        names = list(j)
        pts = np.array([j[n] for n in names]) + self.rng.normal(0.0, c.joint_noise_m, (len(names), 3))
        cam = transform_points(self.T_cam_base, pts)
        return Skeleton(dict(zip(names, cam)), "camera", t)
