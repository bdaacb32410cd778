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

from ..errors import ExecutionError
from ..planning.base import RobotState
from ..safety.crosscheck import CheckedPlan
from ..safety.envelope import Envelope
from .base import ExecutionResult, Robot
from .urscript import URCommand, URConfig, compile_plan


class DryRunRobot(Robot):
    """``record``: a JSON-lines file that gets one object per command (appended); ``stream``: where
    the URScript lines are printed (default stdout; None for silence); ``realtime`` > 0 waits each
    command's expected time (divided by it), so a stop can land mid-plan as it would on the arm."""

    name = "dry-run"

    def __init__(self, config: URConfig | None = None, envelope: Envelope | None = None,
                 home_tcp=(0.22, 0.0, 0.48), record: str | Path | None = None, stream=sys.stdout,
                 realtime: float = 0.0, kinematics: bool = True):
        super().__init__(envelope)
        self.config = config or URConfig()
        self.home_tcp = tuple(float(v) for v in home_tcp)
        self.record = Path(record) if record else None
        self.stream = stream
        self.realtime = float(realtime)
        self.use_kinematics = kinematics
        self._model = None
        self._arm = None  # a SimRobot on the bare UR5 model: IK for the checks
        self.tcp = np.asarray(self.home_tcp, float)
        self.yaw = 0.0
        self.held: int | None = None
        self.commands_sent: list[URCommand] = []
        self.clock = 0.0  # expected robot time of everything rehearsed so far (s)

    def connect(self) -> None:
        if self.use_kinematics and self._arm is None:
            from .kinematics import ArmModel
            from .sim import SimRobot

            self._model = ArmModel(self.home_tcp, self.envelope.config.gripper_max_width)
            self._arm = SimRobot(self._model, envelope=self.envelope)
            self._arm.connect()
        super().connect()

    def disconnect(self) -> None:
        if self._model is not None:
            self._model.close()
            self._model, self._arm = None, None
        super().disconnect()

    def state(self) -> RobotState:
        return RobotState(tuple(float(v) for v in self.tcp), self.yaw, self.held)

    def check_reachable(self, plan, scene=None) -> list[tuple[int, str]]:
        if self._arm is None:
            return []
        self._sync_arm()
        return self._arm.check_reachable(plan, scene)

    def _sync_arm(self) -> None:
        """Put the kinematic model where the virtual TCP is (IK from its current joints)."""
        arm = self._arm
        if np.linalg.norm(arm.tcp_position() - self.tcp) > 1e-4 or abs(arm.yaw - self.yaw) > 1e-6:
            q = arm._ik(self.tcp, self.yaw, 0.0)
            if q is None:
                raise ExecutionError(f"dry-run: no IK solution at the virtual TCP {np.round(self.tcp, 3).tolist()}")
            arm.yaw, arm.tilt = self.yaw, 0.0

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
        commands = compile_plan(plan, self.tcp, self.yaw, self.home_tcp, self.config, self.envelope.config)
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
            if done < 1.0:  # stopped mid-command: a move ends part way along its line
                if cmd.kind == "movel":
                    self.tcp = self.tcp + done * (np.asarray(cmd.tcp, float) - self.tcp)
                self._stopped(cmd, result)
                break
            if cmd.kind == "movel":
                self.tcp = np.asarray(cmd.tcp, float)
                step = plan.steps[cmd.step]
                self.yaw = float(getattr(step, "yaw_deg", self.yaw)) if step.action == "move" else self.yaw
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
