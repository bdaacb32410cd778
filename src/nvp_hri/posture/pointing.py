"""Deictic posture → pointing ray → target: I_t = argmin_k d_k (the paper's point-to-line distance).

Only objects in front of the hand count (the ray is a half-line from the wrist), and actions that
pick restrict the candidates to graspable objects. The target is computed every frame; a
:class:`TargetTracker` keeps the recent frames so the approval word can lock the target that was
pointed at *when it was said* (majority over a short window, which also filters jitter).
"""

from __future__ import annotations

from collections import Counter, deque
from dataclasses import dataclass

import numpy as np

from ..errors import NoPersonInView
from ..geometry import point_line_distance
from ..scene import Scene
from .skeleton import Skeleton

PICKING_ACTIONS = frozenset({"pick", "give"})


@dataclass(frozen=True)
class PointingRay:
    """Half-line ``origin + s * direction`` (s ≥ 0), base frame, metres; ``direction`` is unit."""

    origin: np.ndarray
    direction: np.ndarray
    p1: np.ndarray  # the two joints the ray is drawn through (the paper's l1, l2)
    p2: np.ndarray


RAYS = {"forearm": ("right_elbow", "right_wrist")}  # the paper's ray: the extended right forearm


def pointing_ray(skeleton: Skeleton, kind: str = "forearm") -> PointingRay:
    """The ray through two joints of a base-frame skeleton; raises NoPersonInView if they are missing."""
    if skeleton.frame != "base":
        raise ValueError("pointing_ray: convert the skeleton to the base frame first (Skeleton.to_base)")
    a, b = RAYS[kind]
    if not skeleton.has(a, b):
        raise NoPersonInView(f"no {kind} pointing ray: the skeleton lacks '{a}' or '{b}' "
                             "(is the upper body in view?)")
    p1, p2 = skeleton.joint(a), skeleton.joint(b)
    d = p2 - p1
    n = np.linalg.norm(d)
    if n < 0.05:
        raise NoPersonInView(f"no pointing ray: {a} and {b} are {n * 100:.1f} cm apart")
    return PointingRay(p2, d / n, p1, p2)


@dataclass(frozen=True)
class TargetEstimate:
    """The object nearest the ray (None if none is in front), with d_k for every candidate (metres)."""

    target: int | None
    distances: dict
    timestamp: float = 0.0

    def to_dict(self) -> dict:
        return {"target": self.target, "timestamp": self.timestamp,
                "distances": [{"index": k, "distance": round(float(v), 5)} for k, v in sorted(self.distances.items())]}


def select_target(ray: PointingRay, scene: Scene, action: str | None = None, max_distance: float = 0.25,
                  timestamp: float = 0.0, exclude: frozenset = frozenset()) -> TargetEstimate:
    """Nearest object to the ray among objects in front of the hand (and graspable ones when picking).

    ``max_distance``: objects further than this from the ray (metres) are not candidates.
    ``exclude``: indices that cannot be this target (e.g. the object being carried, when placing).
    """
    objs = [o for o in scene.objects if (action not in PICKING_ACTIONS or o.graspable) and o.index not in exclude]
    if not objs:
        return TargetEstimate(None, {}, timestamp)
    centres = np.array([o.box_center for o in objs])
    ahead = (centres - ray.origin) @ ray.direction > 0.0
    d = point_line_distance(centres, ray.origin, ray.origin + ray.direction)
    distances = {o.index: float(dk) for o, dk, a in zip(objs, d, ahead) if a}
    candidates = {k: v for k, v in distances.items() if v <= max_distance}
    target = min(candidates, key=candidates.get) if candidates else None
    return TargetEstimate(target, distances, timestamp)


class TargetTracker:
    """Per-frame targets for each action over the last ``history_s`` seconds of the session clock."""

    def __init__(self, scene: Scene, ray_kind: str = "forearm", window_before: float = 0.30,
                 window_after: float = 0.10, history_s: float = 10.0):
        self.scene = scene
        self.ray_kind = ray_kind
        self.window_before = window_before
        self.window_after = window_after
        self.history_s = history_s
        self._frames: deque = deque()  # (t, ray)

    def update(self, skeleton_base: Skeleton) -> TargetEstimate:
        """Add one frame; returns this frame's target for a generic action (for display)."""
        ray = pointing_ray(skeleton_base, self.ray_kind)
        t = skeleton_base.timestamp
        self._frames.append((t, ray))
        while self._frames and self._frames[0][0] < t - self.history_s:
            self._frames.popleft()
        return select_target(ray, self.scene, None, timestamp=t)

    def target_at(self, t: float, action: str, exclude: frozenset = frozenset()) -> int | None:
        """The majority target for ``action`` over frames in [t - before, t + after]; None if none."""
        votes = Counter()
        for ft, ray in self._frames:
            if t - self.window_before <= ft <= t + self.window_after:
                est = select_target(ray, self.scene, action, timestamp=ft, exclude=exclude)
                if est.target is not None:
                    votes[est.target] += 1
        return votes.most_common(1)[0][0] if votes else None
