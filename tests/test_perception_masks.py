"""Touching objects split by colour, lens distortion, bad depth, clutter, and the shared 2D-mask -> Γ path."""

from __future__ import annotations

import numpy as np
import pytest

from nvp_hri.errors import PerceptionError
from nvp_hri.geometry import deproject, invert_transform, project, transform_points
from nvp_hri.perception import RGBDFrame, SegmenterConfig, build_scene, build_segmenter
from nvp_hri.perception.frame import undistort_normalized
from nvp_hri.perception.segmentation import frame_points_base, workspace_mask
from nvp_hri.perception.segmentation.masks2d import MaskProposalSegmenter, refine_masks
from test_perception import GRIPPER, T_BASE_CAM, K, render_depth

#: Two boxes of one height, touching along y: depth alone cannot tell them apart.
LEFT = (np.array([0.45, -0.10, 0.0]), np.array([0.52, -0.04, 0.06]))
RIGHT = (np.array([0.45, -0.04, 0.0]), np.array([0.52, 0.02, 0.06]))


def box_pixels(box) -> np.ndarray:
    """(H, W) bool: pixels whose ray first hits ``box`` (rendered alone over the table)."""
    alone = render_depth([box], table_z=None)
    return alone > 0


def coloured_frame(boxes_colours, noise=0.0015, seed=0, table_z=0.0) -> RGBDFrame:
    depth = render_depth([b for b, _ in boxes_colours], table_z=table_z, noise=noise, seed=seed)
    rgb = np.full((K.height, K.width, 3), (150, 120, 90), dtype=np.uint8)
    exact = render_depth([b for b, _ in boxes_colours], table_z=table_z)
    # Colour each pixel by the box its exact surface point lies on.
    pts = transform_points(T_BASE_CAM, deproject(exact, K)).reshape(*exact.shape, 3)
    with np.errstate(invalid="ignore"):
        for (lo, hi), colour in boxes_colours:
            rgb[np.all((pts >= lo - 1e-6) & (pts <= hi + 1e-6), axis=-1)] = colour
    return RGBDFrame(rgb, depth, K, T_BASE_CAM)


def test_touching_objects_of_different_colour_are_split():
    frame = coloured_frame([(LEFT, (200, 30, 30)), (RIGHT, (30, 30, 200))])
    masks = build_segmenter("geometric").segment(frame)
    assert len(masks) == 2
    scene = build_scene(frame, masks, GRIPPER)
    ys = sorted(float(o.box_center[1]) for o in scene.objects)
    assert ys == pytest.approx([-0.07, -0.01], abs=0.01)
    # Without colour edges the same frame is one object: the colour is what separates them.
    depth_only = build_segmenter("geometric", SegmenterConfig(colour_edge_threshold=0)).segment(frame)
    assert len(depth_only) == 1


def test_one_colour_object_is_not_split_by_colour():
    frame = coloured_frame([(LEFT, (200, 30, 30)), (RIGHT, (200, 30, 30))])
    assert len(build_segmenter("geometric").segment(frame)) == 1


def test_distortion_is_undone():
    coeffs = (-0.12, 0.05, 0.001, -0.0007, 0.0)
    x = np.linspace(-0.5, 0.5, 7)
    X, Y = np.meshgrid(x, x * 0.8)
    r2 = X**2 + Y**2
    radial = 1 + coeffs[0] * r2 + coeffs[1] * r2**2
    xd = X * radial + 2 * coeffs[2] * X * Y + coeffs[3] * (r2 + 2 * X**2)
    yd = Y * radial + coeffs[2] * (r2 + 2 * Y**2) + 2 * coeffs[3] * X * Y
    xu, yu = undistort_normalized(xd, yd, coeffs)
    assert np.allclose(xu, X, atol=1e-7) and np.allclose(yu, Y, atol=1e-7)
    cv2 = pytest.importorskip("cv2")
    pts = np.column_stack([xd.ravel(), yd.ravel()]).reshape(-1, 1, 2)
    ref = cv2.undistortPointsIter(pts, np.eye(3), np.array(coeffs), None, None,
                                  (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 50, 1e-12)).reshape(-1, 2)
    assert np.allclose(ref[:, 0], xu.ravel(), atol=1e-6)


def test_a_distorted_frame_gives_the_true_box():
    """A box seen through a distorting lens: with the coefficients, Γ comes out where it is."""
    coeffs = (-0.15, 0.04, 0.0, 0.0, 0.0)
    box = (np.array([0.55, -0.30, 0.0]), np.array([0.62, -0.23, 0.08]))
    ideal = render_depth([box])
    # Distort the image: pixel (u, v) of the distorted image sees the ideal ray of its undistorted point.
    v, u = np.indices(ideal.shape)
    xd, yd = (u - K.cx) / K.fx, (v - K.cy) / K.fy
    xu, yu = undistort_normalized(xd, yd, coeffs)
    ui = np.clip(np.round(xu * K.fx + K.cx).astype(int), 0, K.width - 1)
    vi = np.clip(np.round(yu * K.fy + K.cy).astype(int), 0, K.height - 1)
    depth = ideal[vi, ui]
    rgb = np.full((*depth.shape, 3), 128, dtype=np.uint8)
    seg = build_segmenter("geometric")
    good = RGBDFrame(rgb, depth, K, T_BASE_CAM, distortion=coeffs)
    (obj,) = build_scene(good, seg.segment(good), GRIPPER, seg.table_height).objects
    assert np.allclose(obj.box_center, (box[0] + box[1]) / 2, atol=0.006)
    good_tilt = seg.last_plane.tilt_deg
    # Ignoring the distortion bends the table (the fitted plane tilts) and can move the box or add
    # spurious objects at the image's rim.
    naive = RGBDFrame(rgb, depth, K, T_BASE_CAM)
    objects = build_scene(naive, seg.segment(naive), GRIPPER, seg.table_height).objects
    assert seg.last_plane.tilt_deg > max(0.2, 10 * good_tilt)
    assert len(objects) != 1 or np.linalg.norm(objects[0].box_center - (box[0] + box[1]) / 2) > 0.01 \
        or seg.last_plane.tilt_deg > 0.2


def test_distortion_is_validated():
    depth = render_depth([])
    rgb = np.zeros((*depth.shape, 3), dtype=np.uint8)
    with pytest.raises(PerceptionError, match="distortion"):
        RGBDFrame(rgb, depth, K, T_BASE_CAM, distortion=(0.1, 0.2))
    assert RGBDFrame(rgb, depth, K, T_BASE_CAM, distortion=(0, 0, 0, 0, 0)).distortion is None


@pytest.mark.parametrize("holes", [0.3, 0.5])
def test_depth_with_many_holes(holes):
    box = (np.array([0.45, -0.20, 0.0]), np.array([0.52, -0.13, 0.10]))
    depth = render_depth([box], noise=0.0015, seed=2)
    rng = np.random.default_rng(4)
    depth[rng.random(depth.shape) < holes / 2] = 0.0
    depth[rng.random(depth.shape) < holes / 2] = np.nan
    depth[rng.random(depth.shape) < 0.01] = 50.0  # out of range
    frame = RGBDFrame(np.full((*depth.shape, 3), 128, np.uint8), depth, K, T_BASE_CAM)
    seg = build_segmenter("geometric")
    scene = build_scene(frame, seg.segment(frame), GRIPPER, seg.table_height)
    assert len(scene.objects) == 1
    assert np.allclose(scene.objects[0].box_center, (box[0] + box[1]) / 2, atol=0.01)


def test_object_touching_the_frame_edge_is_kept_and_clipped():
    # A box crossing the bottom of the image: part of it is out of view; it is still an object.
    box = (np.array([0.76, -0.50, 0.0]), np.array([0.84, -0.42, 0.08]))
    assert box_pixels(box)[-1].any()
    depth = render_depth([box])
    frame = RGBDFrame(np.full((*depth.shape, 3), 128, np.uint8), depth, K, T_BASE_CAM)
    seg = build_segmenter("geometric")
    masks = seg.segment(frame)
    assert len(masks) == 1 and masks[0][-1].any()
    (obj,) = build_scene(frame, masks, GRIPPER, seg.table_height).objects
    assert obj.size[2] == pytest.approx(0.08, abs=0.01)


def test_cluttered_table_with_20_objects():
    boxes = []
    for i in range(4):
        for j in range(5):
            x, y = 0.36 + 0.09 * i, -0.30 + 0.12 * j
            boxes.append((np.array([x, y, 0.0]), np.array([x + 0.045, y + 0.05, 0.04 + 0.01 * ((i + j) % 4)])))
    frame = coloured_frame([(b, (40 * (k % 6), 200 - 9 * k, 100)) for k, b in enumerate(boxes)])
    seg = build_segmenter("geometric")
    scene = build_scene(frame, seg.segment(frame), GRIPPER, seg.table_height)
    assert len(scene.objects) == 20
    centres = np.array([(b[0] + b[1]) / 2 for b in boxes])
    for o in scene.objects:
        assert np.min(np.linalg.norm(centres - o.box_center, axis=1)) < 0.012


# -- 2D masks -> Γ -------------------------------------------------------------------------------
BOX_A = (np.array([0.40, -0.20, 0.0]), np.array([0.47, -0.13, 0.10]))
WIDE = (np.array([0.60, 0.05, 0.0]), np.array([0.72, 0.17, 0.05]))


class ListProposer(MaskProposalSegmenter):
    """Proposes the masks it was given: the synthetic stand-in for an image segmenter."""

    name = "list"

    def __init__(self, proposals, **kw):
        super().__init__(**kw)
        self.proposals = proposals

    def propose(self, rgb):
        return list(self.proposals)


def test_synthetic_masks_go_through_the_shared_path():
    frame = coloured_frame([(BOX_A, (200, 40, 40)), (WIDE, (40, 40, 200))])
    a, w = box_pixels(BOX_A), box_pixels(WIDE)
    from scipy import ndimage

    table = np.zeros_like(a)
    table[400:470, 20:300] = True  # a proposal on the bare table
    bled = ndimage.binary_dilation(a, iterations=6)  # a mask that bleeds onto the table around A
    half = a.copy()
    half[: int(np.median(np.nonzero(a)[0]))] = False  # a part of A
    seg = ListProposer([table, bled, a, half, w, w.copy()])
    masks = seg.segment(frame)
    stats = seg.last_stats
    assert len(masks) == 2, stats
    assert stats.background == 1 and stats.merged >= 2 and stats.parts >= 1
    for m in masks:  # disjoint
        assert not np.any(m & np.logical_or.reduce([k for k in masks if k is not m]))
    scene = build_scene(frame, masks, GRIPPER, seg.table_height)
    by_x = sorted(scene.objects, key=lambda o: o.box_center[0])
    assert np.allclose(by_x[0].box_center, (BOX_A[0] + BOX_A[1]) / 2, atol=0.008)
    assert by_x[0].graspable and not by_x[1].graspable  # wider than the gripper: an obstacle
    assert by_x[0].mask is not None and by_x[0].points.shape[1] == 3


def test_a_mask_spanning_two_depths_keeps_one_surface():
    near = (np.array([0.70, -0.10, 0.0]), np.array([0.76, -0.04, 0.12]))
    far = (np.array([0.45, -0.10, 0.0]), np.array([0.51, -0.04, 0.05]))
    frame = coloured_frame([(near, (200, 40, 40)), (far, (200, 40, 40))])
    union = box_pixels(near) | box_pixels(far)
    seg = ListProposer([union])
    (mask,) = seg.segment(frame)
    (obj,) = build_scene(frame, [mask], GRIPPER, seg.table_height).objects
    near_centre, far_centre = (near[0] + near[1]) / 2, (far[0] + far[1]) / 2
    assert np.linalg.norm(obj.box_center - near_centre) < 0.02 or np.linalg.norm(obj.box_center - far_centre) < 0.02


def test_refine_checks_proposals():
    frame = coloured_frame([(BOX_A, (200, 40, 40))])
    points, valid = frame_points_base(frame)
    fg = workspace_mask(points, valid, SegmenterConfig())
    with pytest.raises(PerceptionError, match="proposals\\[0\\]"):
        refine_masks(frame, [np.zeros((3, 3), bool)], points, fg, SegmenterConfig())
    masks, stats = refine_masks(frame, [], points, fg, SegmenterConfig())
    assert masks == [] and stats.proposals == 0


def test_masks_project_back_onto_their_objects():
    frame = coloured_frame([(BOX_A, (200, 40, 40))])
    seg = build_segmenter("geometric")
    (obj,) = build_scene(frame, seg.segment(frame), GRIPPER, seg.table_height).objects
    uv = project(transform_points(invert_transform(T_BASE_CAM), obj.points), K)
    assert obj.mask[np.round(uv[:, 1]).astype(int), np.round(uv[:, 0]).astype(int)].mean() > 0.99


def test_bleeding_duplicated_masks_of_a_simulated_scene_give_the_true_objects():
    """The simulator's ground-truth masks, grown 4 px onto the table and proposed twice each, as a
    coarse image segmenter would: the shared path recovers each object."""
    from scipy import ndimage

    from nvp_hri.perception.scoring import centroid_errors, score_segmentation
    from nvp_hri.sim.cell import CellConfig, SimCell

    with SimCell(CellConfig(), 5) as cell:
        rgb, depth, gt = cell.render()
        frame = RGBDFrame(rgb, depth, cell.config.intrinsics, cell.config.T_base_cam)
        bodies = {o.body: o.name for o in cell.objects}
        grown = [ndimage.binary_dilation(gt == b, iterations=4) for b in bodies]
        seg = ListProposer(grown + [g.copy() for g in grown])
        masks = seg.segment(frame)
        scene = build_scene(frame, masks, cell.config.gripper_max_opening, seg.table_height)
        score = score_segmentation(masks, gt, bodies)
        errors = centroid_errors(scene, cell, gt)
    assert len(masks) == len(bodies) and not score["misses"], seg.last_stats
    assert score["mean_iou"] > 0.9
    assert np.median([e["error"] for e in errors.values()]) < 0.008
