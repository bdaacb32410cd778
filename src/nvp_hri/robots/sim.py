"""The simulated UR5 in the PyBullet cell, executed kinematically.

Each motion is the straight TCP line the cross-check swept, cut into ≤ 5 mm / ≤ 2° sub-steps; each
sub-step is solved by damped-least-squares IK (PyBullet), checked for accuracy, joint limits and
joint jumps, and applied. A held object rides rigidly with the TCP. After every sub-step the
simulator's own contact query runs: any contact of the arm, the gripper or the held object with
something other than the held object is a *protective stop* — execution aborts, as a real UR would.
Released objects fall and settle under physics. Durations are robot time at the commanded speed.
"""

from __future__ import annotations

import time

import numpy as np
from scipy.spatial.transform import Rotation

from ..errors import ExecutionError
from ..planning.base import RobotState
from ..planning.language import Grasp, Home, Move, Pour, Release
from ..safety.crosscheck import CheckedPlan, tool_rotation
from ..sim.cell import REST_JOINTS, _quiet_c_stdout
from .base import ExecutionResult, Robot


class SimRobot(Robot):
    """UR5 + parallel gripper in a :class:`~nvp_hri.sim.cell.SimCell` (which must outlive it)."""

    name = "sim"

    def __init__(self, cell, max_speed: float = 0.25, step_m: float = 0.005, step_deg: float = 2.0,
                 ik_tolerance: float = 0.002, max_joint_jump: float = 0.35, realtime: float = 0.0):
        """``realtime``: pace motions to the wall clock (1 = real speed; 0 = as fast as IK runs)."""
        super().__init__()
        self.realtime = realtime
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
        self._stop = False
        self.home_joints: np.ndarray | None = None

    # -- lifecycle ------------------------------------------------------------------------------
    def connect(self) -> None:
        super().connect()
        if self.home_joints is None:
            self._set_joints(np.array(REST_JOINTS))
            q = self._ik(np.asarray(self.cell.config.home_tcp), 0.0, 0.0)
            if q is None:
                raise ExecutionError(f"home TCP {self.cell.config.home_tcp} is not reachable")
            self.home_joints = q
        self._set_joints(self.home_joints)
        self._set_fingers(self.cell.config.gripper_max_opening)

    def state(self) -> RobotState:
        return RobotState(tuple(float(v) for v in self.tcp_position()), self.yaw, self.held_index)

    def stop(self) -> None:
        """Halt now and refuse further motion until :meth:`resume` (a stop heard while planning counts)."""
        self._stop = True

    def resume(self) -> None:
        self._stop = False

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

    def _ik(self, pos: np.ndarray, yaw: float, tilt: float) -> np.ndarray | None:
        """Joint angles putting the TCP at ``pos`` with the given orientation, or None if unreachable."""
        R = tool_rotation(yaw, tilt)
        quat = Rotation.from_matrix(R).as_quat()
        cell = self.cell
        lower, upper = cell.joint_lower, cell.joint_upper
        # Plain DLS seeded from the current joints: PyBullet's null-space variant (limits + rest
        # poses) converges less accurately, and small steps from the current pose keep the branch.
        for _ in range(4):
            sol = self.p.calculateInverseKinematics(
                cell.robot, cell.tcp_link, pos.tolist(), quat.tolist(),
                maxNumIterations=200, residualThreshold=1e-6)
            q = np.asarray(sol[: len(cell.arm_joints)])
            self._set_joints(q)
            p_now, R_now = self.tcp_pose()
            pos_err = np.linalg.norm(p_now - pos)
            ang_err = np.degrees(Rotation.from_matrix(R_now.T @ R).magnitude())
            if pos_err < self.ik_tolerance and ang_err < 1.0:
                if np.any(q < lower) or np.any(q > upper):
                    return None
                return q
        return None

    #: Links whose boxes are checked against the scene (the gripper and what it carries are the
    #: cross-check's; the long upper arm and forearm have boxes too loose to be useful).
    WRIST_LINKS = ("wrist_1_link", "wrist_2_link", "wrist_3_link")

    def check_reachable(self, plan, scene=None, clearance: float = 0.01) -> list[tuple[int, str]]:
        """IK of every waypoint in order from the current joints, and of a pour's tilt every 10°,
        refusing joint-limit violations and wrist flips (> 1 rad between neighbouring samples).
        With a ``scene``, each tilted pose's wrist links (the arm's own model) must also stay
        ``clearance`` away from every Γ box (untilted, the cross-check's tool box covers them)."""
        saved = self._joints()
        yaw, tilt = self.yaw, self.tilt
        refused: list[tuple[int, str]] = []
        q_prev = saved
        pos = self.tcp_position()
        try:
            for i, step in enumerate(plan.steps):
                if isinstance(step, (Move, Home)):
                    goal = np.asarray(step.position if isinstance(step, Move) else self.cell.config.home_tcp, float)
                    y1, t1 = (step.yaw_deg, step.tilt_deg) if isinstance(step, Move) else (yaw, 0.0)
                    samples = [(pos + s * (goal - pos), yaw + s * (y1 - yaw), tilt + s * (t1 - tilt))
                               for s in np.linspace(0.0, 1.0, 5)[1:]]
                    pos, yaw, tilt = goal, y1, t1
                elif isinstance(step, Pour):
                    angles = np.linspace(tilt, step.angle_deg, max(2, int(abs(step.angle_deg - tilt) / 10) + 1))[1:]
                    samples = [(pos, yaw, a) for a in angles]
                else:
                    continue
                for p_s, y_s, t_s in samples:
                    q = self._ik(np.asarray(p_s), y_s, t_s)
                    if q is None:
                        refused.append((i, f"no IK solution at {np.round(p_s, 3).tolist()} (yaw {y_s:.0f}°, tilt {t_s:.0f}°)"))
                        break
                    if np.max(np.abs(q - q_prev)) > 1.0:
                        refused.append((i, f"wrist flip near {np.round(p_s, 3).tolist()} (tilt {t_s:.0f}°)"))
                        break
                    # Gripper down, the wrist stands above the TCP inside the cross-check's tool box;
                    # tilted (pouring), it swings out of it, so then its own links are checked.
                    tilted = abs(t_s) > 1.0
                    touched = self._wrist_touches(scene, clearance, plan.carried) if scene is not None and tilted else None
                    if touched:
                        refused.append((i, touched))
                        break
                    q_prev = q
                else:
                    continue
                break  # the rest of the plan starts from an unreachable pose: stop at the first refusal
        finally:
            self._set_joints(saved)
        return refused

    def _wrist_touches(self, scene, clearance: float, carried) -> str | None:
        for name in self.WRIST_LINKS:
            lo, hi = self.p.getAABB(self.cell.robot, self.cell.link_index[name])
            lo, hi = np.asarray(lo) - clearance, np.asarray(hi) + clearance
            for o in scene.objects:
                if o.index != carried and np.all(lo <= o.box_max) and np.all(hi >= o.box_min):
                    return f"the {name} would touch object {o.index}"
        return None

    # -- execution --------------------------------------------------------------------------------
    def _execute(self, checked: CheckedPlan) -> ExecutionResult:
        if self._stop:
            return ExecutionResult(ok=False, steps_done=0, failure="stopped: say or press resume first")
        result = ExecutionResult(ok=True, steps_done=0, first_command_wall=time.perf_counter())
        try:
            for i, step in enumerate(checked.plan.steps):
                if isinstance(step, Move):
                    self._move(i, np.asarray(step.position), step.yaw_deg, step.tilt_deg, step.speed, result)
                elif isinstance(step, Home):
                    self._move(i, np.asarray(self.cell.config.home_tcp), self.yaw, 0.0, None, result)
                elif isinstance(step, Grasp):
                    self._grasp(i, step, result)
                elif isinstance(step, Release):
                    self._release(i, result)
                elif isinstance(step, Pour):
                    self._pour(i, step, result)
                result.steps_done = i + 1
        except ExecutionError as exc:
            result.ok = False
            result.failure = str(exc)
        return result

    def _move(self, i: int, goal: np.ndarray, yaw: float, tilt: float, speed: float | None,
              result: ExecutionResult) -> None:
        start = self.tcp_position()
        yaw0, tilt0 = self.yaw, self.tilt
        dist = float(np.linalg.norm(goal - start))
        n = max(1, int(np.ceil(dist / self.step_m)),
                int(np.ceil(max(abs(yaw - yaw0), abs(tilt - tilt0)) / self.step_deg)))
        v = min(speed or self.max_speed, self.max_speed)
        q_prev = self._joints()
        sub_s = max(dist / v, max(abs(yaw - yaw0), abs(tilt - tilt0)) / 60.0) / n
        for s in np.linspace(0.0, 1.0, n + 1)[1:]:
            if self.realtime > 0:
                time.sleep(sub_s / self.realtime)
            if self._stop:
                raise ExecutionError(f"step {i}: stopped on request")
            pos = start + s * (goal - start)
            y, t = yaw0 + s * (yaw - yaw0), tilt0 + s * (tilt - tilt0)
            q = self._ik(pos, y, t)
            if q is None:
                self._set_joints(q_prev)
                raise ExecutionError(f"step {i}: no IK solution at {np.round(pos, 3).tolist()} "
                                     f"(yaw {y:.0f}°, tilt {t:.0f}°)")
            if np.max(np.abs(q - q_prev)) > self.max_joint_jump:
                self._set_joints(q_prev)
                raise ExecutionError(f"step {i}: joint jump of {np.max(np.abs(q - q_prev)):.2f} rad at "
                                     f"{np.round(pos, 3).tolist()} (singularity or IK branch change)")
            q_prev = q
            self.yaw, self.tilt = y, t
            self._carry()
            self._check_contacts(i, result)
        rot_time = max(abs(yaw - yaw0), abs(tilt - tilt0)) / 60.0  # wrist turns at 60 deg/s
        result.duration_s += max(dist / v, rot_time)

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
        body = self.held_body
        self.held_body, self.held_index, self._T_tcp_obj = None, None, None
        self._set_fingers(self.cell.config.gripper_max_opening)
        self.cell.settle(0.8)
        event = {"type": "release", "step": i, "body": body}
        if body is not None:
            lo, hi = self.cell.aabb(body)
            event["rest_aabb"] = [np.round(lo, 4).tolist(), np.round(hi, 4).tolist()]
        result.events.append(event)
        result.duration_s += 0.8

    def _pour(self, i: int, step: Pour, result: ExecutionResult) -> None:
        if self.held_body is None:
            raise ExecutionError(f"step {i}: pour with nothing held")
        tilt0 = self.tilt
        pos = self.tcp_position()
        self._move(i, pos, self.yaw, step.angle_deg, None, result)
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
        result.events.append({"type": "pour", "step": i, "body": self.held_body, "tilt_deg": round(tilt, 2), "commanded_deg": abs(step.angle_deg),
                              "mouth": np.round(mouth, 4).tolist(), "over_body": under})
        result.duration_s += 0.5  # hold the pour
        self._move(i, pos, self.yaw, tilt0, None, result)
