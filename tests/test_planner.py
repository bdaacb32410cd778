import numpy as np
import pytest

from nvp_hri.errors import PlanningError, PlanRejected
from nvp_hri.intent import Intent, IntentStep, Metrics
from nvp_hri.planning import Grasp, Move, PlannerConfig, PlanRequest, Pour, RobotState, build_planner, plan_and_check
from nvp_hri.planning.grammar import GrammarPlanner
from nvp_hri.safety.crosscheck import CrossCheckConfig, cross_check
from nvp_hri.scene import Scene, SceneObject


def obj(i, centre, size, graspable=True):
    c = np.asarray(centre, float)
    return SceneObject(i, c, np.asarray(size, float), graspable, c)


CUP = obj(0, [0.45, -0.10, 0.045], [0.07, 0.10, 0.09])
BOWL = obj(1, [0.55, 0.25, 0.028], [0.16, 0.16, 0.056], graspable=False)
BOX = obj(2, [0.50, 0.08, 0.11], [0.11, 0.17, 0.22], graspable=False)  # a tall cereal box in between
PLATE = obj(3, [0.35, 0.25, 0.007], [0.20, 0.20, 0.014], graspable=False)
SCENE = Scene((CUP, BOWL, BOX, PLATE), 0.085)
HOME = RobotState((0.22, 0.0, 0.48))
CHECK = CrossCheckConfig()


def intent(*steps, angle=None):
    return Intent(tuple(IntentStep(a, t, t is not None, 1.0 if t is not None else None) for a, t in steps),
                  Metrics(angle_deg=angle), True)


def _hang(plan, held):
    """How far the held object reaches below the TCP: its bottom at the grasp, under the TCP there."""
    k = next(i for i, s in enumerate(plan.steps) if isinstance(s, Grasp) and s.target == held.index)
    return plan.steps[k - 1].position[2] - held.box_min[2]


def test_pick_and_pour_crosses_the_tall_box_from_above():
    planner = build_planner("grammar")
    req = PlanRequest(intent(("pick", 0), ("pour", 1), angle=90), SCENE, HOME)
    out = plan_and_check(planner, req, CHECK)
    plan = out.checked.plan
    # Travel clears the tallest obstacle by the planner's margin with what hangs below the TCP (the cup).
    assert plan.safe_height - _hang(plan, CUP) >= BOX.top + planner.config.travel_margin - 1e-4
    wider = GrammarPlanner(PlannerConfig(travel_margin=planner.config.travel_margin + 0.07))
    assert wider.plan(req, []).safe_height == pytest.approx(plan.safe_height + 0.07, abs=1e-4)
    k = next(i for i, s in enumerate(plan.steps) if isinstance(s, Grasp))
    grasp, descent = plan.steps[k], plan.steps[k - 1]
    assert grasp.target == 0
    assert grasp.width == pytest.approx(min(CUP.size[0] + planner.config.grasp_clearance, SCENE.gripper_max_opening))
    assert descent.yaw_deg == 90.0  # fingers close across the cup's narrower (x) extent
    assert descent.position[:2] == pytest.approx(CUP.box_center[:2])
    assert isinstance(plan.steps[-1], Pour) and abs(plan.steps[-1].angle_deg) == 90
    assert plan.scene_summary["carried"][0]["index"] == 0
    assert cross_check(plan, SCENE, HOME.tcp, CHECK).ok


def test_wide_objects_are_refused():
    with pytest.raises(PlanRejected, match="wider than the gripper"):
        plan_and_check(GrammarPlanner(), PlanRequest(intent(("pick", 3)), SCENE, HOME), CHECK)


def test_incomplete_intent_is_refused():
    bad = Intent((IntentStep("pick", None, True, None),), Metrics(), False, ("point at the object",))
    with pytest.raises(PlanningError, match="incomplete"):
        GrammarPlanner().plan(PlanRequest(bad, SCENE, HOME), [])


def test_feedback_raises_the_travel_height_until_the_plan_passes():
    """A real verdict, not a made-up one: a post the planner did not know of stands in the travel
    path; the check's collisions go back, and the repaired plan clears it."""
    post = obj(4, [0.40, 0.075, 0.14], [0.04, 0.04, 0.28], graspable=False)
    planner = GrammarPlanner()
    req = PlanRequest(intent(("pick", 0), ("place", 3)), SCENE, HOME)
    first = planner.plan(req, [])
    seen = Scene(SCENE.objects + (post,), 0.085)
    v1 = cross_check(first, seen, HOME.tcp, CHECK)
    assert not v1.ok and any(c.obstacle == 4 for c in v1.collisions)
    hit = {c.step for c in v1.collisions if c.obstacle == 4}
    assert all(isinstance(first.steps[i], Move) and first.steps[i].position[2] == first.safe_height for i in hit)
    second = planner.plan(req, [v1])
    # The held cup's bottom now crosses above the post, and the whole plan passes where it failed.
    assert second.safe_height - _hang(second, CUP) > post.top >= first.safe_height - _hang(first, CUP)
    assert cross_check(second, seen, HOME.tcp, CHECK).ok


def test_feedback_turns_the_gripper_on_a_descent_collision():
    """A neighbour close along base x: the descent with the fingers across x hits it (a real
    verdict); turned 90°, the fingers close along y and the descent passes."""
    block = obj(0, [0.45, -0.10, 0.03], [0.05, 0.06, 0.06])  # fits the gripper either way
    neighbour = obj(4, [0.45 + 0.025 + 0.035, -0.10, 0.05], [0.03, 0.20, 0.10], graspable=False)
    scene = Scene((block, neighbour) + SCENE.objects[1:], 0.085)
    planner = GrammarPlanner()
    req = PlanRequest(intent(("pick", 0)), scene, HOME)
    first = planner.plan(req, [])
    v1 = cross_check(first, scene, HOME.tcp, CHECK)
    descent = next(i for i, s in enumerate(first.steps) if isinstance(s, Grasp)) - 1
    assert any(c.obstacle == 4 and c.step == descent for c in v1.collisions), v1.reasons()
    second = planner.plan(req, [v1])
    assert first.steps[descent].yaw_deg != second.steps[descent].yaw_deg
    assert not [c for c in cross_check(second, scene, HOME.tcp, CHECK).collisions if c.step == descent]


def test_home_from_a_low_pose_rises_first():
    plan = plan_and_check(GrammarPlanner(), PlanRequest(intent(("home", None)), SCENE,
                                                        RobotState((0.6, -0.3, 0.10))), CHECK).checked.plan
    assert plan.steps[0].position[2] > 0.10 and plan.steps[-1].action == "home"
