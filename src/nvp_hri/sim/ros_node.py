"""``nvp-hri sim-node``: the simulated cell as ROS 1 nodes — what ``ur_gazebo`` and a camera
driver give a lab, without hardware.

One process, one node (``/nvp_hri_sim``), one control thread that alone touches PyBullet:

==============================================  ======================================================
publishes                                       what
==============================================  ======================================================
``/joint_states`` (``sensor_msgs/JointState``)  the UR5's six joints, at ``joint_rate_hz`` (100 Hz)
``/camera/color/image_raw`` (rgb8)              the cell's camera, at ``camera_rate_hz``; a 160×120
``/camera/aligned_depth_to_color/image_raw``    frame while the arm moves (PyBullet's renderer holds
(16UC1 mm), ``/camera/color/camera_info``,      the interpreter for ~0.2 s per 640×480 frame)
``/camera/aligned_depth_to_color/camera_info``
``/tf_static``                                  ``base_link`` → ``camera_color_optical_frame``
``/nvp_hri/skeleton`` (JSON String)             the simulated operator's skeleton (camera frame), 30 Hz
``/nvp_hri/utterance`` (JSON String)            the scenario's utterances, each when its end is reached
==============================================  ======================================================

Between the motions of a plan (until the arm has been still for ``settle_s``, 1 s) no frame is
published: a full render would hold up the joint states the robot backend watches.

It subscribes to the trajectory controller's command topic (``trajectory_msgs/JointTrajectory``:
linear interpolation in joint space between the points, as ros_control's controller does with
positions only; a new trajectory replaces the running one; one without points stops the arm where
it is), the gripper's ``std_msgs/Float64`` opening (m), and ``/nvp_hri/events`` — the loop's
events, which the simulated operator watches as a person watches the view (it re-aims at a wrong
highlight, answers "which one?", and starts each command sequence when the loop listens).

Every control sub-step (≤ 0.01 rad per joint) runs the simulator's contact query; a contact is a
protective stop: the arm halts and refuses trajectories until the node restarts, as a real UR
would until a person clears it. On exit the node judges the run from the simulator's state
(:mod:`nvp_hri.sim.judge`) and writes it with ``--report``.
"""

from __future__ import annotations

import json
import queue
import threading
import time
from types import SimpleNamespace

import numpy as np

from ..errors import ExecutionError

JOINT_NAMES = ("shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint", "wrist_1_joint", "wrist_2_joint",
               "wrist_3_joint")
OPTICAL_FRAME = "camera_color_optical_frame"


class JointTrajectoryPlayer:
    """Positions along a ``JointTrajectory``'s points, linear in joint space between them (seconds
    from the start the trajectory was received), starting from where the arm was."""

    def __init__(self, q0: np.ndarray, points: list[tuple[float, np.ndarray]]):
        self.times = np.array([0.0] + [t for t, _ in points])
        self.joints = np.vstack([q0] + [q for _, q in points])

    @property
    def duration(self) -> float:
        return float(self.times[-1])

    def at(self, t: float) -> np.ndarray:
        if t >= self.times[-1]:
            return self.joints[-1].copy()
        k = int(np.searchsorted(self.times, t, side="right")) - 1
        k = max(0, min(k, len(self.times) - 2))
        t0, t1 = self.times[k], self.times[k + 1]
        f = 0.0 if t1 <= t0 else (t - t0) / (t1 - t0)
        return self.joints[k] + f * (self.joints[k + 1] - self.joints[k])


class SimNode:
    """The simulated world (:class:`~nvp_hri.sim.world.SimWorld`) on ROS topics (see the module
    docstring). ``start()`` runs it on a thread; ``close()`` stops it and returns the judgement."""

    def __init__(self, world, command_topic: str = "/scaled_pos_joint_traj_controller/command",
                 gripper_topic: str = "/gripper/command", joint_rate_hz: float = 100.0, camera_rate_hz: float = 15.0,
                 moving_camera_rate_hz: float = 5.0,
                 play_operator: bool = True, log=None):
        self.world = world
        self.arm = world.arm
        self.topics = {"command": command_topic, "gripper": gripper_topic}
        self.joint_period, self.camera_period = 1.0 / joint_rate_hz, 1.0 / camera_rate_hz
        self.moving_camera_period = max(self.camera_period, 1.0 / moving_camera_rate_hz)
        self.play_operator = play_operator
        self.log = log
        self._inbox: queue.Queue = queue.Queue()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._player: JointTrajectoryPlayer | None = None
        self._player_t0 = 0.0
        self._q_prev_pub: np.ndarray | None = None
        self.robot_events: list[dict] = []
        self.protective_stop: str | None = None
        self.trajectories = self.stops = 0
        self.stop_to_standstill_ms: list[float] = []
        #: (wall time, points) of every trajectory message received (0 points: a stop).
        self.trajectory_log: list[tuple[float, int]] = []
        #: False holds back the joint states (a test of a controller whose state stream stalls).
        self.publish_joint_states = True
        self.error: BaseException | None = None
        self._t0 = time.monotonic()
        #: After the arm last moved or gripped, no camera frame for this long (s): then a full one.
        #: A full 640×480 render holds the interpreter ~0.2 s (more on a busy machine), and between
        #: the motions of a plan that would starve the joint states the robot backend watches.
        self.settle_s = 1.0
        self._last_motion_wall = -1e9
        self._steps = 0  # a counter standing in for plan steps in the arm's event records

    # -- lifecycle --------------------------------------------------------------------------------
    def now(self) -> float:
        """Seconds on the node's clock (the simulated operator's script runs on it)."""
        return time.monotonic() - self._t0

    def start(self) -> SimNode:
        from ..ros.runtime import init_node

        rospy = init_node("nvp_hri_sim", anonymous=False)
        from sensor_msgs.msg import CameraInfo, Image, JointState
        from std_msgs.msg import Float64, String
        from trajectory_msgs.msg import JointTrajectory

        self._rospy = rospy
        self._pub = {
            "joints": rospy.Publisher("/joint_states", JointState, queue_size=10),
            "color": rospy.Publisher("/camera/color/image_raw", Image, queue_size=2),
            "depth": rospy.Publisher("/camera/aligned_depth_to_color/image_raw", Image, queue_size=2),
            "info": rospy.Publisher("/camera/color/camera_info", CameraInfo, queue_size=2),
            # realsense2_camera also gives the aligned depth its own camera info (RViz's DepthCloud reads it)
            "depth_info": rospy.Publisher("/camera/aligned_depth_to_color/camera_info", CameraInfo, queue_size=2),
        }
        if self.play_operator:  # otherwise another node plays the person on these topics
            self._pub["skeleton"] = rospy.Publisher("/nvp_hri/skeleton", String, queue_size=5)
            self._pub["utterance"] = rospy.Publisher("/nvp_hri/utterance", String, queue_size=20)
        self._subs = [rospy.Subscriber(self.topics["command"], JointTrajectory, lambda m: self._inbox.put(("traj", m, time.perf_counter())), queue_size=10),
                      rospy.Subscriber(self.topics["gripper"], Float64, lambda m: self._inbox.put(("grip", m, time.perf_counter())), queue_size=10),
                      rospy.Subscriber("/nvp_hri/events", String, lambda m: self._inbox.put(("event", m, time.perf_counter())), queue_size=200)]
        self._publish_tf()
        self._thread = threading.Thread(target=self._run, name="sim-node", daemon=True)
        self._thread.start()
        return self

    def close(self) -> dict:
        """Stop the node's thread and unregister; the run judged from the simulator's state."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=10)
        for s in getattr(self, "_subs", ()):
            s.unregister()
        for p in getattr(self, "_pub", {}).values():
            p.unregister()
        return self.report()

    def report(self) -> dict:
        from ..planning.base import PlannerConfig
        from .judge import judge_run

        w = self.world
        ok, criteria = judge_run(w.scenario, w.cell, w.arm, w.roles, self.robot_events, PlannerConfig())
        return {"scenario": w.scenario.name, "seed": w.seed, "success": bool(ok), "criteria": criteria,
                "trajectories": self.trajectories, "stops": self.stops, "protective_stop": self.protective_stop,
                "stop_to_standstill_ms": self.stop_to_standstill_ms, "trajectory_log": self.trajectory_log,
                "error": None if self.error is None else f"{type(self.error).__name__}: {self.error}",
                "segments_played": w.script.segment + 1, "corrections": w.script.corrections,
                "robot_events": self.robot_events}

    def _say(self, text: str) -> None:
        if self.log is not None:
            print(f"nvp-hri sim-node: {text}", file=self.log, flush=True)

    # -- the control thread -----------------------------------------------------------------------
    def _run(self) -> None:
        next_camera = next_skeleton = time.perf_counter()
        try:
            while not self._stop.is_set():
                tick = time.perf_counter()
                self._handle_inbox()
                self._advance()
                self._publish_joints()
                if self.play_operator and tick >= next_skeleton:
                    self._operator()
                    next_skeleton = tick + 1 / 30
                settling = self._player is None and tick - self._last_motion_wall < self.settle_s
                if tick >= next_camera and not settling:
                    self._publish_camera()
                    period = self.moving_camera_period if self._player is not None else self.camera_period
                    # At a fixed rate (not period-after-publishing); a late frame does not bunch the next ones.
                    next_camera = max(next_camera + period, time.perf_counter() + 0.5 * period)
                left = self.joint_period - (time.perf_counter() - tick)
                if left > 0:
                    self._stop.wait(left)
        except BaseException as exc:  # reported by close(); the node stops moving
            self.error = exc
            self._say(f"stopped: {type(exc).__name__}: {exc}")

    def _handle_inbox(self) -> None:
        while True:
            try:
                kind, msg, received = self._inbox.get_nowait()
            except queue.Empty:
                return
            if kind == "traj":
                self._on_trajectory(msg, received)
            elif kind == "grip":
                self._on_gripper(float(msg.data))
            elif kind == "event":
                self._on_event(msg.data)

    def _on_trajectory(self, msg, received: float) -> None:
        self.trajectory_log.append((time.time() - (time.perf_counter() - received), len(msg.points)))
        q_now = self.arm._joints()
        if not msg.points:
            if self._player is not None:
                self.stops += 1
                self._player = None
                self.stop_to_standstill_ms.append((time.perf_counter() - received) * 1000)
            return
        if self.protective_stop is not None:
            self._say(f"trajectory refused: protective stop ({self.protective_stop})")
            return
        try:
            order = [list(msg.joint_names).index(n) for n in JOINT_NAMES]
        except ValueError:
            self._say(f"trajectory refused: joint names {list(msg.joint_names)} are not the UR5's")
            return
        points = []
        for pt in msg.points:
            q = np.asarray(pt.positions, dtype=float)
            if q.shape != (6,) or not np.all(np.isfinite(q)):
                self._say("trajectory refused: a point without six finite positions")
                return
            points.append((pt.time_from_start.to_sec(), q[order]))
        if any(b[0] <= a[0] for a, b in zip(points, points[1:])) or points[0][0] < 0:
            self._say("trajectory refused: times do not increase")
            return
        self.trajectories += 1
        self._player, self._player_t0 = JointTrajectoryPlayer(q_now, points), time.perf_counter()

    def _advance(self) -> None:
        """Move the arm to where the running trajectory is now, in sub-steps of ≤ 0.01 rad, each
        with the simulator's contact check."""
        player = self._player
        if player is None:
            return
        self._last_motion_wall = time.perf_counter()
        t = time.perf_counter() - self._player_t0
        goal = player.at(t)
        q = self.arm._joints()
        n = max(1, int(np.ceil(np.max(np.abs(goal - q)) / 0.01)))
        result = SimpleNamespace(events=self.robot_events)
        for k in range(1, n + 1):
            self.arm._set_joints(q + (goal - q) * (k / n))
            self.arm._carry()
            try:
                self.arm._check_contacts(self._steps, result)
            except ExecutionError as exc:
                self.protective_stop = str(exc)
                self._player = None
                self._say(str(exc))
                return
        if t >= player.duration:
            self._player = None
            self._at_rest()

    def _at_rest(self) -> None:
        """A trajectory ended: a held object tilted into a pour is recorded as one (for the judge)."""
        from ..safety.motion import pose_from_rotation

        if self.arm.held_body is None:
            return
        pos, R = self.arm.tcp_pose()
        tilt = pose_from_rotation(pos, R).tilt_deg
        if abs(tilt) >= 20.0:
            self.arm.tilt = tilt
            result = SimpleNamespace(events=self.robot_events, duration_s=0.0)
            self.arm._pour_hold(self._steps, result)

    def _on_gripper(self, opening: float) -> None:
        from ..actions import Grasp

        arm = self.arm
        self._steps += 1
        self._last_motion_wall = time.perf_counter()
        result = SimpleNamespace(events=self.robot_events, duration_s=0.0, stopped=False)
        pace, arm.realtime = arm.realtime, 0.0  # the robot backend waits the fingers' travel time itself
        try:
            if opening < arm.cell.config.gripper_max_opening - 1e-3 and arm.held_body is None:
                arm._grasp(self._steps, Grasp(0, arm.cell.config.gripper_max_opening), result)
            elif opening >= arm.cell.config.gripper_max_opening - 1e-3 and arm.held_body is not None:
                arm._release(self._steps, result)
        except ExecutionError as exc:
            self._say(str(exc))
        finally:
            arm.realtime = pace

    def _on_event(self, text: str) -> None:
        from ..scene import Scene

        try:
            e = json.loads(text)
            kind, t, data = e["kind"], float(e["t"]), dict(e.get("data") or {})
        except (ValueError, KeyError, TypeError):
            return
        if not self.play_operator:
            return
        script = self.world.script
        objects = {}
        if kind == "scene" and isinstance(data.get("scene"), dict):
            try:
                objects["scene"] = Scene.from_dict(data["scene"], "/nvp_hri/events scene")
            except ValueError:
                return
        script.observe(SimpleNamespace(kind=kind, t=t, data=data, objects=objects))  # an event, as the loop's
        if kind == "scene":
            script.listen(self.now())  # the loop listens right after it publishes the scene

    def _operator(self) -> None:
        from std_msgs.msg import String

        script, now = self.world.script, self.now()
        skel = script.skeleton(SimpleNamespace(timestamp=now))
        if skel is not None:
            self._pub["skeleton"].publish(String(json.dumps(skel.to_dict())))
        for u in script.poll(now):
            self._pub["utterance"].publish(String(json.dumps({"text": u.text, "duration_s": round(u.t_end - u.t_start, 3)})))

    def _publish_joints(self) -> None:
        from sensor_msgs.msg import JointState

        if not self.publish_joint_states:
            return
        q = self.arm._joints()
        msg = JointState()
        msg.header.stamp = self._rospy.Time.now()
        msg.name = list(JOINT_NAMES)
        msg.position = [float(v) for v in q]
        prev = self._q_prev_pub
        msg.velocity = [0.0] * 6 if prev is None else [float(v) for v in (q - prev) / self.joint_period]
        self._q_prev_pub = q
        self._pub["joints"].publish(msg)

    def _publish_camera(self) -> None:
        from dataclasses import replace

        from ..ros.convert import camera_info_message, depth_message, rgb_message

        cell = self.world.cell
        full = cell.config
        moving = self._player is not None
        if moving:
            cell.config = replace(full, image_width=160, image_height=120)
        try:
            key = None if moving else cell.state_key()
            cached = getattr(self, "_render_cache", None)
            if moving or cached is None or cached[0] != key:
                rgb, depth, _ = cell.render()
                stamp = self._rospy.Time.now()
                msgs = (rgb_message(rgb, stamp, OPTICAL_FRAME), depth_message(depth, stamp, OPTICAL_FRAME),
                        camera_info_message(cell.config.intrinsics, stamp, OPTICAL_FRAME))
                if not moving:  # a still cell: the same images, stamped anew for every frame
                    self._render_cache = (key, msgs)
            else:
                msgs = cached[1]
        finally:
            cell.config = full
        stamp = self._rospy.Time.now()
        for name, msg in zip(("color", "depth", "info", "depth_info"), (*msgs, msgs[2])):
            msg.header.stamp = stamp
            self._pub[name].publish(msg)

    def _publish_tf(self) -> None:
        import tf2_ros
        from geometry_msgs.msg import TransformStamped

        from ..ros.convert import matrix_to_transform

        (x, y, z), (qx, qy, qz, qw) = matrix_to_transform(self.world.cell.config.T_base_cam)
        tf = TransformStamped()
        tf.header.stamp = self._rospy.Time.now()
        tf.header.frame_id, tf.child_frame_id = "base_link", OPTICAL_FRAME
        tf.transform.translation.x, tf.transform.translation.y, tf.transform.translation.z = x, y, z
        tf.transform.rotation.x, tf.transform.rotation.y, tf.transform.rotation.z, tf.transform.rotation.w = qx, qy, qz, qw
        self._tf = tf2_ros.StaticTransformBroadcaster()
        self._tf.sendTransform(tf)
