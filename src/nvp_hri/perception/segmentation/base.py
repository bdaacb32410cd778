"""The class-agnostic segmenter interface, its configuration, and the backend registry.

A segmenter turns one :class:`~nvp_hri.perception.frame.RGBDFrame` into one boolean pixel mask per
object on the table, without knowing what the objects are. Every backend shares the same workspace
rules, so they live here: a region of interest in the base frame (which keeps the robot base and the
operator out) and the robot self-filter boxes (the gripper and what it holds).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ...errors import ConfigError
from ...geometry import invert_transform, project, transform_points
from ...registry import build_backend
from ..frame import RGBDFrame

#: An axis-aligned box in the base frame: ((3,) min corner, (3,) max corner), metres.
Box = tuple[np.ndarray, np.ndarray]


def _vec3(name: str, value) -> tuple[float, float, float]:
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ConfigError(f"SegmenterConfig.{name}: expected 3 numbers (metres, base frame)") from None
    if arr.shape != (3,) or not np.all(np.isfinite(arr)):
        raise ConfigError(f"SegmenterConfig.{name}: expected 3 finite numbers (metres, base frame)")
    return tuple(float(v) for v in arr)  # type: ignore[return-value]


@dataclass(frozen=True)
class SegmenterConfig:
    """Workspace and thresholds shared by the segmentation backends (metres, base frame).

    roi_min, roi_max: corners of the workspace box; points outside are ignored. The defaults start
        22 cm in front of the base (the UR5 base and shoulder stay out) and end at x = 0.95 m,
        before the operator.
    min_height_above_table: a pixel is foreground when its point is this far above the table plane.
    depth_edge_threshold: two neighbouring pixels whose 3D points are further apart than
        ``depth_edge_threshold * depth`` (metres, i.e. this value at 1 m, growing linearly with depth)
        belong to different surfaces.
    colour_edge_threshold: two neighbouring pixels whose chromaticities ``255 (r, g, b) / (r + g + b)``
        differ by more than this (Euclidean; brightness and shading ignored) are a colour edge; 0
        turns colour edges off.
        Colour edges cut like depth edges; the parts of one object they cut are joined again
        (``merge_gap``) unless neither is a speck and their mean colours differ by more than
        this: two objects of one height touching are told apart by colour where depth cannot.
    merge_gap: image-adjacent components whose points come this close in 3D (metres) are merged:
        the parts of one object split by self-occlusion. Objects closer than this become one mask.
    min_area: masks whose surface facing the camera is smaller than this (m²: each pixel counts
        ``z² / (fx fy)``, the patch it sees at its depth z) are dropped as specks. A floor in metres,
        not pixels: a 4 cm object 1.5 m away covers ~120 px and stays; a speck at 0.8 m does not.
        The default, 4 cm², is a 2 x 2 cm patch.
    min_pixels: ... and so are masks of fewer pixels than this, whatever their depth (too few to
        have a shape).
    max_depth: readings beyond this are discarded (metres along the optical axis).
    plane_inlier_threshold: RANSAC residual (vertical metres) for a table point.
    plane_samples: how many low points RANSAC fits the table plane on.
    max_table_tilt_deg: a fitted plane tilted more than this from horizontal is not a table.
    seed: seeds the plane-fit subsampling and RANSAC, so one frame always gives the same masks.
    """

    roi_min: tuple[float, float, float] = (0.22, -0.60, -0.05)
    roi_max: tuple[float, float, float] = (0.95, 0.60, 0.40)
    min_height_above_table: float = 0.008
    depth_edge_threshold: float = 0.015
    colour_edge_threshold: float = 40.0
    merge_gap: float = 0.02
    min_area: float = 4e-4
    min_pixels: int = 30
    max_depth: float = 2.5
    plane_inlier_threshold: float = 0.006
    plane_samples: int = 2000
    max_table_tilt_deg: float = 15.0
    seed: int = 0

    def __post_init__(self) -> None:
        lo = _vec3("roi_min", self.roi_min)
        hi = _vec3("roi_max", self.roi_max)
        object.__setattr__(self, "roi_min", lo)
        object.__setattr__(self, "roi_max", hi)
        for axis, a, b in zip("xyz", lo, hi):
            if a >= b:
                raise ConfigError(f"SegmenterConfig.roi_min/roi_max: the {axis} range is empty ({a} >= {b})")
        positive = {
            "min_height_above_table": (0.0, 0.2),
            "depth_edge_threshold": (0.0, 0.5),
            "merge_gap": (0.0, 0.2),
            "max_depth": (0.0, 20.0),
            "plane_inlier_threshold": (0.0, 0.1),
            "max_table_tilt_deg": (0.0, 60.0),
            "min_area": (0.0, 0.1),
        }
        for name, (low, high) in positive.items():
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not low < value <= high:
                raise ConfigError(f"SegmenterConfig.{name}: expected a number in ({low}, {high}], got {value!r}")
        ce = self.colour_edge_threshold
        if isinstance(ce, bool) or not isinstance(ce, (int, float)) or not 0 <= ce <= 442:
            raise ConfigError(f"SegmenterConfig.colour_edge_threshold: expected a number in [0, 442], got {ce!r}")
        for name, low in (("min_pixels", 1), ("plane_samples", 50), ("seed", 0)):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < low:
                raise ConfigError(f"SegmenterConfig.{name}: expected an integer >= {low}, got {value!r}")

    @property
    def roi_center(self) -> np.ndarray:
        """(3,) centre of the workspace box, base frame."""
        return (np.asarray(self.roi_min) + np.asarray(self.roi_max)) / 2


def facing_areas(labels: np.ndarray, depth: np.ndarray, fx: float, fy: float) -> np.ndarray:
    """Per label 0..max, the surface it shows the camera (m²): the sum of ``z² / (fx fy)`` over its
    pixels (z: depth, metres; fx, fy: focal lengths, pixels). labels: (H, W) int; depth: (H, W)."""
    z = np.nan_to_num(np.asarray(depth, dtype=np.float64), nan=0.0)
    return np.bincount(labels.ravel(), weights=(z * z).ravel(), minlength=int(labels.max()) + 1) / (fx * fy)


def is_speck(mask: np.ndarray, frame: RGBDFrame, config: SegmenterConfig) -> bool:
    """True when ``mask`` ((H, W) bool on ``frame``) is below the speck floor: fewer than
    ``config.min_pixels`` pixels, or less than ``config.min_area`` m² facing the camera (pixels
    without a depth reading count at the mask's median depth)."""
    n = int(np.count_nonzero(mask))
    if n < config.min_pixels:
        return True
    z = frame.depth[mask]
    z = z[np.isfinite(z) & (z > 0)]
    if z.size == 0:
        return False  # no depth to measure it by: the pixel floor alone decides
    K = frame.intrinsics
    return n * float(np.median(z)) ** 2 / (K.fx * K.fy) < config.min_area


def frame_points_base(frame: RGBDFrame, max_depth: float = np.inf) -> tuple[np.ndarray, np.ndarray]:
    """Deproject every pixel of ``frame`` into the base frame, kept on the image grid.

    Returns ``(points, valid)``: points (3, H, W) float32 metres, base frame, *planar* (``points[0]``
    is x, ``points[1]`` y, ``points[2]`` z; NaN where invalid) so each axis is one contiguous image;
    valid (H, W) bool, depth finite and in (0, max_depth].
    Same values as :func:`nvp_hri.geometry.deproject` + ``transform_points`` (float32), with the
    frame's lens distortion (if any) undone.
    """
    valid = frame.valid_depth(max_depth)
    z = np.where(valid, frame.depth, np.float32(np.nan))
    xr, yr = frame.pixel_rays()
    R = frame.T_base_cam[:3, :3].astype(np.float32)
    t = frame.T_base_cam[:3, 3].astype(np.float32)
    points = np.empty((3, *z.shape), dtype=np.float32)
    for i in range(3):
        # P_base = R @ (z * [xr, yr, 1]) + t, one output axis at a time.
        ray = R[i, 0] * xr + R[i, 1] * yr + R[i, 2]
        np.multiply(ray, z, out=points[i])
        points[i] += t[i]
    return points, valid


def validate_boxes(exclude_boxes: Sequence[Box]) -> list[tuple[np.ndarray, np.ndarray]]:
    """Check ``exclude_boxes`` (a sequence of (min, max) corners, base frame) and return float arrays."""
    out = []
    for i, box in enumerate(exclude_boxes):
        try:
            lo, hi = (np.asarray(c, dtype=float) for c in box)
        except (TypeError, ValueError):
            raise ConfigError(f"exclude_boxes[{i}]: expected a (min, max) pair of 3-vectors (metres)") from None
        if lo.shape != (3,) or hi.shape != (3,) or not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
            raise ConfigError(f"exclude_boxes[{i}]: expected a (min, max) pair of finite 3-vectors (metres)")
        if np.any(lo > hi):
            raise ConfigError(f"exclude_boxes[{i}]: min corner {lo.tolist()} exceeds max corner {hi.tolist()}")
        out.append((lo, hi))
    return out


def _in_box(points: np.ndarray, lo, hi) -> np.ndarray:
    x, y, z = points
    with np.errstate(invalid="ignore"):
        return (x >= lo[0]) & (x <= hi[0]) & (y >= lo[1]) & (y <= hi[1]) & (z >= lo[2]) & (z <= hi[2])


def _box_window(lo: np.ndarray, hi: np.ndarray, frame: RGBDFrame) -> tuple[slice, slice] | None:
    """Image rows/columns that can see base-frame box [lo, hi]; None when the box reaches behind the camera."""
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
    cam = transform_points(invert_transform(frame.T_base_cam), corners)
    if np.any(cam[:, 2] <= 1e-6):
        return None
    uv = project(cam, frame.intrinsics)
    h, w = frame.shape
    c0, r0 = np.floor(uv.min(axis=0)).astype(int) - 1
    c1, r1 = np.ceil(uv.max(axis=0)).astype(int) + 2
    return slice(min(max(r0, 0), h), min(max(r1, 0), h)), slice(min(max(c0, 0), w), min(max(c1, 0), w))


def workspace_mask(points: np.ndarray, valid: np.ndarray, config: SegmenterConfig,
                   exclude_boxes: Sequence[Box] = (), frame: RGBDFrame | None = None) -> np.ndarray:
    """(H, W) bool: valid pixels whose point is inside the ROI and outside every exclude box.

    points: (3, H, W) planar base-frame points as :func:`frame_points_base` returns them.
    frame: the frame they came from; with it, each box is tested only where it projects in the image.
    """
    roi_lo, roi_hi = np.asarray(config.roi_min), np.asarray(config.roi_max)
    keep = valid & _in_box(points, roi_lo, roi_hi)
    for lo, hi in validate_boxes(exclude_boxes):
        if np.any(lo > roi_hi) or np.any(hi < roi_lo):
            continue  # disjoint from the ROI: its points are out already
        # The window comes from the pinhole projection: with lens distortion, test the whole image.
        win = None if frame is None or frame.distortion is not None else _box_window(lo, hi, frame)
        if win is None:
            win = (slice(None), slice(None))
        keep[win] &= ~_in_box(points[(slice(None), *win)], lo, hi)
    return keep


class Segmenter(ABC):
    """Class-agnostic instance segmentation of the objects on the table.

    Subclasses take a :class:`SegmenterConfig` and implement :meth:`segment`.
    """

    #: The registry name of the backend.
    name: str = ""

    def __init__(self, config: SegmenterConfig | None = None):
        if config is not None and not isinstance(config, SegmenterConfig):
            raise ConfigError(f"{type(self).__name__}: config must be a SegmenterConfig, "
                              f"got {type(config).__name__}")
        self.config = config or SegmenterConfig()

    @abstractmethod
    def segment(self, frame: RGBDFrame, exclude_boxes: Sequence[Box] = ()) -> list[np.ndarray]:
        """One (H, W) bool mask per object in the workspace, disjoint, in no particular order.

        exclude_boxes: axis-aligned (min, max) boxes in the base frame whose points are removed
            before anything else (robot self-filter: the gripper and what it holds).
        Raises PerceptionError when the frame cannot be segmented (e.g. no table plane) and
        ConfigError for a malformed exclude box.
        """


#: Backend name -> "module:Class". Modules are imported only when built.
SEGMENTERS: dict[str, str] = {
    "geometric": "nvp_hri.perception.segmentation.geometric:GeometricSegmenter",
    "sam": "nvp_hri.perception.segmentation.sam:SamSegmenter",
    "mobilesam": "nvp_hri.perception.segmentation.sam:MobileSamSegmenter",
}


def build_segmenter(name: str, config: SegmenterConfig | None = None) -> Segmenter:
    """Instantiate the segmenter registered as ``name``; ConfigError lists the known names otherwise."""
    return build_backend(SEGMENTERS, "segmenter", name, config)
