"""Zero-shot scene perception: frames, the geometric segmenter, the scene builder and the scorer.

Most tests use a frame rendered analytically here (a table plane and axis-aligned boxes, exact
depth), so the expected Γ is known to the millimetre; one test runs on the simulated cell.
"""

from __future__ import annotations

import numpy as np
import pytest

from nvp_hri.errors import ConfigError, PerceptionError
from nvp_hri.geometry import CameraIntrinsics, deproject, invert_transform, look_at, project, transform_points
from nvp_hri.perception import RGBDFrame, SegmenterConfig, build_scene, build_segmenter
from nvp_hri.perception.scoring import centroid_errors, score_segmentation
from nvp_hri.perception.segmentation import SEGMENTERS, frame_points_base
from nvp_hri.perception.segmentation.geometric import GeometricSegmenter

K = CameraIntrinsics.from_fov(640, 480, 45.0)
T_BASE_CAM = look_at((1.20, -0.62, 0.72), (0.50, 0.0, 0.0))
GRIPPER = 0.085

#: (min, max) corners, base frame. A is narrow enough to grasp, B is not (10 cm > 8.5 - 0.5 cm).
BOX_A = (np.array([0.40, -0.20, 0.0]), np.array([0.47, -0.13, 0.10]))
BOX_B = (np.array([0.60, 0.05, 0.0]), np.array([0.72, 0.15, 0.05]))


def render_depth(boxes, table_z: float | None = 0.0, noise: float = 0.0, seed: int = 0) -> np.ndarray:
    """Ray-cast a horizontal table plane at ``table_z`` (None: no table) and axis-aligned boxes.

    Returns (H, W) float32 depth along the optical axis, 0 where the ray hits nothing.
    """
    u, v = np.meshgrid(np.arange(K.width), np.arange(K.height))
    d_cam = np.stack([(u - K.cx) / K.fx, (v - K.cy) / K.fy, np.ones(u.shape)], axis=-1)
    # With d_cam's optical component 1, the ray parameter t *is* the depth along the optical axis.
    d = d_cam @ T_BASE_CAM[:3, :3].T
    o = T_BASE_CAM[:3, 3]
    t = np.full(u.shape, np.inf)
    with np.errstate(divide="ignore", invalid="ignore"):
        if table_z is not None:
            t_table = (table_z - o[2]) / d[..., 2]
            t = np.where(t_table > 0, t_table, t)
        for lo, hi in boxes:
            t1, t2 = (lo - o) / d, (hi - o) / d
            t_near = np.minimum(t1, t2).max(axis=-1)
            t_far = np.maximum(t1, t2).min(axis=-1)
            hit = (t_far >= t_near) & (t_near > 0)
            t = np.where(hit & (t_near < t), t_near, t)
    depth = np.where(np.isfinite(t), t, 0.0)
    if noise:
        depth = np.where(depth > 0, depth + np.random.default_rng(seed).normal(0, noise, depth.shape) * depth**2, 0)
    return depth.astype(np.float32)


def make_frame(depth: np.ndarray) -> RGBDFrame:
    rgb = np.full((K.height, K.width, 3), 128, dtype=np.uint8)
    return RGBDFrame(rgb, depth, K, T_BASE_CAM)


@pytest.fixture(scope="module")
def two_boxes() -> RGBDFrame:
    return make_frame(render_depth([BOX_A, BOX_B], noise=0.0015, seed=1))


def assert_box(obj, box, tol=0.01):
    lo, hi = box
    assert np.allclose(obj.size, hi - lo, atol=tol), (obj.size, hi - lo)
    assert np.allclose(obj.box_center, (lo + hi) / 2, atol=tol), (obj.box_center, (lo + hi) / 2)


# -- frames and geometry --------------------------------------------------------------------------
def test_deprojection_round_trip():
    depth = render_depth([BOX_A, BOX_B])
    P_cam = deproject(depth, K)
    ok = np.isfinite(P_cam[:, 2])
    assert ok.mean() > 0.9
    v, u = np.indices(depth.shape)
    uv = project(P_cam[ok], K)
    assert np.allclose(uv, np.column_stack([u.ravel()[ok], v.ravel()[ok]]), atol=1e-6)
    # Through the base frame and back.
    P_base = transform_points(T_BASE_CAM, P_cam[ok])
    assert np.allclose(transform_points(invert_transform(T_BASE_CAM), P_base), P_cam[ok], atol=1e-9)
    # The segmenters' grid deprojection agrees with geometry's (float32).
    grid, valid = frame_points_base(make_frame(depth))
    assert np.array_equal(valid.ravel(), ok)
    assert np.allclose(grid.reshape(3, -1)[:, ok].T, P_base, atol=2e-5)


def test_frame_validation_names_the_field():
    depth = np.zeros((K.height, K.width), np.float32)
    rgb = np.zeros((K.height, K.width, 3), np.uint8)
    with pytest.raises(PerceptionError, match="RGBDFrame.rgb"):
        RGBDFrame(rgb[:, :10], depth, K, T_BASE_CAM)
    with pytest.raises(PerceptionError, match="RGBDFrame.rgb"):
        RGBDFrame(rgb.astype(np.float32), depth, K, T_BASE_CAM)
    with pytest.raises(PerceptionError, match="RGBDFrame.depth"):
        RGBDFrame(rgb, depth.astype(np.uint16), K, T_BASE_CAM)
    with pytest.raises(PerceptionError, match="RGBDFrame.depth"):
        RGBDFrame(rgb, depth[:-1], K, T_BASE_CAM)
    with pytest.raises(PerceptionError, match="RGBDFrame.T_base_cam"):
        RGBDFrame(rgb, depth, K, 2 * T_BASE_CAM)
    with pytest.raises(PerceptionError, match="RGBDFrame.timestamp"):
        RGBDFrame(rgb, depth, K, T_BASE_CAM, timestamp=float("nan"))
    frame = RGBDFrame(rgb, depth.astype(np.float64), K, T_BASE_CAM, timestamp=3)
    assert frame.depth.dtype == np.float32 and frame.timestamp == 3.0


def test_config_and_registry():
    with pytest.raises(ConfigError, match="roi_min/roi_max"):
        SegmenterConfig(roi_min=(1.0, -0.6, -0.05))
    with pytest.raises(ConfigError, match="min_pixels"):
        SegmenterConfig(min_pixels=0)
    with pytest.raises(ConfigError, match="depth_edge_threshold"):
        SegmenterConfig(depth_edge_threshold=-0.01)
    with pytest.raises(ConfigError, match="geometric"):
        build_segmenter("mask-rcnn")
    seg = build_segmenter("geometric", SegmenterConfig(min_pixels=50))
    assert isinstance(seg, GeometricSegmenter) and seg.config.min_pixels == 50
    assert set(SEGMENTERS) >= {"geometric"}


# -- the geometric segmenter and the scene builder -----------------------------------------------
def test_two_boxes_give_two_objects_with_their_extents(two_boxes):
    seg = GeometricSegmenter()
    masks = seg.segment(two_boxes)
    assert len(masks) == 2
    assert all(m.dtype == bool and m.shape == (K.height, K.width) for m in masks)
    assert not np.any(masks[0] & masks[1])
    assert seg.table_height == pytest.approx(0.0, abs=0.002)
    assert seg.last_plane.tilt_deg < 0.5

    scene = build_scene(two_boxes, masks, GRIPPER, seg.table_height)
    assert [o.index for o in scene.objects] == [0, 1]
    a, b = scene.objects  # sorted by x: A (x ~ 0.435) before B (x ~ 0.66)
    assert_box(a, BOX_A)
    assert_box(b, BOX_B)
    assert a.graspable and not b.graspable
    for obj in scene.objects:
        assert obj.mask is not None and obj.points.shape[1] == 3
        assert np.allclose(obj.centroid, obj.points.mean(axis=0))
        assert obj.box_min[2] == pytest.approx(seg.table_height)  # rests on the table
    assert scene.table_height == seg.table_height and scene.gripper_max_opening == GRIPPER


def test_masks_are_not_eroded_at_occlusions(two_boxes):
    # Every pixel that sees a box face more than the height cut above the table is in its mask.
    masks = GeometricSegmenter().segment(two_boxes)
    P, _ = frame_points_base(two_boxes)
    for box, mask in zip((BOX_A, BOX_B), sorted(masks, key=lambda m: np.nanmean(P[0][m]))):
        lo, hi = box
        with np.errstate(invalid="ignore"):
            on_box = np.all((P >= (lo - 0.004)[:, None, None]) & (P <= (hi + 0.004)[:, None, None]), axis=0)
        on_box &= P[2] > 0.012
        assert (mask & on_box).sum() / on_box.sum() > 0.99


def test_depth_holes_are_ignored(two_boxes):
    rng = np.random.default_rng(7)
    depth = two_boxes.depth.copy()
    depth[rng.random(depth.shape) < 0.10] = 0.0
    depth[rng.random(depth.shape) < 0.05] = np.nan
    v, u = np.nonzero(GeometricSegmenter().segment(two_boxes)[0])
    depth[v.min() + 5:v.min() + 25, u.min() + 5:u.min() + 25] = 0.0  # a block of missing readings
    frame = make_frame(depth)
    seg = GeometricSegmenter()
    masks = seg.segment(frame)
    assert len(masks) == 2
    scene = build_scene(frame, masks, GRIPPER, seg.table_height)
    assert_box(scene.objects[0], BOX_A)
    assert_box(scene.objects[1], BOX_B)
    assert all(np.all(np.isfinite(o.points)) for o in scene.objects)


def test_exclude_boxes_remove_an_object(two_boxes):
    seg = GeometricSegmenter()
    held = (BOX_A[0] - 0.01, BOX_A[1] + 0.01)  # e.g. the gripper and what it holds
    masks = seg.segment(two_boxes, exclude_boxes=[held])
    assert len(masks) == 1
    scene = build_scene(two_boxes, masks, GRIPPER, seg.table_height)
    assert_box(scene.objects[0], BOX_B)
    with pytest.raises(ConfigError, match=r"exclude_boxes\[0\]"):
        seg.segment(two_boxes, exclude_boxes=[(BOX_A[1], BOX_A[0])])


@pytest.mark.parametrize("what", ["nothing", "floor only"])
def test_no_table_raises(what):
    depth = np.zeros((K.height, K.width), np.float32) if what == "nothing" else render_depth([], table_z=-0.74)
    with pytest.raises(PerceptionError, match="no table plane"):
        GeometricSegmenter().segment(make_frame(depth))


def test_empty_table_gives_an_empty_scene():
    frame = make_frame(render_depth([], noise=0.0015))
    seg = GeometricSegmenter()
    masks = seg.segment(frame)
    assert masks == []
    scene = build_scene(frame, masks, GRIPPER, seg.table_height)
    assert scene.objects == () and scene.table_height == pytest.approx(0.0, abs=0.002)


def test_build_scene_checks_masks(two_boxes):
    with pytest.raises(PerceptionError, match=r"masks\[0\]"):
        build_scene(two_boxes, [np.ones((10, 10), bool)], GRIPPER)
    tiny = np.zeros((K.height, K.width), bool)
    tiny[100, 100:110] = True  # fewer than 30 valid points: dropped
    assert build_scene(two_boxes, [tiny], GRIPPER).objects == ()


def test_score_segmentation_matches_one_to_one():
    gt = np.full((20, 20), -1, np.int32)
    gt[:10, :10] = 5
    gt[10:, 10:] = 6
    a = np.zeros((20, 20), bool)
    a[:10, :8] = True  # IoU 0.8 with body 5
    spurious = np.zeros((20, 20), bool)
    spurious[15:, :5] = True
    score = score_segmentation([spurious, a], gt, {5: "cup", 6: "bowl"})
    assert score["objects"][5]["iou"] == pytest.approx(0.8) and score["objects"][5]["mask"] == 1
    assert score["misses"] == [6] and score["spurious"] == [0]
    assert score["mean_iou"] == pytest.approx(0.4)
    assert score["mask_majority"] == [-1, 5]


# -- the simulated cell ---------------------------------------------------------------------------
def robot_link_boxes(cell, pad: float = 0.01):
    """The robot self-filter: every robot link's AABB (from its current joint state), padded."""
    p, boxes = cell.p, []
    for link in range(-1, p.getNumJoints(cell.robot, physicsClientId=cell.client)):
        lo, hi = p.getAABB(cell.robot, link, physicsClientId=cell.client)
        boxes.append((np.asarray(lo) - pad, np.asarray(hi) + pad))
    return boxes


@pytest.mark.parametrize("seed", [0, 3])
def test_sim_cell_objects_are_found(seed):
    pytest.importorskip("pybullet")
    from nvp_hri.sim.cell import CellConfig, SimCell

    with SimCell(CellConfig(), seed) as cell:
        rgb, depth, gt_ids = cell.render()
        frame = RGBDFrame(rgb, depth, cell.config.intrinsics, cell.config.T_base_cam)
        seg = build_segmenter("geometric")
        # The arm's initial pose hangs the gripper into the workspace ROI: filter it like the robot does.
        masks = seg.segment(frame, exclude_boxes=robot_link_boxes(cell))
        scene = build_scene(frame, masks, cell.config.gripper_max_opening, seg.table_height)
        score = score_segmentation(masks, gt_ids, {o.body: o.name for o in cell.objects})
        errors = centroid_errors(scene, cell, gt_ids)

        assert seg.table_height == pytest.approx(0.0, abs=0.005)
        assert cell.robot not in score["mask_majority"] and cell.table not in score["mask_majority"]
        visible = [b for b, r in score["objects"].items() if r["gt_pixels"] >= 400]
        assert len(visible) >= 5
        for body in visible:
            r = score["objects"][body]
            assert r["iou"] >= 0.7, (r["name"], r["iou"])
            assert body in errors and errors[body]["error"] <= 0.025, (r["name"], errors.get(body))
        assert len(scene.objects) == len(masks)
