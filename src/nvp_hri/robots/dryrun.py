"""The ``dry-run`` robot: rehearse a plan on a real cell. Nothing moves; it prints (and records) the
exact URScript commands the ``ur`` backend would send for the plan, with their expected timings,
after the same checks (seal, start state, envelope, IK of every waypoint on the UR5's kinematics).

Its TCP is virtual: it starts at ``home_tcp`` and ends each plan where the plan ends (or, with
``realtime`` pacing, part way along the line a stop interrupted), so the live loop plans the next
command from there.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from ..actions import RobotState
from ..errors import ExecutionError
from ..files import check_output_file
from ..registry import refuse_options
from ..safety.crosscheck import CheckedPlan
from ..safety.envelope import Envelope
from ..safety.motion import ToolPose, motions, pose_from_rotation, trajectory
from .base import ExecutionResult, Robot
from .urscript import URCommand, URConfig, compile_plan


class DryRunRobot(Robot):
    """``record``: a JSON-lines file that gets one object per command (appended); ``stream``: where
    the URScript lines are printed (default stdout; None for silence); ``realtime`` > 0 waits each
    command's expected time (divided by it), so a stop can land mid-plan as it would on the arm."""

    name = "dry-run"

    @classmethod
    def from_cell(cls, cell_file, context=None) -> DryRunRobot:
        """The cell file's UR settings, the loop's envelope, ``robot.record``; printed to the loop's
        log; paced like the simulated arm (``[sim] realtime``) in the simulated cell, else real time."""
        world = getattr(context, "world", None)
        refuse_options(cell_file, "robot", "the 'dry-run' robot (its settings are [robot]'s own keys)")
        return cls(config=cell_file.robot, envelope=getattr(context, "envelope", None), home_tcp=cell_file.home_tcp,
                   record=cell_file.record, stream=getattr(context, "log", None) or sys.stderr,
                   realtime=cell_file.sim.realtime if world is not None else 1.0)

    def __init__(self, config: URConfig | None = None, envelope: Envelope | None = None,
                 home_tcp=(0.22, 0.0, 0.48), record: str | Path | None = None, stream=sys.stdout,
                 realtime: float = 0.0, kinematics: bool = True):
        super().__init__(envelope)
        self.config = config or URConfig()
        self.home_tcp = tuple(float(v) for v in home_tcp)
        # Checked now, before anything moves: a wrong path is refused up front, not after a movel.
        self.record = check_output_file(record, "robot.record") if record else None
        self.stream = stream
        self.realtime = float(realtime)
        self.use_kinematics = kinematics
        self._model = None
        self._arm = None  # a SimRobot on the bare UR5 model: IK for the checks
        self.tcp = np.asarray(self.home_tcp, float)
        self.yaw = 0.0
        self.tilt = 0.0
        self.quat: tuple | None = None  # exact orientation after a stop part way through a turn
        self.joints: np.ndarray | None = None  # the UR5 model's joints at the virtual TCP
        self.held: int | None = None
        self.commands_sent: list[URCommand] = []
        self.clock = 0.0  # expected robot time of everything rehearsed so far (s)

    def connect(self) -> None:
        if self.use_kinematics and self._arm is None:
            from ..safety.crosscheck import shared_arm

            self._arm = shared_arm(self.envelope.config.gripper_max_width)
            self.joints = self._arm.home_joints(self.home_tcp)
        super().connect()

    def disconnect(self) -> None:
        self._arm = None
        super().disconnect()

    def pose(self) -> ToolPose:
        return ToolPose(tuple(float(v) for v in self.tcp), self.yaw, self.tilt, self.quat)

    def state(self) -> RobotState:
        joints = None if self.joints is None else tuple(float(v) for v in self.joints)
        quat = tuple(float(v) for v in Rotation.from_matrix(self.pose().rotation).as_quat())
        return RobotState(tuple(float(v) for v in self.tcp), self.yaw, self.held, self.tilt, joints, quat)

    def check_reachable(self, plan, scene=None) -> list[tuple[int, str]]:
        """The UR5's kinematics along the motions the controller would make from the virtual pose."""
        if self._arm is None:
            return []
        from .sim import arm_reachable

        return arm_reachable(self._arm, plan, self.pose(), self.home_tcp, self.held, self.joints)

    def _arrive(self, pose: ToolPose) -> None:
        """The virtual arm is now at ``pose`` (its model's joints follow by IK from the last ones)."""
        self.tcp = pose.xyz
        self.yaw, self.tilt, self.quat = pose.yaw_deg, pose.tilt_deg, pose.quat
        if self._arm is not None and self.joints is not None:
            q = self._arm.ik(pose.xyz, pose.rotation, self.joints)
            if q is None:
                raise ExecutionError(f"dry-run: no IK solution at the virtual TCP {np.round(self.tcp, 3).tolist()}")
            self.joints = q

    def _emit(self, cmd: URCommand) -> None:
        line = f"t={self.clock:8.3f} s  step {cmd.step:2d} {cmd.phase:<9} {cmd.script()}"
        if cmd.duration_s and cmd.kind == "movel":
            line += f"  # {cmd.duration_s:.2f} s"
        if self.stream is not None:
            print(line, file=self.stream, flush=True)
        if self.record is not None:
            with self.record.open("a") as fh:
                fh.write(json.dumps({"t": round(self.clock, 4), **cmd.to_dict()}) + "\n")
        self.commands_sent.append(cmd)

    def _stopped(self, cmd: URCommand, result: ExecutionResult) -> None:
        result.ok, result.stopped = False, True
        result.stop_requested_wall, result.standstill_wall = self.stop_requested_wall, time.perf_counter()
        result.failure = f"step {cmd.step}: stopped on request ({cmd.phase})"
        if self.stream is not None:
            print(f"t={self.clock:8.3f} s  stopL({self.config.stop_deceleration:.1f})", file=self.stream, flush=True)

    def _execute(self, checked: CheckedPlan) -> ExecutionResult:
        result = ExecutionResult(ok=True, steps_done=0, first_command_wall=time.perf_counter())
        if self._stop_event.is_set():
            return ExecutionResult(ok=False, steps_done=0, failure="stopped: say or press resume first", stopped=True)
        plan = checked.plan
        commands = compile_plan(plan, self.tcp, self.yaw, self.home_tcp, self.config, self.envelope.config,
                                self.tilt, self.quat, self.held)
        motion_of = iter(motions(trajectory(plan, self.pose(), self.home_tcp, self.held)))
        last_of_step = {c.step: k for k, c in enumerate(commands)}
        held = checked.start_held
        for k, cmd in enumerate(commands):
            if self._stop_event.is_set():
                self._stopped(cmd, result)
                break
            self._emit(cmd)
            done = 1.0  # fraction of the command carried out
            if self.realtime > 0 and cmd.duration_s > 0:
                t0 = time.perf_counter()
                end = t0 + cmd.duration_s / self.realtime
                while time.perf_counter() < end and not self._stop_event.is_set():
                    time.sleep(min(0.005, max(0.0, end - time.perf_counter())))
                done = min(1.0, (time.perf_counter() - t0) / (end - t0))
            self.clock += cmd.duration_s * done
            result.duration_s += cmd.duration_s * done
            motion = next(motion_of) if cmd.kind == "movel" else None
            if done < 1.0:  # stopped mid-command: a move ends part way along its line and its turn
                if motion is not None:
                    self._arrive(pose_from_rotation(motion.positions([done])[0], motion.rotations([done])[0]))
                self._stopped(cmd, result)
                break
            if motion is not None:
                self._arrive(motion.end)
            step = plan.steps[cmd.step]
            if cmd.kind == "sleep" and step.action == "grasp":
                held = step.target
            elif cmd.kind == "sleep" and step.action == "release":
                held = None
            if last_of_step[cmd.step] == k:
                result.steps_done = cmd.step + 1
        self.held = held
        result.events.append({"type": "dry-run", "commands": len(self.commands_sent), "robot_time_s": round(self.clock, 3)})
        return result
