"""Rigid transforms, pinhole deprojection and the distances the pipeline is built on.

Conventions used everywhere in the package:

* Lengths are metres, angles in the public API are degrees (radians inside numeric code).
* The **base frame** is the robot's: origin at the centre of the UR base flange on the table top,
  +x forward (towards the operator), +y to the robot's left, +z up.
* The **camera frame** is the optical frame: +x right in the image, +y down, +z along the optical axis.
* ``T_a_b`` is the 4x4 homogeneous matrix that maps points expressed in frame *b* into frame *a*
  (so ``P_base = T_base_cam @ P_cam``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import ConfigError


@dataclass(frozen=True)
class CameraIntrinsics:
    """Pinhole intrinsics of an image of ``width`` x ``height`` pixels (focal lengths in pixels)."""

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float

    def __post_init__(self) -> None:
        for name in ("width", "height"):
            if int(getattr(self, name)) <= 0:
                raise ConfigError(f"CameraIntrinsics.{name} must be a positive pixel count")
        for name in ("fx", "fy"):
            value = float(getattr(self, name))
            if not np.isfinite(value) or value <= 0:
                raise ConfigError(f"CameraIntrinsics.{name} must be a positive focal length in pixels")

    @property
    def K(self) -> np.ndarray:
        """The 3x3 camera matrix."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @classmethod
    def from_fov(cls, width: int, height: int, vertical_fov_deg: float) -> CameraIntrinsics:
        """Square-pixel intrinsics with the principal point at the image centre."""
        f = 0.5 * height / np.tan(np.radians(vertical_fov_deg) / 2.0)
        return cls(width, height, f, f, (width - 1) / 2.0, (height - 1) / 2.0)

    def to_dict(self) -> dict:
        return {k: getattr(self, k) for k in ("width", "height", "fx", "fy", "cx", "cy")}


def make_transform(rotation: np.ndarray, translation) -> np.ndarray:
    """4x4 homogeneous matrix from a 3x3 rotation and a translation (metres)."""
    T = np.eye(4)
    T[:3, :3] = rotation
    T[:3, 3] = np.asarray(translation, dtype=float)
    return T


def invert_transform(T: np.ndarray) -> np.ndarray:
    """Inverse of a rigid 4x4 transform, without a general matrix inverse."""
    R = T[:3, :3]
    t = T[:3, 3]
    return make_transform(R.T, -R.T @ t)


def transform_points(T: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Apply 4x4 ``T`` to (N, 3) points; returns (N, 3) float64."""
    points = np.asarray(points, dtype=float)
    return points @ T[:3, :3].T + T[:3, 3]


def look_at(eye, target, up=(0.0, 0.0, 1.0)) -> np.ndarray:
    """``T_base_cam`` of an optical-frame camera at ``eye`` looking at ``target`` (both base frame)."""
    eye = np.asarray(eye, dtype=float)
    z = np.asarray(target, dtype=float) - eye
    z /= np.linalg.norm(z)
    x = np.cross(z, np.asarray(up, dtype=float))
    if np.linalg.norm(x) < 1e-9:
        raise ConfigError("look_at: the viewing direction is parallel to 'up'")
    x /= np.linalg.norm(x)
    y = np.cross(z, x)  # optical +y points down in the image
    return make_transform(np.column_stack([x, y, z]), eye)


def deproject(depth: np.ndarray, intrinsics: CameraIntrinsics, pixels: np.ndarray | None = None) -> np.ndarray:
    """Pixels and their depth to 3D points in the camera frame: ``P_cam = K^-1 [u v 1]^T * depth``.

    depth: (H, W) float, metres along the optical axis; 0 or non-finite means "no reading".
    pixels: optional (N, 2) integer array of (u, v) = (column, row). Without it every pixel is used.
    Returns (N, 3) float64 camera-frame points (N = H*W without ``pixels``); invalid depths give NaN rows.
    """
    depth = np.asarray(depth, dtype=float)
    if pixels is None:
        v, u = np.indices(depth.shape)
        u = u.ravel()
        v = v.ravel()
        z = depth.ravel()
    else:
        pixels = np.asarray(pixels)
        u, v = pixels[:, 0], pixels[:, 1]
        z = depth[v, u]
    z = np.where(np.isfinite(z) & (z > 0), z, np.nan)
    x = (u - intrinsics.cx) / intrinsics.fx * z
    y = (v - intrinsics.cy) / intrinsics.fy * z
    return np.column_stack([x, y, z])


def project(points_cam: np.ndarray, intrinsics: CameraIntrinsics) -> np.ndarray:
    """Camera-frame (N, 3) points to (N, 2) float pixel coordinates (u, v); points behind give NaN."""
    points_cam = np.asarray(points_cam, dtype=float).reshape(-1, 3)
    z = np.where(points_cam[:, 2] > 1e-9, points_cam[:, 2], np.nan)
    u = intrinsics.fx * points_cam[:, 0] / z + intrinsics.cx
    v = intrinsics.fy * points_cam[:, 1] / z + intrinsics.cy
    return np.column_stack([u, v])


def point_line_distance(points: np.ndarray, line_p1, line_p2) -> np.ndarray:
    """The paper's d_k = |(l2 - l1) x (l1 - g_k)| / |l2 - l1| for (N, 3) points; returns (N,)."""
    p1 = np.asarray(line_p1, dtype=float)
    d = np.asarray(line_p2, dtype=float) - p1
    norm = np.linalg.norm(d)
    if norm < 1e-12:
        raise ValueError("point_line_distance: the two line points coincide")
    return np.linalg.norm(np.cross(d, p1 - np.asarray(points, dtype=float)), axis=-1) / norm


def rotation_about_axis(axis, angle_rad: float) -> np.ndarray:
    """3x3 rotation by ``angle_rad`` about the unit ``axis`` (right-hand rule)."""
    axis = np.asarray(axis, dtype=float)
    axis = axis / np.linalg.norm(axis)
    x, y, z = axis
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    C = 1 - c
    return np.array(
        [
            [c + x * x * C, x * y * C - z * s, x * z * C + y * s],
            [y * x * C + z * s, c + y * y * C, y * z * C - x * s],
            [z * x * C - y * s, z * y * C + x * s, c + z * z * C],
        ]
    )


def perturb_direction(direction, sigma_deg: float, rng: np.random.Generator) -> np.ndarray:
    """Rotate a unit vector by a random angle ~ |N(0, sigma)| about a random perpendicular axis."""
    d = np.asarray(direction, dtype=float)
    d = d / np.linalg.norm(d)
    helper = np.array([1.0, 0.0, 0.0]) if abs(d[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    a = np.cross(d, helper)
    a /= np.linalg.norm(a)
    b = np.cross(d, a)
    phi = rng.uniform(0.0, 2 * np.pi)
    axis = np.cos(phi) * a + np.sin(phi) * b
    angle = np.radians(rng.normal(0.0, sigma_deg))
    return rotation_about_axis(axis, angle) @ d


def rigid_transform_problem(T, atol: float = 1e-4) -> str | None:
    """Why ``T`` is not a rigid 4x4 transform — shape, finiteness, an orthonormal rotation with
    determinant +1, last row [0 0 0 1] — or None when it is one."""
    try:
        T = np.asarray(T, dtype=float)
    except (TypeError, ValueError):
        return "expected a 4x4 matrix of numbers"
    if T.shape != (4, 4):
        return f"expected a 4x4 matrix, got shape {T.shape}"
    if not np.all(np.isfinite(T)):
        return "expected finite numbers (no NaN or infinity)"
    R = T[:3, :3]
    if not np.allclose(R @ R.T, np.eye(3), atol=atol) or np.linalg.det(R) < 0:
        return "not a rigid transform: the rotation part must be orthonormal with determinant +1"
    if not np.allclose(T[3], [0.0, 0.0, 0.0, 1.0], atol=1e-9):
        return "not a rigid transform: the last row must be [0 0 0 1]"
    return None


def rigid_transform_from_json(text: str, where: str = "--T-base-cam") -> np.ndarray:
    """A rigid 4x4 transform from JSON text (a command-line flag), or InputFileError naming ``where``."""
    import json

    from .errors import InputFileError

    try:
        T = np.asarray(json.loads(text), dtype=float)
    except (json.JSONDecodeError, TypeError, ValueError, RecursionError):
        raise InputFileError(f"{where}: expected a 4x4 JSON matrix of numbers") from None
    problem = rigid_transform_problem(T)
    if problem:
        raise InputFileError(f"{where}: {problem}")
    return T
