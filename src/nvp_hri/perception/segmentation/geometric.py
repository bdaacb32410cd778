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
from .base import Box, Segmenter, SegmenterConfig, facing_areas, frame_points_base, validate_boxes, workspace_mask

#: RANSAC needs at least this many workspace points to call something a table.
_MIN_PLANE_POINTS = 200
#: ... and at least this fraction of the low points on the plane.
_MIN_INLIER_FRACTION = 0.3
#: How many rounds edge pixels are handed to a neighbouring component (the edge band's width).
_REASSIGN_ROUNDS = 8
#: An unreadable pixel is bridged when at least this many of its 8 neighbours have a reading ...
_FILL_MIN_NEIGHBOURS = 3
_NEIGHBOURS = ((-1, -1), (-1, 0), (-1, 1), (0, -1), (0, 1), (1, -1), (1, 0), (1, 1))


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


#: Pixels darker than this (sum of the 8-bit channels) have no reliable colour.
_MIN_BRIGHTNESS = 45


def _chromaticity(rgb: np.ndarray) -> np.ndarray:
    """(h, w, 3) float32 ``255 * (r, g, b) / (r + g + b)``: colour without brightness, so shading and
    shadows are not colour edges; NaN where the pixel is too dark to have a colour."""
    c = rgb.astype(np.float32)
    total = c.sum(axis=-1, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        out = 255.0 * c / total
    out[total[..., 0] < _MIN_BRIGHTNESS] = np.nan
    return out


def _bridge_holes(points: np.ndarray, valid: np.ndarray, depth: np.ndarray, edge_threshold: float):
    """Give unreadable pixels amid a continuous surface the mean point of their readable neighbours.

    Only for connectivity: with 30-50 % of the pixels unreadable a surface falls apart into specks.
    A hole pixel is bridged when at least ``_FILL_MIN_NEIGHBOURS`` of its 8 neighbours have a reading
    and their depths agree within ``edge_threshold * depth`` (a hole on an occlusion edge, where
    stereo cameras lose depth, is left alone). The scene builder reads the frame's own depth, so
    bridged pixels never become points of Γ. Returns (points, valid, depth) with the bridges in.
    """
    holes = ~valid
    if not holes.any():
        return points, valid, depth
    h, w = valid.shape
    pv = np.pad(valid, 1)
    count = np.zeros((h, w), dtype=np.uint8)
    for dv, du in _NEIGHBOURS:
        count += pv[1 + dv:1 + dv + h, 1 + du:1 + du + w]
    cv, cu = np.nonzero(holes & (count >= _FILL_MIN_NEIGHBOURS))
    if cv.size == 0:
        return points, valid, depth
    # Sparse from here on: only the hole pixels next to readings (few, usually).
    zp = np.pad(np.where(valid, depth, np.nan).astype(np.float32), 1, constant_values=np.nan)
    nz = np.stack([zp[cv + 1 + dv, cu + 1 + du] for dv, du in _NEIGHBOURS], axis=1)  # (n, 8)
    ok = np.isfinite(nz)
    with np.errstate(invalid="ignore"):
        mean_z = np.nansum(nz, axis=1) / ok.sum(axis=1)
        spread = np.nanmax(nz, axis=1) - np.nanmin(nz, axis=1)
        bridge = spread <= edge_threshold * mean_z
    if not bridge.any():
        return points, valid, depth
    cv, cu, ok, mean_z = cv[bridge], cu[bridge], ok[bridge], mean_z[bridge]
    points = points.copy()
    for axis in points:
        ap = np.pad(axis, 1, constant_values=np.nan)
        vals = np.stack([ap[cv + 1 + dv, cu + 1 + du] for dv, du in _NEIGHBOURS], axis=1)
        axis[cv, cu] = np.nansum(np.where(ok, vals, 0.0), axis=1) / ok.sum(axis=1)
    depth = depth.copy()
    depth[cv, cu] = mean_z
    valid = valid.copy()
    valid[cv, cu] = True
    return points, valid, depth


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
    5. image-adjacent components whose 3D points come within ``merge_gap`` of each other are one
       object split by self-occlusion (a duck's head over its body, a mug handle behind the mug)
       and are merged; objects closer together than that merge too;
    6. holes a component encloses in the image are filled where they are unreadable or are
       table-level points inside its horizontal footprint (a bowl's floor), then specks are dropped:
       components showing the camera less than ``min_area`` m² (or fewer than ``min_pixels``).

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
        boxes = validate_boxes(exclude_boxes)
        points, valid = frame_points_base(frame, cfg.max_depth)
        plane = self.fit_table_plane(points, workspace_mask(points, valid, cfg, boxes, frame))
        points, valid, z = _bridge_holes(points, valid, frame.depth, cfg.depth_edge_threshold)
        workspace = workspace_mask(points, valid, cfg, boxes, frame)
        self.last_plane = plane

        with np.errstate(invalid="ignore"):
            height = points[2] - plane.height_at(points[0], points[1]).astype(np.float32)
            fg = workspace & (height > cfg.min_height_above_table)
        rows = np.flatnonzero(fg.any(axis=1))
        if rows.size == 0:
            return []
        cols = np.flatnonzero(fg.any(axis=0))
        crop = (slice(rows[0], rows[-1] + 1), slice(cols[0], cols[-1] + 1))
        P = np.ascontiguousarray(points[(slice(None), *crop)])
        depth = z[crop]
        chroma = _chromaticity(frame.rgb[crop]) if cfg.colour_edge_threshold > 0 else None
        labels = self._label(P, depth, fg[crop], chroma)
        K = frame.intrinsics
        labels = self._merge_parts(P, labels, depth, K, chroma)

        keep = self._not_specks(labels, depth, K)
        keep[0] = False
        labels = self._rejoin_fragments(labels, depth, keep)
        free = ~keep[labels]  # background and specks: what hole filling may hand to a component
        masks = []
        for lab, sl in enumerate(ndimage.find_objects(labels), start=1):
            if sl is None or not keep[lab]:
                continue
            comp = labels[sl] == lab
            extra = self._enclosed_table_level(comp, P[(slice(None), *sl)], free[sl])
            free[sl] &= ~extra  # a pixel enclosed by two nested components goes to the first only
            mask = np.zeros(frame.shape, dtype=bool)
            mask[crop][sl] = comp | extra
            masks.append(mask)
        return masks

    # -- steps ----------------------------------------------------------------------------------
    def _not_specks(self, labels: np.ndarray, depth: np.ndarray, K) -> np.ndarray:
        """(max label + 1,) bool: the components above the speck floor (``min_area``, ``min_pixels``)."""
        cfg = self.config
        counts = np.bincount(labels.ravel(), minlength=int(labels.max()) + 1)
        return (facing_areas(labels, depth, K.fx, K.fy) >= cfg.min_area) & (counts >= cfg.min_pixels)

    def fit_table_plane(self, points: np.ndarray, workspace: np.ndarray) -> TablePlane:
        """RANSAC plane z = a x + b y + c through the low workspace points.

        points: (3, H, W) planar base-frame points; workspace: (H, W) bool pixels to use.
        Raises PerceptionError("no table plane ...") when there are too few points, no consensus,
        or the best plane is tilted more than ``max_table_tilt_deg``.
        """
        import sklearn
        from sklearn.linear_model import LinearRegression, RANSACRegressor

        cfg = self.config
        idx = np.flatnonzero(workspace)
        if idx.size < _MIN_PLANE_POINTS:
            raise PerceptionError(
                f"no table plane: only {idx.size} valid depth points inside the workspace ROI "
                f"{cfg.roi_min}..{cfg.roi_max} (base frame); check T_base_cam and that the table is in view")
        rng = np.random.default_rng(cfg.seed)
        pick = rng.choice(idx, size=min(idx.size, 2 * cfg.plane_samples), replace=False)
        sample = points.reshape(3, -1)[:, pick].T.astype(np.float64)
        # Twice the sample, lowest half kept: objects stand on the table, so the low points are table.
        low = sample[sample[:, 2] <= np.median(sample[:, 2])]
        ransac = RANSACRegressor(LinearRegression(), min_samples=3, residual_threshold=cfg.plane_inlier_threshold,
                                 max_trials=200, stop_probability=0.995, random_state=cfg.seed)
        try:
            # The sample is finite by construction: skip sklearn's per-trial input checks (~30% of the fit).
            with sklearn.config_context(assume_finite=True, skip_parameter_validation=True):
                ransac.fit(low[:, :2], low[:, 2])
        except ValueError as exc:
            raise PerceptionError(
                f"no table plane: RANSAC found no consensus among the workspace points ({exc})") from None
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

    def _label(self, P: np.ndarray, depth: np.ndarray, fg: np.ndarray, rgb: np.ndarray | None = None) -> np.ndarray:
        """(h, w) int32 component labels (0 = none) of the foreground ``fg``; P is (3, h, w) planar,
        rgb (h, w, 3) the :func:`_chromaticity` image (None: depth edges only)."""
        cfg = self.config
        k = np.float32(cfg.depth_edge_threshold)
        z = depth.astype(np.float32, copy=False)
        # Squared 3D distances between horizontal (v, u)-(v, u+1) and vertical (v, u)-(v+1, u)
        # neighbours, +inf unless both pixels are foreground.
        d_h = np.zeros((fg.shape[0], fg.shape[1] - 1), dtype=np.float32)
        d_v = np.zeros((fg.shape[0] - 1, fg.shape[1]), dtype=np.float32)
        for axis in P:
            d_h += np.square(axis[:, 1:] - axis[:, :-1])
            d_v += np.square(axis[1:] - axis[:-1])
        d_h[~(fg[:, 1:] & fg[:, :-1])] = np.inf
        d_v[~(fg[1:] & fg[:-1])] = np.inf
        thr_h = np.square(k * np.minimum(z[:, 1:], z[:, :-1]))
        thr_v = np.square(k * np.minimum(z[1:], z[:-1]))
        if rgb is not None and cfg.colour_edge_threshold > 0:
            # A colour edge cuts too, however smooth the depth (two objects of one height touching);
            # the parts of one object it cuts are joined again in _merge_parts unless both are large
            # and differ in mean colour. Only continuous foreground pairs can change their verdict.
            ct = np.float32(cfg.colour_edge_threshold) ** 2
            for d, thr, a, b in ((d_h, thr_h, rgb[:, 1:], rgb[:, :-1]), (d_v, thr_v, rgb[1:], rgb[:-1])):
                cand = np.nonzero(d <= thr)
                diff = a[cand] - b[cand]
                with np.errstate(invalid="ignore"):
                    colour_edge = np.einsum("ij,ij->i", diff, diff) > ct
                thr[cand[0][colour_edge], cand[1][colour_edge]] = -1.0
        jump_h = np.isfinite(d_h) & (d_h > thr_h)
        jump_v = np.isfinite(d_v) & (d_v > thr_v)

        edge = np.zeros_like(fg)
        edge[:, 1:] |= jump_h
        edge[:, :-1] |= jump_h
        edge[1:] |= jump_v
        edge[:-1] |= jump_v
        labels, _ = ndimage.label(fg & ~edge)

        # Edge pixels follow continuous links only, so one never joins the surface it jumps to.
        # Sparse over the pending pixels: there are few of them.
        pv, pu = np.nonzero(edge & fg)
        if pv.size == 0:
            return labels
        h, w = fg.shape
        link_h = np.where(d_h <= thr_h, d_h, np.inf)
        link_v = np.where(d_v <= thr_v, d_v, np.inf)
        for _ in range(_REASSIGN_ROUNDS):
            best_d = np.full(pv.size, np.inf, dtype=np.float32)
            best_l = np.zeros(pv.size, dtype=labels.dtype)
            for ok, nv, nu, lv, lu, link in (
                (pu < w - 1, pv, pu + 1, pv, pu, link_h),  # right neighbour, link (v, u)
                (pu > 0, pv, pu - 1, pv, pu - 1, link_h),  # left, link (v, u-1)
                (pv < h - 1, pv + 1, pu, pv, pu, link_v),  # down, link (v, u)
                (pv > 0, pv - 1, pu, pv - 1, pu, link_v),  # up, link (v-1, u)
            ):
                i = np.flatnonzero(ok)
                nl = labels[nv[i], nu[i]]
                d = link[lv[i], lu[i]]
                better = (nl > 0) & (d < best_d[i])
                best_d[i[better]] = d[better]
                best_l[i[better]] = nl[better]
            done = best_l > 0
            if not done.any():
                break
            labels[pv[done], pu[done]] = best_l[done]
            pv, pu = pv[~done], pu[~done]
            if pv.size == 0:
                break
        return labels

    def _merge_parts(self, P: np.ndarray, labels: np.ndarray, depth: np.ndarray, K,
                     rgb: np.ndarray | None = None) -> np.ndarray:
        """Merge image-adjacent components whose surfaces come within ``merge_gap`` in 3D.

        Self-occlusion splits one object into components (a duck's head over its body, a mug
        handle behind the mug, the arms of a cross-shaped part); they still touch in 3D, while
        separate objects that only overlap in the image are far apart.
        P: (3, h, w) planar points, labels: (h, w) int components, depth: (h, w) metres, K: the
        camera's intrinsics, rgb: (h, w, 3) colours or None. Two parts that are both above the speck
        floor and whose mean colours differ by more than
        ``colour_edge_threshold`` stay apart however close they are: two objects that touch.
        Returns relabelled components (consecutive labels from 1).
        """
        from scipy.spatial import cKDTree

        n = int(labels.max())
        if n < 2:
            return labels
        counts = np.bincount(labels.ravel(), minlength=n + 1)
        codes = []
        for a, b in ((labels[:, :-1], labels[:, 1:]), (labels[:-1], labels[1:])):
            sel = (a != b) & (a > 0) & (b > 0)
            a, b = a[sel].astype(np.int64), b[sel].astype(np.int64)
            # Key each unordered pair by (larger component, smaller one): the larger one gets the tree.
            big = np.where(counts[a] >= counts[b], a, b)
            codes.append(big * (n + 1) + (a + b - big))
        codes = np.unique(np.concatenate(codes))
        if codes.size == 0:
            return labels
        hosts: dict[int, list[int]] = {}
        for big, small in zip((codes // (n + 1)).tolist(), (codes % (n + 1)).tolist()):
            hosts.setdefault(big, []).append(small)

        slices = ndimage.find_objects(labels)
        cache: dict[int, np.ndarray] = {}

        def points_of(lab: int) -> np.ndarray:
            if lab not in cache:
                sl = slices[lab - 1]
                cache[lab] = P[(slice(None), *sl)][:, labels[sl] == lab].T
            return cache[lab]

        parent = list(range(n + 1))
        colour = None
        if rgb is not None and self.config.colour_edge_threshold > 0:
            flat = labels.ravel()
            colour = np.zeros((n + 1, 3))
            for ch in range(3):
                colour[:, ch] = np.bincount(flat, weights=np.nan_to_num(rgb[..., ch], nan=255 / 3).ravel(),
                                            minlength=n + 1) / np.maximum(counts, 1)
        big_part = self._not_specks(labels, depth, K)
        focal = max(K.fx, K.fy)

        def root(i: int) -> int:
            while parent[i] != i:
                parent[i] = parent[parent[i]]
                i = parent[i]
            return i

        gap_max = self.config.merge_gap
        # A point within gap_max of another projects within this many pixels of it (nearest depth).
        near = max(float(np.min(depth[labels > 0])), 1e-3)
        pad = int(np.ceil(gap_max * focal / near)) + 2
        h, w = labels.shape
        for host, parts in hosts.items():
            # Only the host's points near its smaller neighbours can be within gap_max of them.
            r0 = max(min(slices[p - 1][0].start for p in parts) - pad, 0)
            r1 = min(max(slices[p - 1][0].stop for p in parts) + pad, h)
            c0 = max(min(slices[p - 1][1].start for p in parts) - pad, 0)
            c1 = min(max(slices[p - 1][1].stop for p in parts) + pad, w)
            win = (slice(r0, r1), slice(c0, c1))
            host_points = P[(slice(None), *win)][:, labels[win] == host].T
            if len(host_points) == 0:
                continue
            tree = cKDTree(host_points)
            pts = [points_of(part) for part in parts]
            owner = np.repeat(np.arange(len(parts)), [len(q) for q in pts])
            dist = tree.query(np.concatenate(pts), k=1, distance_upper_bound=gap_max)[0]
            gaps = np.full(len(parts), np.inf)
            np.minimum.at(gaps, owner, dist)
            for part in np.asarray(parts)[gaps <= gap_max].tolist():
                if colour is not None and big_part[part] and big_part[host] and \
                        np.linalg.norm(colour[part] - colour[host]) > self.config.colour_edge_threshold:
                    continue
                ra, rb = root(part), root(host)
                if ra != rb:
                    parent[max(ra, rb)] = min(ra, rb)
        roots = np.array([root(i) for i in range(n + 1)])
        _, relabel = np.unique(roots, return_inverse=True)  # root 0 (background) stays 0
        return relabel.astype(labels.dtype)[labels]

    def _rejoin_fragments(self, labels: np.ndarray, depth: np.ndarray, keep: np.ndarray) -> np.ndarray:
        """Give each speck that touches exactly one kept component, on that component's side of the
        depth edge between them, to that component.

        A few pixels at an object's rim split off at a depth jump are part of its outline: dropping
        them moves its box. A speck is on the component's side when its median depth is no farther
        than the component's pixels along their shared border plus the edge threshold (a speck of
        the surface behind lies beyond it). labels: (h, w) components; depth: (h, w) metres; keep:
        (max label + 1,) the components above the speck floor. Returns the relabelled components.
        """
        specks = np.flatnonzero(~keep)
        specks = specks[specks > 0]
        if specks.size == 0 or not keep.any():
            return labels
        k = self.config.depth_edge_threshold
        slices = ndimage.find_objects(labels)
        out = labels
        for sp in specks.tolist():
            sl = slices[sp - 1]
            if sl is None:
                continue
            # The speck's bounding box grown by one pixel: its 4-neighbours are inside.
            win = tuple(slice(max(s.start - 1, 0), s.stop + 1) for s in sl)
            mine = labels[win] == sp
            ring = ndimage.binary_dilation(mine, structure=ndimage.generate_binary_structure(2, 1)) & ~mine
            neighbours = np.unique(labels[win][ring])
            neighbours = neighbours[(neighbours > 0) & keep[neighbours]]
            if neighbours.size != 1:
                continue
            host = int(neighbours[0])
            border = ring & (labels[win] == host)
            z_speck = float(np.median(depth[win][mine]))
            z_host = float(np.median(depth[win][border]))
            if z_speck <= z_host * (1 + k):
                if out is labels:
                    out = labels.copy()
                out[win][mine] = host
        return out

    def _enclosed_table_level(self, comp: np.ndarray, P: np.ndarray, free: np.ndarray) -> np.ndarray:
        """Pixels enclosed by ``comp`` in the image that belong to it although it did not get them.

        comp: (h, w) bool component inside its bounding slice; P: (3, h, w) its planar points;
        free: (h, w) bool pixels no kept component owns. A free hole pixel joins when it has no
        reading or its point lies inside the component's horizontal footprint (a bowl's floor is
        table-level; the table seen through a mug handle lies behind it, outside the footprint).
        """
        holes = ndimage.binary_fill_holes(comp) & ~comp & free
        if not holes.any():
            return holes
        x, y = P[0], P[1]
        cx, cy = x[comp], y[comp]
        with np.errstate(invalid="ignore"):
            inside = (x >= np.nanmin(cx)) & (x <= np.nanmax(cx)) & (y >= np.nanmin(cy)) & (y <= np.nanmax(cy))
        return holes & (inside | ~np.isfinite(P[2]))
