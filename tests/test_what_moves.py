"""What is checked is what moves: one motion model for the cross-check and every robot, the whole
arm, the true start state. Each test here is a hole that a plan once slipped through."""

import json
import math

import numpy as np
import pytest

from nvp_hri.actions import Grasp, Move, Plan, Release
from nvp_hri.cli import main
from nvp_hri.config import parse_cell
from nvp_hri.errors import ConfigError, ExecutionError, InputFileError
from nvp_hri.robots.base import build_robot
from nvp_hri.robots.urscript import URConfig, compile_plan, from_controller_pose
from nvp_hri.safety.crosscheck import CrossCheckConfig, approve, cross_check, shared_arm
from nvp_hri.safety.envelope import Box, EnvelopeConfig, check_envelope
from nvp_hri.safety.motion import MAX_TURN_PER_MOTION_DEG, Motion, ToolPose, motions, tool_rotation, trajectory
from nvp_hri.scene import Scene, SceneObject

HOME = (0.22, 0.0, 0.48)


def box(i, centre, size, graspable=True):
    c = np.asarray(centre, float)
    return SceneObject(i, c, np.asarray(size, float), graspable, c)


# -- 1. the orientation path ------------------------------------------------------------------------
def test_a_turn_is_checked_the_way_the_controller_turns(monkeypatch):
    """The issue's example: yaw and tilt changing together in one movel swing the tool out of the
    volume a linear yaw/tilt sweep covers. The check sweeps the controller's own interpolation (so
    one movel would be refused), and the turn is cut into pieces that follow the plan's path (so
    the plan is accepted, and that is the path the controller is sent)."""
    import nvp_hri.safety.motion as motion

    scene = Scene((box(0, [0.561, -0.086, 0.485], [0.02, 0.02, 0.02], False),), 0.085)
    plan = Plan((Move((0.45, 0.0, 0.40), -90.0, 90.0),), 0.4)
    cfg = CrossCheckConfig(whole_arm=False)
    with monkeypatch.context() as m:
        m.setattr(motion, "MAX_TURN_PER_MOTION_DEG", 180.0)  # what the backends used to send: one movel
        one = cross_check(plan, scene, (0.45, 0.0, 0.40), cfg)
        assert len(motions(one.motions)) == 1
        assert not one.ok and any(c.obstacle == 0 for c in one.collisions)
    cut = cross_check(plan, scene, (0.45, 0.0, 0.40), cfg)
    assert cut.ok and len(motions(cut.motions)) == 6
    cmds = [c for c in compile_plan(plan, (0.45, 0.0, 0.40), 0.0, HOME, URConfig(), EnvelopeConfig()) if c.kind == "movel"]
    assert [c.tcp for c in cmds] == [m.end.position for m in motions(cut.motions)]


def test_big_turns_are_cut_so_the_shortest_rotation_is_the_planned_one():
    start = ToolPose((0.45, 0.0, 0.30), 0.0, 100.0)
    plan = Plan((Move((0.45, 0.0, 0.30), 0.0, -100.0),), 0.3)
    ms = motions(trajectory(plan, start, HOME))
    assert len(ms) == math.ceil(200 / MAX_TURN_PER_MOTION_DEG)
    assert all(m.turn_deg <= MAX_TURN_PER_MOTION_DEG + 1e-6 for m in ms)
    # The tool goes through "pointing down" (tilt 0), as planned, not the short way through "up".
    tilts = [m.end.tilt_deg for m in ms]
    assert min(abs(t) for t in tilts) < MAX_TURN_PER_MOTION_DEG and tilts == sorted(tilts, reverse=True)
    # The controller receives exactly these motions: one movel per motion, to each motion's end.
    cmds = [c for c in compile_plan(plan, start.position, 0.0, HOME, URConfig(), EnvelopeConfig(), 100.0) if c.kind == "movel"]
    assert len(cmds) == len(ms)
    for c, m in zip(cmds, ms):
        tcp, yaw, tilt = from_controller_pose(c.pose, URConfig().base_yaw_deg)
        assert np.allclose(tcp, m.end.position) and tilt == pytest.approx(m.end.tilt_deg, abs=1e-6)


def test_motion_samples_follow_the_shortest_rotation():
    m = Motion(0, ToolPose((0.4, 0.0, 0.3), 0.0, 0.0), ToolPose((0.5, 0.1, 0.3), 20.0, 15.0), "move")
    s, pos, rot = m.samples(0.005, 1.0)
    assert np.allclose(pos[0], [0.4, 0, 0.3]) and np.allclose(pos[-1], [0.5, 0.1, 0.3])
    assert np.allclose(rot[-1], tool_rotation(20.0, 15.0))
    steps = [np.degrees(np.arccos(np.clip((np.trace(a.T @ b) - 1) / 2, -1, 1))) for a, b in zip(rot, rot[1:])]
    assert max(steps) <= 1.0 + 1e-6 and np.ptp(steps) < 1e-6  # constant angular rate: a slerp


def test_the_simulated_arm_ends_each_motion_where_the_controller_would():
    from nvp_hri.robots.sim import SimRobot
    from nvp_hri.sim.cell import CellConfig, SimCell

    with SimCell(CellConfig(n_unknown=0), seed=3) as cell:
        robot = SimRobot(cell)
        robot.connect()
        plan = Plan((Move((0.40, 0.05, 0.35), 40.0, 35.0),), 0.35)
        scene = Scene((), 0.085)
        state = robot.state()
        v = cross_check(plan, scene, state.tcp, start_yaw_deg=state.yaw_deg, start_joints=state.joints)
        assert v.ok, v.reasons()
        assert robot.execute(approve(plan, v, scene)).ok
        pos, R = robot.tcp_pose()
        assert np.allclose(pos, [0.40, 0.05, 0.35], atol=1e-4) and np.allclose(R, tool_rotation(40.0, 35.0), atol=1e-4)
        st = robot.state()
        assert st.tilt_deg == pytest.approx(35.0) and st.joints is not None


# -- 2. the start orientation -------------------------------------------------------------------------
def test_the_check_starts_from_the_tilted_pose_and_the_robot_refuses_another():
    plan = Plan((Move((0.45, 0.0, 0.30)),), 0.3)
    scene = Scene((), 0.085)
    start = (0.45, 0.0, 0.30)
    assert not motions(trajectory(plan, ToolPose(start), HOME))[0].turn_deg  # untilted: no turn
    tilted = cross_check(plan, scene, start, start_tilt_deg=60.0)
    assert tilted.ok and tilted.start.tilt_deg == 60.0
    assert motions(tilted.motions)[0].turn_deg == pytest.approx(30.0)  # the first piece turns back
    with build_robot("dry-run", stream=None) as robot:
        robot._arrive(ToolPose(start, 0.0, 60.0))  # where a stop mid-pour left it
        untilted = cross_check(plan, scene, start)
        with pytest.raises(ExecutionError, match="orientation"):
            robot.execute(approve(plan, untilted, scene))
        st = robot.state()
        ok = cross_check(plan, scene, st.tcp, start_yaw_deg=st.yaw_deg, start_tilt_deg=st.tilt_deg,
                         start_joints=st.joints)
        assert robot.execute(approve(plan, ok, scene)).ok
        assert robot.state().tilt_deg == pytest.approx(0.0, abs=1e-9)


# -- 3. release in mid-air ----------------------------------------------------------------------------
CUP = box(0, [0.5, 0.0, 0.045], [0.06, 0.06, 0.09])
BLOCK = box(1, [0.5, 0.3, 0.05], [0.06, 0.06, 0.10], False)


def _pick_cup():
    return (Move((0.5, 0.0, 0.30), 0.0), Move((0.5, 0.0, 0.06), 0.0), Grasp(0, 0.08), Move((0.5, 0.0, 0.30), 0.0))


def test_a_release_in_mid_air_is_refused():
    plan = Plan(_pick_cup() + (Move((0.5, -0.25, 0.30), 0.0), Release()), 0.3)
    v = cross_check(plan, Scene((CUP,), 0.085), config=CrossCheckConfig(whole_arm=False))
    assert not v.ok and any("mid-air" in p for p in v.problems)
    onto = Plan(_pick_cup() + (Move((0.5, -0.25, 0.30), 0.0), Move((0.5, -0.25, 0.07), 0.0), Release(),
                               Move((0.5, -0.25, 0.30), 0.0)), 0.3)
    assert cross_check(onto, Scene((CUP,), 0.085), config=CrossCheckConfig(whole_arm=False)).ok


def test_the_released_object_rests_where_it_lands():
    """Let go 1.5 cm above the table: in Γ the cup now stands on the table, and a later move low
    through where it stands collides with it."""
    plan = Plan(_pick_cup() + (Move((0.5, -0.25, 0.30), 0.0), Move((0.5, -0.25, 0.075), 0.0), Release(),
                               Move((0.5, -0.25, 0.30), 0.0), Move((0.5, -0.40, 0.30), 0.0),
                               Move((0.5, -0.40, 0.11), 0.0), Move((0.5, -0.10, 0.11), 0.0)), 0.3)
    v = cross_check(plan, Scene((CUP,), 0.085), config=CrossCheckConfig(whole_arm=False))
    assert any(c.obstacle == 0 and c.step == 10 for c in v.collisions), v.reasons()


# -- 4. exemptions only where contact is meant --------------------------------------------------------
def test_a_sideways_drive_into_the_grasp_target_collides():
    plan = Plan((Move((0.15, 0.0, 0.06), 0.0), Move((0.5, 0.0, 0.06), 0.0), Grasp(0, 0.08)), 0.3)
    v = cross_check(plan, Scene((CUP,), 0.085), (0.15, 0.0, 0.30), CrossCheckConfig(whole_arm=False))
    assert any(c.obstacle == 0 and c.step == 1 for c in v.collisions)
    down = Plan((Move((0.5, 0.0, 0.30), 0.0), Move((0.5, 0.0, 0.06), 0.0), Grasp(0, 0.08)), 0.3)
    assert cross_check(down, Scene((CUP,), 0.085), (0.5, 0.0, 0.30), CrossCheckConfig(whole_arm=False)).ok


def test_the_released_object_is_exempt_only_on_a_vertical_retreat():
    put = _pick_cup() + (Move((0.5, -0.25, 0.30), 0.0), Move((0.5, -0.25, 0.07), 0.0), Release())
    sideways = Plan(put + (Move((0.5, -0.05, 0.07), 0.0),), 0.3)
    v = cross_check(sideways, Scene((CUP,), 0.085), config=CrossCheckConfig(whole_arm=False))
    assert any(c.obstacle == 0 and c.step == 7 for c in v.collisions)
    up = Plan(put + (Move((0.5, -0.25, 0.30), 0.0),), 0.3)
    assert cross_check(up, Scene((CUP,), 0.085), config=CrossCheckConfig(whole_arm=False)).ok


# -- 5. the table height --------------------------------------------------------------------------------
@pytest.mark.parametrize("table", ["NaN", "-Infinity", -1e9, "1" + "0" * 5000])
def test_a_table_height_that_would_switch_off_table_collisions_is_refused(tmp_path, table):
    text = '{"frame": "base", "gripper_max_opening": 0.085, "objects": [], "table_height": ' + str(table) + "}"
    path = tmp_path / "scene.json"
    path.write_text(text)
    with pytest.raises(InputFileError, match="table_height: expected|not readable JSON"):
        Scene.load(path)
    if isinstance(table, float):
        v = cross_check(Plan((Move((0.5, 0.0, 0.01)),), 0.3), Scene((), 0.085, table))
        assert not v.ok and "table_height" in v.problems[0]


# -- 6. what is held comes from the robot ----------------------------------------------------------------
def test_the_plans_carried_field_is_not_trusted(tmp_path, capsys):
    wall = box(0, [0.5, 0.0, 0.3], [0.6, 0.05, 0.6], False)
    scene = Scene((wall,), 0.085)
    through = Plan((Move((0.5, -0.2, 0.3)), Move((0.5, 0.2, 0.3))), 0.3, carried=0)
    v = cross_check(through, scene, config=CrossCheckConfig(whole_arm=False))
    assert not v.ok and any("plan.carried" in p for p in v.problems)
    assert any(c.obstacle == 0 for c in v.collisions)  # the wall is an obstacle, whatever the plan says
    (tmp_path / "scene.json").write_text(json.dumps(scene.to_dict()))
    (tmp_path / "plan.json").write_text(json.dumps(Plan((Move((0.4, 0.1, 0.3)),), 0.3).to_dict()))
    assert main(["check", "--scene", str(tmp_path / "scene.json"), "--plan", str(tmp_path / "plan.json"),
                 "--held", "0"]) == 1  # --held: the robot says it holds the 0.6 m wall, which hits the table
    out = json.loads(capsys.readouterr().out)
    assert not out["ok"] and "envelope" in out


# -- 7. the envelope sees what the gripper holds ------------------------------------------------------
def test_a_long_carried_object_reaches_into_a_keep_out_box():
    keep = Box((0.60, -0.1, 0.0), (0.8, 0.1, 0.3), "operator torso")
    cfg = EnvelopeConfig(keep_out=(keep,))
    plan = Plan((Move((0.40, 0.0, 0.30)),), 0.3)
    assert check_envelope(plan, HOME, HOME, cfg, HOME).ok
    v = check_envelope(plan, HOME, HOME, cfg, HOME, body_reach=0.25)
    assert not v.ok and "operator torso" in v.reasons[0]


# -- 8. bounded cell settings ---------------------------------------------------------------------------
@pytest.mark.parametrize("section, field, value, text", [
    ("envelope", "max_tcp_speed", 3.0, "envelope.max_tcp_speed"),
    ("envelope", "max_tcp_speed", 0.5, "collaborative = false"),
    ("envelope", "start_tolerance", 10.0, "envelope.start_tolerance"),
    ("envelope", "person_pad", 0.0, "envelope.person_pad"),
    ("envelope", "workspace_min", [-100.0, -100.0, -0.005], "envelope.workspace_min"),
    ("robot", "home_tcp", [0.22, 0.0, -0.1], "robot.home_tcp"),
])
def test_cell_safety_settings_are_bounded(section, field, value, text):
    with pytest.raises(ConfigError, match=text) as err:
        parse_cell({section: {field: value}}, "cell.toml")
    assert str(err.value).startswith("cell.toml: ")


def test_a_faster_cell_must_say_it_is_not_collaborative():
    with pytest.warns(UserWarning, match="no person may be in the cell"):
        cell = parse_cell({"envelope": {"max_tcp_speed": 0.5, "collaborative": False}}, "cell.toml")
    assert cell.envelope.max_tcp_speed == 0.5
    with pytest.raises(ConfigError, match="envelope.max_tcp_speed"):
        parse_cell({"envelope": {"max_tcp_speed": 1.5, "collaborative": False}}, "cell.toml")


# -- 9. the whole arm -------------------------------------------------------------------------------
def test_the_ur5_model_matches_the_urdf():
    """ur-analytic-ik's kinematics against the URDF the simulated arm runs (PyBullet FK)."""
    arm = shared_arm(0.085)
    rng = np.random.default_rng(0)
    for _ in range(5):
        q = rng.uniform(-2.5, 2.5, 6)
        arm._set(q)
        assert np.allclose(arm.fk(q), arm._link_pose("tcp"), atol=1e-6)
        back = arm.ik(arm.fk(q)[:3, 3], arm.fk(q)[:3, :3], q + 0.01)
        assert back is not None and np.allclose(back, q, atol=1e-6)


def test_the_forearm_is_checked_where_the_gripper_is_clear():
    """A tall post beside the grasp: the gripper's descent misses it, the UR5's forearm does not."""
    cup = box(0, [0.55, -0.15, 0.045], [0.06, 0.06, 0.09])
    post = box(1, [0.42, -0.10, 0.22], [0.06, 0.06, 0.44], False)
    scene = Scene((cup, post), 0.085)
    plan = Plan((Move((0.55, -0.15, 0.50), 0.0), Move((0.55, -0.15, 0.06), 0.0), Grasp(0, 0.08)), 0.5)
    boxes_only = cross_check(plan, scene, config=CrossCheckConfig(whole_arm=False))
    assert boxes_only.ok, boxes_only.reasons()
    whole = cross_check(plan, scene)
    assert not whole.ok and any(c.obstacle == 1 and c.link for c in whole.collisions), whole.reasons()


def test_the_arm_check_is_continuous_between_samples():
    """A 5 mm slab the forearm sweeps through between two coarse samples is still found."""
    arm = shared_arm(0.085)
    plan = Plan((Move((0.45, 0.30, 0.30), 0.0),), 0.3)
    free = cross_check(plan, Scene((), 0.085), (0.45, -0.30, 0.30), CrossCheckConfig(arm_step_m=0.05, arm_step_deg=10))
    assert free.ok, free.reasons()
    # Where is the forearm half way? Put a thin slab right there, between samples 5 cm apart.
    m = motions(free.motions)[0]
    q = arm.ik(m.positions([0.5])[0], m.rotations([0.5])[0], arm.home_joints(HOME))
    arm._set(q)
    lo, hi = arm.p.getAABB(arm.robot, arm.link_index["forearm_link"])
    centre = (np.asarray(lo) + np.asarray(hi)) / 2
    slab = SceneObject(0, centre, np.array([0.3, 0.005, 0.3]), False, centre)
    hit = cross_check(plan, Scene((slab,), 0.085), (0.45, -0.30, 0.30), CrossCheckConfig(arm_step_m=0.05, arm_step_deg=10))
    assert not hit.ok and any(c.link for c in hit.collisions), hit.reasons()
