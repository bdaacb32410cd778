"""The simulated UR5 in the PyBullet cell, executed kinematically.

The arm follows the motion model every backend shares (:mod:`nvp_hri.safety.motion`): each
controller motion is the TCP's straight line with the tool turning along the shortest rotation, as a
UR controller's ``movel`` does, cut into ≤ 5 mm / ≤ 2° sub-steps; each sub-step is solved by the
UR5's closed-form IK nearest the current joints (as the controller's own linear-move IK), checked
for joint limits and joint jumps, and applied. A held object rides rigidly with the TCP. After every sub-step the
simulator's own contact query runs: any contact of the arm, the gripper or the held object with
something other than the held object is a *protective stop* — execution aborts, as a real UR would.
Released objects fall and settle under physics. Durations are robot time at the commanded speed.

``realtime`` > 0 paces the sub-steps on the wall clock (1.0: real time, 4.0: four times faster),
which is how the arm is stopped *mid-motion*: ``stop()`` from another thread (or run the plan with
``Robot.start``) is seen at the next sub-step, after which the TCP brakes along the same checked
line at ``stop_deceleration`` (m/s², like ``stopL``) and stands still. Gripper actions take
``gripper_time_s`` and are also interrupted by a stop. A sub-step that finishes more than
``stall_timeout_s`` late (wall clock) is a stalled control loop: the arm stops with a RobotFault.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np
from scipy.spatial.transform import Rotation

from ..actions import Grasp, RobotState
from ..errors import ExecutionError, RobotFault
from ..registry import refuse_options
from ..safety.crosscheck import CheckedPlan, shared_arm
from ..safety.envelope import Envelope, EnvelopeConfig
from ..safety.motion import Motion, ToolPose, tool_rotation, trajectory
from ..sim.cell import REST_JOINTS, _quiet_c_stdout
from .base import ExecutionResult, Robot, phase_of


class SimRobot(Robot):
    """UR5 + parallel gripper in a :class:`~nvp_hri.sim.cell.SimCell` (which must outlive it)."""

    name = "sim"

    def __init__(self, cell, max_speed: float = 0.25, step_m: float = 0.005, step_deg: float = 2.0,
                 ik_tolerance: float = 0.002, max_joint_jump: float = 0.35, envelope: Envelope | None = None,
                 realtime: float = 0.0, stop_deceleration: float = 10.0, wrist_speed_deg: float = 60.0,
                 gripper_time_s: float = 0.5, stall_timeout_s: float = 1.0):
        if envelope is None:
            envelope = Envelope(EnvelopeConfig(gripper_max_width=cell.config.gripper_max_opening))
        super().__init__(envelope)
        if not realtime >= 0 or not stop_deceleration > 0:
            raise ExecutionError("SimRobot: realtime must be >= 0 and stop_deceleration > 0")
        self.home_tcp = tuple(cell.config.home_tcp)
        self.realtime = float(realtime)
        self.stop_deceleration = float(stop_deceleration)
        self.wrist_speed_deg = float(wrist_speed_deg)
        self.wrist_deceleration_deg = 600.0  # deg/s², about 10 rad/s² on the wrist
        self.gripper_time_s = float(gripper_time_s)
        self.stall_timeout_s = float(stall_timeout_s)
        self.phase: str | None = None  # what the arm is doing now (approach, grasp, ...); None when idle
        self.control_steps = 0  # sub-steps applied so far (IK + contact check each)
        self.cell = cell
        self.p = cell.p
        self.max_speed = max_speed
        self.step_m = step_m
        self.step_deg = step_deg
        self.ik_tolerance = ik_tolerance
        self.max_joint_jump = max_joint_jump
        self.yaw = 0.0
        self.tilt = 0.0
        self.held_body: int | None = None
        self.held_index: int | None = None
        self._T_tcp_obj: np.ndarray | None = None
        self._mouth_local: np.ndarray | None = None
        self.home_joints: np.ndarray | None = None
        self.arm = shared_arm(cell.config.gripper_max_opening)  # the UR5's kinematics, shared with the check
        self._rotation: np.ndarray | None = None  # exact tool orientation after a stop mid-turn
        #: Called with the step index after every control sub-step, before its contact check (a
        #: simulator probe: e.g. a bench measuring clearances as a plan runs).
        self.substep_probe: Callable[[int], None] | None = None

    @classmethod
    def from_cell(cls, cell_file, context=None) -> SimRobot:
        """The arm of the loop's simulated world, in the loop's envelope."""
        from ..config import StageContext

        context = context or StageContext()
        arm = context.require_world("robot 'sim'").arm
        refuse_options(cell_file, "robot", "the 'sim' robot (the simulated world's arm)")
        if context.envelope is not None:
            arm.envelope = context.envelope
        return arm

    # -- lifecycle ------------------------------------------------------------------------------
    def connect(self) -> None:
        super().connect()
        if self.home_joints is None:
            self._set_joints(np.array(REST_JOINTS))
            q = self._ik(np.asarray(self.cell.config.home_tcp), 0.0, 0.0, seed=np.array(REST_JOINTS))
            if q is None:
                raise ExecutionError(f"home TCP {self.cell.config.home_tcp} is not reachable")
            self.home_joints = q
        self._set_joints(self.home_joints)
        self._set_fingers(self.cell.config.gripper_max_opening)

    def state(self) -> RobotState:
        pos, R = self.tcp_pose()
        quat = tuple(float(v) for v in Rotation.from_matrix(R).as_quat())
        return RobotState(tuple(float(v) for v in pos), self.yaw, self.held_index, self.tilt,
                          tuple(float(v) for v in self._joints()), quat)

    def pose(self) -> ToolPose:
        """The TCP pose now, with its exact orientation."""
        st = self.state()
        return ToolPose(st.tcp, st.yaw_deg, st.tilt_deg, st.quat)

    def self_filter_boxes(self, pad: float = 0.02) -> list[tuple[np.ndarray, np.ndarray]]:
        """Axis-aligned boxes (base frame, metres) around every link of the arm and gripper at the
        current joints, padded by ``pad``: the robot's own model, so perception can drop its points."""
        p = self.p
        boxes = []
        for link in range(-1, p.getNumJoints(self.cell.robot)):
            lo, hi = p.getAABB(self.cell.robot, link)
            lo, hi = np.asarray(lo), np.asarray(hi)
            if np.all(hi - lo > 1e-6):
                boxes.append((lo - pad, hi + pad))
        return boxes

    # -- kinematics -----------------------------------------------------------------------------
    def _set_joints(self, q: np.ndarray) -> None:
        for j, v in zip(self.cell.arm_joints, q):
            self.p.resetJointState(self.cell.robot, j, float(v))

    def _joints(self) -> np.ndarray:
        return np.array([self.p.getJointState(self.cell.robot, j)[0]
                         for j in self.cell.arm_joints])

    def _set_fingers(self, opening: float) -> None:
        for j in self.cell.finger_joints:
            self.p.resetJointState(self.cell.robot, j, opening / 2.0)

    def tcp_pose(self) -> tuple[np.ndarray, np.ndarray]:
        st = self.p.getLinkState(self.cell.robot, self.cell.tcp_link, computeForwardKinematics=True)
        return np.asarray(st[4]), Rotation.from_quat(st[5]).as_matrix()

    def tcp_position(self) -> np.ndarray:
        return self.tcp_pose()[0]

    def _ik(self, pos: np.ndarray, yaw: float, tilt: float, seed=None, rotation=None) -> np.ndarray | None:
        """Joint angles putting the TCP at ``pos`` with the given orientation (``rotation``, else
        yaw/tilt), the closed-form solution nearest ``seed`` (default: the current joints), or None."""
        R = tool_rotation(yaw, tilt) if rotation is None else rotation
        q = self.arm.ik(np.asarray(pos, float), R, self._joints() if seed is None else seed)
        if q is not None:
            self._set_joints(q)
        return q

    def check_reachable(self, plan, scene=None) -> list[tuple[int, str]]:
        """The arm's own kinematics along the motions it would make from where it is now: the
        closed-form IK at every sample, inside the joint limits, without a wrist flip. (The links
        against the scene are the cross-check's, on the same model.)"""
        return arm_reachable(self.arm, plan, self.pose(), self.home_tcp, self.held_index, self._joints())

    def reset(self) -> None:
        """Simulator only: let go of what it holds (no release motion), forget the tool-orientation
        bookkeeping, clear a stop and go home with the fingers open — the arm as after
        :meth:`connect`, for the next of many plans in one cell."""
        self.held_body = self.held_index = None
        self._T_tcp_obj = self._mouth_local = self._rotation = None
        self.yaw = self.tilt = 0.0
        self.resume()
        self.connect()

    def run_unadmitted(self, checked: CheckedPlan) -> ExecutionResult:
        """SIMULATOR ONLY: run ``checked`` without :meth:`execute`'s admission (seal, start state,
        envelope), to see what a plan the cross-check refused would really have touched — the
        ground truth its false alarms are counted against. No real robot has this; in the system a
        refused plan never reaches a robot."""
        return self._execute(checked)

    # -- execution --------------------------------------------------------------------------------
    def _execute(self, checked: CheckedPlan) -> ExecutionResult:
        if self._stop_event.is_set():
            return ExecutionResult(ok=False, steps_done=0, failure="stopped: say or press resume first", stopped=True)
        result = ExecutionResult(ok=True, steps_done=0, first_command_wall=time.perf_counter())
        plan = checked.plan
        items = trajectory(plan, self.pose(), self.home_tcp, self.held_index)
        last_of_step = {item.step: k for k, item in enumerate(items)}
        try:
            for k, item in enumerate(items):
                i = item.step
                if self._stop_event.is_set():
                    self._halt(i, result)
                self.phase = phase_of(plan, i)
                if isinstance(item, Motion):
                    self._move(i, item, result)
                elif item.kind == "grasp":
                    self._grasp(i, plan.steps[i], result)
                elif item.kind == "release":
                    self._release(i, result)
                elif item.kind == "pour_hold":
                    self._pour_hold(i, result)
                if last_of_step[i] == k:
                    result.steps_done = i + 1
            # Steps with no motion at all (a move to where the arm already is) count as done too.
            result.steps_done = max(result.steps_done, len(plan.steps)) if result.ok else result.steps_done
        except ExecutionError as exc:
            result.ok = False
            result.failure = str(exc)
        finally:
            self.phase = None
        return result

    def _halt(self, i: int, result: ExecutionResult) -> None:
        """The arm is at rest now: record it and end the plan here."""
        result.stopped = True
        result.stop_requested_wall = self.stop_requested_wall
        result.standstill_wall = time.perf_counter()
        raise ExecutionError(f"step {i}: stopped on request")

    def _pace(self, due: float, i: int) -> float:
        """Wait until wall time ``due`` (realtime mode) and return the next sub-step's reference.
        A sub-step that took longer than ``stall_timeout_s`` since the previous one is a stalled
        control loop; one merely late is not made up for by rushing the next ones."""
        now = time.perf_counter()
        if now - self._last_step_wall > self.stall_timeout_s:
            raise RobotFault(f"step {i}: control loop stalled ({(now - self._last_step_wall) * 1000:.0f} ms "
                             "between control steps); the arm was stopped and nothing is retried")
        if now < due:
            time.sleep(due - now)
        self._last_step_wall = time.perf_counter()
        return max(due, self._last_step_wall)

    def _move(self, i: int, motion: Motion, result: ExecutionResult) -> None:
        """One controller motion: the TCP along its line, the tool along the shortest rotation."""
        s_all, positions, rotations = motion.samples(self.step_m, self.step_deg)
        dist, turn = motion.distance, motion.turn_deg
        v = self.envelope.cap_speed(motion.speed, self.max_speed)
        rot_time = turn / self.wrist_speed_deg
        n = len(s_all) - 1
        step_time = max(dist / v, rot_time) / n  # robot seconds per sub-step at cruise
        q_prev = self._joints()
        due = self._last_step_wall = time.perf_counter()
        braking: int | None = None  # sub-steps left to brake once a stop is seen
        for k in range(1, n + 1):
            scale = self.realtime  # read every sub-step: the pace may change mid-motion
            if self._stop_event.is_set():
                if braking is None:
                    # Braking from cruise at a constant deceleration along the same path: v/a seconds
                    # over v²/2a metres (for a turn, the wrist's speed over the same time).
                    t_brake = (v / self.stop_deceleration if dist / v >= rot_time
                               else self.wrist_speed_deg / self.wrist_deceleration_deg)
                    braking = int(np.ceil(0.5 * t_brake / step_time)) if step_time > 0 else 0
                    brake_dt = t_brake / max(braking, 1)
                    seen_at = self.tcp_position()
                    result.events.append({"type": "stop", "step": i, "phase": self.phase,
                                          "speed": round(v if dist / v >= rot_time else 0.0, 4),
                                          "braking_m": 0.0})
                if braking <= 0:
                    result.events[-1]["braking_m"] = round(float(np.linalg.norm(self.tcp_position() - seen_at)), 5)
                    self._halt(i, result)
                braking -= 1
                due += brake_dt / scale if scale > 0 else 0.0
            else:
                due += step_time / scale if scale > 0 else 0.0
            pos, R = positions[k], rotations[k]
            q = self._ik(pos, 0.0, 0.0, seed=q_prev, rotation=R)
            if q is None:
                self._set_joints(q_prev)
                raise ExecutionError(f"step {i}: no IK solution at {np.round(pos, 3).tolist()}")
            if np.max(np.abs(q - q_prev)) > self.max_joint_jump:
                self._set_joints(q_prev)
                raise ExecutionError(f"step {i}: joint jump of {np.max(np.abs(q - q_prev)):.2f} rad at "
                                     f"{np.round(pos, 3).tolist()} (singularity or IK branch change)")
            q_prev = q
            f = float(s_all[k])
            self.yaw = motion.start.yaw_deg + f * (motion.end.yaw_deg - motion.start.yaw_deg)
            self.tilt = motion.start.tilt_deg + f * (motion.end.tilt_deg - motion.start.tilt_deg)
            self._rotation = None if k == n else R
            self._carry()
            if self.substep_probe is not None:
                self.substep_probe(i)
            self._check_contacts(i, result)
            self.control_steps += 1
            if scale > 0:
                due = self._pace(due, i)
        if braking is not None:  # the segment ended while braking: at rest at its end
            result.events[-1]["braking_m"] = round(float(np.linalg.norm(self.tcp_position() - seen_at)), 5)
            self._halt(i, result)
        result.duration_s += max(dist / v, rot_time)

    def _gripper_wait(self, i: int, result: ExecutionResult) -> None:
        """The fingers' travel time in realtime mode, interrupted by a stop (they halt where they are)."""
        if self.realtime <= 0:
            if self._stop_event.is_set():
                self._halt(i, result)
            return
        end = time.perf_counter() + self.gripper_time_s / self.realtime
        while time.perf_counter() < end:
            if self._stop_event.is_set():
                self._halt(i, result)
            time.sleep(min(0.005, max(0.0, end - time.perf_counter())))

    def _carry(self) -> None:
        if self.held_body is None:
            return
        pos, R = self.tcp_pose()
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = R, pos
        T_obj = T @ self._T_tcp_obj
        quat = Rotation.from_matrix(T_obj[:3, :3]).as_quat()
        self.p.resetBasePositionAndOrientation(self.held_body, T_obj[:3, 3].tolist(), quat.tolist())
        self.p.resetBaseVelocity(self.held_body, [0, 0, 0], [0, 0, 0])

    def _check_contacts(self, i: int, result: ExecutionResult) -> None:
        p = self.p
        p.performCollisionDetection()
        movers = [self.cell.robot] + ([self.held_body] if self.held_body is not None else [])
        for body in movers:
            for cp in p.getContactPoints(bodyA=body):
                other = cp[2]
                if other in movers or cp[8] > -0.001:  # touching within a millimetre is not contact
                    continue
                if body == self.cell.robot and cp[3] == self.cell.link_index["base_link"]:
                    continue  # the base is bolted to the table
                name = "table" if other == self.cell.table else getattr(self.cell.object_by_body(other), "name", str(other))
                links = {v: k for k, v in self.cell.link_index.items()}
                who = "held object" if body == self.held_body else links.get(cp[3], "arm")
                event = {"type": "contact", "step": i, "who": who, "with": name, "body": int(other),
                         "point": [round(v, 4) for v in cp[6]]}
                result.events.append(event)
                raise ExecutionError(f"step {i}: protective stop — the {who} touched the {name}")

    def _grasp(self, i: int, step: Grasp, result: ExecutionResult) -> None:
        cfg = self.cell.config
        if step.width > cfg.gripper_max_opening + 1e-9:
            raise ExecutionError(f"step {i}: opening {step.width:.3f} m beyond the gripper's {cfg.gripper_max_opening} m")
        tcp, R = self.tcp_pose()
        closing = R[:, 1]  # fingers move along tool y
        axis = int(np.argmax(np.abs(closing[:2])))
        between = []
        for o in self.cell.objects:
            lo, hi = self.cell.aabb(o.body)
            if np.all(tcp >= lo - 0.01) and np.all(tcp <= hi + 0.01):
                between.append((o, self._width_along(o.body, closing, hi[axis] - lo[axis])))
        if not between:
            result.events.append({"type": "grasp", "step": i, "ok": False, "reason": "nothing between the fingers"})
            raise ExecutionError(f"step {i}: grasp closed on nothing at {np.round(tcp, 3).tolist()}")
        o, width = min(between, key=lambda ow: np.linalg.norm((sum(self.cell.aabb(ow[0].body)) / 2) - tcp))
        if width > step.width + 1e-9:
            result.events.append({"type": "grasp", "step": i, "ok": False, "body": o.body, "object": o.name,
                                  "reason": f"opening {step.width:.3f} m < object width {width:.3f} m"})
            raise ExecutionError(f"step {i}: the {o.name} ({width * 100:.1f} cm) does not fit an opening of "
                                 f"{step.width * 100:.1f} cm")
        self._gripper_wait(i, result)
        self._set_fingers(width)
        pos, orn = self.p.getBasePositionAndOrientation(o.body)
        T_obj = np.eye(4)
        T_obj[:3, :3], T_obj[:3, 3] = Rotation.from_quat(orn).as_matrix(), pos
        T_tcp = np.eye(4)
        T_tcp[:3, :3], T_tcp[:3, 3] = R, tcp
        self._T_tcp_obj = np.linalg.inv(T_tcp) @ T_obj
        lo, hi = self.cell.aabb(o.body)
        mouth_world = np.array([(lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, hi[2], 1.0])
        self._mouth_local = (np.linalg.inv(T_obj) @ mouth_world)[:3]
        self.held_body, self.held_index = o.body, step.target
        result.events.append({"type": "grasp", "step": i, "ok": True, "body": o.body, "object": o.name,
                              "width": round(float(width), 4), "opening": step.width})
        result.duration_s += 0.5

    def _width_along(self, body: int, axis: np.ndarray, fallback: float) -> float:
        """The body's true extent (m) along ``axis`` from its collision mesh; the AABB (which PyBullet
        pads by a collision margin) only where the shape is not a mesh."""
        p = self.p
        try:
            with _quiet_c_stdout():  # PyBullet prints to C stdout for shapes without a mesh
                n, verts = p.getMeshData(body, -1)
        except Exception:  # primitives have no mesh data
            return fallback
        if n <= 0:
            return fallback
        pos, orn = p.getBasePositionAndOrientation(body)
        world = np.asarray(verts) @ Rotation.from_quat(orn).as_matrix().T + pos
        proj = world @ axis
        return float(proj.max() - proj.min())

    def _release(self, i: int, result: ExecutionResult) -> None:
        self._gripper_wait(i, result)
        body = self.held_body
        self.held_body, self.held_index, self._T_tcp_obj = None, None, None
        self._set_fingers(self.cell.config.gripper_max_opening)
        # The released object settles under physics while the arm waits; a stop meanwhile finds the
        # arm already at rest (the world still finishes settling before the plan ends).
        standstill, opened = None, time.perf_counter()
        for _ in range(8):
            self.cell.settle(0.1)
            if standstill is None and self._stop_event.is_set():
                standstill = max(opened, self.stop_requested_wall or opened)  # it was still already
        event = {"type": "release", "step": i, "body": body}
        if body is not None:
            lo, hi = self.cell.aabb(body)
            event["rest_aabb"] = [np.round(lo, 4).tolist(), np.round(hi, 4).tolist()]
        result.events.append(event)
        result.duration_s += 0.8
        if standstill is not None:
            result.stopped, result.stop_requested_wall, result.standstill_wall = True, self.stop_requested_wall, standstill
            raise ExecutionError(f"step {i}: stopped on request")

    def _pour_hold(self, i: int, result: ExecutionResult) -> None:
        """At the pour's angle: record where the mouth is and what lies under it, then hold."""
        if self.held_body is None:
            raise ExecutionError(f"step {i}: pour with nothing held")
        posb, orn = self.p.getBasePositionAndOrientation(self.held_body)
        Rb = Rotation.from_quat(orn).as_matrix()
        tilt = float(np.degrees(np.arccos(np.clip(Rb[2, 2], -1.0, 1.0))))
        mouth = Rb @ self._mouth_local + np.asarray(posb)
        under = None
        for o in self.cell.objects:
            if o.body == self.held_body:
                continue
            lo, hi = self.cell.aabb(o.body)
            if lo[0] <= mouth[0] <= hi[0] and lo[1] <= mouth[1] <= hi[1] and mouth[2] >= hi[2]:
                under = o.body
        result.events.append({"type": "pour", "step": i, "body": self.held_body, "tilt_deg": round(tilt, 2),
                              "commanded_deg": abs(self.tilt), "mouth": np.round(mouth, 4).tolist(), "over_body": under})
        result.duration_s += 0.5  # hold the pour


def arm_reachable(arm, plan, start: ToolPose, home_tcp, held, joints) -> list[tuple[int, str]]:
    """(step, reason) for the first motion of ``plan`` the UR5 cannot make from ``joints``: no IK
    inside the joint limits, or a wrist flip, along the motion model's samples."""
    q = np.asarray(joints, dtype=float)
    for item in trajectory(plan, start, home_tcp, held):
        if not isinstance(item, Motion):
            continue
        _, positions, rotations = item.samples(0.02, 4.0)
        path, why = arm.path_ik(positions, rotations, q)
        if why is not None:
            return [(item.step, f"{why} (yaw {item.end.yaw_deg:.0f}°, tilt {item.end.tilt_deg:.0f}°)")]
        q = path[-1]
    return []
