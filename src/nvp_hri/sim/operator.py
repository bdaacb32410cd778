"""The simulated operator: a seated person across the table who points and speaks.

No pose model sees a rendered stick figure, so the operator hands over a 3D upper-body skeleton in
the *camera* frame (as a pose model + aligned depth would): eyes, nose, shoulders, elbows, wrists
and index fingertips. Speech arrives as timed text utterances (the speech stage feeds audio into the
same seam).

**How the person points** (``aim_line``):

* ``"eye_index"`` (default) — the person puts the index fingertip on the line of sight from the
  dominant eye to the target: pointing is aimed through the eye, not along the arm (Taylor &
  McCloskey 1988, "Pointing", Behav. Brain Res. 29; Henriques & Crawford 2002, J. Neurophysiol. 87;
  Herbort & Kunde 2016, "Spatial (mis-)interpretation of pointing gestures to distal referents",
  JEP:HPP 42; Mayer et al. 2015, "Modeling distant pointing for compensating systematic
  displacements", CHI). The aim error ``sigma_deg`` (once per gesture, a rotation of the eye →
  target line) and ``tremor_deg`` (per frame) apply to that line. The fingertip sits at a reach of
  ``extension`` × the arm's length from the shoulder (drawn per gesture), the elbow hangs as low as
  that reach allows (``elbow_raise`` lifts it outwards), and the forearm turns only part of the way
  (``forearm_alignment``, per gesture) from the straight elbow → fingertip line towards the aimed
  point, the wrist bending to keep the fingertip on the line of sight. The forearm is therefore
  *offset* from the aim line — it crosses it near the fingertip and points above and beyond the
  target — which is the systematic bias those studies report for arm-based readings of pointing.
* ``"forearm"`` — the model the paper's ray assumes: the elbow → wrist direction is aimed at the
  target with the error ``sigma_deg``; the eye is wherever the head is.

A comparison of rays on this operator is decided by this choice: with ``"eye_index"`` the
eye → fingertip ray recovers the aim by construction (up to joint noise) and the forearm carries the
offset; with ``"forearm"`` the reverse. The accuracy study (``nvp-hri bench --only pointing``)
reports both, and which one real people follow is a question for the literature above, not for
this simulator. Every joint gets ``joint_noise_m`` of isotropic noise per frame.

``aim_bias_deg`` is the person's own systematic offset, the same in every gesture: the aim line
(eye → target, or shoulder → target) turned by (azimuth, elevation) degrees in the base frame. Real
people's pointing is displaced consistently, each in their own way (Mayer et al. 2015; 2018); the
default operator has none, the bench's adaptation study draws one per simulated person.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import ConfigError
from ..geometry import invert_transform, perturb_direction, transform_points
from ..posture.skeleton import Skeleton

AIM_LINES = ("eye_index", "forearm")


@dataclass(frozen=True)
class OperatorConfig:
    """Where the operator sits (base frame, metres) and how they point (degrees, seconds)."""

    seat: tuple[float, float] = (1.08, 0.18)  # pelvis under the sternum, across the table from the robot
    shoulder_height: float = 0.32  # above the table top
    shoulder_width: float = 0.38
    upper_arm: float = 0.29
    forearm: float = 0.26
    index_length: float = 0.17  # wrist → tip of the extended index finger
    eye_height: float = 0.26  # above the shoulders
    eye_spacing: float = 0.063
    sigma_deg: float = 5.0
    tremor_deg: float = 0.7
    joint_noise_m: float = 0.01
    aim_line: str = "eye_index"
    dominant_eye: str = "right"
    pointing_arm: str = "right"
    extension: tuple[float, float] = (0.90, 0.99)  # shoulder → fingertip over the arm's length, per gesture
    #: How far the forearm turns towards the aimed point, per gesture (0: arm straight from the elbow
    #: to the fingertip; 1: the forearm points at the aim and the wrist bends). An assumption of this
    #: model, not a measured figure; it sets how biased the forearm ray is.
    forearm_alignment: tuple[float, float] = (0.3, 0.8)
    reach_time_s: float = 0.35  # time to move the arm onto a new target
    #: Watch the feedback screen: when the highlighted object is not the one meant, re-aim (a new
    #: gesture, so a new aim error) before saying the approval word, as the paper's users did.
    uses_feedback: bool = True
    reaction_s: float = 0.25  # from the arm's arrival, or a wrong highlight appearing, to reacting to it
    reaim_s: float = 0.5  # how much a correction delays the rest of the sequence
    max_corrections: int = 3
    #: (azimuth, elevation) degrees, base frame: the person's systematic aim offset (module docstring).
    aim_bias_deg: tuple[float, float] = (0.0, 0.0)

    def __post_init__(self) -> None:
        if self.aim_line not in AIM_LINES:
            raise ConfigError(f"OperatorConfig.aim_line: expected one of {AIM_LINES}, got {self.aim_line!r}")
        for name in ("dominant_eye", "pointing_arm"):
            if getattr(self, name) not in ("right", "left"):
                raise ConfigError(f"OperatorConfig.{name}: expected 'right' or 'left'")
        for name, low in (("extension", 0.3), ("forearm_alignment", 0.0)):
            lo, hi = getattr(self, name)
            if not low <= lo <= hi <= 1.0:
                raise ConfigError(f"OperatorConfig.{name}: expected {low} <= low <= high <= 1")
        for name, high in (("sigma_deg", 45.0), ("tremor_deg", 45.0), ("joint_noise_m", 0.2), ("reach_time_s", 10.0),
                           ("reaction_s", 10.0), ("reaim_s", 10.0)):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not 0.0 <= v <= high:  # NaN fails too
                raise ConfigError(f"OperatorConfig.{name}: expected a number in 0..{high:g}, got {v!r}")
        bias = self.aim_bias_deg
        if not isinstance(bias, (tuple, list)) or len(bias) != 2 or not all(isinstance(b, (int, float)) and not isinstance(b, bool) and -30 <= b <= 30
                                     for b in bias):
            raise ConfigError(f"OperatorConfig.aim_bias_deg: expected (azimuth, elevation) within ±30°, got {bias!r}")


class SimulatedOperator:
    def __init__(self, T_base_cam: np.ndarray, rng: np.random.Generator, config: OperatorConfig | None = None):
        self.cfg = config or OperatorConfig()
        self.T_cam_base = invert_transform(T_base_cam)
        self.rng = rng
        self._gesture_seed: np.ndarray | None = None  # fixes the aim error and posture of one gesture
        #: 0 = elbow down by the side; 1 = elbow raised. People raise the arm to point "over" a
        #: nearer object that keeps getting highlighted instead of theirs.
        self.elbow_raise = 0.0
        #: Where the operator aims relative to the object meant (base frame, metres): after seeing
        #: a neighbour highlighted, people point "a bit further away from it".
        self.aim_offset = np.zeros(3)

    def _rest(self) -> dict:
        c = self.cfg
        x, y = c.seat
        z = c.shoulder_height
        # Facing -x (towards the robot): the operator's right is base +y.
        j = {"nose": np.array([x - 0.10, y, z + c.eye_height - 0.04]),
             "right_eye": np.array([x - 0.08, y + c.eye_spacing / 2, z + c.eye_height]),
             "left_eye": np.array([x - 0.08, y - c.eye_spacing / 2, z + c.eye_height])}
        for side, s in (("right", 1.0), ("left", -1.0)):
            sh = np.array([x, y + s * c.shoulder_width / 2, z])
            j[f"{side}_shoulder"] = sh
            # Elbow by the side, forearm resting on the table edge, hands towards the midline.
            j[f"{side}_elbow"] = sh + [0.06, 0.0, -0.27]
            j[f"{side}_wrist"] = sh + [-0.16, -s * 0.14, -0.27]
            j[f"{side}_index"] = sh + [-0.16 - c.index_length * 0.8, -s * (0.14 + c.index_length * 0.6), -0.27]
        return j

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
        if target is not None:
            if new_gesture or self._gesture_seed is None:
                self._gesture_seed = self.rng.integers(0, 2**63 - 1, size=2)
            # The aim error and posture are fixed for a gesture; the tremor changes every frame.
            gesture_rng = np.random.default_rng(self._gesture_seed)
            aim_point = np.asarray(target, float) + self.aim_offset
            if any(c.aim_bias_deg):
                apex = j[f"{c.dominant_eye}_eye"] if c.aim_line == "eye_index" else j[f"{c.pointing_arm}_shoulder"]
                aim_point = _biased(aim_point, apex, *c.aim_bias_deg)
            pose = self._eye_index_arm if c.aim_line == "eye_index" else self._forearm_arm
            j.update(pose(j, aim_point, gesture_rng))
        names = list(j)
        pts = np.array([j[n] for n in names]) + self.rng.normal(0.0, c.joint_noise_m, (len(names), 3))
        cam = transform_points(self.T_cam_base, pts)
        return Skeleton(dict(zip(names, cam)), "camera", t)

    def _eye_index_arm(self, j: dict, aim_point: np.ndarray, g: np.random.Generator) -> dict:
        c = self.cfg
        side = c.pointing_arm
        S = j[f"{side}_shoulder"]
        E = j[f"{c.dominant_eye}_eye"]
        dist = np.linalg.norm(aim_point - E)
        u = perturb_direction(aim_point - E, c.sigma_deg, g)
        ext, k = g.uniform(*c.extension), g.uniform(*c.forearm_alignment)
        u = perturb_direction(u, c.tremor_deg, self.rng)
        aimed = E + dist * u  # where the person actually aims
        U, L = c.upper_arm, c.forearm + c.index_length
        R = ext * (U + L)
        # Fingertip F = E + s u at distance R from the shoulder (the root in front of the eye), never
        # beyond 90 % of the way to the aimed point (a near object gets a bent arm, not a touch).
        b = u @ (E - S)
        disc = b * b - ((E - S) @ (E - S) - R * R)
        s = min(-b + np.sqrt(max(disc, 0.0)), 0.9 * dist)
        F = E + s * u
        D = np.linalg.norm(F - S)
        n = (F - S) / D
        a = (U * U - L * L + D * D) / (2 * D)
        r = np.sqrt(max(U * U - a * a, 0.0))
        down = np.array([0.0, 0.0, -1.0]) - (-n[2]) * n
        down /= np.linalg.norm(down)
        outward = np.array([0.0, 1.0 if side == "right" else -1.0, 0.0])  # the operator's right is +y
        out = outward - (outward @ n) * n - (outward @ down) * down
        out /= max(np.linalg.norm(out), 1e-9)
        theta = np.radians(70.0) * self.elbow_raise
        elbow = S + a * n + r * (np.cos(theta) * down + np.sin(theta) * out)
        # The forearm turns part of the way (k) from the straight elbow → fingertip line towards the
        # aimed point; the wrist bends so that the fingertip stays on the line of sight.
        straight = (F - elbow) / np.linalg.norm(F - elbow)
        towards = (aimed - elbow) / np.linalg.norm(aimed - elbow)
        fore = (1.0 - k) * straight + k * towards
        fore /= np.linalg.norm(fore)
        return {f"{side}_elbow": elbow, f"{side}_wrist": elbow + c.forearm * fore, f"{side}_index": F}

    def _forearm_arm(self, j: dict, aim_point: np.ndarray, g: np.random.Generator) -> dict:
        c = self.cfg
        side = c.pointing_arm
        S = j[f"{side}_shoulder"]
        to_target = aim_point - S
        to_target /= np.linalg.norm(to_target)
        upper = to_target * 0.8 + np.array([0.0, 0.0, -0.6 * (1.0 - self.elbow_raise)])
        elbow = S + c.upper_arm * upper / np.linalg.norm(upper)
        d = perturb_direction(aim_point - elbow, c.sigma_deg, g)
        d = perturb_direction(d, c.tremor_deg, self.rng)
        return {f"{side}_elbow": elbow, f"{side}_wrist": elbow + c.forearm * d,
                f"{side}_index": elbow + (c.forearm + c.index_length) * d}


def _biased(point: np.ndarray, apex: np.ndarray, azimuth_deg: float, elevation_deg: float) -> np.ndarray:
    """``point`` turned about ``apex`` by (azimuth, elevation) degrees (base frame), same distance."""
    v = point - apex
    r = float(np.linalg.norm(v))
    az = np.arctan2(v[1], v[0]) + np.radians(azimuth_deg)
    el = np.clip(np.arctan2(v[2], np.hypot(v[0], v[1])) + np.radians(elevation_deg), -1.55, 1.55)
    return apex + r * np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
