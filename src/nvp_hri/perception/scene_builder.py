"""Masks + depth -> the scene Γ: one (index, centroid, size, graspable) per object, base frame."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ..errors import ConfigError, PerceptionError
from ..geometry import invert_transform, project, transform_points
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
#: A measured width may be off by this many pixels at the object's depth: its silhouette's edges are
#: quantised to the pixel grid. An object that fits the gripper only if its width were exact is kept
#: as an obstacle. (Larger allowances were tried on the varied layouts' tuning seeds: 2-4 px agree a
#: little more often with the truth, 90.7-91.8 % against 89.7 %, but refuse objects the demo's
#: scenarios pick; most wrong flags come from a back the camera cannot see, which no allowance fixes.)
WIDTH_UNCERTAINTY_PX = 1.0
#: Probes for a hidden bottom: this far below an object's lowest seen points (metres) ...
BOTTOM_PROBE_DEPTH = 0.02
#: ... hidden when the camera sees something at least this much nearer there (metres) ...
OCCLUDER_MARGIN = 0.01
#: ... for at least this share of the probes.
HIDDEN_SHARE = 0.5


def bottom_hidden(frame: RGBDFrame, points: np.ndarray) -> bool:
    """True when the camera cannot see what lies just below an object's lowest points.

    points: (N, 3) base-frame points of one object. The points within 1 cm of its lowest one are
    moved BOTTOM_PROBE_DEPTH down and projected into the image: a probe is hidden when it falls
    outside the image or the depth reading there is OCCLUDER_MARGIN nearer than the probe (something
    in front of it), and the bottom is hidden when HIDDEN_SHARE of the probes are. Then the object,
    seen above whatever hides its foot, is taken to stand on the table like the rest. A probe that
    shows the table or the object's support behind it means the camera sees the bottom.
    """
    low = points[points[:, 2] <= points[:, 2].min() + 0.01]
    probes = low - np.array([0.0, 0.0, BOTTOM_PROBE_DEPTH])
    cam = transform_points(invert_transform(frame.T_base_cam), probes)
    uv = np.nan_to_num(np.round(project(cam, frame.intrinsics)), nan=-1.0).astype(np.int64)
    h, w = frame.shape
    inside = (uv[:, 0] >= 0) & (uv[:, 0] < w) & (uv[:, 1] >= 0) & (uv[:, 1] < h) & (cam[:, 2] > 0)
    hidden = ~inside
    seen = frame.depth[uv[inside, 1], uv[inside, 0]]
    hidden[inside] = np.isfinite(seen) & (seen > 0) & (seen < cam[inside, 2] - OCCLUDER_MARGIN)
    return bool(np.mean(hidden) >= HIDDEN_SHARE)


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
    gripper_max_opening: metres; an object is graspable when its smaller horizontal extent plus its
        width uncertainty (WIDTH_UNCERTAINTY_PX pixels at its depth) is at most
        ``gripper_max_opening - margin``.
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
        if table - REST_TOLERANCE <= lo[2] <= table + REST_TOLERANCE or (lo[2] > table and bottom_hidden(frame, pts)):
            # It rests on the table: the camera sees neither its underside nor the band the height
            # threshold cut off, and depth noise can dip a point just below the table. An object
            # whose foot is hidden behind a nearer one stands on the table too.
            lo[2] = table
        unc = WIDTH_UNCERTAINTY_PX * float(np.median(z)) / max(frame.intrinsics.fx, frame.intrinsics.fy)
        found.append((pts.mean(axis=0), lo, hi, mask, pts, unc))

    found.sort(key=lambda f: (f[0][0], f[0][1]))
    objects = []
    for index, (centroid, lo, hi, mask, pts, unc) in enumerate(found):
        size = hi - lo
        graspable = fits_gripper(size, gripper_max_opening, margin, unc)
        objects.append(SceneObject(index, centroid, size, graspable, center=(lo + hi) / 2, mask=mask, points=pts,
                                   width_uncertainty=unc))
    return Scene(tuple(objects), float(gripper_max_opening), table)
