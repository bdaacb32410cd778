"""One RGB-D observation with the calibration needed to put its pixels in the robot base frame."""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from ..errors import PerceptionError
from ..geometry import CameraIntrinsics, rigid_transform_problem


@dataclass(frozen=True, eq=False)
class RGBDFrame:
    """A registered colour + depth image pair.

    rgb: (H, W, 3) uint8, aligned pixel for pixel with ``depth``.
    depth: (H, W) float32 metres along the optical axis; 0 or NaN means "no reading".
        A float64 array is accepted and stored as float32.
    intrinsics: pinhole model of the depth image; ``H = intrinsics.height``, ``W = intrinsics.width``.
    T_base_cam: (4, 4) float64 rigid transform mapping camera optical-frame points to the base frame.
    timestamp: seconds on the session clock.
    distortion: None (an ideal pinhole, or an image already rectified) or the lens distortion of
        the depth image in OpenCV's order ``(k1, k2, p1, p2[, k3[, k4, k5, k6]])`` (Brown-Conrady,
        normalised image coordinates); a tuple of zeros is stored as None.

    Raises PerceptionError naming the offending field when the arrays do not fit the intrinsics.
    """

    rgb: np.ndarray
    depth: np.ndarray
    intrinsics: CameraIntrinsics
    T_base_cam: np.ndarray
    timestamp: float = 0.0
    distortion: tuple[float, ...] | None = None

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

        problem = rigid_transform_problem(self.T_base_cam, atol=1e-5)
        if problem:
            raise PerceptionError(f"RGBDFrame.T_base_cam: {problem}")
        object.__setattr__(self, "T_base_cam", np.asarray(self.T_base_cam, dtype=float))

        try:
            ts = float(self.timestamp)
        except (TypeError, ValueError):
            raise PerceptionError("RGBDFrame.timestamp: expected seconds as a number") from None
        if not np.isfinite(ts):
            raise PerceptionError("RGBDFrame.timestamp: must be finite")
        object.__setattr__(self, "timestamp", ts)
        object.__setattr__(self, "distortion", check_distortion(self.distortion, "RGBDFrame.distortion"))

    @property
    def shape(self) -> tuple[int, int]:
        """(H, W) of the images."""
        return self.depth.shape  # type: ignore[return-value]

    def pixel_rays(self) -> tuple[np.ndarray, np.ndarray]:
        """(H, W) float32 undistorted normalised coordinates ``x = X/Z``, ``y = Y/Z`` of every pixel's ray.

        A point at depth z on pixel (u, v) is ``(x[v, u] * z, y[v, u] * z, z)`` in the camera frame.
        Cached per (intrinsics, distortion); the arrays are read-only.
        """
        return _pixel_rays(self.intrinsics, self.distortion)

    def valid_depth(self, max_depth: float = np.inf) -> np.ndarray:
        """(H, W) bool: pixels with a finite reading in (0, max_depth] metres."""
        d = self.depth
        with np.errstate(invalid="ignore"):
            return np.isfinite(d) & (d > 0) & (d <= max_depth)


def check_distortion(value, name: str = "distortion") -> tuple[float, ...] | None:
    """Validate OpenCV-order distortion coefficients; returns a float tuple, or None for none/all-zero."""
    if value is None:
        return None
    try:
        arr = np.asarray(value, dtype=float).ravel()
    except (TypeError, ValueError):
        raise PerceptionError(f"{name}: expected 4, 5 or 8 numbers (k1, k2, p1, p2[, k3[, k4, k5, k6]])") from None
    if arr.size not in (4, 5, 8) or not np.all(np.isfinite(arr)):
        raise PerceptionError(f"{name}: expected 4, 5 or 8 finite numbers (k1, k2, p1, p2[, k3[, k4, k5, k6]]), "
                              f"got {arr.size}")
    if not np.any(arr):
        return None
    return tuple(float(v) for v in arr)


def undistort_normalized(xd: np.ndarray, yd: np.ndarray, coeffs: tuple[float, ...],
                         iterations: int = 20) -> tuple[np.ndarray, np.ndarray]:
    """Invert OpenCV's distortion model on distorted normalised coordinates (fixed-point iteration,
    as ``cv2.undistortPoints`` does). Returns the ideal pinhole coordinates (x, y)."""
    c = np.zeros(8)
    c[:len(coeffs)] = coeffs
    k1, k2, p1, p2, k3, k4, k5, k6 = c
    x, y = xd.copy(), yd.copy()
    for _ in range(iterations):
        r2 = x * x + y * y
        radial = (1 + ((k3 * r2 + k2) * r2 + k1) * r2) / (1 + ((k6 * r2 + k5) * r2 + k4) * r2)
        dx = 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
        dy = p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
        x = (xd - dx) / radial
        y = (yd - dy) / radial
    return x, y


@lru_cache(maxsize=8)
def _pixel_rays(intrinsics: CameraIntrinsics, distortion: tuple[float, ...] | None) -> tuple[np.ndarray, np.ndarray]:
    u = (np.arange(intrinsics.width, dtype=np.float64) - intrinsics.cx) / intrinsics.fx
    v = (np.arange(intrinsics.height, dtype=np.float64) - intrinsics.cy) / intrinsics.fy
    shape = (intrinsics.height, intrinsics.width)
    if distortion is None:
        xr = np.broadcast_to(u.astype(np.float32)[None, :], shape)
        yr = np.broadcast_to(v.astype(np.float32)[:, None], shape)
        return xr, yr
    x, y = undistort_normalized(*np.meshgrid(u, v), distortion)
    xr, yr = x.astype(np.float32), y.astype(np.float32)
    xr.flags.writeable = False
    yr.flags.writeable = False
    return xr, yr
