"""The 3D upper-body skeleton B: joint name → position (metres) in the camera or base frame."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import InputFileError, NoPersonInView
from ..geometry import transform_points
from ..scene import parse_vec3, read_json

JOINTS = ("nose", "left_eye", "right_eye", "left_shoulder", "right_shoulder", "left_elbow",
          "right_elbow", "left_wrist", "right_wrist", "left_index", "right_index")


@dataclass(frozen=True, eq=False)
class Skeleton:
    """Joints (3,) float arrays; ``frame`` is "camera" (optical) or "base"; ``timestamp`` in seconds."""

    joints: dict
    frame: str = "camera"
    timestamp: float = 0.0

    def __post_init__(self) -> None:
        if self.frame not in ("camera", "base"):
            raise InputFileError(f"skeleton.frame: expected 'camera' or 'base', got {self.frame!r}")

    def has(self, *names: str) -> bool:
        return all(n in self.joints and np.all(np.isfinite(self.joints[n])) for n in names)

    def joint(self, name: str) -> np.ndarray:
        if not self.has(name):
            raise NoPersonInView(f"the skeleton has no usable '{name}' joint")
        return np.asarray(self.joints[name], dtype=float)

    def to_base(self, T_base_cam: np.ndarray) -> Skeleton:
        if self.frame == "base":
            return self
        names = list(self.joints)
        pts = transform_points(T_base_cam, np.array([self.joints[n] for n in names]))
        return Skeleton(dict(zip(names, pts)), "base", self.timestamp)

    def to_dict(self) -> dict:
        return {"frame": self.frame, "timestamp": self.timestamp,
                "joints": {k: [round(float(x), 5) for x in v] for k, v in self.joints.items()}}

    @classmethod
    def from_dict(cls, data: Any, source: str = "skeleton") -> Skeleton:
        if not isinstance(data, dict):
            raise InputFileError(f"{source}: expected a JSON object with 'frame' and 'joints'")
        frame = data.get("frame", "camera")
        if frame not in ("camera", "base"):
            raise InputFileError(f"{source}: frame: expected 'camera' or 'base', got {frame!r}")
        joints_in = data.get("joints")
        if not isinstance(joints_in, dict) or not joints_in:
            raise InputFileError(f"{source}: joints: expected an object of name → [x, y, z]")
        joints = {}
        for name, v in joints_in.items():
            if name not in JOINTS:
                raise InputFileError(f"{source}: joints.{name}: unknown joint; known: {', '.join(JOINTS)}")
            joints[name] = parse_vec3(v, f"{source}: joints.{name}")
        t = data.get("timestamp", 0.0)
        if isinstance(t, bool) or not isinstance(t, (int, float)):
            raise InputFileError(f"{source}: timestamp: expected seconds")
        return cls(joints, frame, float(t))

    @classmethod
    def load(cls, path: str | Path) -> Skeleton:
        return cls.from_dict(read_json(path), str(path))
