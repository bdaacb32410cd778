"""Stopping the simulated arm mid-plan, at every phase: approach, grasp, transport, pour, release,
home. The plan runs on a worker thread (Robot.start); stop() comes from this thread."""

import time

import numpy as np
import pytest

from nvp_hri.bench.robot import PHASES, every_phase_plan
from nvp_hri.errors import ExecutionError
from nvp_hri.robots.base import phase_of
from nvp_hri.robots.sim import SimRobot
from nvp_hri.sim.cell import CellConfig, SimCell

CFG = CellConfig()


def full_plan(cell, robot):
    """Pick a cup, pour it into a bowl, put it on the plate, go home: every phase in one plan."""
    checked = every_phase_plan(cell, robot)
    assert checked is not None, "this layout gives no collision-free pick-pour-place plan"
    return checked


@pytest.mark.parametrize("phase", PHASES)
def test_stop_halts_the_arm_in_every_phase(phase):
    with SimCell(CFG, 1) as cell:
        robot = SimRobot(cell, realtime=8.0, gripper_time_s=0.8)
        robot.connect()
        checked = full_plan(cell, robot)
        phases = [phase_of(checked.plan, i) for i in range(len(checked.plan.steps))]
        assert set(PHASES) <= set(phases)
        run = robot.start(checked)
        deadline = time.perf_counter() + 60
        while robot.phase != phase and not run.done and time.perf_counter() < deadline:
            time.sleep(0.001)
        assert robot.phase == phase, f"never reached {phase}"
        time.sleep(0.01)
        held_before = robot.held_body
        robot.stop()
        result = run.wait(10)
        assert result is not None and result.stopped and not result.ok and "stopped" in result.failure
        stopped_at = result.steps_done
        assert phases[stopped_at] == phase or phases[stopped_at - 1] == phase  # a stop at a step's very end
        assert stopped_at < len(checked.plan.steps)
        assert result.standstill_wall >= result.stop_requested_wall
        q = robot._joints()
        time.sleep(0.05)
        assert np.allclose(q, robot._joints())  # standing still
        brakes = [e for e in result.events if e["type"] == "stop"]
        for e in brakes:  # braking along the checked line: v²/2a plus at most one sub-step
            assert e["braking_m"] <= e["speed"] ** 2 / (2 * robot.stop_deceleration) + robot.step_m + 1e-4
        if phase == "grasp":
            assert robot.held_body is None  # the fingers stopped before closing
        if phase == "release":  # stopped before the fingers opened (still held), or while the object settled
            assert held_before is not None
            assert robot.held_body == held_before or any(e["type"] == "release" for e in result.events)
        q = robot._joints()
        with pytest.raises(ExecutionError, match="away from where the arm is"):
            robot.execute(checked)  # the plan no longer starts where the arm is
        assert np.allclose(q, robot._joints())


def test_a_stalled_control_loop_stops_with_a_fault():
    with SimCell(CFG, 1) as cell:
        robot = SimRobot(cell, realtime=1.0, stall_timeout_s=0.05)
        robot.connect()
        checked = full_plan(cell, robot)
        original = robot._check_contacts

        def slow(i, result):  # the control loop hangs for a moment
            time.sleep(0.2)
            original(i, result)

        robot._check_contacts = slow
        result = robot.execute(checked)
        assert not result.ok and "stalled" in result.failure and result.steps_done == 0
