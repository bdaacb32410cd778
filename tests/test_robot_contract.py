"""One contract over every registered robot: only sealed plans, from where the arm is, inside the
envelope; a stop refuses motion until resume. (ur runs against the faked ur_rtde.)"""

import math
from dataclasses import replace

import pytest

from fake_ur_rtde import FakeArm, install
from nvp_hri.actions import Move, Plan
from nvp_hri.errors import EnvelopeViolation, ExecutionError
from nvp_hri.robots.base import ROBOTS, build_robot
from nvp_hri.robots.urscript import URConfig, to_controller_pose
from nvp_hri.safety.crosscheck import Verdict, approve
from nvp_hri.scene import Scene

SCENE = Scene((), 0.085)


@pytest.fixture(scope="module", autouse=True)
def _release_ros_sim_node():
    """The simulated cell that the ROS backends' tests share runs only while this module's do."""
    yield
    from ros_fixture import release_sim_node

    release_sim_node()


@pytest.fixture(params=sorted(ROBOTS))
def robot(request, monkeypatch):
    name = request.param
    if name == "sim":
        from nvp_hri.sim.cell import SimCell

        cell = SimCell(seed=0)
        r = build_robot("sim", cell=cell)
        yield r.__enter__()
        r.disconnect()
        cell.close()
        return
    if name == "ros":  # the simulated cell's trajectory controller and joint states on a real roscore
        from ros_fixture import shared_sim_node

        shared_sim_node()
        with build_robot("ros") as r:
            yield r
        return
    if name == "ur":
        install(monkeypatch, FakeArm(to_controller_pose((0.22, 0.0, 0.48), 0.0, 0.0, 180.0), time_scale=50))
        r = build_robot("ur", config=URConfig(host="10.0.0.7"))
    else:
        r = build_robot(name, stream=None)
    with r:
        yield r


def sealed(plan, start):
    return approve(plan, Verdict(True), SCENE, start)


def test_contract(robot):
    here = robot.state().tcp
    up = Plan((Move((here[0], here[1], here[2] - 0.05)),), 0.2)
    with pytest.raises(ExecutionError, match="did not pass the cross-check"):
        robot.execute(replace(sealed(up, here), seal="0" * 64))
    with pytest.raises(ExecutionError, match="away from where the arm is"):
        robot.execute(sealed(up, (here[0] + 0.05, here[1], here[2])))
    with pytest.raises(EnvelopeViolation, match="not finite"):
        robot.execute(sealed(Plan((Move((here[0], math.nan, here[2])),), 0.2), here))
    with pytest.raises(EnvelopeViolation, match="exceeds the cap"):
        robot.execute(sealed(Plan((Move((here[0], here[1], 0.3), speed=1.0),), 0.2), here))
    assert math.dist(robot.state().tcp, here) < 1e-3  # nothing moved
    robot.stop()
    result = robot.execute(sealed(up, here))
    assert not result.ok and result.stopped and math.dist(robot.state().tcp, here) < 1e-3
    robot.resume()
    result = robot.execute(sealed(up, here))
    assert result.ok, result.failure
    assert robot.state().tcp[2] == pytest.approx(here[2] - 0.05, abs=0.003)


def test_dry_run_stopped_mid_move_ends_part_way():
    import io
    import time

    out = io.StringIO()
    with build_robot("dry-run", stream=out, realtime=1.0) as robot:
        here = robot.state().tcp
        run = robot.start(sealed(Plan((Move((0.5, 0.0, 0.3)),), 0.2), here))
        time.sleep(0.4)
        robot.stop()
        result = run.wait(5)
        assert result.stopped and not result.ok and result.steps_done == 0
        tcp = robot.state().tcp
        assert here[0] < tcp[0] < 0.5 and 0.3 < tcp[2] < here[2]
    assert "stopL(" in out.getvalue().splitlines()[-1]
