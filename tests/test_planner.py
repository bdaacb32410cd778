import numpy as np
import pytest

from nvp_hri.errors import PlanningError, PlanRejected
from nvp_hri.intent import Intent, IntentStep, Metrics
from nvp_hri.planning import Grasp, Move, PlanRequest, Pour, RobotState, build_planner, plan_and_check
from nvp_hri.planning.grammar import GrammarPlanner
from nvp_hri.safety.crosscheck import Collision, CrossCheckConfig, Verdict, cross_check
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


def test_pick_and_pour_crosses_the_tall_box_from_above():
    out = plan_and_check(build_planner("grammar"), PlanRequest(intent(("pick", 0), ("pour", 1), angle=90), SCENE, HOME), CHECK)
    plan = out.checked.plan
    assert plan.safe_height > BOX.top + 0.05  # travel clears the tallest obstacle with what hangs below the TCP
    grasp = next(s for s in plan.steps if isinstance(s, Grasp))
    assert grasp.width >= CUP.size[0] and grasp.width <= 0.085
    moves = [s for s in plan.steps if isinstance(s, Move)]
    assert moves[1].yaw_deg == 90.0  # fingers close across the cup's narrower (x) extent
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


def test_feedback_raises_the_travel_height():
    planner = GrammarPlanner()
    req = PlanRequest(intent(("pick", 0), ("place", 3)), SCENE, HOME)
    first = planner.plan(req, [])
    travel_step = next(i for i, s in enumerate(first.steps) if isinstance(s, Move) and i > 3)
    verdict = Verdict(False, (Collision(travel_step, 2, (0.5, 0.0, first.safe_height)),))
    second = planner.plan(req, [verdict])
    assert second.safe_height == pytest.approx(first.safe_height + 0.05)


def test_feedback_turns_the_gripper_on_a_descent_collision():
    planner = GrammarPlanner()
    block = obj(0, [0.45, -0.10, 0.03], [0.05, 0.06, 0.06])  # fits the gripper either way
    req = PlanRequest(intent(("pick", 0)), Scene((block,) + SCENE.objects[1:], 0.085), HOME)
    first = planner.plan(req, [])
    descent = 1
    verdict = Verdict(False, (Collision(descent, 2, (0.45, -0.1, 0.06)),))
    second = planner.plan(req, [verdict])
    assert first.steps[descent].yaw_deg != second.steps[descent].yaw_deg


def test_home_from_a_low_pose_rises_first():
    plan = plan_and_check(GrammarPlanner(), PlanRequest(intent(("home", None)), SCENE,
                                                        RobotState((0.6, -0.3, 0.10))), CHECK).checked.plan
    assert plan.steps[0].position[2] > 0.10 and plan.steps[-1].action == "home"
