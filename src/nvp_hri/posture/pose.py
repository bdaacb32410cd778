"""Pose estimation: an RGB-D frame → the 3D skeletons of the people in view.

Backends (registry ``POSE_ESTIMATORS``, built with :func:`build_pose_estimator`):

* ``mediapipe`` (default): MediaPipe Pose with the model that ships inside the ``mediapipe==0.10.21``
  wheel (``model_complexity=1``), 2D landmarks lifted to 3D with the aligned depth
  (:mod:`nvp_hri.posture.lifting`). At most one person per frame (the solution's tracker follows one).
* ``skeleton``: 3D joints given directly — the simulated operator, a motion-capture system, a JSON
  file (:class:`SkeletonSource`).

When several people are in view, :func:`choose_person` picks the one facing the camera and closest
to it, and says so.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import ConfigError, InputFileError
from ..perception.frame import RGBDFrame
from ..registry import build_backend, build_from_options, refuse_options
from ..scene import read_json
from .skeleton import Skeleton

POSE_ESTIMATORS: dict[str, str] = {
    "mediapipe": "nvp_hri.posture.mediapipe_pose:MediaPipePose",
    "skeleton": "nvp_hri.posture.pose:SkeletonSource",
    "ros": "nvp_hri.posture.ros_skeleton:RosSkeletonSource",
}


class PoseEstimator(ABC):
    """Turns one RGB-D frame into the skeletons of the people in it (camera or base frame, metres).

    A joint the backend cannot place (not visible, out of the image, no depth) is absent or NaN;
    an empty list means nobody is in view. ``close()`` frees the backend's resources.
    """

    name: str = "?"

    @abstractmethod
    def estimate(self, frame: RGBDFrame) -> list[Skeleton]:
        ...

    def operator(self, frame: RGBDFrame) -> PersonChoice:
        """The person to follow in ``frame`` (see :func:`choose_person`), skeleton in the base frame."""
        people = [s.to_base(frame.T_base_cam) for s in self.estimate(frame)]
        return choose_person(people, frame.T_base_cam[:3, 3])

    def close(self) -> None:  # noqa: B027 - most backends hold nothing
        pass

    @classmethod
    def from_cell(cls, cell_file, context=None) -> PoseEstimator:
        """The pose backend a cell file names, from its ``[pose.options]``."""
        return build_from_options(cls, cell_file, "pose")

    def __enter__(self) -> PoseEstimator:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def build_pose_estimator(name: str = "mediapipe", **kwargs) -> PoseEstimator:
    """Build a registered pose backend; an unknown name is a ConfigError listing the known ones."""
    return build_backend(POSE_ESTIMATORS, "pose estimator", name, **kwargs)


class SkeletonSource(PoseEstimator):
    """3D joints given directly: a callable ``frame -> Skeleton | list[Skeleton] | None`` (the
    simulated operator, a mocap client), skeletons given once, or a JSON file.

    The file holds one skeleton object (``{"frame", "joints", "timestamp"}``, as
    :meth:`Skeleton.from_dict` reads), a list of them, or ``{"people": [...]}``. A skeleton's
    timestamp 0 takes the frame's timestamp.
    """

    name = "skeleton"

    def __init__(self, source: str | Path | Callable | Skeleton | Iterable[Skeleton] | None = None):
        if source is None:
            raise ConfigError("the skeleton pose backend needs a source: a JSON file path, skeletons, "
                              "or a callable frame -> skeletons")
        if isinstance(source, (str, Path)):
            self._fixed = load_skeletons(source)
            self._fn = None
        elif callable(source):
            self._fixed, self._fn = None, source
        elif isinstance(source, Skeleton):
            self._fixed, self._fn = [source], None
        else:
            self._fixed, self._fn = list(source), None
            if not all(isinstance(s, Skeleton) for s in self._fixed):
                raise ConfigError("SkeletonSource: expected Skeleton objects")

    @classmethod
    def from_cell(cls, cell_file, context=None) -> SkeletonSource:
        """In the simulated cell: the simulated operator's skeleton at each frame's time; otherwise
        the skeletons of ``[pose.options] source`` (a JSON file)."""
        if context is not None and context.world is not None:
            refuse_options(cell_file, "pose", "the 'skeleton' pose in the simulated cell (the operator's script)")
            return cls(context.world.script.skeleton)
        return super().from_cell(cell_file, context)

    def estimate(self, frame: RGBDFrame | None) -> list[Skeleton]:
        got = self._fn(frame) if self._fn is not None else self._fixed
        if got is None:
            return []
        people = [got] if isinstance(got, Skeleton) else list(got)
        t = 0.0 if frame is None else frame.timestamp
        return [s if s.timestamp or not t else Skeleton(s.joints, s.frame, t) for s in people]


def load_skeletons(path: str | Path) -> list[Skeleton]:
    """One or several skeletons from a JSON file; a bad file raises InputFileError naming the field."""
    data = read_json(path)
    if isinstance(data, dict) and "people" in data:
        data = data["people"]
        where = f"{path}: people"
    else:
        where = str(path)
    if isinstance(data, list):
        return [Skeleton.from_dict(d, f"{where}[{k}]") for k, d in enumerate(data)]
    if isinstance(data, dict):
        return [Skeleton.from_dict(data, where)]
    raise InputFileError(f"{path}: expected a skeleton object, a list of them, or {{'people': [...]}}")


@dataclass(frozen=True)
class PersonChoice:
    """The operator chosen among the people in view; ``status`` says what happened, for the user."""

    skeleton: Skeleton | None
    index: int | None  # position in the estimator's list
    people: int  # how many were in view
    status: str


def facing_score(skeleton: Skeleton, camera_position) -> float:
    """Cosine between the person's forward direction and the direction to the camera (NaN if unknown).

    Forward is ``up × (right_shoulder − left_shoulder)`` with up taken from the shoulders' midpoint
    to the nose (or the eyes): no hips needed, so a seated, table-occluded person works.
    """
    if not skeleton.has("left_shoulder", "right_shoulder"):
        return float("nan")
    head = next((n for n in ("nose", "right_eye", "left_eye") if skeleton.has(n)), None)
    if head is None:
        return float("nan")
    ls, rs = skeleton.joint("left_shoulder"), skeleton.joint("right_shoulder")
    mid = (ls + rs) / 2
    up = skeleton.joint(head) - mid
    fwd = np.cross(up, rs - ls)
    to_cam = np.asarray(camera_position, float) - mid
    n = np.linalg.norm(fwd) * np.linalg.norm(to_cam)
    return float(fwd @ to_cam / n) if n > 1e-9 else float("nan")


def choose_person(skeletons: list[Skeleton], camera_position=(0.0, 0.0, 0.0),
                  min_facing: float = 0.2) -> PersonChoice:
    """The person facing the camera (score ≥ ``min_facing``) and closest to it.

    ``camera_position``: the camera's centre in the skeletons' frame (the origin for camera-frame
    skeletons, ``T_base_cam[:3, 3]`` for base-frame ones). People without both shoulders cannot
    point and are skipped; with nobody facing the camera the closest person is taken and the
    status says so.
    """
    n = len(skeletons)
    if n == 0:
        return PersonChoice(None, None, 0, "nobody in view")
    cam = np.asarray(camera_position, float)
    usable = []
    for k, s in enumerate(skeletons):
        if s.has("left_shoulder", "right_shoulder"):
            mid = (s.joint("left_shoulder") + s.joint("right_shoulder")) / 2
            usable.append((k, float(np.linalg.norm(mid - cam)), facing_score(s, cam)))
    if not usable:
        return PersonChoice(None, None, n, f"{n} {'person' if n == 1 else 'people'} in view, but no upper "
                            "body (both shoulders) is visible")
    facing = [u for u in usable if u[2] >= min_facing]
    k, dist, _ = min(facing or usable, key=lambda u: u[1])
    if n == 1:
        status = "one person in view"
    elif facing:
        status = (f"{n} people in view: following the one facing the camera and closest to it "
                  f"({dist:.2f} m away; {len(facing)} facing the camera)")
    else:
        status = f"{n} people in view, none facing the camera: following the closest ({dist:.2f} m away)"
    return PersonChoice(skeletons[k], k, n, status)
