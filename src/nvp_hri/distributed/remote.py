"""The stage backends the interaction loop uses to reach stages that run in other processes
(``nvp-hri node planner``): the same interfaces as the local backends
(:mod:`nvp_hri.app.stages`), over the topics of :mod:`~nvp_hri.distributed.topics`.

* :class:`ZenohCamera` — the camera node's colour, aligned depth, camera info and ``/tf_static``,
  paired by their header stamp; a frame older than ``frame_max_age_s`` is refused
  (:class:`~nvp_hri.errors.StaleFrame`), none within the timeout is a
  :class:`~nvp_hri.errors.FrameTimeout`.
* :class:`ZenohSkeletons` — the posture node's skeletons (base frame); older than the frame
  limit counts as nobody in view.
* :class:`ZenohListener` — the speech node's utterances, timed on the loop's clock on arrival.
* :class:`ZenohRobot` — the robot node: its state, and a checked plan sent to it with the scene it
  was checked on. The robot node checks it again on its own scene and state before anything moves
  (:mod:`~nvp_hri.distributed.nodes`); this side only asks.
"""

from __future__ import annotations

import json
import threading
import time
import uuid
import weakref
from dataclasses import replace

import numpy as np

from ..actions import RobotState
from ..errors import (
    FrameTimeout,
    InputFileError,
    PerceptionError,
    RobotFault,
    StageUnavailable,
    StaleFrame,
)
from ..posture.pose import SkeletonSource
from ..posture.skeleton import Skeleton
from ..robots.base import ExecutionResult, Robot, pose_of
from ..speech.topic import TopicListener
from . import topics, wire
from .bus import Bus, DistributedConfig

#: The epoch stamp (s) of every frame a ZenohCamera gave out, for the stages that match on it.
SOURCE_STAMPS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def _json(msg, where: str) -> dict:
    try:
        data = json.loads(msg.data)
    except ValueError as exc:
        raise InputFileError(f"{where}: not JSON ({exc})") from None
    if not isinstance(data, dict):
        raise InputFileError(f"{where}: expected a JSON object")
    return data


class ZenohCamera:
    """The camera stage over the camera node's topics (see the module docstring). ``clock``: the
    loop's ``now`` (a frame's timestamp is that clock at its capture)."""

    name = "zenoh"

    def __init__(self, bus: Bus, config: DistributedConfig | None = None, clock=None, timeout_s: float = 2.0,
                 T_base_cam=None, keep: int = 0, queue: int = 1, watch=None):
        self.bus, self.config = bus, config or bus.config
        #: A NodeWatch: with it, no frame while the camera node's token is gone is StageUnavailable.
        self.watch = watch
        self.timeout_s = float(timeout_s)
        self._clock = clock or time.monotonic
        self._T_fixed = None if T_base_cam is None else np.asarray(T_base_cam, dtype=float)
        self._T = None
        self._parts: dict[float, dict] = {}
        #: Complete frames not yet read, oldest first, at most ``queue`` (1: only the newest, what
        #: the loop wants; the posture node keeps a few so a late read loses none).
        self.queue = max(1, int(queue))
        self._pending: list[tuple[float, dict]] = []
        #: The last ``keep`` complete frames' messages by stamp (the perception node segments the
        #: frame a request names, which may not be the newest).
        self.keep = int(keep)
        self._kept: dict[float, dict] = {}
        #: Frames complete here (all three topics of one stamp arrived); complete frames dropped
        #: unread because newer ones filled the queue.
        self.completed = self.superseded = 0
        self._given: float = 0.0  # the stamp of the last frame read
        self._cond = threading.Condition()
        self._subs = []
        #: Milliseconds from a frame's capture (its stamp) to it being complete here, last frame.
        self.last_latency_ms: float | None = None
        self.frames = 0

    def open(self) -> ZenohCamera:
        if self._subs:
            return self
        for key, topic in (("color", topics.COLOR), ("depth", topics.DEPTH), ("info", topics.CAMERA_INFO)):
            self._subs.append(self.bus.subscribe(topic.name, topic.typename, self._part(key), topic.qos))
        self._subs.append(self.bus.subscribe(topics.TF_STATIC.name, topics.TF_STATIC.typename, self._on_tf,
                                             topics.TF_STATIC.qos))
        return self

    def _part(self, key):
        def on(msg, att, received):
            s = wire.stamp_seconds(msg.header.stamp)
            with self._cond:
                parts = self._parts.setdefault(s, {})
                parts[key] = msg
                if len(parts) == 3:
                    whole = self._parts.pop(s)
                    self.completed += 1
                    if s > self._given:  # an older stamp than one already read: out of order, never given
                        self._pending.append((s, whole))
                        while len(self._pending) > self.queue:
                            self._pending.pop(0)
                            self.superseded += 1
                    if self.keep:
                        self._kept[s] = whole
                        while len(self._kept) > self.keep:
                            del self._kept[min(self._kept)]
                    self.last_latency_ms = (time.time() - s) * 1000.0
                    for old in [k for k in self._parts if k < s]:  # a frame that never completed
                        del self._parts[old]
                    self._cond.notify_all()
                elif len(self._parts) > 8:
                    del self._parts[min(self._parts)]
        return on

    def _on_tf(self, msg, att, received):
        T = wire.tf_matrix(msg, topics.BASE_FRAME, topics.OPTICAL_FRAME)
        if T is not None:
            with self._cond:
                self._T = T

    def _next(self, wait_s: float):
        deadline = time.monotonic() + wait_s
        with self._cond:
            while not self._pending or (self._T_fixed is None and self._T is None):
                left = deadline - time.monotonic()
                if left <= 0:
                    if self._pending and self._T_fixed is None and self._T is None:
                        raise FrameTimeout(f"camera node: no {topics.BASE_FRAME} <- {topics.OPTICAL_FRAME} transform "
                                           f"on {topics.TF_STATIC.name} within {wait_s:.1f} s")
                    if self.watch is not None and not self.watch.alive(topics.NODE_NAMES["camera"]):
                        raise StageUnavailable("the camera node is gone (no liveliness token); start it again: "
                                               "nvp-hri node camera --config ...")
                    raise FrameTimeout(f"camera node: no new frame within {wait_s:.1f} s on {topics.COLOR.name} "
                                       "(is 'nvp-hri node camera' running?)")
                self._cond.wait(min(left, 0.05))
            stamp, parts = self._pending.pop(0)
            self._given = stamp
            T = self._T_fixed if self._T_fixed is not None else self._T
        return stamp, parts, T

    def _frame(self, wait_s: float):
        stamp, parts, T = self._next(wait_s)
        age = time.time() - stamp
        if age > self.config.frame_max_age_s:
            raise StaleFrame(f"camera node: frame {age * 1000:.0f} ms old (limit {self.config.frame_max_age_s * 1000:.0f} ms)")
        self.frames += 1
        return self._build(stamp, parts, T)

    def _build(self, stamp: float, parts: dict, T):
        from ..perception.frame import RGBDFrame
        from ..ros.convert import camera_info_to_intrinsics, check_sizes, image_to_depth, image_to_rgb

        rgb = image_to_rgb(parts["color"], topics.COLOR.name)
        depth = image_to_depth(parts["depth"], topics.DEPTH.name)
        intr, dist = camera_info_to_intrinsics(parts["info"], topics.CAMERA_INFO.name)
        check_sizes(rgb, depth, intr, (topics.COLOR.name, topics.DEPTH.name, topics.CAMERA_INFO.name))
        frame = RGBDFrame(rgb, depth, intr, T, float(self._clock()) - (time.time() - stamp), dist)
        SOURCE_STAMPS[frame] = stamp
        return frame

    def frame_at(self, stamp: float, wait_s: float = 1.0):
        """The kept frame of ``stamp`` (waiting up to ``wait_s`` for it to arrive), or None;
        ``keep`` must be > 0."""
        deadline = time.monotonic() + wait_s
        with self._cond:
            while stamp not in self._kept or (self._T_fixed is None and self._T is None):
                left = deadline - time.monotonic()
                if left <= 0:
                    return None
                self._cond.wait(min(left, 0.05))
            parts, T = self._kept[stamp], self._T_fixed if self._T_fixed is not None else self._T
        return self._build(stamp, parts, T)

    def read(self):
        self.open()
        return self._frame(self.timeout_s)

    def read_watch(self):
        """A frame for the watch during motion: no longer wait than a tick for it."""
        self.open()
        return self._frame(0.05)

    def close(self) -> None:
        for s in self._subs:
            s.close()
        self._subs = []


class ZenohSkeletons(SkeletonSource):
    """The pose stage over the posture node's skeletons (see the module docstring)."""

    name = "zenoh"

    def __init__(self, bus: Bus, max_age_s: float | None = None):
        super().__init__(self._newest)
        self.max_age_s = float(max_age_s if max_age_s is not None else bus.config.frame_max_age_s)
        self.rejected = 0
        self.last_error: str | None = None
        self._sub = bus.subscribe(topics.SKELETONS.name, topics.SKELETONS.typename)

    def _newest(self, frame):
        got = self._sub.latest()
        if got is None:
            return None
        msg, att, received = got
        try:
            data = _json(msg, topics.SKELETONS.name)
            stamp = float(data["stamp"])
            people = [Skeleton.from_dict(p, f"{topics.SKELETONS.name} people[{k}]")
                      for k, p in enumerate(data.get("people") or [])]
        except (InputFileError, KeyError, TypeError, ValueError) as exc:
            self.rejected += 1
            self.last_error = str(exc)
            return None
        if time.time() - stamp > self.max_age_s:
            return None  # the posture node is behind or gone: nobody in view
        t = 0.0 if frame is None else frame.timestamp
        return [Skeleton(p.joints, p.frame, t) for p in people]

    def close(self) -> None:
        self._sub.close()


class ZenohListener(TopicListener):
    """The speech stage's listener over the utterance topic (the speech node, or the simulated
    operator), each utterance timed on the loop's clock when it arrives."""

    def __init__(self, bus: Bus, clock=None):
        super().__init__(clock)
        self._sub = bus.subscribe(topics.UTTERANCE.name, topics.UTTERANCE.typename,
                                  lambda msg, att, received: self.hear(msg.data))

    def _unsubscribe(self) -> None:
        self._sub.close()


class ZenohSegmenter:
    """The segmentation stage on the perception node: the frame is named by its camera stamp (the
    perception node has its own copy of the camera node's frames), the exclusion boxes are sent, the
    masks come back bit-packed (see :data:`~nvp_hri.distributed.topics.SEGMENT_MASKS`).
    :class:`~nvp_hri.errors.StageUnavailable` when the node is gone or does not answer."""

    name = "zenoh"
    ACK_S = 3.0  # s for a request to be taken ("working") by the perception node

    def __init__(self, bus: Bus, watch=None, timeout_s: float | None = None):
        self.bus, self.watch = bus, watch
        self.timeout_s = float(timeout_s if timeout_s is not None else bus.config.perception_timeout_s)
        self.table_height: float | None = None
        self._cond = threading.Condition()
        self._results: dict[str, dict] = {}
        self._masks: dict[str, object] = {}
        self._req = bus.publisher(topics.SEGMENT_REQUEST.name, topics.SEGMENT_REQUEST.typename)
        self._subs = [bus.subscribe(topics.SEGMENT_RESULT.name, topics.SEGMENT_RESULT.typename, self._on_result),
                      bus.subscribe(topics.SEGMENT_MASKS.name, topics.SEGMENT_MASKS.typename, self._on_masks)]
        #: Milliseconds of the last request: sent → masks here (segmentation included), and the
        #: perception node's own segmentation time.
        self.last_round_trip_ms = self.last_segment_ms = None

    def _on_result(self, msg, att, received) -> None:
        try:
            data = _json(msg, topics.SEGMENT_RESULT.name)
        except InputFileError:
            return
        with self._cond:
            self._results[str(data.get("id"))] = data
            self._cond.notify_all()

    def _on_masks(self, msg, att, received) -> None:
        with self._cond:
            self._masks[str(msg.header.frame_id)] = msg
            self._cond.notify_all()

    def _node(self) -> str:
        return topics.NODE_NAMES["perception"]

    def segment(self, frame, exclude_boxes=()) -> list:
        from ..perception.segmentation.base import validate_boxes

        if self.watch is not None and not self.watch.alive(self._node()):
            raise StageUnavailable("the perception node is gone (no liveliness token); start it again: "
                                   "nvp-hri node perception --config ...")
        stamp = SOURCE_STAMPS.get(frame)
        if stamp is None:
            raise PerceptionError("the perception node segments the camera node's frames only (this frame did not "
                                  "come from it)")
        boxes = [[lo.tolist(), hi.tolist()] for lo, hi in validate_boxes(exclude_boxes)]
        rid = uuid.uuid4().hex
        t0 = time.perf_counter()
        self._req.publish(wire.string(json.dumps({"id": rid, "stamp": stamp, "exclude_boxes": boxes})))
        # The node says "working" when a request reaches it; none within ACK_S (a node that has just
        # started and is not subscribed yet): the loop tries again with a new frame.
        taken_by = time.monotonic() + min(self.ACK_S, self.timeout_s)
        deadline = time.monotonic() + self.timeout_s
        with self._cond:
            while True:
                result = self._results.get(rid)
                final = result is not None and result.get("status") != "working"
                if final and (result.get("error") or rid in self._masks):
                    break
                if result is None and time.monotonic() > taken_by:
                    self._results.pop(rid, None)
                    raise StageUnavailable(f"the perception node did not take the request within {self.ACK_S:.0f} s")
                if time.monotonic() > deadline:
                    raise StageUnavailable(f"the perception node did not answer within {self.timeout_s:.0f} s")
                if self.watch is not None and not self.watch.alive(self._node()):
                    raise StageUnavailable("the perception node went away while segmenting")
                self._cond.wait(0.05)
            self._results.pop(rid)
            msg = self._masks.pop(rid, None)
        if result.get("error") and result.get("retry"):  # e.g. a node that started after that frame
            raise StageUnavailable(f"perception node: {result['error']}")
        if result.get("error"):
            raise PerceptionError(f"perception node: {result['error']}")
        self.last_round_trip_ms = (time.perf_counter() - t0) * 1000.0
        self.last_segment_ms = result.get("segment_ms")
        self.table_height = result.get("table_height")
        return unpack_masks(msg, int(result["masks"]), frame.shape)

    def close(self) -> None:
        for s in self._subs:
            s.close()


def pack_masks(masks, shape, request_id: str, seconds: float | None = None):
    """(H, W) bool masks as one ``sensor_msgs/msg/Image`` (8UC1): mask k's rows bit-packed
    (numpy's packbits, big bit order) in rows k·H … (k+1)·H − 1; ``frame_id`` the request id."""
    h, w = shape
    n = len(masks)
    if n == 0:
        packed = np.zeros((1, (w + 7) // 8), np.uint8)
    else:
        packed = np.packbits(np.asarray(masks, dtype=bool).reshape(n * h, w), axis=1)
    return wire.image(packed, "8UC1", seconds, request_id)


def unpack_masks(msg, n: int, shape) -> list:
    h, w = shape
    if n == 0:
        return []
    if int(msg.height) != n * h or int(msg.width) != (w + 7) // 8:
        raise PerceptionError(f"perception node: masks image of {msg.width}x{msg.height}, expected "
                              f"{(w + 7) // 8}x{n * h} for {n} masks of {w}x{h}")
    rows = np.asarray(msg.data, dtype=np.uint8).reshape(n * h, int(msg.width))
    bits = np.unpackbits(rows, axis=1)[:, :w].astype(bool)
    return [bits[k * h:(k + 1) * h] for k in range(n)]


def robot_state_from(data: dict) -> RobotState:
    """A :class:`RobotState` from the robot node's JSON (checked: finite, the right lengths)."""
    tcp = tuple(float(v) for v in data["tcp"])
    joints = data.get("joints")
    quat = data.get("quat")
    st = RobotState(tcp, float(data.get("yaw_deg", 0.0)), None if data.get("held") is None else int(data["held"]),
                    float(data.get("tilt_deg", 0.0)), None if joints is None else tuple(float(v) for v in joints),
                    None if quat is None else tuple(float(v) for v in quat))
    if len(tcp) != 3 or not np.all(np.isfinite(tcp)) or (st.joints is not None and len(st.joints) != 6):
        raise ValueError("robot state: tcp must be three finite numbers and joints six")
    return st


def robot_state_dict(st: RobotState) -> dict:
    return {"tcp": [float(v) for v in st.tcp], "yaw_deg": float(st.yaw_deg), "tilt_deg": float(st.tilt_deg),
            "held": st.held, "joints": None if st.joints is None else [float(v) for v in st.joints],
            "quat": None if st.quat is None else [float(v) for v in st.quat]}


class ZenohRobot(Robot):
    """The robot stage over the robot node (see the module docstring). ``scene_id`` is the id of the
    scene the loop published last (:class:`ScenePublisher` sets it): the robot node checks a plan on
    its copy of that scene and on nothing the plan message says about it."""

    name = "zenoh"

    def __init__(self, bus: Bus, envelope=None, home_tcp=(0.22, 0.0, 0.48), gripper_max_opening: float = 0.085,
                 state_timeout_s: float = 1.0, intent_age=None):
        super().__init__(envelope)
        from ..safety.crosscheck import shared_arm

        self.bus = bus
        self.home_tcp = tuple(float(v) for v in home_tcp)
        self.arm = shared_arm(gripper_max_opening)
        self.state_timeout_s = float(state_timeout_s)
        self.scene_id: str | None = None
        #: A NodeWatch: with it, a stale state while the robot node's token is gone is StageUnavailable.
        self.watch = None
        #: Called with nothing, returns the seconds since the oldest target of the plan being sent
        #: was locked (the planner node's loop knows); sent with the plan for the node's age check.
        self.intent_age = intent_age
        self._state_sub = self._exec_sub = None
        self._cond = threading.Condition()
        self._results: dict[str, dict] = {}

    def connect(self) -> None:
        if self._state_sub is None:
            self._state_sub = self.bus.subscribe(topics.ROBOT_STATE.name, topics.ROBOT_STATE.typename)
            self._exec_sub = self.bus.subscribe(topics.EXECUTION.name, topics.EXECUTION.typename, self._on_result)
            self._plan_pub = self.bus.publisher(topics.PLAN.name, topics.PLAN.typename)
            self._cmd_pub = self.bus.publisher(topics.ROBOT_COMMAND.name, topics.ROBOT_COMMAND.typename)
        if self._state_sub.wait(0, self.bus.config.node_timeout_s) is None:
            raise RobotFault(f"robot node: no state on {topics.ROBOT_STATE.name} within "
                             f"{self.bus.config.node_timeout_s:.0f} s (is 'nvp-hri node robot' running?)")
        super().connect()

    def disconnect(self) -> None:
        super().disconnect()

    def _on_result(self, msg, att, received) -> None:
        try:
            data = _json(msg, topics.EXECUTION.name)
        except InputFileError:
            return
        with self._cond:
            self._results[str(data.get("id"))] = data
            self._cond.notify_all()

    def _state_data(self) -> dict:
        got = self._state_sub.latest() if self._state_sub is not None else None
        if got is None:
            raise RobotFault("robot node: no state received")
        msg, att, received = got
        age = time.time() - att.source_time
        if age > self.state_timeout_s:
            if self.watch is not None and not self.watch.alive(topics.NODE_NAMES["robot"]):
                raise StageUnavailable("the robot node is gone (no liveliness token); start it again: "
                                       "nvp-hri node robot --config ...")
            raise RobotFault(f"robot node: its last state is {age:.1f} s old (limit {self.state_timeout_s:.1f} s); "
                             "the node or the link is gone")
        return _json(msg, topics.ROBOT_STATE.name)

    def state(self) -> RobotState:
        st = robot_state_from(self._state_data())
        # -1: the arm holds something the robot node cannot place in Γ (this loop did not see it
        # picked); planned as empty, the robot node refuses the plan until the object is released.
        return replace(st, held=None) if st.held == -1 else st

    def holding_still(self) -> str | None:
        """Why the robot node refuses motion now (a node it depends on is gone), or None."""
        return self._state_data().get("holding_still")

    def check_reachable(self, plan, scene=None) -> list[tuple[int, str]]:
        from ..robots.sim import arm_reachable

        st = self.state()
        return arm_reachable(self.arm, plan, pose_of(st), self.home_tcp, st.held, st.joints)

    def self_filter_boxes(self, pad: float = 0.02) -> list:
        try:
            st = self.state()
        except RobotFault:
            return []
        return [] if st.joints is None else self.arm.link_boxes(np.asarray(st.joints), pad)

    def stop(self) -> None:
        super().stop()
        if self._state_sub is not None:
            self._cmd_pub.publish(wire.string(json.dumps({"command": "stop"})))

    def resume(self) -> None:
        super().resume()
        if self._state_sub is not None:
            self._cmd_pub.publish(wire.string(json.dumps({"command": "resume"})))

    def _execute(self, checked) -> ExecutionResult:
        request = {"id": uuid.uuid4().hex, "scene_id": self.scene_id, "plan": checked.plan.to_dict(),
                   "start_held": checked.start_held,
                   "target_age_s": None if self.intent_age is None else self.intent_age()}
        sent, sent_epoch = time.perf_counter(), time.time()
        self._plan_pub.publish(wire.string(json.dumps(request)))
        deadline = time.monotonic() + self.bus.config.node_timeout_s
        with self._cond:
            while request["id"] not in self._results:
                self._cond.wait(0.05)
                if self._stop_event.is_set():
                    deadline = min(deadline, time.monotonic() + self.bus.config.node_timeout_s)
                try:
                    busy = self._state_data().get("busy") == request["id"]
                except (RobotFault, StageUnavailable) as exc:
                    return ExecutionResult(False, 0, failure=str(exc))
                if busy:
                    deadline = time.monotonic() + self.bus.config.node_timeout_s
                elif time.monotonic() > deadline:
                    return ExecutionResult(False, 0, failure=f"robot node: no answer to the plan within "
                                                             f"{self.bus.config.node_timeout_s:.0f} s")
            data = self._results.pop(request["id"])
        if data.get("refused"):  # nothing moved
            return ExecutionResult(False, 0, failure=f"the robot node refused the plan: {data['refused']}")
        r = data.get("result") or {}
        first = r.get("first_command_epoch")  # on this host's clock: sent + (first - sent), both epoch
        return ExecutionResult(bool(r.get("ok")), int(r.get("steps_done", 0)), list(r.get("events") or []),
                               r.get("failure"), float(r.get("duration_s", 0.0)),
                               None if first is None else sent + (float(first) - sent_epoch),
                               stopped=bool(r.get("stopped")))


class EventPublisher:
    """An observer of the loop that puts every event on ``/nvp_hri/events`` (the simulated operator
    and the view watch them) and every scene on ``/nvp_hri/scene`` for the robot node, setting the
    robot's ``scene_id``."""

    def __init__(self, bus: Bus, robot: ZenohRobot | None = None, clock=None):
        self.robot = robot
        self._clock = clock
        self._events = bus.publisher(topics.EVENTS.name, topics.EVENTS.typename)
        self._scenes = bus.publisher(topics.SCENE.name, topics.SCENE.typename)
        #: When (the loop's clock) the oldest target of the last finished command was locked.
        self.locked_at: float | None = None
        if robot is not None and clock is not None:
            robot.intent_age = self.target_age

    def target_age(self) -> float | None:
        """Seconds since the oldest locked target of the command being sent (None: none locked)."""
        return None if self.locked_at is None else round(float(self._clock()) - self.locked_at, 3)

    def __call__(self, event) -> None:
        from ..feedback.ros_markers import _json_default

        data = dict(event.data)
        if event.kind == "intent":
            times = [s.get("approved_at") for s in (data.get("intent") or {}).get("steps", [])]
            times = [t for t in times if isinstance(t, (int, float))]
            self.locked_at = min(times) if times else None
        if event.kind == "scene" and "scene" in event.objects:
            scene = event.objects["scene"].to_dict()
            data["scene"] = scene
            scene_id = uuid.uuid4().hex
            self._scenes.publish(wire.string(json.dumps({"scene_id": scene_id, "stamp": time.time(), "scene": scene},
                                                        default=_json_default)))
            if self.robot is not None:
                self.robot.scene_id = scene_id
        self._events.publish(wire.string(json.dumps({"kind": event.kind, "t": event.t, "data": data},
                                                    default=_json_default)))
