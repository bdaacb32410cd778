"""Perception on cells unlike the demo's: the varied layouts, the speck floor in metres, hidden feet,
the width uncertainty of Γ, and ``nvp-hri scene``."""

from __future__ import annotations

import json

import numpy as np
import pytest

from nvp_hri.cli import main
from nvp_hri.perception import RGBDFrame, SegmenterConfig, build_scene, build_segmenter
from nvp_hri.perception.scene_builder import bottom_hidden
from nvp_hri.perception.scoring import score_segmentation
from nvp_hri.perception.segmentation.base import facing_areas, is_speck
from nvp_hri.planning import PlanRequest, RobotState, build_planner, plan_and_check
from nvp_hri.safety.crosscheck import CrossCheckConfig
from nvp_hri.scene import Scene, fits_gripper
from nvp_hri.sim import layouts
from test_perception import GRIPPER, T_BASE_CAM, K, make_frame, render_depth
from test_planner import intent

#: The speck floor of the 150-pixel days, for comparison.
PIXEL_FLOOR = SegmenterConfig(min_area=1e-9, min_pixels=150)


def test_varied_layouts_are_reproducible_spread_and_held_apart():
    a, b = layouts.varied_layout(7), layouts.varied_layout(7)
    assert a == b
    drawn = [layouts.varied_layout(s) for s in range(12)]
    distances = [d.camera_distance for d in drawn]
    assert min(distances) >= 0.8 and max(distances) <= 1.6 and max(distances) - min(distances) > 0.4
    assert all(25 <= d.elevation_deg <= 65 for d in drawn)
    assert len({d.config.camera_eye for d in drawn}) == 12
    for d in drawn:
        assert 5 <= len(d.config.object_specs) <= 8
    assert not set(layouts.TUNING_SEEDS) & set(layouts.HELD_OUT_SEEDS)


def test_the_speck_floor_is_in_metres_not_pixels():
    cfg = SegmenterConfig()
    mask = np.zeros((K.height, K.width), dtype=bool)
    mask[200:210, 300:312] = True  # 120 px
    rgb = np.zeros((K.height, K.width, 3), dtype=np.uint8)
    far = RGBDFrame(rgb, np.full(mask.shape, 1.5, np.float32), K, T_BASE_CAM)
    near = RGBDFrame(rgb, np.full(mask.shape, 0.6, np.float32), K, T_BASE_CAM)
    # 120 px at 1.5 m: 120 * (1.5 / 579)^2 = 8.0 cm² > 4 cm²; at 0.6 m: 1.3 cm², a speck.
    assert not is_speck(mask, far, cfg) and is_speck(mask, near, cfg)
    labels = mask.astype(np.int32)
    area = facing_areas(labels, far.depth, K.fx, K.fy)[1]
    assert area == pytest.approx(120 * 1.5**2 / (K.fx * K.fy))
    tiny = np.zeros_like(mask)
    tiny[0:4, 0:5] = True  # 20 px: below min_pixels however far
    assert is_speck(tiny, RGBDFrame(rgb, np.full(mask.shape, 2.4, np.float32), K, T_BASE_CAM), cfg)


def test_a_small_object_far_away_is_found():
    """Layout 27: a 5.3 cm ball 1.5 m from the camera covers 92 px: the 150-px floor dropped it."""
    from nvp_hri.sim.cell import SimCell

    layout = layouts.varied_layout(27)
    with SimCell(layout.config, layout.seed) as cell:
        rgb, depth, gt = cell.render()
        frame = RGBDFrame(rgb, depth, layout.config.intrinsics, layout.config.T_base_cam)
        ball = next(o.body for o in cell.objects
                    if o.name.startswith("small sphere") and 60 < np.count_nonzero(gt == o.body) < 150)
        misses = {}
        for name, cfg in (("metres", SegmenterConfig()), ("pixels", PIXEL_FLOOR)):
            seg = build_segmenter("geometric", cfg)
            scene = build_scene(frame, seg.segment(frame), GRIPPER, seg.table_height)
            score = score_segmentation([o.mask for o in scene.objects], gt, {o.body: o.name for o in cell.objects})
            misses[name] = set(score["misses"])
    assert ball in misses["pixels"] and ball not in misses["metres"]


# A graspable box A and a wall in front of it, between it and the camera (base -y, +x side).
BOX = (np.array([0.45, -0.05, 0.0]), np.array([0.51, 0.01, 0.12]))
WALL = (np.array([0.56, -0.20, 0.0]), np.array([0.60, 0.12, 0.07]))
SHELF = (np.array([0.45, -0.05, 0.06]), np.array([0.51, 0.01, 0.12]))  # the box's top half, in the air


def _object_at(scene, centre_xy):
    return min(scene.objects, key=lambda o: np.linalg.norm(o.box_center[:2] - np.asarray(centre_xy)))


def test_a_foot_hidden_behind_a_nearer_object_reaches_the_table():
    frame = make_frame(render_depth([BOX, WALL]))
    seg = build_segmenter("geometric")
    scene = build_scene(frame, seg.segment(frame), GRIPPER, seg.table_height)
    box = _object_at(scene, (BOX[0][:2] + BOX[1][:2]) / 2)
    assert box.box_min[2] == pytest.approx(scene.table_height, abs=1e-6)
    assert box.box_max[2] == pytest.approx(0.12, abs=0.006)
    assert bottom_hidden(frame, box.points)


def test_a_floating_box_whose_underside_shows_the_table_is_not_extended():
    frame = make_frame(render_depth([SHELF]))
    seg = build_segmenter("geometric")
    scene = build_scene(frame, seg.segment(frame), GRIPPER, seg.table_height)
    (box,) = scene.objects
    assert not bottom_hidden(frame, box.points)
    assert box.box_min[2] == pytest.approx(0.06, abs=0.006)


def test_a_width_within_its_uncertainty_of_the_opening_is_an_obstacle_with_the_reason():
    # 7.8 cm measured, the gripper takes 8.0 cm (8.5 - 0.5 margin): fits exactly, not with 4 mm doubt.
    assert fits_gripper([0.078, 0.10, 0.1], GRIPPER) and not fits_gripper([0.078, 0.10, 0.1], GRIPPER, uncertainty=0.004)
    data = {"gripper_max_opening": GRIPPER, "objects": [
        {"index": 0, "centroid": [0.45, -0.1, 0.05], "size": [0.078, 0.10, 0.10], "width_uncertainty": 0.004},
        {"index": 1, "centroid": [0.55, 0.2, 0.05], "size": [0.060, 0.10, 0.10], "width_uncertainty": 0.004}]}
    scene = Scene.from_dict(data)
    doubtful, clear = scene.objects
    assert not doubtful.graspable and clear.graspable
    again = Scene.from_dict(json.loads(json.dumps(scene.to_dict())))
    assert again.objects[0].width_uncertainty == pytest.approx(0.004) and not again.objects[0].graspable
    with pytest.raises(Exception, match="measurement uncertainty"):
        plan_and_check(build_planner("grammar"), PlanRequest(intent(("pick", 0)), scene, RobotState((0.22, 0.0, 0.48))),
                       CrossCheckConfig())
    for bad in (-0.001, "0.004", True, 2.0):
        with pytest.raises(Exception, match="width_uncertainty"):
            Scene.from_dict({**data, "objects": [{**data["objects"][0], "width_uncertainty": bad}]})


def test_gamma_carries_a_width_uncertainty_that_grows_with_depth():
    frame = make_frame(render_depth([BOX]))
    seg = build_segmenter("geometric")
    (box,) = build_scene(frame, seg.segment(frame), GRIPPER, seg.table_height).objects
    z = np.linalg.norm(box.box_center - T_BASE_CAM[:3, 3])
    assert 0 < box.width_uncertainty == pytest.approx(z / K.fx, rel=0.15)


def test_scene_command_prints_gamma_that_target_reads_and_draws_it(tmp_path, capsys):
    rec = tmp_path / "rec"
    assert main(["record", str(rec), "--camera", "sim", "--frames", "2", "--seed", "1"]) == 0
    capsys.readouterr()
    png = tmp_path / "scene.png"
    assert main(["scene", "--recording", str(rec), "--frame", "1", "--png", str(png)]) == 0
    out = capsys.readouterr()
    data = json.loads(out.out)
    scene = Scene.from_dict(data)
    assert len(scene.objects) >= 5 and data["segmentation_ms"] > 0 and data["segmenter"] == "geometric"
    assert png.stat().st_size > 10_000 and "graspable" in out.err
    (tmp_path / "scene.json").write_text(out.out)
    skel = tmp_path / "skel.json"
    o = scene.objects[0]
    skel.write_text(json.dumps({"frame": "base", "joints": {
        "right_elbow": (o.box_center + [0.5, 0.0, 0.25]).tolist(),
        "right_wrist": (o.box_center + [0.3, 0.0, 0.15]).tolist()}}))
    assert main(["target", "--scene", str(tmp_path / "scene.json"), "--skeleton", str(skel)]) == 0
    assert json.loads(capsys.readouterr().out)["target"] == o.index


@pytest.mark.parametrize("argv, message", [
    ([], "nothing to look at"),
    (["--camera", "recording"], "--recording"),
    (["--recording", "REC", "--frame", "9"], "has 1 frames"),
    (["--recording", "REC", "--camera", "sim"], "choose one"),
    (["--recording", "REC", "--segmenter", "nope"], "nope"),
    (["--recording", "REC", "--png", "/nowhere/x.png"], "--png"),
])
def test_scene_command_bad_input_is_one_clear_line(tmp_path, capsys, argv, message):
    rec = tmp_path / "rec"
    assert main(["record", str(rec), "--camera", "sim", "--frames", "1"]) == 0
    capsys.readouterr()
    code = main(["scene", *[str(rec) if a == "REC" else a for a in argv]])
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1 and message in err, err


def test_rim_fragments_on_an_objects_side_of_the_edge_rejoin_it_and_specks_behind_do_not():
    seg = build_segmenter("geometric")
    labels = np.zeros((20, 30), dtype=np.int32)
    depth = np.full(labels.shape, 1.0, dtype=np.float32)
    labels[5:15, 5:15] = 1  # the object, 1.00 m
    labels[8:11, 15:17] = 2  # a rim fragment beside it, a little nearer
    depth[8:11, 15:17] = 0.99
    labels[2:4, 8:11] = 3  # a speck of a surface behind, touching the object's top edge
    labels[4, 8:11] = 3
    depth[2:5, 8:11] = 1.2
    labels[16:18, 25:28] = 4  # a speck touching nothing
    keep = np.array([False, True, False, False, False])
    out = seg._rejoin_fragments(labels, depth, keep)
    assert np.all(out[8:11, 15:17] == 1)
    assert np.all(out[2:5, 8:11] == 3) and np.all(out[16:18, 25:28] == 4)
    assert np.array_equal(seg._rejoin_fragments(labels, depth, np.array([False] * 5)), labels)


def test_the_true_box_of_a_turned_body_is_tight_where_pybullets_aabb_is_not():
    from nvp_hri.sim import objects as obj
    from nvp_hri.sim.cell import CellConfig, SimCell

    specs = (obj.ObjectSpec("can", obj.UNKNOWN, (0.2, 0.5, 0.8, 1.0), shape="cylinder", dims=(0.035, 0.10),
                            yaw_choices=(30.0,)),
             obj.ObjectSpec("brick", obj.UNKNOWN, (0.8, 0.3, 0.2, 1.0), shape="box", dims=(0.12, 0.05, 0.04),
                            yaw_choices=(30.0,)))
    with SimCell(CellConfig(object_specs=specs), 0) as cell:
        can, brick = cell.objects
        lo, hi = cell.aabb(can.body)
        tlo, thi = cell.true_box(can.body)
        assert min((hi - lo)[:2]) > 0.08  # the loose AABB of a 7 cm can turned 20-40 deg
        # (the renderer's cylinder comes out ~1 mm wider a side than its 3.5 cm radius)
        assert np.allclose((thi - tlo)[:2], 0.071, atol=0.0015) and np.isclose(thi[2] - tlo[2], 0.10, atol=0.002)
        blo, bhi = cell.true_box(brick.body)
        pos, orn = cell.p.getBasePositionAndOrientation(brick.body)
        yaw = cell.p.getEulerFromQuaternion(orn)[2]
        c, s = abs(np.cos(yaw)), abs(np.sin(yaw))
        assert np.allclose((bhi - blo)[:2], [0.12 * c + 0.05 * s, 0.12 * s + 0.05 * c], atol=0.001)
        assert np.allclose((blo + bhi)[:2] / 2, pos[:2], atol=0.0015)
