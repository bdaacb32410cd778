"""``robot = "ros"``: a UR arm behind ROS 1's ``joint_trajectory_controller`` (the UR ROS driver's
``scaled_pos_joint_traj_controller`` by default), or ``nvp-hri sim-node``.

**What moves is what was checked.** Every controller motion of the shared motion model
(:mod:`nvp_hri.safety.motion`: the TCP's straight line, the tool's shortest rotation) is sampled
every ≤ 5 mm / ≤ 2°, each sample solved by the UR5's closed-form IK nearest the previous one
(the same :class:`~nvp_hri.safety.arm.ArmModel` and the same rule as the cross-check's sweep), and
sent as one dense ``trajectory_msgs/JointTrajectory`` of positions only. With positions only, the
controller interpolates *linearly in joint space* between neighbouring points (ros_control's
``joint_trajectory_controller``: linear segments when no velocities are given), and between two
neighbouring samples the cross-check's continuity bound already covers that path (its ``δ`` holds
any path whose links stay within the samples' reach). Timing follows a trapezoidal profile at the
envelope's speed and acceleration caps. Each motion ends at rest, as a ``movel`` does.

**Stop** publishes an empty trajectory on the same topic (the controller then holds where it is),
from the thread that calls :meth:`stop`, and waits for the joint states to stand still.

**Faults** (raised as :class:`~nvp_hri.errors.RobotFault`; the arm is stopped first and nothing
is sent afterwards until a new connection): joint states older than ``state_timeout_s`` (0.5 s),
the ROS master gone (checked every ``master_check_s``), nobody subscribed to the command topic, a
motion that does not arrive within twice its duration plus 2 s. A motion has arrived when the time
is up, every joint is within ``arrive_tolerance_rad`` of the last point and the joints stand still.

**Gripper:** ``std_msgs/Float64`` of the opening in metres on ``gripper_topic`` — 0 to close on
the object (a force-limited grip stops at its width), the full opening to release — then a wait of
``gripper_time_s``; bridge it to the lab's gripper driver (Robotiq's, a UR tool output).

Joint names default to the UR driver's. Tested against a real roscore with ``nvp-hri sim-node``
as the controller; not run against a real UR.
"""

from __future__ import annotations

import math
import threading
import time

import numpy as np

from ..actions import RobotState
from ..errors import ConfigError, ExecutionError, RobotFault
from ..safety.crosscheck import CheckedPlan, shared_arm
from ..safety.envelope import Envelope, EnvelopeConfig
from ..safety.motion import GripperAction, Motion, pose_from_rotation, trajectory
from .base import ExecutionResult, Robot, phase_of, pose_of

UR_JOINTS = ("shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint", "wrist_1_joint", "wrist_2_joint",
             "wrist_3_joint")
COMMAND_TOPIC = "/scaled_pos_joint_traj_controller/command"


def trapezoid_times(s: np.ndarray, length: float, v: float, a: float) -> np.ndarray:
    """Seconds at which a trapezoidal (or, when short, triangular) profile of top speed ``v`` (m/s)
    and acceleration ``a`` (m/s²) over ``length`` metres reaches each fraction ``s`` of it."""
    if length <= 1e-9:
        return np.zeros_like(s)
    d = np.asarray(s, dtype=float) * length
    d_acc = v * v / (2 * a)
    if 2 * d_acc >= length:  # never reaches v: accelerate to the middle, then brake
        v_top = math.sqrt(a * length)
        t_half = v_top / a
        return np.where(d <= length / 2, np.sqrt(2 * d / a), 2 * t_half - np.sqrt(np.maximum(0.0, 2 * (length - d) / a)))
    t_acc = v / a
    t_cruise = (length - 2 * d_acc) / v
    return np.where(d <= d_acc, np.sqrt(2 * d / a),
                    np.where(d <= length - d_acc, t_acc + (d - d_acc) / v,
                             2 * t_acc + t_cruise - np.sqrt(np.maximum(0.0, 2 * (length - d) / a))))


class RosRobot(Robot):
    """A UR arm over ROS 1 (see the module docstring)."""

    name = "ros"

    def __init__(self, command_topic: str = COMMAND_TOPIC, joint_states_topic: str = "/joint_states",
                 gripper_topic: str = "/gripper/command", joint_names=UR_JOINTS, max_speed: float = 0.25,
                 wrist_speed_deg: float = 60.0, gripper_max_opening: float = 0.085, gripper_time_s: float = 0.5,
                 state_timeout_s: float = 0.5, master_check_s: float = 0.1, connect_timeout_s: float = 5.0,
                 arrive_tolerance_rad: float = 0.002, step_m: float = 0.005, step_deg: float = 2.0,
                 home_tcp=(0.22, 0.0, 0.48), envelope: Envelope | None = None):
        if envelope is None:
            envelope = Envelope(EnvelopeConfig(gripper_max_width=gripper_max_opening))
        super().__init__(envelope)
        names = tuple(joint_names)
        if len(names) != 6 or len(set(names)) != 6 or not all(isinstance(n, str) and n for n in names):
            raise ConfigError(f"RosRobot.joint_names: expected the six arm joints' names, got {list(joint_names)!r}")
        for key, v in (("max_speed", max_speed), ("wrist_speed_deg", wrist_speed_deg), ("state_timeout_s", state_timeout_s),
                       ("master_check_s", master_check_s), ("connect_timeout_s", connect_timeout_s),
                       ("arrive_tolerance_rad", arrive_tolerance_rad), ("step_m", step_m), ("step_deg", step_deg),
                       ("gripper_max_opening", gripper_max_opening)):
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not 0 < v < 1e4:
                raise ConfigError(f"RosRobot.{key}: expected a positive number, got {v!r}")
        self.topics = {"command": command_topic, "joint_states": joint_states_topic, "gripper": gripper_topic}
        self.joint_names = names
        self.max_speed, self.wrist_speed_deg = float(max_speed), float(wrist_speed_deg)
        self.gripper_max_opening, self.gripper_time_s = float(gripper_max_opening), float(gripper_time_s)
        self.state_timeout_s, self.master_check_s = float(state_timeout_s), float(master_check_s)
        self.connect_timeout_s, self.arrive_tolerance_rad = float(connect_timeout_s), float(arrive_tolerance_rad)
        self.step_m, self.step_deg = float(step_m), float(step_deg)
        self.home_tcp = tuple(float(v) for v in home_tcp)
        self.arm = shared_arm(self.gripper_max_opening)
        self.held: int | None = None
        self.fault: str | None = None  # set by a RobotFault; nothing is sent until a new connect()
        self._lock = threading.Lock()
        self._q: np.ndarray | None = None
        self._q_wall = 0.0
        self._moving = False
        self.trajectories_sent = 0
        #: perf_counter() of the first trajectory message of the last plan (a bench probe).
        self.first_message_wall: float | None = None

    @classmethod
    def from_cell(cls, cell_file, context=None) -> RosRobot:
        """``[robot.options]`` (topics, joint names, timeouts), the cell's home and gripper, in the
        loop's envelope."""
        from ..registry import build_from_options

        env = getattr(context, "envelope", None)
        opening = env.config.gripper_max_width if env is not None else 0.085
        return build_from_options(cls, cell_file, "robot", errors=(TypeError, ValueError), envelope=env,
                                  home_tcp=cell_file.home_tcp, gripper_max_opening=opening)

    # -- lifecycle --------------------------------------------------------------------------------
    def connect(self) -> None:
        from ..ros.runtime import init_node

        rospy = init_node("nvp_hri")
        from sensor_msgs.msg import JointState
        from std_msgs.msg import Float64
        from trajectory_msgs.msg import JointTrajectory

        self._rospy = rospy
        self.fault = None
        self._sub = rospy.Subscriber(self.topics["joint_states"], JointState, self._on_joints, queue_size=5)
        self._cmd = rospy.Publisher(self.topics["command"], JointTrajectory, queue_size=10)
        self._grip = rospy.Publisher(self.topics["gripper"], Float64, queue_size=2)
        deadline = time.monotonic() + self.connect_timeout_s
        while self._q is None or self._cmd.get_num_connections() == 0:
            if time.monotonic() > deadline:
                self._unregister()
                what = (f"no joint states on {self.topics['joint_states']}" if self._q is None
                        else f"nothing subscribes to {self.topics['command']} (is the trajectory controller running?)")
                raise RobotFault(f"robot 'ros': {what} within {self.connect_timeout_s:.0f} s")
            time.sleep(0.02)
        super().connect()

    def _unregister(self) -> None:
        for name in ("_sub", "_cmd", "_grip"):
            h = getattr(self, name, None)
            if h is not None:
                h.unregister()
                setattr(self, name, None)

    def disconnect(self) -> None:
        self._unregister()
        super().disconnect()

    def _on_joints(self, msg) -> None:
        pos = dict(zip(msg.name, msg.position))
        if not all(n in pos for n in self.joint_names):
            return  # another robot's (or a gripper's) joint states on the same topic
        q = np.array([pos[n] for n in self.joint_names], dtype=float)
        if not np.all(np.isfinite(q)):
            return
        with self._lock:
            self._q, self._q_wall = q, time.perf_counter()

    # -- state ------------------------------------------------------------------------------------
    def joints(self, wait_s: float = 0.0) -> np.ndarray:
        """The six joint angles (rad) now; RobotFault when the newest joint state is older than
        ``state_timeout_s`` and none fresher comes within ``wait_s`` (0 while the arm moves: then
        a late joint state is a fault at once)."""
        self._require()
        deadline = time.perf_counter() + wait_s
        while True:
            with self._lock:
                q, at = self._q, self._q_wall
            age = time.perf_counter() - at
            if (q is not None and age <= self.state_timeout_s) or time.perf_counter() >= deadline:
                break
            time.sleep(0.01)
        if q is None or age > self.state_timeout_s:
            raise RobotFault(f"robot 'ros': the newest joint state on {self.topics['joint_states']} is "
                             f"{age * 1000:.0f} ms old (limit {self.state_timeout_s * 1000:.0f} ms)")
        return q.copy()

    def state(self) -> RobotState:
        # At rest a joint state may come late on a busy machine: wait for a fresh one (twice the
        # limit) before calling the stream lost. While the arm moves, _move allows no such wait.
        q = self.joints(wait_s=0.0 if self._moving else 2 * self.state_timeout_s)
        T = self.arm.fk(q)
        pose = pose_from_rotation(T[:3, 3], T[:3, :3])
        return RobotState(pose.position, pose.yaw_deg, self.held, pose.tilt_deg, tuple(float(v) for v in q), pose.quat)

    def check_reachable(self, plan, scene=None) -> list[tuple[int, str]]:
        from .sim import arm_reachable

        st = self.state()
        return arm_reachable(self.arm, plan, pose_of(st), self.home_tcp, self.held, st.joints)

    def self_filter_boxes(self, pad: float = 0.02) -> list:
        """Boxes (base frame, m) around the arm's and gripper's links at the newest joints, however
        old: the scene is taken with the arm at rest, and an arm left in view would become an
        obstacle (a tall one, which no plan clears). None received yet: no boxes."""
        with self._lock:
            q = None if self._q is None else self._q.copy()
        return [] if q is None else self.arm.link_boxes(q, pad)

    # -- stop -------------------------------------------------------------------------------------
    def stop(self) -> None:
        super().stop()
        if self._connected and self._moving:
            self._send_stop()

    def _send_stop(self) -> None:
        from trajectory_msgs.msg import JointTrajectory

        msg = JointTrajectory()
        msg.joint_names = list(self.joint_names)
        try:
            self._cmd.publish(msg)  # no points: the controller stops and holds where it is
        except Exception:  # the publisher is gone with the master; the controller's own timeout remains
            pass

    # -- execution --------------------------------------------------------------------------------
    def _execute(self, checked: CheckedPlan) -> ExecutionResult:
        result = ExecutionResult(ok=True, steps_done=0)
        if self.fault is not None:
            result.ok, result.failure = False, f"not starting after a fault ({self.fault}); reconnect first"
            return result
        if self._stop_event.is_set():
            result.ok, result.stopped, result.failure = False, True, "stopped: say or press resume first"
            return result
        plan = checked.plan
        self.first_message_wall = None
        try:
            state = self.state()
            items = trajectory(plan, pose_of(state), self.home_tcp, self.held)
            last_of_step = {item.step: k for k, item in enumerate(items)}
            q = np.asarray(state.joints)
            for k, item in enumerate(items):
                i = item.step
                if self._stop_event.is_set():
                    self._halted(i, result, moving=False)
                if isinstance(item, Motion):
                    q = self._move(i, item, q, result, phase_of(plan, i))
                else:
                    self._gripper(i, item, plan, result)
                if last_of_step[i] == k:
                    result.steps_done = i + 1
            result.steps_done = max(result.steps_done, len(plan.steps))
        except RobotFault as exc:
            self.fault = str(exc)
            result.ok, result.failure = False, str(exc)
        except ExecutionError as exc:
            result.ok, result.failure = False, str(exc)
        except BaseException:
            self._send_stop()
            raise
        finally:
            self._moving = False
        result.first_command_wall = self.first_message_wall
        return result

    def _points(self, motion: Motion, q0: np.ndarray) -> tuple[list[np.ndarray], np.ndarray]:
        """(joints, seconds from start) of the dense trajectory of one motion, from joints ``q0``."""
        s, positions, rotations = motion.samples(self.step_m, self.step_deg)
        path, why = self.arm.path_ik(positions, rotations, q0)
        if why is not None:
            raise ExecutionError(f"step {motion.step}: {why}")
        v = self.envelope.cap_speed(motion.speed, self.max_speed)
        a = self.envelope.config.max_tcp_acceleration
        # A turn is timed as if it were a line of the wrist's pace at the same speed.
        length = max(motion.distance, motion.turn_deg / self.wrist_speed_deg * v)
        return path, trapezoid_times(s, length, v, a)

    def _move(self, i: int, motion: Motion, q0: np.ndarray, result: ExecutionResult, phase: str) -> np.ndarray:
        from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

        rospy = self._rospy
        path, times = self._points(motion, q0)
        if len(path) < 2 or times[-1] <= 0:
            return q0
        if self._cmd.get_num_connections() == 0:
            raise RobotFault(f"step {i} ({phase}): nothing subscribes to {self.topics['command']} any more")
        msg = JointTrajectory()
        msg.header.stamp = rospy.Time(0)  # start now
        msg.joint_names = list(self.joint_names)
        for qk, tk in zip(path[1:], times[1:]):
            pt = JointTrajectoryPoint()
            pt.positions = [float(v) for v in qk]
            pt.time_from_start = rospy.Duration.from_sec(float(tk))
            msg.points.append(pt)
        self._moving = True
        if self._stop_event.is_set():
            self._halted(i, result, moving=False)
        self._cmd.publish(msg)
        self.trajectories_sent += 1
        if self.first_message_wall is None:
            self.first_message_wall = time.perf_counter()
        goal = path[-1]
        t0 = time.perf_counter()
        deadline = t0 + 2.0 * float(times[-1]) + 2.0
        next_master = t0 + self.master_check_s
        from ..ros.runtime import master_alive

        while True:
            if self._stop_event.is_set():
                self._halted(i, result, moving=True)
            now = time.perf_counter()
            try:
                q = self.joints()
            except RobotFault as exc:
                self._send_stop()
                raise RobotFault(f"step {i} ({phase}): {exc}; the arm was sent a stop and nothing more is sent") from None
            if now >= next_master:
                if not master_alive(timeout_s=0.2):
                    self._send_stop()
                    raise RobotFault(f"step {i} ({phase}): the ROS master is gone; the arm was sent a stop and "
                                     "nothing more is sent")
                next_master = time.perf_counter() + self.master_check_s
            if now - t0 >= times[-1] and np.max(np.abs(q - goal)) <= self.arrive_tolerance_rad:
                self._wait_standstill()  # at rest, as a movel ends, before the gripper acts or the next motion
                break
            if now > deadline:
                self._send_stop()
                raise RobotFault(f"step {i} ({phase}): the arm did not arrive within {deadline - t0:.1f} s "
                                 f"({np.max(np.abs(q - goal)):.3f} rad from the last point)")
            time.sleep(0.005)
        self._moving = False
        result.duration_s += float(times[-1])
        return goal

    def _halted(self, i: int, result: ExecutionResult, moving: bool) -> None:
        if moving:
            self._send_stop()
            self._wait_standstill()
        result.stopped = True
        result.stop_requested_wall = self.stop_requested_wall
        result.standstill_wall = time.perf_counter()
        raise ExecutionError(f"step {i}: stopped on request")

    def _wait_standstill(self, still_rad: float = 2e-4, timeout_s: float = 1.0) -> None:
        """Until two joint states 20 ms apart agree within ``still_rad`` (or ``timeout_s``)."""
        end = time.perf_counter() + timeout_s
        prev = None
        while time.perf_counter() < end:
            with self._lock:
                q = None if self._q is None else self._q.copy()
            if prev is not None and q is not None and np.max(np.abs(q - prev)) <= still_rad:
                return
            prev = q
            time.sleep(0.02)

    def _gripper(self, i: int, item: GripperAction, plan, result: ExecutionResult) -> None:
        from std_msgs.msg import Float64

        step = plan.steps[i]
        if item.kind in ("grasp", "release"):
            # A grasp closes the fingers until they meet the object (force-limited, as a Robotiq does);
            # the plan's width is the opening the approach was checked with, which is the open gripper.
            width = 0.0 if item.kind == "grasp" else self.gripper_max_opening
            self._grip.publish(Float64(width))
        end = time.perf_counter() + self.gripper_time_s
        while time.perf_counter() < end:
            if self._stop_event.is_set():
                self._halted(i, result, moving=False)
            time.sleep(0.005)
        if item.kind == "grasp":
            self.held = step.target
        elif item.kind == "release":
            self.held = None
        result.events.append({"type": item.kind, "step": i, "ok": True})
