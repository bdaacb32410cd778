"""What the gripper holds is kept in Γ between commands, carried rigidly with the TCP's pose."""

import numpy as np
import pytest

from nvp_hri.actions import Grasp, Move, Plan, RobotState
from nvp_hri.app.carried import Carried, after_plan
from nvp_hri.safety.motion import ToolPose
from nvp_hri.scene import Scene, SceneObject

BOX = SceneObject(0, np.array([0.5, 0.0, 0.05]), np.array([0.04, 0.10, 0.10]), True, np.array([0.5, 0.0, 0.05]))
SCENE = Scene((BOX,), 0.085)


def test_a_held_box_turns_with_the_tool():
    held = Carried.grasped(BOX, ToolPose((0.5, 0.0, 0.07), 0.0, 0.0))
    moved = held.at(ToolPose((0.4, 0.2, 0.30), 90.0, 0.0))
    assert moved.obj.size == pytest.approx([0.10, 0.04, 0.10])  # a quarter turn swaps x and y
    assert moved.obj.box_center == pytest.approx([0.4, 0.2, 0.28])  # it hangs 2 cm below the TCP, as grasped
    tilted = held.at(ToolPose((0.5, 0.0, 0.07), 0.0, 90.0))
    assert tilted.obj.size == pytest.approx([0.04, 0.10, 0.10])  # a square section tipped about x


def test_after_a_plan_the_last_grasp_is_held_where_the_robot_is():
    plan = Plan((Move((0.5, 0.0, 0.30)), Move((0.5, 0.0, 0.07)), Grasp(0, 0.08), Move((0.5, 0.0, 0.30))), 0.3)
    start = RobotState((0.22, 0.0, 0.48))
    now = ToolPose((0.5, 0.0, 0.30))
    held = after_plan(None, plan, SCENE, start, (0.22, 0.0, 0.48), True, now)
    assert held.obj.box_center == pytest.approx([0.5, 0.0, 0.28])
    assert after_plan(held, plan, SCENE, start, (0.22, 0.0, 0.48), False, now) is None  # the robot holds nothing
    scene, index = held.into(Scene((), 0.085))
    assert index == 0 and scene.get(0).graspable and held.exclude_box()[0] == pytest.approx(held.obj.box_min - 0.02)
