"""2D landmarks + aligned depth → 3D joints in the camera frame.

A joint's depth is read robustly from a small window around its pixel: holes (0, NaN, out of
range) are dropped; the window's median is taken as the surface the joint lies on and pixels more
than ``edge_tolerance_m`` from it (the background seen past an arm's silhouette, flying pixels at a
depth edge) are dropped too; the joint is kept only if enough of the window survives. A landmark
with low visibility, outside the image, or without a trustworthy depth is left out of the skeleton
(never guessed), so a pointing ray that needs it reports "no usable joint" instead of a wrong ray.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import ConfigError
from ..geometry import CameraIntrinsics


@dataclass(frozen=True)
class LiftConfig:
    """How a landmark's depth is read (pixels, metres)."""

    window_px: int = 7  # side of the square window around the landmark (odd)
    min_valid_fraction: float = 0.25  # of the window's pixels, after holes and edge pixels are dropped
    edge_tolerance_m: float = 0.04  # a pixel this far from the window's median depth is another surface
    min_depth_m: float = 0.15
    max_depth_m: float = 5.0
    min_visibility: float = 0.5  # landmarks the pose model is less sure of are left out

    def __post_init__(self) -> None:
        if self.window_px < 1 or self.window_px % 2 == 0:
            raise ConfigError("LiftConfig.window_px must be a positive odd pixel count")
        if not 0.0 < self.min_valid_fraction <= 1.0:
            raise ConfigError("LiftConfig.min_valid_fraction must be in (0, 1]")
        if not self.edge_tolerance_m > 0:
            raise ConfigError("LiftConfig.edge_tolerance_m must be a positive length in metres")
        if not 0.0 <= self.min_depth_m < self.max_depth_m:
            raise ConfigError("LiftConfig: need 0 <= min_depth_m < max_depth_m (metres)")
        if not 0.0 <= self.min_visibility <= 1.0:
            raise ConfigError("LiftConfig.min_visibility must be in [0, 1]")


def joint_depth(depth: np.ndarray, u: float, v: float, config: LiftConfig = LiftConfig()) -> float:
    """Robust depth (metres) at pixel (u, v) = (column, row); NaN if the window cannot be trusted."""
    h, w = depth.shape
    if not (np.isfinite(u) and np.isfinite(v)) or not (0 <= u < w and 0 <= v < h):
        return float("nan")
    r = config.window_px // 2
    ui, vi = int(round(u)), int(round(v))
    win = np.asarray(depth[max(0, vi - r):vi + r + 1, max(0, ui - r):ui + r + 1], dtype=float)
    n = config.window_px ** 2  # pixels cut off by the image border count as missing
    with np.errstate(invalid="ignore"):
        z = win[np.isfinite(win) & (win >= config.min_depth_m) & (win <= config.max_depth_m)]
    if z.size < config.min_valid_fraction * n:
        return float("nan")
    m = np.median(z)
    inliers = z[np.abs(z - m) <= config.edge_tolerance_m]
    if inliers.size < config.min_valid_fraction * n:
        return float("nan")
    return float(np.median(inliers))


def lift_landmarks(pixels: np.ndarray, visibility: np.ndarray, depth: np.ndarray, intrinsics: CameraIntrinsics,
                   config: LiftConfig = LiftConfig(), distortion: tuple[float, ...] | None = None) -> np.ndarray:
    """(N, 2) pixel landmarks (u, v) with (N,) visibility in [0, 1] → (N, 3) camera-frame points.

    Rows whose landmark is not visible enough, outside the image, or over a hole/edge are NaN.
    ``distortion``: the image's lens distortion (OpenCV order), undone before deprojecting.
    """
    pixels = np.asarray(pixels, dtype=float).reshape(-1, 2)
    visibility = np.asarray(visibility, dtype=float).reshape(-1)
    out = np.full((len(pixels), 3), np.nan)
    for i, ((u, v), vis) in enumerate(zip(pixels, visibility)):
        if not vis >= config.min_visibility:  # NaN visibility is "not visible"
            continue
        z = joint_depth(depth, u, v, config)
        if np.isfinite(z):
            out[i] = pixel_at_depth(u, v, z, intrinsics, distortion)
    return out


def pixel_at_depth(u: float, v: float, z: float, intrinsics: CameraIntrinsics,
                   distortion: tuple[float, ...] | None = None) -> np.ndarray:
    """The camera-frame point (m) seen at pixel (u, v) at depth ``z`` (m); ``distortion`` undone first."""
    x, y = (u - intrinsics.cx) / intrinsics.fx, (v - intrinsics.cy) / intrinsics.fy
    if distortion:
        from ..perception.frame import undistort_normalized

        x, y = (float(np.ravel(c)[0]) for c in undistort_normalized(np.array([x]), np.array([y]), tuple(distortion)))
    return np.array([x * z, y * z, z])
