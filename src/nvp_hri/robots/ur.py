"""A real Universal Robots arm through ``ur_rtde`` (``pip install ur_rtde``; the ``ur`` extra).

Uses the three interfaces ur_rtde documents: ``rtde_control.RTDEControlInterface`` (motion, TCP,
payload, IK), ``rtde_receive.RTDEReceiveInterface`` (pose, safety status) and
``rtde_io.RTDEIOInterface`` (the tool digital outputs that drive the gripper). The controller needs
*remote control* enabled on the teach pendant (e-Series).

Execution of a checked plan (the commands of :mod:`nvp_hri.robots.urscript`):

* each motion of the shared motion model (:mod:`nvp_hri.safety.motion`, turns cut into ≤ 30°
  pieces) is ``moveL(pose, speed, acceleration, asynchronous=True)`` with the envelope's caps;
  its return value is checked (ur_rtde returns False instead of raising on a protective or
  emergency stop). While it runs, this thread polls at the RTDE rate: the stop event (→ ``stopL``),
  the protective/emergency stop flags and safety mode, both connections, and whether RTDE samples
  still arrive (a stalled link → ``stopL`` and a RobotFault). A finished move must end within
  ``arrive_tolerance`` of its target;
* the gripper is ``setToolDigitalOut`` (return value checked), then a wait of ``gripper_time_s``;
* on any failure the rest of the plan is dropped, nothing more is sent, and the error carries the
  robot's safety status. This code never clears a protective stop, never unlocks, never
  reconnects, never changes safety settings: a person does that on the pendant.

Not done: a Robotiq gripper through its URCap socket (port 63352) or RTDE registers; force
control; blending (each movel ends at rest, which keeps the braking distance of every segment).
This backend has not been run against a real arm or URSim; its tests fake ur_rtde at its boundary.
"""

from __future__ import annotations

import math
import time

import numpy as np
from scipy.spatial.transform import Rotation

from ..actions import RobotState
from ..errors import ConfigError, DependencyMissing, ExecutionError, RobotFault
from ..registry import refuse_options
from ..safety.crosscheck import CheckedPlan
from ..safety.envelope import Envelope
from .base import ExecutionResult, Robot
from .urscript import URCommand, URConfig, compile_plan, controller_rotation, from_controller_pose

#: RTDE ``safety_mode`` values (UR controller documentation).
SAFETY_MODES = {1: "NORMAL", 2: "REDUCED", 3: "PROTECTIVE_STOP", 4: "RECOVERY", 5: "SAFEGUARD_STOP",
                6: "SYSTEM_EMERGENCY_STOP", 7: "ROBOT_EMERGENCY_STOP", 8: "VIOLATION", 9: "FAULT",
                10: "VALIDATE_JOINT_ID", 11: "UNDEFINED_SAFETY_MODE", 12: "AUTOMATIC_MODE_SAFEGUARD_STOP",
                13: "SYSTEM_THREE_POSITION_ENABLING_STOP"}
ROBOT_MODES = {-1: "NO_CONTROLLER", 0: "DISCONNECTED", 1: "CONFIRM_SAFETY", 2: "BOOTING", 3: "POWER_OFF",
               4: "POWER_ON", 5: "IDLE", 6: "BACKDRIVE", 7: "RUNNING", 8: "UPDATING_FIRMWARE"}
MOVING_OK = (1, 2)  # normal and reduced mode: motion may go on


def _import_ur_rtde():
    try:
        import rtde_control
        import rtde_io
        import rtde_receive
    except ImportError as exc:
        raise DependencyMissing(f"the 'ur' robot needs ur_rtde: pip install ur_rtde (or pip install 'nvp-hri[ur]'); "
                                f"import failed: {exc}") from None
    return rtde_control, rtde_receive, rtde_io


class URRobot(Robot):
    """A UR arm at ``config.host`` (or ``host``). ``home_tcp``: base frame, metres."""

    name = "ur"

    @classmethod
    def from_cell(cls, cell_file, context=None) -> URRobot:
        """The cell file's ``[robot]`` (host, tool, speeds) in the loop's envelope."""
        refuse_options(cell_file, "robot", "the 'ur' robot (its settings are [robot]'s own keys)")
        return cls(config=cell_file.robot, envelope=getattr(context, "envelope", None), home_tcp=cell_file.home_tcp)

    def __init__(self, host: str | None = None, config: URConfig | None = None, envelope: Envelope | None = None,
                 home_tcp: tuple[float, float, float] = (0.22, 0.0, 0.48)):
        super().__init__(envelope)
        cfg = config or URConfig()
        if host:
            from dataclasses import replace
            cfg = replace(cfg, host=host)
        if not cfg.host:
            raise ConfigError("robot.host: the 'ur' robot needs the arm's address (--robot-host or robot.host)")
        self.config = cfg
        self.home_tcp = tuple(float(v) for v in home_tcp)
        self.held: int | None = None
        self.sent: list[URCommand] = []  # every command this session sent, in order (for records)
        self._c = self._r = self._io = None

    # -- lifecycle ------------------------------------------------------------------------------
    def connect(self) -> None:
        rtde_control, rtde_receive, rtde_io = _import_ur_rtde()
        host = self.config.host
        try:
            self._r = rtde_receive.RTDEReceiveInterface(host)
            self._c = rtde_control.RTDEControlInterface(host)
            self._io = rtde_io.RTDEIOInterface(host)
        except RuntimeError as exc:  # ur_rtde raises RuntimeError when it cannot connect
            self._close()
            raise RobotFault(f"ur: could not connect to {host}: {exc}") from None
        super().connect()
        bad = self._safety_problem()
        if bad:
            self._close()
            self._connected = False
            raise RobotFault(f"ur: the arm is not ready ({bad}); nvp-hri never clears a stop — do it on the pendant")
        if not self._c.setTcp(list(self.config.tcp_offset)):
            self._fail_connect("setTcp returned False")
        if not self._c.setPayload(float(self.config.payload_kg), list(self.config.payload_cog)):
            self._fail_connect("setPayload returned False")

    def _fail_connect(self, why: str) -> None:
        status = self.safety_status()
        self._close()
        self._connected = False
        raise RobotFault(f"ur: {why}; {status}")

    def _close(self) -> None:
        for iface in (self._io, self._c, self._r):
            if iface is not None:
                try:
                    iface.disconnect()
                except Exception:  # already gone: nothing else to do on the way out
                    pass
        self._c = self._r = self._io = None

    def disconnect(self) -> None:
        self._close()
        super().disconnect()

    # -- state ------------------------------------------------------------------------------------
    def state(self) -> RobotState:
        self._require()
        pose = self._r.getActualTCPPose()
        if len(pose) != 6:
            raise RobotFault(f"ur: getActualTCPPose returned {pose!r}; {self.safety_status()}")
        tcp, yaw, tilt = from_controller_pose(pose, self.config.base_yaw_deg)
        quat = tuple(float(v) for v in Rotation.from_matrix(controller_rotation(pose, self.config.base_yaw_deg)).as_quat())
        return RobotState(tuple(float(v) for v in tcp), float(yaw), self.held, float(tilt), self._actual_q(), quat)

    def _actual_q(self) -> tuple[float, ...] | None:
        """The six joint angles (rad) the controller reports, or None if it reports none usable."""
        try:
            q = [float(v) for v in self._r.getActualQ()]
        except Exception:  # an older ur_rtde or a link problem: the check then solves IK from the pose
            return None
        return tuple(q) if len(q) == 6 and all(math.isfinite(v) for v in q) else None

    def safety_status(self) -> str:
        """The robot's own account of its safety state, from RTDE receive (never raises)."""
        r = self._r
        if r is None:
            return "safety status unknown (not connected)"
        try:
            mode = int(r.getSafetyMode())
            bits = int(r.getSafetyStatusBits())
            robot_mode = int(r.getRobotMode())
            return (f"safety mode {mode} ({SAFETY_MODES.get(mode, '?')}), safety status bits 0x{bits:03x}, "
                    f"protective stop: {'yes' if r.isProtectiveStopped() else 'no'}, "
                    f"emergency stop: {'yes' if r.isEmergencyStopped() else 'no'}, "
                    f"robot mode {robot_mode} ({ROBOT_MODES.get(robot_mode, '?')}), "
                    f"RTDE connected: {'yes' if r.isConnected() else 'no'}")
        except Exception as exc:  # the link itself is gone
            return f"safety status unreadable ({type(exc).__name__}: {exc})"

    def _safety_problem(self) -> str | None:
        r, c = self._r, self._c
        if not r.isConnected():
            return "RTDE receive connection lost"
        if c is not None and not c.isConnected():
            return "RTDE control connection lost"
        if r.isEmergencyStopped():
            return "emergency stop"
        if r.isProtectiveStopped():
            return "protective stop"
        mode = int(r.getSafetyMode())
        if mode not in MOVING_OK:
            return f"safety mode {mode} ({SAFETY_MODES.get(mode, '?')})"
        return None

    # -- checks -----------------------------------------------------------------------------------
    def commands(self, checked_or_plan, start_tcp=None, start_yaw_deg: float | None = None) -> list[URCommand]:
        """The controller commands of a plan from the arm's pose now (its exact orientation)."""
        plan = getattr(checked_or_plan, "plan", checked_or_plan)
        state = self.state()
        return compile_plan(plan, state.tcp if start_tcp is None else start_tcp,
                            state.yaw_deg if start_yaw_deg is None else start_yaw_deg,
                            self.home_tcp, self.config, self.envelope.config, state.tilt_deg,
                            state.quat if start_yaw_deg is None else None, state.held)

    def check_reachable(self, plan, scene=None) -> list[tuple[int, str]]:
        """The controller's own kinematics: IK must have a solution and the pose must be inside the
        robot's safety limits (planes, orientation limits) for every movel target."""
        self._require()
        refused = []
        for cmd in self.commands(plan):
            if cmd.kind != "movel":
                continue
            pose = list(cmd.pose)
            if not self._c.getInverseKinematicsHasSolution(pose):
                refused.append((cmd.step, f"no IK solution for {np.round(cmd.tcp, 3).tolist()}"))
                break
            if not self._c.isPoseWithinSafetyLimits(pose):
                refused.append((cmd.step, f"{np.round(cmd.tcp, 3).tolist()} is outside the robot's safety limits"))
                break
        return refused

    # -- execution --------------------------------------------------------------------------------
    def _execute(self, checked: CheckedPlan) -> ExecutionResult:
        result = ExecutionResult(ok=True, steps_done=0)
        if self._stop_event.is_set():
            result.ok, result.stopped, result.failure = False, True, "stopped: say or press resume first"
            return result
        try:
            bad = self._safety_problem()
            if bad:
                raise RobotFault(f"not starting: {bad}; {self.safety_status()}")
            commands = self.commands(checked)
            result.first_command_wall = time.perf_counter()
            held = checked.start_held
            last_of_step = {c.step: k for k, c in enumerate(commands)}
            for k, cmd in enumerate(commands):
                if self._stop_event.is_set():
                    self._halted(cmd, result, moving=False)
                if cmd.kind == "movel":
                    self._movel(cmd, result)
                elif cmd.kind == "set_tool_digital_out":
                    self.sent.append(cmd)
                    if not self._io.setToolDigitalOut(cmd.output, cmd.level):
                        raise RobotFault(f"step {cmd.step}: setToolDigitalOut({cmd.output}, {cmd.level}) returned "
                                         f"False; {self.safety_status()}")
                else:
                    self._wait(cmd, result)
                result.duration_s += cmd.duration_s
                step = checked.plan.steps[cmd.step]
                if cmd.kind == "sleep" and step.action == "grasp":
                    held = step.target
                elif cmd.kind == "sleep" and step.action == "release":
                    held = None
                self.held = held
                if last_of_step[cmd.step] == k:
                    result.steps_done = cmd.step + 1
        except ExecutionError as exc:
            result.ok = False
            result.failure = str(exc)
        except BaseException:  # Ctrl-C (or anything) while an async move may be running: halt it first
            try:
                self._c.stopL(self.config.stop_deceleration, False)
            finally:
                raise
        return result

    def _halted(self, cmd: URCommand, result: ExecutionResult, moving: bool) -> None:
        if moving:
            self._c.stopL(self.config.stop_deceleration, False)  # blocks until the tool is at rest
        result.stopped = True
        result.stop_requested_wall = self.stop_requested_wall
        result.standstill_wall = time.perf_counter()
        raise ExecutionError(f"step {cmd.step}: stopped on request ({cmd.phase})")

    def _fault(self, cmd: URCommand, why: str, stop_first: bool) -> None:
        if stop_first:
            try:
                self._c.stopL(self.config.stop_deceleration, False)
            except Exception:  # the control link may be the thing that failed; the arm's own watchdog remains
                pass
        raise RobotFault(f"step {cmd.step} ({cmd.phase}): {why}; {self.safety_status()}. The rest of the plan was "
                         "dropped; nvp-hri does not clear protective stops or retry")

    def _movel(self, cmd: URCommand, result: ExecutionResult) -> None:
        self.sent.append(cmd)
        if not self._c.moveL(list(cmd.pose), float(cmd.speed), float(cmd.acceleration), True):
            self._fault(cmd, "moveL returned False", stop_first=False)
        cfg = self.config
        t0 = time.perf_counter()
        deadline = t0 + 2.0 * cmd.duration_s + 2.0
        last_stamp, last_stamp_wall = None, t0
        while True:
            if self._stop_event.is_set():
                self._halted(cmd, result, moving=True)
            bad = self._safety_problem()
            if bad:
                self._fault(cmd, bad, stop_first=True)
            now = time.perf_counter()
            stamp = self._r.getTimestamp()
            if stamp != last_stamp:
                last_stamp, last_stamp_wall = stamp, now
            elif now - last_stamp_wall > cfg.stall_timeout_s:
                self._fault(cmd, f"no RTDE data for {(now - last_stamp_wall) * 1000:.0f} ms (stalled link)", stop_first=True)
            if self._c.getAsyncOperationProgress() < 0:  # the async move is over
                pose = self._r.getActualTCPPose()
                if math.dist(pose[:3], cmd.pose[:3]) <= cfg.arrive_tolerance:
                    return
                if now - t0 > 0.5:  # not started after half a second, or ended short of the target
                    self._fault(cmd, f"moveL ended {math.dist(pose[:3], cmd.pose[:3]) * 1000:.0f} mm from its "
                                f"target", stop_first=True)
            if now > deadline:
                self._fault(cmd, f"moveL did not finish within {deadline - t0:.1f} s", stop_first=True)
            time.sleep(cfg.poll_s)

    def _wait(self, cmd: URCommand, result: ExecutionResult) -> None:
        end = time.perf_counter() + cmd.duration_s
        while time.perf_counter() < end:
            if self._stop_event.is_set():
                self._halted(cmd, result, moving=False)
            bad = self._safety_problem()
            if bad:
                self._fault(cmd, bad, stop_first=False)
            time.sleep(min(self.config.poll_s, max(0.0, end - time.perf_counter())))
