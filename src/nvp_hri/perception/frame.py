"""One RGB-D observation with the calibration needed to put its pixels in the robot base frame."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import PerceptionError
from ..geometry import CameraIntrinsics


@dataclass(frozen=True, eq=False)
class RGBDFrame:
    """A registered colour + depth image pair.

    rgb: (H, W, 3) uint8, aligned pixel for pixel with ``depth``.
    depth: (H, W) float32 metres along the optical axis; 0 or NaN means "no reading".
        A float64 array is accepted and stored as float32.
    intrinsics: pinhole model of the depth image; ``H = intrinsics.height``, ``W = intrinsics.width``.
    T_base_cam: (4, 4) float64 rigid transform mapping camera optical-frame points to the base frame.
    timestamp: seconds on the session clock.

    Raises PerceptionError naming the offending field when the arrays do not fit the intrinsics.
    """

    rgb: np.ndarray
    depth: np.ndarray
    intrinsics: CameraIntrinsics
    T_base_cam: np.ndarray
    timestamp: float = 0.0

    def __post_init__(self) -> None:
        if not isinstance(self.intrinsics, CameraIntrinsics):
            raise PerceptionError(
                f"RGBDFrame.intrinsics: expected CameraIntrinsics, got {type(self.intrinsics).__name__}")
        shape = (int(self.intrinsics.height), int(self.intrinsics.width))

        rgb = self.rgb
        if not isinstance(rgb, np.ndarray) or rgb.dtype != np.uint8:
            raise PerceptionError(
                f"RGBDFrame.rgb: expected a uint8 array, got {getattr(rgb, 'dtype', type(rgb).__name__)}")
        if rgb.shape != (*shape, 3):
            raise PerceptionError(f"RGBDFrame.rgb: expected shape {(*shape, 3)} from the intrinsics, got {rgb.shape}")

        depth = self.depth
        if not isinstance(depth, np.ndarray) or depth.dtype not in (np.float32, np.float64):
            raise PerceptionError(
                "RGBDFrame.depth: expected float32 metres (convert uint16 millimetres with depth / 1000), "
                f"got {getattr(depth, 'dtype', type(depth).__name__)}")
        if depth.shape != shape:
            raise PerceptionError(f"RGBDFrame.depth: expected shape {shape} from the intrinsics, got {depth.shape}")
        if depth.dtype != np.float32:
            object.__setattr__(self, "depth", depth.astype(np.float32))

        try:
            T = np.asarray(self.T_base_cam, dtype=float)
        except (TypeError, ValueError):
            raise PerceptionError("RGBDFrame.T_base_cam: expected a 4x4 numeric matrix") from None
        if T.shape != (4, 4) or not np.all(np.isfinite(T)):
            raise PerceptionError(f"RGBDFrame.T_base_cam: expected a finite 4x4 matrix, got shape {T.shape}")
        R = T[:3, :3]
        if (not np.allclose(T[3], [0.0, 0.0, 0.0, 1.0], atol=1e-9)
                or not np.allclose(R.T @ R, np.eye(3), atol=1e-5) or np.linalg.det(R) < 0):
            raise PerceptionError("RGBDFrame.T_base_cam: not a rigid transform (rotation must be orthonormal, "
                                  "det +1, last row [0 0 0 1])")
        object.__setattr__(self, "T_base_cam", T)

        try:
            ts = float(self.timestamp)
        except (TypeError, ValueError):
            raise PerceptionError("RGBDFrame.timestamp: expected seconds as a number") from None
        if not np.isfinite(ts):
            raise PerceptionError("RGBDFrame.timestamp: must be finite")
        object.__setattr__(self, "timestamp", ts)

    @property
    def shape(self) -> tuple[int, int]:
        """(H, W) of the images."""
        return self.depth.shape  # type: ignore[return-value]

    def valid_depth(self, max_depth: float = np.inf) -> np.ndarray:
        """(H, W) bool: pixels with a finite reading in (0, max_depth] metres."""
        d = self.depth
        with np.errstate(invalid="ignore"):
            return np.isfinite(d) & (d > 0) & (d <= max_depth)
