import numpy as np
import pytest

from nvp_hri.actions import Grasp, Home, Move, Plan, Pour, Release
from nvp_hri.errors import ExecutionError, PlanValidationError
from nvp_hri.safety.crosscheck import CrossCheckConfig, approve, cross_check, segment_hits_box
from nvp_hri.scene import Scene, SceneObject


def obj(i, centre, size, graspable=True):
    c = np.asarray(centre, float)
    return SceneObject(i, c, np.asarray(size, float), graspable, c)


CUP = obj(0, [0.5, 0.0, 0.045], [0.07, 0.07, 0.09])
WALL = obj(1, [0.5, 0.25, 0.10], [0.30, 0.02, 0.20], graspable=False)  # thin and tall, between waypoints
PLATE = obj(2, [0.5, 0.45, 0.007], [0.20, 0.20, 0.014], graspable=False)
SCENE = Scene((CUP, WALL, PLATE), 0.085)
CFG = CrossCheckConfig()


def pick_and_place(travel_z):
    return Plan((
        Move((0.5, 0.0, 0.30), 90.0), Move((0.5, 0.0, 0.055), 90.0), Grasp(0, 0.085),
        Move((0.5, 0.0, travel_z), 90.0), Move((0.5, 0.45, travel_z), 90.0),
        Move((0.5, 0.45, 0.014 + 0.055 + 0.01), 90.0), Release(), Move((0.5, 0.45, 0.30), 90.0), Home(),
    ), safe_height=travel_z)


def test_a_plan_high_enough_is_free():
    v = cross_check(pick_and_place(0.40), SCENE, config=CFG)
    assert v.ok, v.reasons()


def test_thin_obstacle_between_two_waypoints_is_caught():
    # Both waypoints of step 4 are clear of the wall; only the segment between them crosses it.
    v = cross_check(pick_and_place(0.20), SCENE, config=CFG)
    assert not v.ok
    hits = [c for c in v.collisions if c.obstacle == 1]
    assert hits and hits[0].step == 4
    assert 0.0 < hits[0].point[1] < 0.25  # first contact is on the way, before the wall's centre


def test_segment_slab_test():
    lo, hi = np.array([0.0, 0.0, 0.0]), np.array([1.0, 1.0, 1.0])
    assert segment_hits_box(np.array([-1.0, 0.5, 0.5]), np.array([2.0, 0.5, 0.5]), lo, hi) == pytest.approx(1 / 3)
    assert segment_hits_box(np.array([-1.0, 2.0, 0.5]), np.array([2.0, 2.0, 0.5]), lo, hi) is None


def test_descending_into_a_neighbour_collides_and_table_is_an_obstacle():
    neighbour = obj(3, [0.5, 0.07, 0.05], [0.05, 0.05, 0.10])
    scene = Scene((CUP, neighbour), 0.085)
    plan = Plan((Move((0.5, 0.0, 0.3)), Move((0.5, 0.0, 0.055)), Grasp(0, 0.085)), 0.3)
    v = cross_check(plan, scene, config=CFG)
    assert any(c.obstacle == 3 and c.step == 1 for c in v.collisions)
    low = Plan((Move((0.7, 0.3, 0.01)),), 0.3)
    assert any(c.obstacle == -1 for c in cross_check(low, Scene((), 0.085), config=CFG).collisions)


def test_plan_level_problems():
    plan = Plan((Move((0.5, 0.0, 0.3), 90.0), Move((0.5, 0.0, 0.055), 90.0), Grasp(0, 0.05), Release(), Release()), 0.3)
    v = cross_check(plan, SCENE, config=CFG)
    assert any("narrower" in p for p in v.problems)
    assert any("nothing held" in p for p in v.problems)
    far = Plan((Move((0.5, 0.3, 0.3)), Grasp(0, 0.085)), 0.3)
    assert any("away from it" in p for p in cross_check(far, SCENE, config=CFG).problems)
    wide = Plan((Move((0.5, 0.25, 0.3)), Move((0.5, 0.25, 0.21)), Grasp(1, 0.085)), 0.3)
    assert any("obstacle" in p for p in cross_check(wide, SCENE, config=CFG).problems)


def test_pour_must_end_over_its_target():
    bowl = obj(4, [0.5, -0.3, 0.03], [0.15, 0.15, 0.06], graspable=False)
    scene = Scene((CUP, bowl), 0.085)
    base = (Move((0.5, 0.0, 0.3), 90.0), Move((0.5, 0.0, 0.055), 90.0), Grasp(0, 0.085), Move((0.5, 0.0, 0.3), 90.0))
    away = Plan(base + (Move((0.2, 0.3, 0.3), 90.0), Pour(4, 90.0)), 0.3)
    assert any("not over object 4" in p for p in cross_check(away, scene, config=CFG).problems)


def test_plan_validation_names_the_field():
    with pytest.raises(PlanValidationError, match=r"steps\[1\]\.action"):
        Plan.from_dict({"safe_height": 0.3, "steps": [{"action": "home"}, {"action": "fly"}]})
    with pytest.raises(PlanValidationError, match=r"position\[2\]"):
        Plan.from_dict({"safe_height": 0.3, "steps": [{"action": "move", "position": [0, 0, float("nan")]}]})
    plan = pick_and_place(0.4)
    assert Plan.from_dict(plan.to_dict()).steps == plan.steps


def test_robots_accept_only_checked_plans():
    from nvp_hri.planning.base import RobotState
    from nvp_hri.robots.base import Robot
    from nvp_hri.safety.crosscheck import CheckedPlan

    class Recorder(Robot):
        name = "recorder"

        def __init__(self):
            super().__init__()
            self.ran = []

        def _execute(self, checked):
            self.ran.append(checked)

        def state(self):
            return RobotState(CFG.home_tcp)

        def stop(self):
            pass

    plan = pick_and_place(0.4)
    v = cross_check(plan, SCENE, config=CFG)
    with Recorder() as robot:
        with pytest.raises(ExecutionError):
            robot.execute(plan)  # a bare plan
        bad = pick_and_place(0.2)
        with pytest.raises(ValueError):
            approve(bad, cross_check(bad, SCENE, config=CFG), SCENE, CFG.home_tcp)
        good = approve(plan, v, SCENE, CFG.home_tcp)
        with pytest.raises(ExecutionError):  # a colliding plan swapped into a sealed one
            robot.execute(CheckedPlan(bad, good.verdict, good.start, None, good.scene_digest, good.seal))
        with pytest.raises(ExecutionError):  # a hand-made seal
            robot.execute(CheckedPlan(plan, v, good.start, None, good.scene_digest, "0" * 64))
        with pytest.raises(ValueError, match="differs from the state"):  # a seal for another start
            approve(plan, v, SCENE, (0.5, 0.3, 0.3))
        elsewhere = (0.5, 0.3, 0.3)
        with pytest.raises(ExecutionError, match="away from where the arm is"):
            robot.execute(approve(plan, cross_check(plan, SCENE, elsewhere, CFG), SCENE))
        robot.execute(good)
        assert robot.ran == [good]


def test_a_released_object_is_an_obstacle_where_it_was_put():
    plan = pick_and_place(0.40)
    # After putting the cup on the plate, slide through it at the height it now stands.
    slide = Plan(plan.steps[:-1] + (Move((0.5, 0.60, 0.06), 90.0), Move((0.5, 0.30, 0.06), 90.0)), 0.4)
    v = cross_check(slide, SCENE, config=CFG)
    assert any(c.obstacle == 0 and c.step == 9 for c in v.collisions), v.reasons()
    # ... and where it was picked from, nothing stands any more.
    free = Plan(plan.steps[:-1] + (Move((0.5, 0.0, 0.06), 90.0),), 0.4)
    assert not [c for c in cross_check(free, SCENE, config=CFG).collisions if c.obstacle == 0]


def test_start_state_is_validated():
    v = cross_check(pick_and_place(0.4), SCENE, (float("nan"), 0.0, 0.3), CFG)
    assert not v.ok and "finite" in v.problems[0]
    assert not cross_check(pick_and_place(0.4), SCENE, (3.0, 0.0, 0.3), CFG).ok


def test_the_process_keeps_a_few_arm_models_not_one_per_gripper_opening_ever_seen():
    """An arm model is ~60 MB: a process that checks plans for many grippers (a service, a fuzzer)
    keeps the last few, and the one in use stays the same object while it is in use."""
    from nvp_hri.safety import crosscheck as C

    first = C.shared_arm(0.085)
    assert C.shared_arm(0.085) is first
    for k in range(C._ARMS_KEPT + 3):
        C.shared_arm(0.050 + 0.001 * k)
    assert len(C._ARMS) == C._ARMS_KEPT and 0.085 not in C._ARMS
    assert C.shared_arm(0.050 + 0.001 * (C._ARMS_KEPT + 2)) is C._ARMS[round(0.050 + 0.001 * (C._ARMS_KEPT + 2), 4)]
