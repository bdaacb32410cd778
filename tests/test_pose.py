"""Pose backends: MediaPipe on real photos that ship offline, lifting with aligned depth, the skeleton
backend, and choosing the operator among several people."""

import json

import numpy as np
import pytest

from nvp_hri.errors import ConfigError, InputFileError
from nvp_hri.geometry import CameraIntrinsics
from nvp_hri.perception.frame import RGBDFrame
from nvp_hri.posture.lifting import LiftConfig, joint_depth, lift_landmarks
from nvp_hri.posture.pose import SkeletonSource, build_pose_estimator, choose_person, load_skeletons
from nvp_hri.posture.skeleton import Skeleton

skdata = pytest.importorskip("skimage.data")


@pytest.fixture(scope="module")
def mp_pose():
    pytest.importorskip("mediapipe")
    est = build_pose_estimator("mediapipe", static_image_mode=True)
    yield est
    est.close()


def _frame(rgb, depth):
    h, w = depth.shape
    return RGBDFrame(rgb, depth.astype(np.float32), CameraIntrinsics.from_fov(w, h, 45.0), np.eye(4))


def test_mediapipe_finds_the_astronaut_where_she_is(mp_pose):
    img = skdata.astronaut()  # 512x512, a person from the chest up, face in the upper middle
    marks = mp_pose.detect(img)
    assert marks is not None
    (u, v), vis = marks.of("nose")
    assert vis > 0.9 and 170 < u < 270 and 90 < v < 170
    (lu, lv), lvis = marks.of("left_shoulder")
    (ru, rv), rvis = marks.of("right_shoulder")
    assert lvis > 0.9 and rvis > 0.9
    assert lu > u > ru  # facing the camera: her left shoulder is on the image's right
    assert v < lv and v < rv  # shoulders below the nose


def test_mediapipe_finds_nobody_in_a_photo_without_people(mp_pose):
    assert mp_pose.detect(skdata.coffee()) is None
    depth = np.full(skdata.coffee().shape[:2], 1.0)
    assert mp_pose.estimate(_frame(skdata.coffee(), depth)) == []
    choice = mp_pose.operator(_frame(skdata.coffee(), depth))
    assert choice.skeleton is None and choice.status == "nobody in view"


def test_mediapipe_lifts_landmarks_with_the_depth_and_drops_holes(mp_pose):
    img = skdata.astronaut()
    depth = np.full(img.shape[:2], 1.2)
    (u, v), _ = mp_pose.detect(img).of("nose")
    depth[int(v) - 10:int(v) + 10, int(u) - 10:int(u) + 10] = 0.0  # a hole at the nose
    (skel,) = mp_pose.estimate(_frame(img, depth))
    assert skel.frame == "camera"
    assert "nose" not in skel.joints  # no depth there: left out, not guessed
    for name in ("left_shoulder", "right_shoulder"):
        assert skel.joint(name)[2] == pytest.approx(1.2, abs=1e-6)
    assert skel.joint("left_shoulder")[0] > skel.joint("right_shoulder")[0]


def test_mediapipe_refuses_models_it_would_download():
    pytest.importorskip("mediapipe")
    from nvp_hri.posture import mediapipe_pose

    if (mediapipe_pose.Path(mediapipe_pose._mediapipe().__file__).parent / "modules/pose_landmark"
            / "pose_landmark_heavy.tflite").exists():
        pytest.skip("the heavy model was installed by hand here")
    with pytest.raises(ConfigError, match="model_complexity=2 needs pose_landmark_heavy.tflite.*model_path"):
        build_pose_estimator("mediapipe", model_complexity=2)
    with pytest.raises(ConfigError, match="not a file"):
        build_pose_estimator("mediapipe", model_complexity=0, model_path="/nonexistent/pose_landmark_lite.tflite")
    with pytest.raises(ConfigError, match="0, 1 or 2"):
        build_pose_estimator("mediapipe", model_complexity=3)


def test_unknown_pose_backend_lists_the_known():
    with pytest.raises(ConfigError, match="mediapipe, ros, skeleton"):
        build_pose_estimator("openpose")


# -- lifting --------------------------------------------------------------------------------------

def test_joint_depth_is_robust_to_holes_and_edges():
    depth = np.full((100, 100), 2.0)
    depth[40:60, 40:60] = 0.8  # an arm in front of a wall
    noisy = depth + np.random.default_rng(0).normal(0, 0.003, depth.shape)
    assert joint_depth(noisy, 50, 50) == pytest.approx(0.8, abs=0.003)
    # On the arm's silhouette the background pixels are another surface, not averaged in.
    assert joint_depth(depth, 41, 50) == pytest.approx(0.8)
    holes = depth.copy()
    holes[45:55, 45:55] = np.nan
    holes[44:56, 44:56][::2, ::2] = 0.0
    assert np.isnan(joint_depth(holes, 50, 50))  # the window is mostly holes: no depth
    partial = depth.copy()
    partial[48:52, 48:52] = 0.0
    assert joint_depth(partial, 50, 50) == pytest.approx(0.8)  # a few holes: the rest is enough
    assert np.isnan(joint_depth(depth, -1, 50)) and np.isnan(joint_depth(depth, 50, 100))
    assert np.isnan(joint_depth(depth, np.nan, 50))


def test_lift_landmarks_deprojects_and_respects_visibility():
    K = CameraIntrinsics(100, 100, 50.0, 50.0, 50.0, 50.0)
    depth = np.full((100, 100), 1.0)
    pts = lift_landmarks([[50, 50], [100, 50], [75, 50], [75, 50]], [1.0, 1.0, 1.0, 0.2], depth, K)
    assert np.allclose(pts[0], [0, 0, 1])
    assert np.isnan(pts[1]).all()  # outside the image
    assert np.allclose(pts[2], [0.5, 0, 1])
    assert np.isnan(pts[3]).all()  # not visible enough
    with pytest.raises(ConfigError):
        LiftConfig(window_px=4)


def test_lift_landmarks_undoes_the_lens_distortion_as_the_scene_builder_does():
    from nvp_hri.perception.frame import RGBDFrame

    K = CameraIntrinsics(100, 100, 50.0, 50.0, 50.0, 50.0)
    dist = (-0.3, 0.1, 0.001, -0.002, 0.0)
    frame = RGBDFrame(np.zeros((100, 100, 3), np.uint8), np.full((100, 100), 1.0, np.float32), K, np.eye(4), 0.0, dist)
    x, y = frame.pixel_rays()
    (pt,) = lift_landmarks([[90, 15]], [1.0], frame.depth, K, distortion=dist)
    assert np.allclose(pt, [x[15, 90], y[15, 90], 1.0], atol=1e-5)  # the same ray as the segmented scene's
    (plain,) = lift_landmarks([[90, 15]], [1.0], frame.depth, K)
    assert np.linalg.norm(plain - pt) > 0.05  # without it the corner joint would be centimetres off


# -- skeleton backend and choosing the operator -------------------------------------------------

def person(x, facing_camera=True, dz=2.0):
    """A camera-frame upper body ``dz`` m in front of the camera (camera frame: y down)."""
    s = 1.0 if facing_camera else -1.0
    c = np.array([x, 0.0, dz])
    return {"right_shoulder": c + [-0.19 * s, 0, 0], "left_shoulder": c + [0.19 * s, 0, 0],
            "nose": c + [0, -0.22, -0.08 * s], "right_elbow": c + [-0.2 * s, 0.28, 0],
            "right_wrist": c + [-0.2 * s, 0.3, -0.25 * s]}


def test_choose_person_prefers_facing_and_close_and_says_so():
    near_back = Skeleton(person(0.0, facing_camera=False, dz=1.2))
    far_facing = Skeleton(person(0.5, dz=2.5))
    near_facing = Skeleton(person(-0.5, dz=1.8))
    choice = choose_person([near_back, far_facing, near_facing])
    assert choice.index == 2 and choice.people == 3
    assert "facing the camera and closest" in choice.status
    assert choose_person([near_back]).index == 0  # alone: taken even from behind
    assert choose_person([]).skeleton is None and "nobody" in choose_person([]).status
    headless = Skeleton({"nose": np.zeros(3)})
    assert choose_person([headless]).skeleton is None


def test_skeleton_backend_from_file_callable_and_nan(tmp_path):
    path = tmp_path / "people.json"
    two = [Skeleton(person(0.0)).to_dict(), Skeleton(person(0.6, dz=3.0)).to_dict()]
    path.write_text(json.dumps({"people": two}))
    est = build_pose_estimator("skeleton", source=str(path))
    frame = _frame(np.zeros((4, 4, 3), np.uint8), np.ones((4, 4)))
    got = est.estimate(frame)
    assert len(got) == 2 and choose_person(got).index == 0
    chosen = est.operator(frame)  # the same through the estimator, in the base frame
    assert chosen.index == 0 and chosen.people == 2 and chosen.skeleton.frame == "base"
    assert "2 people in view" in chosen.status
    assert len(load_skeletons(path)) == 2
    (tmp_path / "bad.json").write_text(json.dumps({"people": [{"joints": {"elbow": [0, 0, 0]}}]}))
    with pytest.raises(InputFileError, match=r"people\[0\].*joints.elbow"):
        build_pose_estimator("skeleton", source=str(tmp_path / "bad.json"))
    joints = person(0.0)
    joints["right_wrist"] = np.array([np.nan, 0.0, 1.0])
    est = SkeletonSource(lambda f: Skeleton(joints))
    (skel,) = est.estimate(frame)
    assert not skel.has("right_wrist") and skel.has("right_elbow")
    assert SkeletonSource(lambda f: None).estimate(frame) == []
    with pytest.raises(ConfigError):
        SkeletonSource()


def test_pointing_bench_runs_on_a_tiny_study():
    from nvp_hri.bench.pointing import accuracy_study

    out = accuracy_study(1, seed0=1000, verbose=False)
    assert out["layouts"] == 1
    for aim_line, rays in out["tables"].items():
        for ray, conditions in rays.items():
            for key, cell in conditions["filtered+ask"].items():
                where = (aim_line, ray, key)
                # One gesture per layout and scenario: each figure is all or nothing, and asking
                # only ever withholds an answer the filtered lock gave.
                assert cell["trials"] == 1, where
                for cond in ("single", "filtered", "filtered+ask"):
                    c = conditions[cond][key]
                    assert c["answered_pct"] in (0.0, 100.0) and c["correct_pct"] in (0.0, 100.0), (where, cond)
                    assert c["correct_pct"] <= c["answered_pct"], (where, cond)
                assert cell["answered_pct"] <= conditions["filtered"][key]["answered_pct"], where
                assert cell["correct_pct"] <= conditions["filtered"][key]["correct_pct"], where
    # The ray along the line the operator aims with recovers the aim at a small error, in every scenario.
    matched = out["tables"]["eye_index"]["eye_index"]["filtered"]
    assert [matched[f"3/{sc}"]["correct_pct"] for sc in ("S1", "S2", "S3")] == [100.0] * 3
    sweep = out["margin_sweep"]
    assert list(sweep) == ["0.5", "1.0", "1.5", "2.0", "3.0", "4.0"]
    answered = [sweep[m]["answered_pct"] for m in sweep]
    assert all(r["trials"] == 3 for r in sweep.values())  # S1 + S2 + S3
    assert answered == sorted(answered, reverse=True)  # a wider margin asks more, never answers more


def test_adaptation_bench_learns_each_simulated_persons_offset():
    """The adaptation study on a tiny set, for a population without offsets and one where every
    session's operator has an offset of their own: the learnt correction comes closer to it than
    learning nothing would (3.5° median at 3° per axis), and every tracker and the paper's rule are
    reported per aiming style and for both, for each third of the session and all after the first."""
    from nvp_hri.bench.pointing import adaptation_study

    out = adaptation_study(4, seed0=1000, session=6)
    assert (out["ambiguity_margin_deg"], out["adapted_ambiguity_margin_deg"], out["adapted_after"]) == (1.5, 3.0, 4)
    assert list(out["populations"]) == ["offset_sd_0", "offset_sd_3"]
    for pop in out["populations"].values():
        for aim_line in ("eye_index", "forearm"):
            assert pop[aim_line]["sessions"] == 2
        for who in ("eye_index", "forearm", "both"):
            assert set(pop[who]["trackers"]) == {"default", "fixed margin", "weights only", "paper forearm rule"}
            for rows in pop[who]["trackers"].values():
                assert set(rows) == {"1-2", "3-4", "5-6", "3-6"}
                assert rows["3-6"]["trials"] == (16 if who == "both" else 8)  # 2 sessions × 4 positions
        paper = pop["both"]["trackers"]["paper forearm rule"]["3-6"]
        assert paper["answered_pct"] > 90  # it never asks
    assert out["populations"]["offset_sd_3"]["eye_index"]["offset_error_deg_median"] < 2.5


def test_accuracy_rates_count_answers_asks_and_catchable_mistakes():
    from nvp_hri.bench.pointing import accuracy_rates

    # (intended, single-frame target, filtered target, runner-up, margin °) per gesture.
    trials = [(0, 0, 0, 1, 5.0),  # right, clearly
              (0, 1, 1, 0, 0.5),  # wrong, and the intended one was the close runner-up: asked
              (0, 1, 0, 1, 0.8),  # right but close: asked
              (0, None, None, None, None)]  # no ray
    r = accuracy_rates(trials, "filtered+ask", 1.0)
    assert (r["answered_pct"], r["correct_pct"], r["correct_of_answered_pct"]) == (25.0, 25.0, 100.0)
    assert (r["catchable_wrong"], r["catchable_flagged"]) == (1, 1)
    r = accuracy_rates(trials, "filtered", 1.0)
    assert (r["answered_pct"], r["correct_pct"], r["correct_of_answered_pct"]) == (75.0, 50.0, 200 / 3)
    assert (r["catchable_wrong"], r["catchable_flagged"]) == (1, 0)
    r = accuracy_rates(trials, "single", 1.0)
    assert (r["answered_pct"], r["correct_pct"], r["catchable_wrong"]) == (75.0, 25.0, 0)
    assert accuracy_rates(trials, "filtered+ask", None)["answered_pct"] == 75.0  # no margin: never asks
    assert accuracy_rates([], "filtered", 1.0)["answered_pct"] is None


def test_arm_out_of_the_frame_gives_no_wrist_and_no_ray(mp_pose):
    from nvp_hri.posture.pointing import TargetTracker
    from nvp_hri.scene import Scene

    img = np.ascontiguousarray(skdata.astronaut()[:300])  # cut below the shoulders: wrists out of frame
    marks = mp_pose.detect(img)
    assert marks is not None
    for name in ("left_wrist", "right_wrist"):
        (u, v), vis = marks.of(name)
        assert vis == 0.0 or not 0 <= v < 300
    (skel,) = mp_pose.estimate(_frame(img, np.full(img.shape[:2], 1.2)))
    assert not skel.has("right_wrist") and not skel.has("left_wrist") and skel.has("nose")
    tracker = TargetTracker(Scene((), 0.085))
    assert tracker.update(skel.to_base(np.eye(4))).target is None
    assert "out of the frame" in tracker.status


# -- pose on fewer frames: the joints predicted between runs ----------------------------------------------
def _moving(t: float, v=(0.3, -0.1, 0.05)) -> Skeleton:
    """A skeleton whose wrist moves at ``v`` m/s and whose shoulder stays (base frame)."""
    return Skeleton({"right_wrist": np.array([0.5, 0.1, 0.3]) + t * np.asarray(v),
                     "right_shoulder": np.array([1.0, 0.2, 0.35])}, "base", t)


def test_the_predictor_carries_each_joint_at_its_velocity_and_never_far():
    from nvp_hri.posture.prediction import JointPredictor

    pred = JointPredictor("velocity", max_gap_s=0.2)
    assert pred.predict(0.0) is None  # nothing seen yet
    pred.observe(_moving(0.0))
    assert np.allclose(pred.predict(0.033).joint("right_wrist"), _moving(0.0).joint("right_wrist"))  # one run: held
    pred.observe(_moving(1 / 15))
    got = pred.predict(0.1)
    assert got.timestamp == 0.1 and got.frame == "base"
    assert np.allclose(got.joint("right_wrist"), _moving(0.1).joint("right_wrist"))
    assert np.allclose(got.joint("right_shoulder"), _moving(0.1).joint("right_shoulder"))
    assert pred.predict(1 / 15 + 0.25) is None  # further than max_gap_s past the last run: no guess
    assert pred.predict(0.0) is None  # before the last run: not a prediction
    hold = JointPredictor("hold")
    for t in (0.0, 1 / 15):
        hold.observe(_moving(t))
    assert np.allclose(hold.predict(0.1).joint("right_wrist"), _moving(1 / 15).joint("right_wrist"))
    pred.observe(None)  # nobody in view: nothing to predict from
    assert pred.predict(0.1) is None
    with pytest.raises(ConfigError, match="prediction"):
        JointPredictor("spline")


def test_strided_pose_runs_the_model_on_every_nth_frame_and_at_once_when_nobody_was_there():
    from nvp_hri.posture.pose import PersonChoice
    from nvp_hri.posture.prediction import StridedPose

    class Model:
        name, calls, present = "counting", [], True

        def operator(self, frame):
            self.calls.append(frame.timestamp)
            if not self.present:
                return PersonChoice(None, None, 0, "nobody in view")
            return PersonChoice(_moving(frame.timestamp), 0, 1, "one person in view")

        def close(self):
            self.closed = True

    model = Model()
    pose = StridedPose(model, stride=2)
    K = CameraIntrinsics.from_fov(64, 48, 45.0)
    frames = [RGBDFrame(np.zeros((48, 64, 3), np.uint8), np.ones((48, 64), np.float32), K, np.eye(4), k / 30.0)
              for k in range(12)]
    got = [pose.operator(f) for f in frames[:6]]
    assert model.calls == [frames[k].timestamp for k in (0, 2, 4)] and (pose.runs, pose.predicted) == (3, 3)
    for k, choice in enumerate(got):  # once two runs are seen, a predicted frame is where the model puts the wrist
        assert choice.skeleton.timestamp == frames[k].timestamp
        truth = _moving(frames[k if k != 1 else 0].timestamp)  # frame 1 follows a single run: held
        assert np.allclose(choice.skeleton.joint("right_wrist"), truth.joint("right_wrist"))
    assert "predicted" in got[1].status and "predicted" not in got[2].status
    model.present, model.calls[:] = False, []
    for f in frames[6:10]:
        assert pose.operator(f).skeleton is None
    assert len(model.calls) == 4  # with nobody in view the model looks at every frame
    model.present = True
    assert pose.operator(frames[10]).skeleton is not None and len(model.calls) == 5
    pose.close()
    assert model.closed
    with pytest.raises(ConfigError, match="stride"):
        StridedPose(model, stride=0)
