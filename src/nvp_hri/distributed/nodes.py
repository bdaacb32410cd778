"""``nvp-hri node camera | posture | planner | robot | router --config cell.toml``: the stages as
separate processes, each running the same stage code as the single-process loop.

==========  ==============================================================================================
node        what it runs, what it publishes
==========  ==============================================================================================
router      a Zenoh router on ``[distributed] router`` (ROS 2's ``rmw_zenohd`` does the same job)
camera      the cell's camera backend → colour (rgb8), aligned depth (16UC1 mm), camera info, ``/tf_static``
posture     the cell's pose backend on every frame → ``/nvp_hri/skeletons`` (base frame); in the simulated
            cell it plays the simulated operator instead (skeleton and voice, watching the loop's events)
planner     the interaction loop with the other nodes' stages (:mod:`nvp_hri.app.planner_node`)
robot       the cell's robot backend; **trusts nothing on the wire**: a plan runs only after this node's
            own cross-check on its copy of the scene it names, from its own robot state, and the envelope
            (the operator's body, from the posture node, included); it holds still while any node it has
            seen is gone, and refuses a scene or a locked target older than the cell's limits
==========  ==============================================================================================

Every node is a Zenoh peer on 127.0.0.1 unless the cell file's ``[distributed]`` table names other
endpoints (:class:`~nvp_hri.distributed.bus.DistributedConfig`). A node prints one line when it is
up and, at its end (SIGINT/SIGTERM or its input's end), a JSON summary (``--report FILE``).
"""

from __future__ import annotations

import json
import sys
import threading
import time
from types import SimpleNamespace

import numpy as np

from ..errors import EndOfStream, FrameTimeout, NvpHriError, StaleFrame
from . import topics, wire
from .bus import Bus, NodeWatch


def _world(cell):
    if cell.backends.camera != "sim":
        return None
    from ..sim.world import SimWorld

    return SimWorld.from_cell(cell)


def world_state(world) -> dict:
    """The simulated world as the robot node's arm has left it (:data:`topics.SIM_WORLD`)."""
    p = world.cell.p
    bodies = []
    for o in world.cell.objects:
        pos, orn = p.getBasePositionAndOrientation(o.body)
        bodies.append([int(o.body), *(float(v) for v in pos), *(float(v) for v in orn)])
    return {"joints": [float(v) for v in world.arm._joints()], "bodies": bodies, "held_body": world.arm.held_body}


def follow_world(world, data: dict) -> None:
    """Put ``world``'s objects and arm where :func:`world_state` says (another node's copy of the
    simulated cell: the camera sees the arm and what it moved where the robot node's arm left them)."""
    p = world.cell.p
    known = {o.body for o in world.cell.objects}
    for b in data.get("bodies") or []:
        if int(b[0]) in known and len(b) == 8:
            p.resetBasePositionAndOrientation(int(b[0]), b[1:4], b[4:8])
    q = data.get("joints")
    if isinstance(q, list) and len(q) == 6:
        world.arm._set_joints(np.asarray(q, dtype=float))
    held = data.get("held_body")
    world.arm.held_body = held if held in known else None


def _request_id(text: str) -> str | None:
    """The ``id`` of a JSON request, or None when it has none (the refusal still goes out)."""
    try:
        rid = json.loads(text).get("id")
    except (ValueError, AttributeError):
        return None
    return None if rid is None else str(rid)


def _context(cell, world, envelope=None, clock=time.monotonic):
    from ..config import StageContext

    return StageContext(clock=clock, envelope=envelope, world=world, log=sys.stderr)


class Node:
    """A node's life: ``start()`` opens its session and its stage, ``run(stop)`` works until the
    event is set, ``summary()`` is what it reports at its end."""

    kind = "?"

    def __init__(self, cell, log=sys.stderr):
        self.cell, self.log = cell, log
        self.bus: Bus | None = None
        self._cpu0 = time.process_time()
        self._wall0 = time.monotonic()

    def say(self, text: str) -> None:
        if self.log is not None:
            print(f"nvp-hri node {self.kind}: {text}", file=self.log, flush=True)

    def open_bus(self) -> Bus:
        self.bus = Bus(topics.NODE_NAMES[self.kind], self.cell.distributed)
        return self.bus

    def summary(self) -> dict:
        wall = max(1e-9, time.monotonic() - self._wall0)
        return {"node": self.kind, "cpu_s": round(time.process_time() - self._cpu0, 3), "wall_s": round(wall, 3),
                "cpu_percent": round(100 * (time.process_time() - self._cpu0) / wall, 1)}

    def close(self) -> None:
        if self.bus is not None:
            self.bus.close()
            self.bus = None


# -- camera -------------------------------------------------------------------------------------------
class CameraNode(Node):
    """The camera stage, published (see the module docstring). ``rate_hz``: at most this many frames
    a second (the camera's own pace when lower)."""

    kind = "camera"

    def __init__(self, cell, log=sys.stderr, rate_hz: float = 30.0, depth_encoding: str = "16UC1"):
        super().__init__(cell, log)
        self.rate_hz = float(rate_hz)
        if depth_encoding not in ("16UC1", "32FC1"):
            raise ValueError(f"depth_encoding {depth_encoding!r}: 16UC1 (mm) or 32FC1 (m)")
        #: 16UC1 millimetres (what realsense2_camera publishes, half the bytes) or 32FC1 metres (no
        #: conversion at either end).
        self.depth_encoding = depth_encoding
        self.world = self.camera = None
        self.published = self.skipped = 0
        self.publish_ms: list[float] = []

    def start(self) -> CameraNode:
        from ..config import build_stage

        self.world = _world(self.cell)
        self.camera = build_stage("camera", self.cell, _context(self.cell, self.world))
        self.camera.open()
        bus = self.open_bus()
        self.open_publishers(bus)
        self._world_msg = None
        if self.world is not None:  # the simulated arm and objects are where the robot node's are
            bus.subscribe(topics.SIM_WORLD.name, topics.SIM_WORLD.typename,
                          lambda msg, att, r: setattr(self, "_world_msg", msg.data))
        return self

    def _follow(self) -> None:
        text, self._world_msg = self._world_msg, None
        if text is not None:
            try:
                follow_world(self.world, json.loads(text))
            except (ValueError, TypeError, IndexError) as exc:
                self.say(f"{topics.SIM_WORLD.name} dropped: {exc}")

    def open_publishers(self, bus: Bus) -> None:
        """The camera topics' publishers on ``bus`` (:meth:`publish` then puts frames on them)."""
        self._pub = {k: bus.publisher(t.name, t.typename, t.qos) for k, t in
                     (("color", topics.COLOR), ("depth", topics.DEPTH), ("info", topics.CAMERA_INFO),
                      ("tf", topics.TF_STATIC))}
        self._tf_sent = None

    def publish(self, frame, stamp: float | None = None) -> float:
        """Publish one frame (stamped ``stamp``, epoch seconds; now when None); its stamp."""
        t0 = time.perf_counter()
        stamp = time.time() if stamp is None else stamp
        T = frame.T_base_cam
        # /tf_static is transient local: a node that joins later gets it from the publisher's cache
        # at once; it is sent again once a second all the same, and whenever the camera moves.
        if self._tf_sent is None or time.monotonic() - self._tf_sent[1] > 1.0 or not (self._tf_sent[0] == T).all():
            self._pub["tf"].publish(wire.tf_message(T, topics.BASE_FRAME, topics.OPTICAL_FRAME, stamp))
            self._tf_sent = (T.copy(), time.monotonic())
        self._pub["color"].publish(wire.image(frame.rgb, "rgb8", stamp, topics.OPTICAL_FRAME), stamp)
        depth = (wire.image(wire.depth_mm(frame.depth), "16UC1", stamp, topics.OPTICAL_FRAME)
                 if self.depth_encoding == "16UC1" else
                 wire.image(np.nan_to_num(frame.depth, nan=0.0, posinf=0.0, neginf=0.0), "32FC1", stamp,
                            topics.OPTICAL_FRAME))
        self._pub["depth"].publish(depth, stamp)
        self._pub["info"].publish(wire.camera_info(frame.intrinsics, frame.distortion, stamp, topics.OPTICAL_FRAME),
                                  stamp)
        self.published += 1
        self.publish_ms.append((time.perf_counter() - t0) * 1000)
        return stamp

    def run(self, stop: threading.Event) -> None:
        period = 1.0 / self.rate_hz
        next_t = time.monotonic()
        while not stop.is_set():
            if self.world is not None:
                self._follow()
            try:
                frame = self.camera.read()
            except (StaleFrame, FrameTimeout):
                self.skipped += 1
                continue
            except EndOfStream as exc:
                self.say(f"{exc}; the node ends")
                return
            self.publish(frame)
            next_t = max(next_t + period, time.monotonic())
            stop.wait(max(0.0, next_t - time.monotonic()))

    def summary(self) -> dict:
        out = super().summary()
        out.update(published=self.published, skipped=self.skipped,
                   publish_ms_median=round(float(np.median(self.publish_ms)), 3) if self.publish_ms else None)
        return out

    def close(self) -> None:
        try:
            if self.camera is not None:
                self.camera.close()
        finally:
            if self.world is not None:
                self.world.close()
            super().close()


# -- posture ------------------------------------------------------------------------------------------
class PostureNode(Node):
    """The pose stage on the camera node's frames, or the simulated operator (module docstring)."""

    kind = "posture"

    def start(self) -> PostureNode:
        self.world = _world(self.cell)
        bus = self.open_bus()
        self._pub = bus.publisher(topics.SKELETONS.name, topics.SKELETONS.typename)
        self.estimated = 0
        if self.world is not None:
            self._t0 = time.monotonic()
            self._speech = bus.publisher(topics.UTTERANCE.name, topics.UTTERANCE.typename)
            self._inbox: list = []
            self._lock = threading.Lock()
            self._world_msg = None
            bus.subscribe(topics.EVENTS.name, topics.EVENTS.typename, self._on_event)
            bus.subscribe(topics.SIM_WORLD.name, topics.SIM_WORLD.typename,
                          lambda msg, att, r: setattr(self, "_world_msg", msg.data))
        else:
            from ..config import build_stage
            from .remote import ZenohCamera

            self.pose = build_stage("pose", self.cell, _context(self.cell, None))
            self.camera = ZenohCamera(bus, clock=time.monotonic, timeout_s=0.5, queue=3).open()
        return self

    def now(self) -> float:
        return time.monotonic() - self._t0

    def _on_event(self, msg, att, received) -> None:
        with self._lock:
            self._inbox.append(msg.data)

    def _play(self) -> None:
        """The simulated operator: every event of the loop observed, as a person watches the view."""
        from ..scene import Scene

        with self._lock:
            inbox, self._inbox = self._inbox, []
        text, self._world_msg = self._world_msg, None
        if text is not None:  # what the arm holds (a hand-over is aimed at it)
            try:
                follow_world(self.world, json.loads(text))
            except (ValueError, TypeError, IndexError):
                pass
        script = self.world.script
        for text in inbox:
            try:
                e = json.loads(text)
                kind, t, data = e["kind"], float(e["t"]), dict(e.get("data") or {})
                objects = {}
                if kind == "scene" and isinstance(data.get("scene"), dict):
                    objects["scene"] = Scene.from_dict(data["scene"], f"{topics.EVENTS.name} scene")
            except (ValueError, KeyError, TypeError):
                continue
            script.observe(SimpleNamespace(kind=kind, t=t, data=data, objects=objects))
            if kind == "scene":
                script.listen(self.now())  # the loop listens right after it publishes the scene
        now = self.now()
        skel = script.skeleton(SimpleNamespace(timestamp=now))
        people = [] if skel is None else [skel.to_base(self.world.cell.config.T_base_cam).to_dict()]
        self._pub.publish(wire.string(json.dumps({"stamp": time.time(), "people": people})))
        self.estimated += 1
        for u in script.poll(now):
            self._speech.publish(wire.string(json.dumps({"text": u.text, "duration_s": round(u.t_end - u.t_start, 3)})))

    def run(self, stop: threading.Event) -> None:
        from .remote import SOURCE_STAMPS

        while not stop.is_set():
            if self.world is not None:
                self._play()
                stop.wait(1 / 30)
                continue
            try:
                frame = self.camera.read()
            except (StaleFrame, FrameTimeout):
                continue
            people = [s.to_base(frame.T_base_cam).to_dict() for s in self.pose.estimate(frame)]
            self._pub.publish(wire.string(json.dumps({"stamp": SOURCE_STAMPS.get(frame, time.time()), "people": people})))
            self.estimated += 1

    def summary(self) -> dict:
        out = super().summary()
        out["estimated"] = self.estimated
        if self.world is None:
            out.update(frames_complete=self.camera.completed, frames_superseded=self.camera.superseded)
        return out

    def close(self) -> None:
        try:
            for part in (getattr(self, "world", None), getattr(self, "camera", None), getattr(self, "pose", None)):
                if part is not None:
                    part.close()
        finally:
            super().close()


# -- perception ---------------------------------------------------------------------------------------
class PerceptionNode(Node):
    """The segmentation stage on its own host (SAM on a GPU, say): it keeps the camera node's last
    frames and segments the one a request names, leaving out the request's boxes (the arm's links,
    the held object). Γ is built by the planner node from the masks."""

    kind = "perception"

    def start(self) -> PerceptionNode:
        from ..perception.segmentation import SEGMENTERS, SegmenterConfig
        from ..registry import build_with_options, resolve_backend
        from .remote import ZenohCamera

        cell = self.cell
        self.segmenter = build_with_options(resolve_backend(SEGMENTERS, "segmenter", cell.backends.segmenter),
                                            cell.options.get("segmenter", {}), f"{cell.source}: segmenter.options",
                                            SegmenterConfig)
        bus = self.open_bus()
        self.camera = ZenohCamera(bus, clock=time.monotonic, timeout_s=0.5, keep=90).open()  # 3 s at 30 FPS
        self._result = bus.publisher(topics.SEGMENT_RESULT.name, topics.SEGMENT_RESULT.typename)
        self._masks = bus.publisher(topics.SEGMENT_MASKS.name, topics.SEGMENT_MASKS.typename)
        self._requests: list = []
        self._cond = threading.Condition()
        bus.subscribe(topics.SEGMENT_REQUEST.name, topics.SEGMENT_REQUEST.typename, self._on_request)
        self.segmented = 0
        self.segment_ms: list[float] = []
        return self

    def _on_request(self, msg, att, received) -> None:
        with self._cond:
            self._requests.append(msg.data)
            self._cond.notify_all()

    def handle(self, text: str) -> None:
        """Answer one request (masks, then the result), or the result with its error."""
        from .remote import pack_masks

        rid = None
        try:
            req = json.loads(text)
            rid, stamp = str(req["id"]), float(req["stamp"])
            boxes = [(lo, hi) for lo, hi in req.get("exclude_boxes") or []]
            self._result.publish(wire.string(json.dumps({"id": rid, "status": "working", "error": None})))
            frame = self.camera.frame_at(stamp, 1.0)
            if frame is None:  # not received (this node started after it) or no longer kept: ask again
                self._result.publish(wire.string(json.dumps({
                    "id": rid, "retry": True,
                    "error": f"no camera frame of stamp {stamp:.3f} here (the last {self.camera.keep} are kept)"})))
                return
            t0 = time.perf_counter()
            masks = self.segmenter.segment(frame, exclude_boxes=boxes)
            ms = (time.perf_counter() - t0) * 1000.0
        except (ValueError, KeyError, TypeError, NvpHriError) as exc:
            self._result.publish(wire.string(json.dumps({"id": rid, "error": f"{type(exc).__name__}: {exc}"})))
            return
        self._masks.publish(pack_masks(masks, frame.shape, rid))
        table = getattr(self.segmenter, "table_height", None)
        self._result.publish(wire.string(json.dumps({"id": rid, "masks": len(masks), "segment_ms": round(ms, 3),
                                                     "table_height": None if table is None else float(table),
                                                     "error": None})))
        self.segmented += 1
        self.segment_ms.append(ms)

    def run(self, stop: threading.Event) -> None:
        while not stop.is_set():
            with self._cond:
                if not self._requests:
                    self._cond.wait(0.05)
                    continue
                text = self._requests.pop(0)
            self.handle(text)

    def summary(self) -> dict:
        out = super().summary()
        out.update(segmented=self.segmented, frames_seen=self.camera.completed)
        return out

    def close(self) -> None:
        try:
            if getattr(self, "camera", None) is not None:
                self.camera.close()
        finally:
            super().close()


# -- speech -------------------------------------------------------------------------------------------
class SpeechNode(Node):
    """The speech stage next to the microphone: the cell's listener, started anew with every
    command sequence (a ``scene`` event of the loop), its utterances published as they end."""

    kind = "speech"

    def start(self) -> SpeechNode:
        from ..config import build_stage
        from ..errors import ConfigError

        if self.cell.backends.camera == "sim":
            raise ConfigError(f"{self.cell.source}: in the simulated cell the operator's voice comes from the "
                              "posture node (it plays the simulated operator); run no speech node")
        self._t0 = time.monotonic()
        self.listener = build_stage("asr", self.cell, _context(self.cell, None, clock=self.now))
        bus = self.open_bus()
        self._pub = bus.publisher(topics.UTTERANCE.name, topics.UTTERANCE.typename)
        self._listen = threading.Event()
        bus.subscribe(topics.EVENTS.name, topics.EVENTS.typename, self._on_event)
        self.heard = 0
        return self

    def now(self) -> float:
        return time.monotonic() - self._t0

    def _on_event(self, msg, att, received) -> None:
        try:
            kind = json.loads(msg.data).get("kind")
        except (ValueError, AttributeError):
            return
        if kind == "scene":  # the loop listens from now: a new command sequence
            self._listen.set()

    def run(self, stop: threading.Event) -> None:
        while not stop.is_set() and self.listener.more():
            if self._listen.is_set():
                self._listen.clear()
                self.listener.listen(self.now())
            for u in self.listener.poll(self.now()):
                self._pub.publish(wire.string(json.dumps({"text": u.text, "duration_s": round(u.t_end - u.t_start, 3)})))
                self.heard += 1
            stop.wait(1 / 30)
        if not self.listener.more():
            self.say(f"{self.listener.ended}; the node ends")

    def summary(self) -> dict:
        out = super().summary()
        out["heard"] = self.heard
        return out

    def close(self) -> None:
        try:
            if getattr(self, "listener", None) is not None:
                self.listener.close()
        finally:
            super().close()


# -- robot --------------------------------------------------------------------------------------------
class RobotNode(Node):
    """The robot stage behind its own checks (see the module docstring)."""

    kind = "robot"

    def __init__(self, cell, log=sys.stderr, state_rate_hz: float = 30.0):
        super().__init__(cell, log)
        self.state_period = 1.0 / float(state_rate_hz)
        self.refused: list[str] = []
        self.executed = 0
        self.holding_still: str | None = None
        self._busy: str | None = None
        self._scene = None  # (scene_id, Scene, epoch stamp)

    def start(self) -> RobotNode:
        from ..config import build_stage
        from ..safety.envelope import Envelope

        self.world = _world(self.cell)
        self.envelope = Envelope(self.cell.envelope)
        context = _context(self.cell, self.world, self.envelope)
        self.robot = self.world.arm if self.world is not None else build_stage("robot", self.cell, context)
        if self.world is not None:
            self.robot.envelope = self.envelope
        self.robot.connect()
        bus = self.open_bus()
        self._state_pub = bus.publisher(topics.ROBOT_STATE.name, topics.ROBOT_STATE.typename)
        self._joints_pub = bus.publisher(topics.JOINT_STATES.name, topics.JOINT_STATES.typename, topics.JOINT_STATES.qos)
        self._result_pub = bus.publisher(topics.EXECUTION.name, topics.EXECUTION.typename)
        self._world_pub = (bus.publisher(topics.SIM_WORLD.name, topics.SIM_WORLD.typename)
                           if self.world is not None else None)
        self._world_sent = 0.0
        self._plans: list = []
        self._cond = threading.Condition()
        bus.subscribe(topics.SCENE.name, topics.SCENE.typename, self._on_scene)
        bus.subscribe(topics.PLAN.name, topics.PLAN.typename, self._on_plan)
        bus.subscribe(topics.ROBOT_COMMAND.name, topics.ROBOT_COMMAND.typename, self._on_command)
        bus.subscribe(topics.SKELETONS.name, topics.SKELETONS.typename, self._on_skeletons)
        self.watch = NodeWatch(bus, self._on_node)
        return self

    # -- what arrives -----------------------------------------------------------------------------
    def _on_node(self, name: str, alive: bool) -> None:
        if name == self.bus.node_name or name not in topics.NODE_NAMES.values():
            return  # only the system's own nodes count (a probe, a bag recorder, a rogue do not)
        if not alive:
            self.holding_still = f"node {name} is gone"
            self.robot.stop()  # hold still: nothing runs without the nodes it was planned with
            self.say(f"{name} is gone: holding still")
        else:
            missing = [n for n in topics.NODE_NAMES.values() if self.watch.seen(n) and not self.watch.alive(n)
                       and n != self.bus.node_name]
            self.holding_still = f"node {missing[0]} is gone" if missing else None
            self.say(f"{name} is up" + (f"; still holding: {self.holding_still}" if self.holding_still else ""))

    def _on_scene(self, msg, att, received) -> None:
        from ..scene import Scene

        try:
            data = json.loads(msg.data)
            self._scene = (str(data["scene_id"]), Scene.from_dict(data["scene"], topics.SCENE.name), att.source_time)
        except (ValueError, KeyError, TypeError) as exc:
            self.say(f"scene dropped: {exc}")

    def _on_skeletons(self, msg, att, received) -> None:
        from ..posture.skeleton import Skeleton

        try:
            people = json.loads(msg.data).get("people") or []
            if people:
                skel = Skeleton.from_dict(people[0], topics.SKELETONS.name)
                if skel.frame == "base":
                    self.envelope.set_person(skel.joints)
        except (ValueError, KeyError, TypeError, AttributeError, NvpHriError):
            pass

    def _on_command(self, msg, att, received) -> None:
        try:
            command = json.loads(msg.data).get("command")
        except (ValueError, AttributeError):
            return
        if command == "stop":
            self.robot.stop()
        elif command == "resume" and self.holding_still is None:
            self.robot.resume()

    def _on_plan(self, msg, att, received) -> None:
        if self._busy is not None:  # one plan at a time: nothing queues up behind a motion
            self._refuse(_request_id(msg.data), f"busy with plan {self._busy}")
            return
        with self._cond:
            self._plans.append((msg.data, received))
            self._cond.notify_all()

    def _refuse(self, rid: str | None, why: str) -> None:
        self.refused.append(why)
        self.say(f"plan refused: {why}")
        self._result_pub.publish(wire.string(json.dumps({"id": rid, "ok": False, "refused": why})))

    # -- the checks -------------------------------------------------------------------------------
    def check(self, text: str):
        """(request id, CheckedPlan) for a plan request the node's own checks pass; raises
        :class:`~nvp_hri.errors.ExecutionError` with the reason otherwise. Nothing in the message but
        the plan and the scene id is used: the scene is the node's own copy, the state the robot's."""
        from ..actions import Plan
        from ..errors import ExecutionError
        from ..robots.base import body_reach
        from ..safety.crosscheck import CrossCheckConfig, approve, cross_check

        d = self.cell.distributed
        try:
            req = json.loads(text)
            rid = str(req["id"])
            plan = Plan.from_dict(req["plan"])
        except (ValueError, KeyError, TypeError, NvpHriError) as exc:
            raise ExecutionError(f"not a plan request: {exc}") from None
        if self.holding_still:
            raise ExecutionError(f"holding still: {self.holding_still}")
        deadline = time.monotonic() + 1.0  # the scene is published just before the plan
        while (self._scene is None or self._scene[0] != req.get("scene_id")) and time.monotonic() < deadline:
            time.sleep(0.01)
        if self._scene is None:
            raise ExecutionError("no scene received from the planner node")
        scene_id, scene, stamp = self._scene
        if req.get("scene_id") != scene_id:
            raise ExecutionError(f"the plan names scene {req.get('scene_id')!r}, the newest here is {scene_id!r}")
        if time.time() - stamp > d.scene_max_age_s:
            raise ExecutionError(f"the scene is {time.time() - stamp:.0f} s old (limit {d.scene_max_age_s:.0f} s)")
        age = req.get("target_age_s")
        if age is not None and (not isinstance(age, (int, float)) or age > d.target_max_age_s):
            raise ExecutionError(f"the target was locked {age} s ago (limit {d.target_max_age_s:.0f} s)")
        state = self.robot.state()
        held = None
        if getattr(self.robot, "held_body", None) is not None or state.held is not None:
            held = req.get("start_held")
            if not isinstance(held, int) or not 0 <= held < len(scene.objects):
                raise ExecutionError("the arm holds an object the plan request does not place in the scene")
        env = self.cell.envelope
        config = CrossCheckConfig(home_tcp=self.cell.home_tcp, workspace_min=env.workspace_min,
                                  workspace_max=env.workspace_max)
        keep_out = (*self.envelope.config.keep_out, *self.envelope.person_boxes)
        verdict = cross_check(plan, scene, state.tcp, config, state.yaw_deg, start_tilt_deg=state.tilt_deg,
                              start_quat=state.quat, held=held, start_joints=state.joints, keep_out=keep_out)
        if not verdict.ok:
            raise ExecutionError("the cross-check on this node's scene failed: " + "; ".join(verdict.reasons()[:3]))
        reach = self.robot.check_reachable(plan, scene)
        if reach:
            raise ExecutionError("unreachable: " + "; ".join(f"step {i}: {why}" for i, why in reach[:3]))
        checked = approve(plan, verdict, scene, state.tcp, held)
        v = self.envelope.check(plan, state.tcp, state.tcp, self.robot.home_tcp, body_reach=body_reach(verdict))
        if not v.ok:
            raise ExecutionError("outside the envelope: " + "; ".join(v.reasons[:3]))
        return rid, checked

    def _handle(self, text: str, received: float) -> None:
        from ..errors import ExecutionError

        try:
            rid, checked = self.check(text)
        except (ExecutionError, NvpHriError) as exc:
            self._refuse(_request_id(text), str(exc))
            return
        self._busy = rid
        try:
            # No resume here: a stop (the operator's, a lost node's) holds until the planner node's
            # next finished command resumes the arm.
            run = self.robot.start(checked)
            while not run.done:
                if self.holding_still:
                    self.robot.stop()
                run.wait(0.02)
            result = run.wait()
        except (ExecutionError, NvpHriError) as exc:
            self._busy = None
            self._refuse(rid, str(exc))
            return
        self.executed += 1
        if self.world is not None:
            self.robot_events.extend(result.events)
        out = result.to_dict()
        if result.first_command_wall is not None:  # epoch seconds: the planner node is another process
            out["first_command_epoch"] = time.time() - (time.perf_counter() - result.first_command_wall)
        self._busy = None
        self._publish_state()
        self._result_pub.publish(wire.string(json.dumps({"id": rid, "ok": result.ok, "refused": None, "result": out},
                                                        default=str)))

    def _publish_state(self) -> None:
        from .remote import robot_state_dict

        st = self.robot.state()
        d = robot_state_dict(st)
        d.update(busy=self._busy, holding_still=self.holding_still, stamp=time.time())
        if getattr(self.robot, "held_body", None) is not None and d["held"] is None:
            d["held"] = -1  # something is held; its Γ index is the planner's to say
        self._state_pub.publish(wire.string(json.dumps(d)))
        if self._world_pub is not None and time.monotonic() - self._world_sent > 0.1:
            self._world_pub.publish(wire.string(json.dumps(world_state(self.world))))
            self._world_sent = time.monotonic()
        if st.joints is not None:
            self._joints_pub.publish(wire.joint_state(
                ("shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint", "wrist_1_joint", "wrist_2_joint",
                 "wrist_3_joint"), st.joints))

    def run(self, stop: threading.Event) -> None:
        self.robot_events: list = []
        worker_jobs: list = []

        def worker():
            while not stop.is_set():
                with self._cond:
                    if not self._plans:
                        self._cond.wait(0.05)
                        continue
                    text, received = self._plans.pop(0)
                self._handle(text, received)

        t = threading.Thread(target=worker, name="robot-node-plans", daemon=True)
        t.start()
        worker_jobs.append(t)
        while not stop.is_set():
            try:
                self._publish_state()
            except NvpHriError as exc:
                self.say(f"state: {exc}")
            stop.wait(self.state_period)
        self.robot.stop()
        t.join(timeout=5)

    def summary(self) -> dict:
        out = super().summary()
        out.update(executed=self.executed, refused=self.refused)
        if self.world is not None:
            from ..planning.base import PlannerConfig
            from ..sim.judge import judge_run

            w = self.world
            ok, criteria = judge_run(w.scenario, w.cell, w.arm, w.roles, getattr(self, "robot_events", []),
                                     PlannerConfig())
            out.update(scenario=w.scenario.name, seed=w.seed, success=bool(ok), criteria=criteria)
        return out

    def close(self) -> None:
        try:
            if getattr(self, "world", None) is not None:
                self.world.close()
            elif getattr(self, "robot", None) is not None:
                self.robot.disconnect()
        finally:
            super().close()


# -- view -------------------------------------------------------------------------------------------
GRASPABLE, OBSTACLE = (0.1, 0.8, 0.2, 0.5), (1.0, 0.55, 0.1, 0.5)
HIGHLIGHT, LOCKED, PATH, STATUS = (1.0, 0.9, 0.1, 0.6), (1.0, 0.2, 0.2, 0.7), (0.0, 0.85, 0.95, 1.0), (1.0, 1.0, 1.0, 1.0)


class ViewNode(Node):
    """What the paper showed in RViz, for RViz 2: from the loop's events, Γ's boxes (green graspable,
    orange obstacles) with their indices, the highlighted target, the locked targets, the planned TCP
    path and a line of status (waiting for a node, a stop, a refusal), as one
    ``visualization_msgs/msg/MarkerArray`` on ``/nvp_hri/markers`` (DELETEALL, then every marker)."""

    kind = "view"

    def start(self) -> ViewNode:
        bus = self.open_bus()
        self._pub = bus.publisher(topics.MARKERS.name, topics.MARKERS.typename)
        self._inbox: list = []
        self._cond = threading.Condition()
        bus.subscribe(topics.EVENTS.name, topics.EVENTS.typename, self._on_event)
        self.scene, self.highlight, self.locked, self.path, self.status = None, None, [], [], ""
        self.published = 0
        return self

    def _on_event(self, msg, att, received) -> None:
        with self._cond:
            self._inbox.append(msg.data)
            self._cond.notify_all()

    def observe(self, e: dict) -> bool:
        """Take one event of the loop; whether the picture changed."""
        from ..scene import Scene

        kind, data = e.get("kind"), e.get("data") or {}
        if kind == "scene" and isinstance(data.get("scene"), dict):
            self.scene = Scene.from_dict(data["scene"], f"{topics.EVENTS.name} scene")
            self.highlight, self.locked, self.path, self.status = None, [], [], "listening"
        elif kind in ("frame", "target"):
            if data.get("target") == self.highlight:
                return False
            self.highlight = data.get("target")
        elif kind == "approval" and data.get("target") is not None:
            self.locked.append(int(data["target"]))
        elif kind == "plan":
            steps = (data.get("plan") or {}).get("steps") or []
            self.path = [s["position"] for s in steps if s.get("action") == "move" and "position" in s]
            self.status = "plan passed the cross-check" if data.get("ok") else f"refused: {data.get('refused')}"
        elif kind == "waiting":
            self.status = f"waiting: {data.get('reason')}"
        elif kind == "stop":
            self.status = f"stopped: {data.get('reason') or 'stop word'}"
        elif kind == "execution":
            r = data.get("result") or {}
            self.status = "done" if r.get("ok") else f"the arm stopped: {r.get('failure')}"
        else:
            return False
        return True

    def markers(self):
        """The MarkerArray of the picture now (base frame)."""
        out = [wire.marker("", 0, 1, (0, 0, 0, 0), action=3)]  # delete all, then the picture
        objects = self.scene.objects if self.scene is not None else ()
        for o in objects:
            c, size = o.box_center, o.size
            out.append(wire.marker("gamma", o.index, 1, GRASPABLE if o.graspable else OBSTACLE, c, size))
            out.append(wire.marker("labels", o.index, 9, STATUS, (c[0], c[1], o.top + 0.04), (0, 0, 0.04),
                                   text=str(o.index)))
            if o.index == self.highlight or o.index in self.locked:
                out.append(wire.marker("locked" if o.index in self.locked else "highlight", o.index, 1,
                                       LOCKED if o.index in self.locked else HIGHLIGHT, c, size + 0.03))
        if len(self.path) >= 2:
            out.append(wire.marker("path", 0, 4, PATH, scale=(0.01, 0, 0), points=self.path))
        if self.status:
            out.append(wire.marker("status", 0, 9, STATUS, (0.4, 0.0, 0.6), (0, 0, 0.05), text=self.status))
        return wire.marker_array(out)

    def run(self, stop: threading.Event) -> None:
        while not stop.is_set():
            with self._cond:
                if not self._inbox:
                    self._cond.wait(0.05)
                    continue
                inbox, self._inbox = self._inbox, []
            changed = False
            for text in inbox:
                try:
                    changed |= self.observe(json.loads(text))
                except (ValueError, TypeError, KeyError, NvpHriError) as exc:
                    self.say(f"event dropped: {exc}")
            if changed:
                self._pub.publish(self.markers())
                self.published += 1

    def summary(self) -> dict:
        out = super().summary()
        out["published"] = self.published
        return out


NODE_CLASSES = {"view": ViewNode, "camera": CameraNode, "posture": PostureNode, "perception": PerceptionNode, "speech": SpeechNode,
                "robot": RobotNode}
