"""A base frame for a scene with no robot: levelled on the supporting plane the camera looks down on.

Used to run the segmenters on RGB-D data recorded without a calibrated robot (the Middlebury
motorcycle in the benchmark, a first look at a new camera): the dominant plane in the lower part of
the image becomes z = 0.
"""

from __future__ import annotations

import numpy as np

from ..errors import PerceptionError
from ..geometry import make_transform
from .frame import RGBDFrame


def level_camera(frame: RGBDFrame, lower_fraction: float = 0.4, inlier_threshold: float = 0.02,
                 seed: int = 0) -> tuple[np.ndarray, dict]:
    """``T_base_cam`` of a frame whose origin is below the camera on the support plane, z up
    (towards the camera), x the optical axis projected on the plane (metres).

    The plane is fitted with RANSAC (scikit-learn) on the valid points of the lowest
    ``lower_fraction`` of the image rows, as camera-frame ``y = a x + b z + c`` (the camera looks
    roughly level or down). Returns (T_base_cam, info) with info = {"normal_cam", "inlier_fraction",
    "extent": [[xmin, xmax], [ymin, ymax]] of the 2nd..98th percentile of all points, base frame}.
    PerceptionError when there are too few points or no plane.
    """
    from sklearn.linear_model import LinearRegression, RANSACRegressor

    h, w = frame.shape
    valid = frame.valid_depth()
    xr, yr = frame.pixel_rays()
    z = frame.depth
    P = np.stack([xr * z, yr * z, z], axis=-1)
    low = valid.copy()
    low[: int(h * (1 - lower_fraction))] = False
    pts = P[low]
    if len(pts) < 200:
        raise PerceptionError(f"level_camera: only {len(pts)} valid points in the lower image; no support plane")
    rng = np.random.default_rng(seed)
    pts = pts[rng.choice(len(pts), size=min(len(pts), 4000), replace=False)]
    ransac = RANSACRegressor(LinearRegression(), min_samples=3, residual_threshold=inlier_threshold,
                             max_trials=300, random_state=seed)
    try:
        ransac.fit(pts[:, [0, 2]], pts[:, 1])
    except ValueError as exc:
        raise PerceptionError(f"level_camera: no support plane ({exc})") from None
    a, b = ransac.estimator_.coef_
    c = float(ransac.estimator_.intercept_)
    # Plane: a x - y + b z + c = 0; the camera (origin) is on the side where -y (up) is positive.
    n = np.array([a, -1.0, b])
    n /= np.linalg.norm(n)
    if np.dot(n, [0.0, -1.0, 0.0]) < 0:
        n = -n
    nv = np.array([a, -1.0, b])
    origin = -c * nv / np.dot(nv, nv)  # the camera centre's foot on the plane
    fwd = np.array([0.0, 0.0, 1.0]) - np.dot([0.0, 0.0, 1.0], n) * n
    if np.linalg.norm(fwd) < 1e-6:
        raise PerceptionError("level_camera: the camera looks straight at the plane; no forward direction")
    fwd /= np.linalg.norm(fwd)
    left = np.cross(n, fwd)
    R_cam_base = np.column_stack([fwd, left, n])  # base axes in camera coordinates
    T_cam_base = make_transform(R_cam_base, origin)
    T_base_cam = np.linalg.inv(T_cam_base)
    T_base_cam[3] = [0, 0, 0, 1]
    allp = P[valid] @ T_base_cam[:3, :3].T + T_base_cam[:3, 3]
    ext = np.percentile(allp[:, :2], [2, 98], axis=0).T
    return T_base_cam, {"normal_cam": n.tolist(), "inlier_fraction": float(np.mean(ransac.inlier_mask_)),
                        "extent": ext.tolist()}
