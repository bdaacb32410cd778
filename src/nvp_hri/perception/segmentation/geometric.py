"""The default offline CPU segmenter: table plane + height + depth discontinuities, no classes.

Everything that sticks out of the table inside the workspace is an object; objects touching in the
image are told apart where their 3D surfaces jump. Works on any object the camera sees with depth,
trained on nothing.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from ...errors import PerceptionError
from ..frame import RGBDFrame
from .base import Box, Segmenter, SegmenterConfig, frame_points_base, workspace_mask

#: RANSAC needs at least this many workspace points to call something a table.
_MIN_PLANE_POINTS = 200
#: ... and at least this fraction of the low points on the plane.
_MIN_INLIER_FRACTION = 0.3
#: How many rounds edge pixels are handed to a neighbouring component (the edge band's width).
_REASSIGN_ROUNDS = 8
#: A component whose lowest point is this far above the foreground cut does not reach the table.
_FLOAT_MARGIN = 0.004


@dataclass(frozen=True)
class TablePlane:
    """The fitted support plane z = a x + b y + c (base frame, metres).

    height: z of the plane at the ROI centre (x, y), what :class:`~nvp_hri.scene.Scene` calls
        ``table_height``.
    inlier_fraction: share of the low workspace points within the inlier threshold of the plane.
    """

    a: float
    b: float
    c: float
    height: float
    inlier_fraction: float

    def height_at(self, x, y) -> np.ndarray:
        """Plane z at base-frame (x, y) (scalars or arrays of the same shape), metres."""
        return self.a * np.asarray(x) + self.b * np.asarray(y) + self.c

    @property
    def normal(self) -> np.ndarray:
        """(3,) unit upward normal, base frame."""
        n = np.array([-self.a, -self.b, 1.0])
        return n / np.linalg.norm(n)

    @property
    def tilt_deg(self) -> float:
        """Angle between the plane and the horizontal, degrees."""
        return float(np.degrees(np.arccos(np.clip(self.normal[2], -1.0, 1.0))))


class GeometricSegmenter(Segmenter):
    """Class-agnostic segmentation from depth geometry alone.

    1. every pixel is deprojected and moved to the base frame; points outside the ROI or inside an
       exclude box are dropped;
    2. the table plane is fitted with RANSAC on a seeded subsample of the lowest points;
    3. foreground = points more than ``min_height_above_table`` above the plane;
    4. neighbouring foreground pixels whose 3D points jump by more than
       ``depth_edge_threshold * depth`` are edge pixels; the rest is labelled into 4-connected
       components on the image grid, and edge pixels then join the neighbouring component they are
       continuous with (so masks are not eroded at occlusion boundaries);
    5. a component that does not reach down to the table (its lowest point is more than 4 mm above
       the foreground cut) and comes within ``merge_gap`` in 3D of an image-adjacent component is a
       self-occluded part (a duck's head over its body, a mug handle behind the mug) and joins it;
    6. holes a component encloses in the image are filled where they are unreadable or are
       table-level points inside its horizontal footprint (a bowl's floor), then components smaller
       than ``min_pixels`` are dropped.

    After each :meth:`segment` call, :attr:`last_plane` holds the fitted :class:`TablePlane`
    (and :attr:`table_height` its height at the ROI centre) for the scene builder. The segmenter
    keeps that state, so use one instance per camera thread.
    """

    name = "geometric"

    def __init__(self, config: SegmenterConfig | None = None):
        super().__init__(config)
        self.last_plane: TablePlane | None = None

    @property
    def table_height(self) -> float | None:
        """Table z at the ROI centre from the last :meth:`segment` call (None before the first)."""
        return None if self.last_plane is None else self.last_plane.height

    def segment(self, frame: RGBDFrame, exclude_boxes: Sequence[Box] = ()) -> list[np.ndarray]:
        if not isinstance(frame, RGBDFrame):
            raise PerceptionError(f"GeometricSegmenter.segment: expected an RGBDFrame, got {type(frame).__name__}")
        cfg = self.config
        points, valid = frame_points_base(frame, cfg.max_depth)
        workspace = workspace_mask(points, valid, cfg, exclude_boxes)
        plane = self.fit_table_plane(points, workspace)
        self.last_plane = plane

        rows = np.flatnonzero(workspace.any(axis=1))
        cols = np.flatnonzero(workspace.any(axis=0))
        crop = (slice(rows[0], rows[-1] + 1), slice(cols[0], cols[-1] + 1))
        P = points[crop]
        with np.errstate(invalid="ignore"):
            height = P[..., 2] - plane.height_at(P[..., 0], P[..., 1]).astype(np.float32)
            fg = workspace[crop] & (height > cfg.min_height_above_table)
        if not fg.any():
            return []
        labels = self._label(P, frame.depth[crop], fg)
        labels = self._merge_parts(P, height, labels)

        counts = np.bincount(labels.ravel())
        masks = []
        for lab, sl in enumerate(ndimage.find_objects(labels), start=1):
            if sl is None or counts[lab] < cfg.min_pixels:
                continue
            comp = labels[sl] == lab
            mask = np.zeros(frame.shape, dtype=bool)
            mask[crop][sl] = comp | self._enclosed_table_level(comp, P[sl], labels[sl])
            masks.append(mask)
        return masks

    # -- steps ----------------------------------------------------------------------------------
    def fit_table_plane(self, points: np.ndarray, workspace: np.ndarray) -> TablePlane:
        """RANSAC plane z = a x + b y + c through the low workspace points.

        points: (H, W, 3) base-frame points; workspace: (H, W) bool pixels to use.
        Raises PerceptionError("no table plane ...") when there are too few points, no consensus,
        or the best plane is tilted more than ``max_table_tilt_deg``.
        """
        from sklearn.linear_model import LinearRegression, RANSACRegressor

        cfg = self.config
        idx = np.flatnonzero(workspace)
        if idx.size < _MIN_PLANE_POINTS:
            raise PerceptionError(
                f"no table plane: only {idx.size} valid depth points inside the workspace ROI "
                f"{cfg.roi_min}..{cfg.roi_max} (base frame); check T_base_cam and that the table is in view")
        rng = np.random.default_rng(cfg.seed)
        flat = points.reshape(-1, 3)
        # Twice the sample, lowest half kept: objects stand on the table, so the low points are table.
        sample = flat[rng.choice(idx, size=min(idx.size, 2 * cfg.plane_samples), replace=False)].astype(np.float64)
        low = sample[sample[:, 2] <= np.median(sample[:, 2])]
        ransac = RANSACRegressor(LinearRegression(), min_samples=3, residual_threshold=cfg.plane_inlier_threshold,
                                 max_trials=200, stop_probability=0.995, random_state=cfg.seed)
        try:
            ransac.fit(low[:, :2], low[:, 2])
        except ValueError as exc:
            raise PerceptionError(f"no table plane: RANSAC found no consensus among the workspace points ({exc})") from None
        inlier_fraction = float(np.mean(ransac.inlier_mask_))
        if inlier_fraction < _MIN_INLIER_FRACTION:
            raise PerceptionError(
                f"no table plane: only {inlier_fraction:.0%} of the low workspace points lie on one plane")
        a, b = ransac.estimator_.coef_
        c = ransac.estimator_.intercept_
        # The low half is biased downwards by the depth noise: refit on every sample point near the plane.
        near = np.abs(sample[:, 2] - (a * sample[:, 0] + b * sample[:, 1] + c)) <= cfg.plane_inlier_threshold
        if near.sum() >= 3:
            A = np.column_stack([sample[near, :2], np.ones(near.sum())])
            a, b, c = np.linalg.lstsq(A, sample[near, 2], rcond=None)[0]
        centre = cfg.roi_center
        plane = TablePlane(float(a), float(b), float(c), float(a * centre[0] + b * centre[1] + c), inlier_fraction)
        if plane.tilt_deg > cfg.max_table_tilt_deg:
            raise PerceptionError(
                f"no table plane: the dominant low plane is tilted {plane.tilt_deg:.1f} deg "
                f"(> max_table_tilt_deg = {cfg.max_table_tilt_deg}); check T_base_cam")
        return plane

    def _label(self, P: np.ndarray, depth: np.ndarray, fg: np.ndarray) -> np.ndarray:
        """(h, w) int32 component labels (0 = none) of the foreground ``fg`` of the cropped points ``P``."""
        k = np.float32(self.config.depth_edge_threshold)
        z = depth.astype(np.float32, copy=False)
        # Squared 3D distance between horizontal (v, u)-(v, u+1) and vertical (v, u)-(v+1, u) neighbours,
        # +inf where either pixel is not foreground.
        d_h = np.sum((P[:, 1:] - P[:, :-1]) ** 2, axis=-1)
        d_v = np.sum((P[1:] - P[:-1]) ** 2, axis=-1)
        d_h[~(fg[:, 1:] & fg[:, :-1])] = np.inf
        d_v[~(fg[1:] & fg[:-1])] = np.inf
        thr_h = (k * np.minimum(z[:, 1:], z[:, :-1])) ** 2
        thr_v = (k * np.minimum(z[1:], z[:-1])) ** 2
        jump_h = np.isfinite(d_h) & (d_h > thr_h)
        jump_v = np.isfinite(d_v) & (d_v > thr_v)

        edge = np.zeros_like(fg)
        edge[:, 1:] |= jump_h
        edge[:, :-1] |= jump_h
        edge[1:] |= jump_v
        edge[:-1] |= jump_v
        labels, _ = ndimage.label(fg & ~edge)

        # Links an edge pixel may follow: continuous ones only, so it never joins the surface it jumps to.
        link_h = np.where(d_h <= thr_h, d_h, np.inf)
        link_v = np.where(d_v <= thr_v, d_v, np.inf)
        pending = fg & (labels == 0)
        h, w = fg.shape
        for _ in range(_REASSIGN_ROUNDS):
            if not pending.any():
                break
            best_d = np.full((h, w), np.inf, dtype=np.float32)
            best_l = np.zeros((h, w), dtype=labels.dtype)
            # (target slice, neighbour slice, link distances) for right, left, down and up neighbours.
            for tgt, src, dist in (
                ((slice(None), slice(0, w - 1)), (slice(None), slice(1, w)), link_h),
                ((slice(None), slice(1, w)), (slice(None), slice(0, w - 1)), link_h),
                ((slice(0, h - 1), slice(None)), (slice(1, h), slice(None)), link_v),
                ((slice(1, h), slice(None)), (slice(0, h - 1), slice(None)), link_v),
            ):
                nl = labels[src]
                better = pending[tgt] & (nl > 0) & (dist < best_d[tgt])
                best_d[tgt][better] = dist[better]
                best_l[tgt][better] = nl[better]
            assign = pending & (best_l > 0)
            if not assign.any():
                break
            labels[assign] = best_l[assign]
            pending &= ~assign
        return labels

    def _merge_parts(self, P: np.ndarray, height: np.ndarray, labels: np.ndarray) -> np.ndarray:
        """Merge components that do not reach the table into the touching neighbour they are part of.

        P: (h, w, 3) points, height: (h, w) metres above the table, labels: (h, w) int components.
        Returns relabelled components (consecutive labels from 1).
        """
        from scipy.spatial import cKDTree

        n = int(labels.max())
        if n < 2:
            return labels
        index = np.arange(1, n + 1)
        lowest = np.asarray(ndimage.minimum(height, labels, index))
        floating = lowest > self.config.min_height_above_table + _FLOAT_MARGIN
        if not floating.any():
            return labels
        # Image-adjacent component pairs (4-neighbours with different labels).
        pairs = set()
        for a, b in ((labels[:, :-1], labels[:, 1:]), (labels[:-1], labels[1:])):
            sel = (a > 0) & (b > 0) & (a != b)
            if sel.any():
                pairs.update(map(tuple, np.unique(np.stack([a[sel], b[sel]], axis=1), axis=0).tolist()))
        parent = list(range(n + 1))

        def root(i: int) -> int:
            while parent[i] != i:
                parent[i] = parent[parent[i]]
                i = parent[i]
            return i

        trees: dict[int, cKDTree] = {}

        def tree(lab: int) -> cKDTree:
            if lab not in trees:
                trees[lab] = cKDTree(P[labels == lab])
            return trees[lab]

        best: dict[int, tuple[float, int]] = {}
        for a, b in pairs:
            for part, other in ((a, b), (b, a)):
                if floating[part - 1]:
                    # The smaller set queries the larger one's tree: the gap is symmetric.
                    gap = float(tree(other).query(P[labels == part], k=1, distance_upper_bound=self.config.merge_gap)[0].min())
                    if gap <= self.config.merge_gap and gap < best.get(part, (np.inf, 0))[0]:
                        best[part] = (gap, other)
        if not best:
            return labels
        for part, (_, other) in best.items():
            ra, rb = root(part), root(other)
            if ra != rb:
                parent[ra] = rb
        lut = np.zeros(n + 1, dtype=labels.dtype)
        roots = {}
        for lab in index:
            lut[lab] = roots.setdefault(root(int(lab)), len(roots) + 1)
        return lut[labels]

    def _enclosed_table_level(self, comp: np.ndarray, P: np.ndarray, labels: np.ndarray) -> np.ndarray:
        """Pixels enclosed by ``comp`` in the image that belong to it although they are not foreground.

        comp: (h, w) bool component inside its bounding slice; P: (h, w, 3) its points; labels: the
        slice's labels. A hole pixel joins when no other component owns it and it either has no
        reading or its point lies inside the component's horizontal footprint (a bowl's floor is
        table-level; the table seen through a mug handle lies behind it, outside the footprint).
        """
        holes = ndimage.binary_fill_holes(comp) & ~comp & (labels == 0)
        if not holes.any():
            return holes
        xy = P[comp][:, :2]
        lo, hi = np.nanmin(xy, axis=0), np.nanmax(xy, axis=0)
        hx, hy = P[..., 0], P[..., 1]
        with np.errstate(invalid="ignore"):
            inside = (hx >= lo[0]) & (hx <= hi[0]) & (hy >= lo[1]) & (hy <= hi[1])
        return holes & (inside | ~np.isfinite(P[..., 2]))
