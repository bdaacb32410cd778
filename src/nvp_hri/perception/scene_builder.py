"""Masks + depth -> the scene Γ: one (index, centroid, size, graspable) per object, base frame."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ..errors import ConfigError, PerceptionError
from ..geometry import transform_points
from ..scene import GRASP_MARGIN, Scene, SceneObject, fits_gripper
from .frame import RGBDFrame

#: Masks with fewer valid depth points than this give no object.
MIN_POINTS = 30
#: A box whose bottom is at most this far above the table is taken to rest on it.
REST_TOLERANCE = 0.03
#: Points further from the cluster's median point than median + MAD_K * sigma_MAD are outliers.
MAD_K = 3.5
#: ... but the bound never goes below median + this (metres), so small clusters keep their noise.
MIN_OUTLIER_SLACK = 0.01


def consistent_points(points: np.ndarray) -> np.ndarray:
    """(N,) bool: the points of one cluster that agree with it.

    Drops flying pixels and bits of the background a mask bled onto: points whose distance to the
    cluster's (per-axis) median exceeds ``median + max(MAD_K * 1.4826 * MAD, MIN_OUTLIER_SLACK)``.
    points: (N, 3) metres, any frame.
    """
    dist = np.linalg.norm(points - np.median(points, axis=0), axis=1)
    med = np.median(dist)
    mad = 1.4826 * np.median(np.abs(dist - med))
    return dist <= med + max(MAD_K * mad, MIN_OUTLIER_SLACK)


def build_scene(frame: RGBDFrame, masks: Sequence[np.ndarray], gripper_max_opening: float,
                table_height: float | None = None, margin: float = GRASP_MARGIN) -> Scene:
    """Summarise each mask as a :class:`~nvp_hri.scene.SceneObject` (Γ) in the base frame.

    frame: the frame the masks were computed on.
    masks: (H, W) bool masks, one per object (e.g. from a :class:`Segmenter`).
    gripper_max_opening: metres; an object is graspable when its smaller horizontal extent is
        at most ``gripper_max_opening - margin``.
    table_height: z of the table top (e.g. ``GeometricSegmenter.table_height``); None uses the
        base-frame convention z = 0. Boxes whose bottom is within 3 cm above it are extended down to
        it, since the camera does not see where an object meets the table.

    Per object: its valid-depth pixels are deprojected to base-frame points, outliers dropped by
    :func:`consistent_points`, centroid = mean of the points, box = per-axis [min, max] (bottom
    extended to the table), size = max - min, center = box centre. Masks with fewer than 30 valid
    points are dropped. Objects are sorted by centroid x, then y, and indexed 0..N-1.
    Returns a Scene (possibly with no objects). ConfigError for a bad gripper_max_opening, margin
    or table_height; PerceptionError for a mask that is not (H, W) bool.
    """
    if isinstance(gripper_max_opening, bool) or not isinstance(gripper_max_opening, (int, float)) \
            or not 0 < gripper_max_opening < 1:
        raise ConfigError(f"build_scene: gripper_max_opening must be metres in (0, 1), got {gripper_max_opening!r}")
    if isinstance(margin, bool) or not isinstance(margin, (int, float)) or not 0 <= margin < gripper_max_opening:
        raise ConfigError(f"build_scene: margin must be metres in [0, gripper_max_opening), got {margin!r}")
    table = 0.0 if table_height is None else float(table_height)
    if not np.isfinite(table):
        raise ConfigError(f"build_scene: table_height must be finite metres, got {table_height!r}")

    for i, mask in enumerate(masks):
        if not isinstance(mask, np.ndarray) or mask.shape != frame.shape or mask.dtype != bool:
            raise PerceptionError(f"build_scene: masks[{i}] must be a bool array of shape {frame.shape}, got "
                                  f"{getattr(mask, 'dtype', type(mask).__name__)} {getattr(mask, 'shape', '')}")
    found = []
    valid = frame.valid_depth()
    width = frame.shape[1]
    for mask in masks:
        v, u = np.divmod(np.flatnonzero(mask & valid), width)
        if v.size < MIN_POINTS:
            continue
        z = frame.depth[v, u].astype(np.float64)
        xr, yr = frame.pixel_rays()
        pts = transform_points(frame.T_base_cam, np.column_stack([xr[v, u] * z, yr[v, u] * z, z]))
        pts = pts[consistent_points(pts)]
        if len(pts) < MIN_POINTS:
            continue
        lo, hi = pts.min(axis=0), pts.max(axis=0)
        if table - REST_TOLERANCE <= lo[2] <= table + REST_TOLERANCE:
            # It rests on the table: the camera sees neither its underside nor the band the height
            # threshold cut off, and depth noise can dip a point just below the table.
            lo[2] = table
        found.append((pts.mean(axis=0), lo, hi, mask, pts))

    found.sort(key=lambda f: (f[0][0], f[0][1]))
    objects = []
    for index, (centroid, lo, hi, mask, pts) in enumerate(found):
        size = hi - lo
        graspable = fits_gripper(size, gripper_max_opening, margin)
        objects.append(SceneObject(index, centroid, size, graspable, center=(lo + hi) / 2, mask=mask, points=pts))
    return Scene(tuple(objects), float(gripper_max_opening), table)
