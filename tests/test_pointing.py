import numpy as np
import pytest

from nvp_hri.errors import NoPersonInView
from nvp_hri.geometry import look_at
from nvp_hri.posture.pointing import TargetTracker, pointing_ray, select_target
from nvp_hri.posture.skeleton import Skeleton
from nvp_hri.scene import Scene, SceneObject
from nvp_hri.sim.operator import OperatorConfig, SimulatedOperator


def obj(i, centre, size=(0.07, 0.07, 0.09), graspable=True):
    c = np.asarray(centre, float)
    return SceneObject(i, c, np.asarray(size, float), graspable, c)


SCENE = Scene((obj(0, [0.45, -0.20, 0.045]), obj(1, [0.45, 0.10, 0.045]),
               obj(2, [0.60, 0.10, 0.03], (0.2, 0.2, 0.06), graspable=False),
               obj(3, [1.30, 0.10, 0.05])), 0.085)  # object 3 is behind the operator's hand


def arm_towards(point, elbow=(1.0, 0.15, 0.30), t=0.0):
    elbow = np.asarray(elbow, float)
    d = np.asarray(point, float) - elbow
    return Skeleton({"right_elbow": elbow, "right_wrist": elbow + 0.26 * d / np.linalg.norm(d)}, "base", t)


def test_nearest_object_to_the_ray_in_front_of_the_hand():
    est = select_target(pointing_ray(arm_towards([0.45, -0.20, 0.045])), SCENE)
    assert est.target == 0
    assert 3 not in est.distances  # behind the wrist: never a candidate
    assert est.distances[0] < 0.01 < est.distances[1]


def test_picking_skips_obstacles():
    ray = pointing_ray(arm_towards([0.60, 0.10, 0.03]))
    assert select_target(ray, SCENE).target == 2
    assert select_target(ray, SCENE, "pick").target == 1


def test_missing_arm_is_no_person():
    with pytest.raises(NoPersonInView):
        pointing_ray(Skeleton({"nose": np.zeros(3)}, "base"))


def test_tracker_locks_what_was_pointed_when_the_word_was_said():
    tracker = TargetTracker(SCENE)
    for k in range(60):
        t = k / 30.0
        aim = [0.45, -0.20, 0.045] if t < 1.0 else [0.45, 0.10, 0.045]
        tracker.update(arm_towards(aim, t=t))
    assert tracker.target_at(0.8, "pick") == 0
    assert tracker.target_at(1.8, "pick") == 1
    assert tracker.target_at(5.0, "pick") is None  # no frames then


def test_simulated_operator_points_within_its_error():
    T = look_at([1.2, -0.62, 0.72], [0.5, 0.0, 0.0])
    op = SimulatedOperator(T, np.random.default_rng(0), OperatorConfig(sigma_deg=5.0, joint_noise_m=0.0, tremor_deg=0.0))
    target = np.array([0.5, 0.0, 0.04])
    errors = []
    for g in range(200):
        skel = op.skeleton(float(g), target, new_gesture=True).to_base(T)
        ray = pointing_ray(skel)
        to_target = target - ray.p1  # the forearm's direction error, seen from the elbow
        errors.append(np.degrees(np.arccos(ray.direction @ to_target / np.linalg.norm(to_target))))
    assert 3.0 < np.sqrt(np.mean(np.square(errors))) < 7.5  # ~ sigma; a broken model lands far from it
    assert set(skel.joints) >= {"nose", "right_shoulder", "right_elbow", "right_wrist", "right_index", "left_wrist"}
