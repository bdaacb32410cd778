"""The 'ur' backend against ur_rtde faked at its module boundary (rtde_control / rtde_receive /
rtde_io): call sequence, caps, abort on False, nothing sent after a fault, stop mid-motion."""

import math
import sys
import threading
import time

import numpy as np
import pytest

from fake_ur_rtde import FakeArm, install
from nvp_hri.actions import Grasp, Home, Move, Plan, Release
from nvp_hri.errors import ConfigError, DependencyMissing, EnvelopeViolation, RobotFault
from nvp_hri.robots.base import build_robot
from nvp_hri.robots.urscript import GripperConfig, URConfig, from_controller_pose, to_controller_pose
from nvp_hri.safety.crosscheck import approve, cross_check
from nvp_hri.safety.envelope import Envelope, EnvelopeConfig
from nvp_hri.scene import Scene, SceneObject

HOME = (0.22, 0.0, 0.48)
CUP = SceneObject(0, np.array([0.5, 0.1, 0.05]), np.array([0.06, 0.06, 0.10]), True, np.array([0.5, 0.1, 0.05]))
SCENE = Scene((CUP,), 0.085)
MOTION = {"moveL", "moveJ", "setToolDigitalOut"}


def pick_and_place(speed=None) -> Plan:
    return Plan((Move((0.5, 0.1, 0.25), speed=speed), Move((0.5, 0.1, 0.07)), Grasp(0, 0.08),
                 Move((0.5, 0.1, 0.25)), Move((0.5, -0.2, 0.25)), Move((0.5, -0.2, 0.08)), Release(),
                 Move((0.5, -0.2, 0.25)), Home()), safe_height=0.2)


def checked(plan, start=HOME, held=None):
    verdict = cross_check(plan, SCENE, start, held=held)
    assert verdict.ok, verdict.reasons()
    return approve(plan, verdict, SCENE, start)


@pytest.fixture
def arm(monkeypatch):
    a = FakeArm(to_controller_pose(HOME, 0.0, 0.0, 180.0), time_scale=40.0)
    install(monkeypatch, a)
    return a


def make_robot(**cfg):
    config = URConfig(host="10.0.0.7", speed=cfg.pop("speed", 0.5), acceleration=cfg.pop("acceleration", 5.0),
                      tcp_offset=(0, 0, 0.17, 0, 0, 0), payload_kg=1.3, payload_cog=(0, 0, 0.06),
                      gripper=GripperConfig(0, 1, 0.02), **cfg)
    return build_robot("ur", config=config, envelope=Envelope(EnvelopeConfig(max_tcp_speed=0.25,
                                                                             max_tcp_acceleration=1.2)))


def test_missing_ur_rtde_names_the_install_line(monkeypatch):
    for name in ("rtde_control", "rtde_receive", "rtde_io"):
        monkeypatch.setitem(sys.modules, name, None)
    robot = build_robot("ur", host="10.0.0.7")
    with pytest.raises(DependencyMissing, match="pip install ur_rtde"):
        robot.connect()


def test_needs_a_host():
    with pytest.raises(ConfigError, match="robot.host"):
        build_robot("ur")


def test_pose_conversion_round_trips():
    for yaw, tilt in ((0, 0), (90, 0), (-35, 60), (20, -90)):
        pose = to_controller_pose((0.4, -0.1, 0.2), yaw, tilt, 180.0)
        assert pose[0] == pytest.approx(-0.4) and pose[1] == pytest.approx(0.1)
        tcp, y, t = from_controller_pose(pose, 180.0)
        assert np.allclose(tcp, (0.4, -0.1, 0.2)) and y == pytest.approx(yaw) and t == pytest.approx(tilt)


def test_connect_sets_tcp_and_payload_then_executes_with_capped_speeds(arm):
    with make_robot() as robot:
        assert arm.names()[:5] == ["RTDEReceiveInterface", "RTDEControlInterface", "RTDEIOInterface",
                                   "setTcp", "setPayload"]
        assert arm.calls[3][1] == [0, 0, 0.17, 0, 0, 0] and arm.calls[4][1:] == (1.3, [0, 0, 0.06])
        assert all(c[1] == "10.0.0.7" for c in arm.calls[:3])
        result = robot.execute(checked(pick_and_place()))
        assert result.ok, result.failure
        assert result.steps_done == 9
    motion = [c for c in arm.calls if c[0] in MOTION]
    assert [c[0] for c in motion] == ["moveL", "moveL", "setToolDigitalOut", "setToolDigitalOut", "moveL", "moveL",
                                      "moveL", "setToolDigitalOut", "setToolDigitalOut", "moveL", "moveL"]
    assert [c[1:] for c in motion if c[0] == "setToolDigitalOut"] == [(0, True), (1, False), (0, False), (1, True)]
    moves = [c for c in motion if c[0] == "moveL"]
    assert all(c[2] <= 0.25 + 1e-12 and c[3] <= 1.2 + 1e-12 and c[4] is True for c in moves)  # caps, async
    assert moves[1][1][:3] == pytest.approx([-0.5, -0.1, 0.07])  # base frame turned 180° into the controller's
    assert moves[-1][1][:3] == pytest.approx([-HOME[0], -HOME[1], HOME[2]])
    assert "moveJ" not in arm.names() and "stopL" not in arm.names()
    assert arm.names()[-3:] == ["io.disconnect", "control.disconnect", "receive.disconnect"]


def test_plan_speed_is_capped_by_the_envelope_and_above_the_cap_refused(arm):
    with make_robot() as robot:
        robot.execute(checked(pick_and_place(speed=0.1)))
        first = next(c for c in arm.calls if c[0] == "moveL")
        assert first[2] == pytest.approx(0.1)
        back = checked(Plan((Move(HOME),), 0.2), robot.state().tcp)
        robot.execute(back)
        n = len(arm.calls)
        with pytest.raises(EnvelopeViolation, match="exceeds the cap"):
            robot.execute(checked(pick_and_place(speed=0.4), robot.state().tcp))
        assert not [c for c in arm.calls[n:] if c[0] in MOTION]


def test_moveL_false_aborts_the_plan_and_reports_safety_status(arm):
    arm.fail_moveL_at = 1
    with make_robot() as robot:
        result = robot.execute(checked(pick_and_place()))
    assert not result.ok and result.steps_done == 1
    assert "moveL returned False" in result.failure and "PROTECTIVE_STOP" in result.failure
    assert "protective stop: yes" in result.failure
    k = max(i for i, c in enumerate(arm.calls) if c[0] == "moveL")
    assert arm.moves == 2  # nothing after the failed call
    assert not [c for c in arm.calls[k + 1:] if c[0] in MOTION]


@pytest.mark.parametrize("fault, text", [("protective_during", "protective stop"),
                                         ("disconnect_during", "connection lost"),
                                         ("stall_during", "stalled link")])
def test_a_fault_during_motion_stops_and_sends_nothing_more(arm, fault, text):
    setattr(arm, fault, 3)
    with make_robot() as robot:
        result = robot.execute(checked(pick_and_place()))
        assert not result.ok and text in result.failure and "does not clear" in result.failure
        assert arm.moves == 4
        k = max(i for i, c in enumerate(arm.calls) if c[0] == "moveL")
        after = [c[0] for c in arm.calls[k + 1:]]
        assert "stopL" in after and not set(after) & MOTION
        if fault != "stall_during":  # the arm is still faulted: the next plan is refused before any command
            n = len(arm.calls)
            state = robot.state()
            again = robot.execute(checked(Plan((Move((0.5, 0.1, 0.3)),), 0.2), state.tcp, state.held))
            assert not again.ok and "not starting" in again.failure
            assert not [c for c in arm.calls[n:] if c[0] in MOTION]
    assert not any("unlock" in name.lower() or "reconnect" in name.lower() for name in arm.names())


def test_not_ready_at_connect_is_refused_and_left_alone(arm):
    arm.protective, arm.safety_mode = True, 3
    robot = make_robot()
    with pytest.raises(RobotFault, match="protective stop"):
        robot.connect()
    assert "setTcp" not in arm.names() and not robot.is_connected


def test_unreachable_waypoint_is_refused_before_motion(arm):
    arm.ik_fails_for_z_above = 0.3
    with make_robot() as robot:
        plan = Plan((Move((0.5, 0.1, 0.25)), Move((0.5, 0.1, 0.35))), 0.2)
        with pytest.raises(EnvelopeViolation, match="no IK solution"):
            robot.execute(checked(plan))
    assert "moveL" not in arm.names()


def test_stop_mid_motion_sends_stopL_and_nothing_after(arm):
    arm.time_scale = 2.0
    with make_robot() as robot:
        run = robot.start(checked(pick_and_place()))
        while arm.moves < 2:
            time.sleep(0.002)
        time.sleep(0.02)
        robot.stop()
        result = run.wait(5.0)
        assert result is not None and result.stopped and not result.ok
        assert "approach" in result.failure
        names = arm.names()
        k = names.index("stopL")
        assert names.count("moveL") == 2 and not set(names[k + 1:]) & MOTION
        z_at_stop = robot.state().tcp[2]
        assert 0.07 + 0.005 < z_at_stop < 0.25 - 0.005  # halted mid-descent
        refused = robot.execute(checked(Plan((Move((0.5, 0.1, 0.3)),), 0.2), robot.state().tcp))
        assert refused.stopped and not refused.ok and arm.names().count("moveL") == 2


def test_held_object_tracked_through_the_plan(arm):
    with make_robot() as robot:
        plan = Plan((Move((0.5, 0.1, 0.25)), Move((0.5, 0.1, 0.07)), Grasp(0, 0.08), Move((0.5, 0.1, 0.25))), 0.2)
        assert robot.execute(checked(plan)).ok
        assert robot.state().held == 0
        assert math.dist(robot.state().tcp, (0.5, 0.1, 0.25)) < 0.003


def test_stop_from_another_thread_while_idle_refuses_the_next_plan(arm):
    with make_robot() as robot:
        t = threading.Thread(target=robot.stop)
        t.start()
        t.join()
        result = robot.execute(checked(pick_and_place()))
        assert result.stopped and "moveL" not in arm.names()
        robot.resume()
        assert robot.execute(checked(pick_and_place())).ok


def test_ctrl_c_during_a_blocking_execute_halts_the_arm_first(arm, monkeypatch):
    import nvp_hri.robots.ur as ur

    real_sleep = time.sleep

    def interrupted(s):
        if arm.moves >= 1:
            raise KeyboardInterrupt
        real_sleep(s)

    with make_robot() as robot:
        monkeypatch.setattr(ur.time, "sleep", interrupted)
        with pytest.raises(KeyboardInterrupt):
            robot.execute(checked(pick_and_place()))
        monkeypatch.setattr(ur.time, "sleep", real_sleep)
        names = arm.names()
        assert names.count("moveL") == 1 and names[names.index("moveL") + 1:].count("stopL") == 1
