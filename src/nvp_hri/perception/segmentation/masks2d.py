"""From 2D mask proposals (SAM, MobileSAM, any image segmenter) to object masks every backend agrees on.

An image-only segmenter proposes masks that know nothing of depth: the table, the wall, half of a
neighbour, the same object three times at three granularities. :func:`refine_masks` keeps what the
scene builder can trust, with the same workspace rules as the geometric backend:

1. **workspace**: only pixels with valid depth inside the ROI, outside every exclude box;
2. **table / background rejection**: only pixels more than ``min_height_above_table`` above the
   fitted table plane; a proposal that keeps less than ``min_foreground_fraction`` of its pixels is
   the table or the background and is dropped;
3. **depth consistency**: inside a proposal, neighbouring pixels whose 3D points jump by more than
   ``depth_edge_threshold * depth`` are cut apart; the largest 3D-connected part is kept with the
   parts that come within ``merge_gap`` of it (a mug's handle), the rest (a neighbour the mask bled
   onto, the background seen past an edge) is dropped;
4. **duplicates and overlaps**: largest first, a proposal whose IoU with a kept mask is at least
   ``duplicate_iou`` is merged into it; one lying mostly (``containment``) inside a kept mask is a
   part of it and is dropped; pixels claimed by two masks stay with the one kept first, so the
   output masks are disjoint;
5. masks below the speck floor (``min_area`` m² facing the camera, ``min_pixels``) are dropped.
"""

from __future__ import annotations

from abc import abstractmethod
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from scipy import ndimage

from ...errors import PerceptionError
from ..frame import RGBDFrame
from .base import Box, Segmenter, SegmenterConfig, frame_points_base, is_speck, validate_boxes, workspace_mask


@dataclass(frozen=True)
class MaskFilterConfig:
    """Thresholds of :func:`refine_masks` beyond the shared :class:`SegmenterConfig`.

    min_foreground_fraction: share of a proposal's pixels that must stand above the table.
    duplicate_iou: proposals overlapping a kept mask with at least this IoU are merged into it.
    containment: proposals with at least this share of their pixels inside a kept mask are parts of it.
    max_area_fraction: proposals covering more than this share of the image are background.
    """

    min_foreground_fraction: float = 0.3
    duplicate_iou: float = 0.5
    containment: float = 0.8
    max_area_fraction: float = 0.4


@dataclass
class RefineStats:
    """What :func:`refine_masks` did with the proposals (counts)."""

    proposals: int = 0
    background: int = 0
    merged: int = 0
    parts: int = 0
    specks: int = 0
    trimmed_px: int = 0
    kept: int = 0
    reasons: list[str] = field(default_factory=list)


def _depth_consistent(mask: np.ndarray, P: np.ndarray, z: np.ndarray, cfg: SegmenterConfig) -> np.ndarray:
    """The 3D-consistent part of ``mask`` (all arrays cropped to the mask's bounding box)."""
    from scipy.spatial import cKDTree

    k = np.float32(cfg.depth_edge_threshold)
    d_h = np.zeros((mask.shape[0], mask.shape[1] - 1), dtype=np.float32)
    d_v = np.zeros((mask.shape[0] - 1, mask.shape[1]), dtype=np.float32)
    for axis in P:
        d_h += np.square(axis[:, 1:] - axis[:, :-1])
        d_v += np.square(axis[1:] - axis[:-1])
    with np.errstate(invalid="ignore"):
        jump_h = mask[:, 1:] & mask[:, :-1] & ~(d_h <= np.square(k * np.minimum(z[:, 1:], z[:, :-1])))
        jump_v = mask[1:] & mask[:-1] & ~(d_v <= np.square(k * np.minimum(z[1:], z[:-1])))
    edge = np.zeros_like(mask)
    edge[:, 1:] |= jump_h
    edge[:, :-1] |= jump_h
    edge[1:] |= jump_v
    edge[:-1] |= jump_v
    labels, n = ndimage.label(mask & ~edge)
    if n <= 1:
        return mask if n == 1 else np.zeros_like(mask)
    counts = np.bincount(labels.ravel())
    counts[0] = 0
    main = int(np.argmax(counts))
    keep = np.zeros(n + 1, dtype=bool)
    keep[main] = True
    tree = cKDTree(P[:, labels == main].T)
    for lab in np.flatnonzero(counts >= 1):
        if lab == main:
            continue
        pts = P[:, labels == lab].T
        if np.min(tree.query(pts[:: max(1, len(pts) // 200)], k=1, distance_upper_bound=cfg.merge_gap)[0]) \
                <= cfg.merge_gap:
            keep[lab] = True
    kept = keep[labels]
    # Edge pixels next to a kept part stay with it (a mask is not eroded at its own outline).
    return kept | (edge & mask & ndimage.binary_dilation(kept))


def refine_masks(frame: RGBDFrame, proposals: Sequence[np.ndarray], points: np.ndarray, foreground: np.ndarray,
                 config: SegmenterConfig, filters: MaskFilterConfig | None = None) -> tuple[list[np.ndarray], RefineStats]:
    """Turn 2D proposals into disjoint, depth-consistent object masks (see the module docstring).

    frame: the frame the proposals were computed on. proposals: (H, W) bool masks (any order).
    points: (3, H, W) planar base-frame points (:func:`frame_points_base`). foreground: (H, W) bool,
    pixels inside the workspace and above the table plane. Returns (masks, stats).
    PerceptionError for a proposal that is not an (H, W) bool array.
    """
    filters = filters or MaskFilterConfig()
    stats = RefineStats(proposals=len(proposals))
    H, W = frame.shape
    z = frame.depth
    candidates = []
    for i, m in enumerate(proposals):
        if not isinstance(m, np.ndarray) or m.shape != (H, W) or m.dtype != bool:
            raise PerceptionError(f"refine_masks: proposals[{i}] must be a bool array of shape {(H, W)}, got "
                                  f"{getattr(m, 'dtype', type(m).__name__)} {getattr(m, 'shape', '')}")
        area = int(np.count_nonzero(m))
        if area == 0:
            continue
        if area > filters.max_area_fraction * H * W:
            stats.background += 1
            continue
        fg = m & foreground
        n_fg = int(np.count_nonzero(fg))
        if n_fg < filters.min_foreground_fraction * area:
            stats.background += 1
            continue
        rows, cols = np.flatnonzero(fg.any(axis=1)), np.flatnonzero(fg.any(axis=0))
        sl = (slice(rows[0], rows[-1] + 1), slice(cols[0], cols[-1] + 1))
        part = _depth_consistent(fg[sl], points[(slice(None), *sl)], z[sl], config)
        out = np.zeros((H, W), dtype=bool)
        out[sl] = part
        stats.trimmed_px += area - int(np.count_nonzero(out))
        if is_speck(out, frame, config):
            stats.specks += 1
            continue
        candidates.append(out)

    candidates.sort(key=lambda m: -int(np.count_nonzero(m)))
    kept: list[np.ndarray] = []
    claimed = np.zeros((H, W), dtype=bool)
    for m in candidates:
        area = int(np.count_nonzero(m))
        merged = False
        for j, k in enumerate(kept):
            inter = int(np.count_nonzero(m & k))
            if inter == 0:
                continue
            if inter / (area + np.count_nonzero(k) - inter) >= filters.duplicate_iou:
                kept[j] = k | (m & ~(claimed & ~k))
                claimed |= kept[j]
                stats.merged += 1
                merged = True
                break
        if merged:
            continue
        if np.count_nonzero(m & claimed) >= filters.containment * area:
            stats.parts += 1
            continue
        own = m & ~claimed
        if is_speck(own, frame, config):
            stats.specks += 1
            continue
        kept.append(own)
        claimed |= own
    stats.kept = len(kept)
    return kept, stats


class MaskProposalSegmenter(Segmenter):
    """A segmenter made of an image-only mask proposer and :func:`refine_masks`.

    Subclasses implement :meth:`propose` (RGB in, bool masks out). The table plane is fitted as the
    geometric backend does; after :meth:`segment`, :attr:`last_plane`, :attr:`table_height` and
    :attr:`last_stats` describe the frame.
    """

    def __init__(self, config: SegmenterConfig | None = None, filters: MaskFilterConfig | None = None):
        super().__init__(config)
        from .geometric import GeometricSegmenter

        self.filters = filters or MaskFilterConfig()
        self._plane_fitter = GeometricSegmenter(self.config)
        self.last_plane = None
        self.last_stats: RefineStats | None = None

    @property
    def table_height(self) -> float | None:
        return None if self.last_plane is None else self.last_plane.height

    @abstractmethod
    def propose(self, rgb: np.ndarray) -> list[np.ndarray]:
        """(H, W, 3) uint8 RGB -> (H, W) bool mask proposals, in any order, possibly overlapping."""

    def segment(self, frame: RGBDFrame, exclude_boxes: Sequence[Box] = ()) -> list[np.ndarray]:
        if not isinstance(frame, RGBDFrame):
            raise PerceptionError(f"{type(self).__name__}.segment: expected an RGBDFrame, got {type(frame).__name__}")
        cfg = self.config
        boxes = validate_boxes(exclude_boxes)
        points, valid = frame_points_base(frame, cfg.max_depth)
        workspace = workspace_mask(points, valid, cfg, boxes, frame)
        plane = self._plane_fitter.fit_table_plane(points, workspace)
        self.last_plane = plane
        with np.errstate(invalid="ignore"):
            fg = workspace & (points[2] - plane.height_at(points[0], points[1]).astype(np.float32)
                              > cfg.min_height_above_table)
        masks, self.last_stats = refine_masks(frame, self.propose(frame.rgb), points, fg, cfg, self.filters)
        return masks
