"""``camera = "rosbag"``: a ROS 1 ``.bag`` of a RealSense played back as RGB-D frames, without ROS.

The bag is what ``rosbag record`` writes from ``realsense2_camera`` (launched with
``align_depth:=true``); the defaults are that driver's topic names, as for ``camera = "ros"``:
``/camera/color/image_raw`` (rgb8/bgr8/...), ``/camera/aligned_depth_to_color/image_raw``
(16UC1 millimetres or 32FC1 metres, aligned pixel for pixel to the colour image) and
``/camera/color/camera_info``. It is read with the pure-Python ``rosbags`` package
(``pip install 'nvp-hri[ros]'``) and its ROS 1 Noetic typestore; message types the typestore lacks
(``tf2_msgs/TFMessage``) are taken from the definitions stored in the bag.

Pairing: every colour image is paired with the depth image and the camera info whose header stamps
are nearest to its own, each within ``slop_s`` seconds; a colour image without both is dropped
(counted in :attr:`RosbagCamera.dropped`), as is one not stamped after the last delivered. The bag is
streamed in recording order, a few frames of look-ahead at a time, so a bag of any length plays in
bounded memory.

Frames: intrinsics and distortion come from each frame's ``CameraInfo`` (pixels, of the aligned
depth image); ``T_base_cam`` (camera optical frame -> robot base frame, metres) from the cell file's
``[camera] T_base_cam`` or, without one, from the bag's ``/tf_static`` and ``/tf``: the chain
``base_frame`` <- the camera info's ``frame_id``, composed through intermediate frames, with each
``/tf`` edge at its latest value recorded before the colour image (its first value for images
recorded before it), as the live camera looks up the latest TF.
Timestamps are seconds since the first delivered frame's header stamp (recording-relative, always
increasing); a frame's key is its colour image's index in the colour topic (0-based).

Errors: the bag missing or not a ROS 1 bag is an :class:`~nvp_hri.errors.InputFileError` naming
the file; a topic the bag lacks, a topic of the wrong message type or a missing TF chain is a
:class:`~nvp_hri.errors.CameraError` (listing the bag's topics, or saying to give
``camera.T_base_cam``); a message the pipeline cannot use (a depth encoding other than 16UC1/32FC1,
a zero K, sizes that disagree) is the CameraError of :mod:`nvp_hri.ros.convert` naming the topic;
:class:`~nvp_hri.errors.EndOfStream` after the last frame.
"""

from __future__ import annotations

import os
import time
from collections import deque
from pathlib import Path

import numpy as np

from ...errors import CameraError, ConfigError, DependencyMissing, EndOfStream, InputFileError
from ..frame import RGBDFrame
from .base import Camera
from .ros import COLOR_TOPIC, DEPTH_TOPIC, INFO_TOPIC

#: The TF topics searched for ``T_base_cam`` (static first).
TF_STATIC_TOPIC = "/tf_static"
TF_TOPIC = "/tf"
IMAGE_TYPE = "sensor_msgs/msg/Image"
INFO_TYPE = "sensor_msgs/msg/CameraInfo"
#: ns of bag (receive) time after a colour image by which its depth and info must have been
#: recorded; past it the colour image is paired with what has come (or dropped).
_LOOKAHEAD_NS = 1_000_000_000


def _import_rosbags():
    try:
        from rosbags.rosbag1 import Reader, ReaderError
        from rosbags.serde import SerdeError
        from rosbags.typesys import Stores, TypesysError, get_types_from_msg, get_typestore
    except ImportError as exc:
        raise DependencyMissing(f"camera 'rosbag' reads .bag files with the rosbags package: "
                                f"pip install 'nvp-hri[ros]' (import failed: {exc})") from None
    return Reader, ReaderError, SerdeError, Stores, TypesysError, get_types_from_msg, get_typestore


def _stamp_ns(msg) -> int:
    """A rosbags message's header stamp in nanoseconds."""
    stamp = msg.header.stamp
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def _frame_id(name: str) -> str:
    return str(name).lstrip("/")  # tf2 ignores a leading slash


class _TfTree:
    """Transforms between named frames, from TF messages: child -> (parent, T_parent_child)."""

    def __init__(self) -> None:
        self.edges: dict[str, tuple[str, np.ndarray]] = {}
        self.version = 0

    def add(self, msg) -> set[str]:
        """Add a ``tf2_msgs/TFMessage``'s transforms (newer values replace older); the children set."""
        from ...ros.convert import transform_matrix

        children = set()
        for tf in msg.transforms:
            t, q = tf.transform.translation, tf.transform.rotation
            try:
                T = transform_matrix((t.x, t.y, t.z), (q.x, q.y, q.z, q.w))
            except ValueError:  # a zero quaternion: not a transform
                continue
            child = _frame_id(tf.child_frame_id)
            self.edges[child] = (_frame_id(tf.header.frame_id), T)
            children.add(child)
        if children:
            self.version += 1
        return children

    def _to_root(self, frame: str) -> tuple[list[str], list[np.ndarray]]:
        """The frames from ``frame`` up to its root, and T_ancestor_frame for each."""
        chain, Ts, T = [frame], [np.eye(4)], np.eye(4)
        while frame in self.edges:
            parent, T_parent_child = self.edges[frame]
            if parent in chain:  # a cycle: stop at it
                break
            T = T_parent_child @ T
            chain.append(parent)
            Ts.append(T)
            frame = parent
        return chain, Ts

    def lookup(self, target: str, source: str) -> tuple[np.ndarray, set[str]] | None:
        """(T_target_source, the edges used), or None when the two frames are not connected."""
        up_s, T_s = self._to_root(source)
        up_t, T_t = self._to_root(target)
        index_t = {f: i for i, f in enumerate(up_t)}
        for i, frame in enumerate(up_s):
            if frame in index_t:  # the nearest common ancestor
                j = index_t[frame]
                return np.linalg.inv(T_t[j]) @ T_s[i], set(up_s[:i]) | set(up_t[:j])
        return None


class RosbagCamera(Camera):
    """Plays the camera topics of a ROS 1 bag (see the module docstring); EndOfStream after the last.

    bag: the ``.bag`` file.
    color_topic, depth_topic, info_topic: the colour image, the depth image aligned to it and the
        colour camera's info (realsense2_camera's names by default).
    T_base_cam: camera optical frame -> robot base frame (4x4, metres), or None to take it from the
        bag's TF: ``base_frame`` <- the camera info's frame_id.
    realtime: 0 hands frames out as fast as they are read; r > 0 paces them as recorded, r times
        faster (a read waits until the frame's time since the first read, scaled by 1 / r).
    slop_s: seconds within which colour, depth and info header stamps pair up.
    """

    name = "rosbag"

    def __init__(self, bag: str | os.PathLike, color_topic: str = COLOR_TOPIC, depth_topic: str = DEPTH_TOPIC,
                 info_topic: str = INFO_TOPIC, T_base_cam=None, base_frame: str = "base_link",
                 realtime: float = 0.0, slop_s: float = 0.02):
        super().__init__()
        if not isinstance(bag, (str, os.PathLike)) or not str(bag):
            raise ConfigError(f"RosbagCamera.bag: expected the path of a .bag file, got {bag!r}")
        self.bag = Path(bag)
        for name, topic in (("color_topic", color_topic), ("depth_topic", depth_topic), ("info_topic", info_topic)):
            if not isinstance(topic, str) or not topic.strip("/ "):
                raise ConfigError(f"RosbagCamera.{name}: expected a topic name, got {topic!r}")
        self.topics = (color_topic, depth_topic, info_topic)
        if not isinstance(base_frame, str) or not base_frame.strip("/ "):
            raise ConfigError(f"RosbagCamera.base_frame: expected a TF frame name, got {base_frame!r}")
        self.base_frame = base_frame
        if isinstance(realtime, bool) or not isinstance(realtime, (int, float)) or not 0 <= realtime < 1e6:
            raise ConfigError(f"RosbagCamera.realtime: expected a pace >= 0 (0: as fast as read), got {realtime!r}")
        self.realtime = float(realtime)
        if isinstance(slop_s, bool) or not isinstance(slop_s, (int, float)) or not 0 < slop_s <= 10:
            raise ConfigError(f"RosbagCamera.slop_s: expected seconds in (0, 10], got {slop_s!r}")
        self.slop_s = float(slop_s)
        if T_base_cam is None:
            self.T_base_cam = None
        else:
            try:
                T = np.asarray(T_base_cam, dtype=float)
            except (TypeError, ValueError):
                T = None
            if T is None or T.shape != (4, 4) or not np.all(np.isfinite(T)):
                raise ConfigError("RosbagCamera.T_base_cam: expected a finite 4x4 matrix (camera optical frame -> "
                                  "robot base frame, metres)")
            self.T_base_cam = T
        #: Colour images dropped so far: no depth or info within slop_s, or not stamped after the last.
        self.dropped = 0
        #: The bag's topics -> message type (after open).
        self.bag_topics: dict[str, str] = {}
        self._reader = None
        self._stream = None
        self._cell_intrinsics = (None, "")

    @classmethod
    def from_cell(cls, cell_file, context=None) -> RosbagCamera:
        """From a cell file's ``[camera.options]``: ``bag`` (relative to the cell file's folder), the
        topics, ``base_frame``, ``realtime``, ``slop_s``. The cell's ``camera.T_base_cam``, when given,
        replaces the bag's TF; its ``intrinsics``, when given, must be the bag's (checked on open)."""
        from ...registry import build_with_options

        opts = dict(cell_file.options.get("camera", {}))
        if "bag" not in opts:
            raise ConfigError(f"{cell_file.source}: camera.options.bag: the .bag file is missing")
        bag = opts.pop("bag")
        if not isinstance(bag, str) or not bag:
            raise ConfigError(f"{cell_file.source}: camera.options.bag: expected a path, got {bag!r}")
        path = Path(bag)
        if not path.is_absolute():
            path = Path(cell_file.source).parent / path
        cam = build_with_options(cls, opts, f"{cell_file.source}: camera.options", bag=path,
                                 T_base_cam=cell_file.T_base_cam)
        cam._cell_intrinsics = (cell_file.intrinsics, cell_file.source)
        return cam

    # -- open / close --------------------------------------------------------------------------------
    def _open_impl(self) -> None:
        Reader, ReaderError, SerdeError, Stores, TypesysError, get_types_from_msg, get_typestore = _import_rosbags()
        self._ReaderError, self._SerdeError = ReaderError, SerdeError
        if not self.bag.exists():
            raise InputFileError(f"{self.bag}: bag file not found")
        if not self.bag.is_file():
            raise InputFileError(f"{self.bag}: not a file (camera 'rosbag' plays a ROS 1 .bag file, "
                                 "not a ROS 2 bag folder)")
        reader = Reader(self.bag)
        try:
            reader.open()
        except (ReaderError, OSError) as exc:
            raise InputFileError(f"{self.bag}: not a readable ROS 1 bag ({exc})") from None
        try:
            self._reader = reader
            self._typestore = get_typestore(Stores.ROS1_NOETIC)
            self._get_types, self._TypesysError = get_types_from_msg, TypesysError
            self._setup()
        except BaseException:
            self._reader = None
            reader.close()
            raise

    def _setup(self) -> None:
        reader = self._reader
        by_topic: dict[str, list] = {}
        for conn in reader.connections:
            by_topic.setdefault(conn.topic, []).append(conn)
        counts = {t: info.msgcount for t, info in reader.topics.items()}
        self.bag_topics = {t: conns[0].msgtype for t, conns in sorted(by_topic.items())}
        listed = ", ".join(f"{t} ({m}, {counts.get(t, 0)} messages)" for t, m in self.bag_topics.items()) or "none"

        def topic(name: str, msgtype: str) -> str:
            found = name if name in by_topic else "/" + name.strip("/")
            if found not in by_topic:
                raise CameraError(f"camera 'rosbag': {self.bag} has no topic {name!r}; its topics: {listed} "
                                  "(name the right ones in camera.options: color_topic, depth_topic, info_topic)")
            have = by_topic[found][0].msgtype
            if have != msgtype:
                raise CameraError(f"camera 'rosbag': {self.bag}: {found} is {have}, expected {msgtype}")
            if not counts.get(found):
                raise CameraError(f"camera 'rosbag': {self.bag}: {found} has no messages")
            return found

        color, depth, info = (topic(self.topics[0], IMAGE_TYPE), topic(self.topics[1], IMAGE_TYPE),
                              topic(self.topics[2], INFO_TYPE))
        self._bag_names = (color, depth, info)
        self._conns = [c for t in dict.fromkeys((color, depth, info)) for c in by_topic[t]]
        self._tf_conns = {t: by_topic.get(t, []) for t in (TF_STATIC_TOPIC, TF_TOPIC)}
        tf_conns = self._tf_conns[TF_STATIC_TOPIC] + self._tf_conns[TF_TOPIC] if self.T_base_cam is None else []
        for conn in self._conns + tf_conns:
            self._register(conn)

        first_info = self._deserialize(next(self._messages(by_topic[info]))[2], info, INFO_TYPE)
        want, source = self._cell_intrinsics
        if want is not None:
            from ...ros.convert import camera_info_to_intrinsics

            have, _ = camera_info_to_intrinsics(first_info, info)
            if want != have:
                raise ConfigError(f"{source}: camera.intrinsics: {want} differs from the camera info of {self.bag} "
                                  f"({have}); leave it out to use the bag's")

        self._tf = _TfTree()
        self._T_cache: dict[str, tuple[int, np.ndarray, set[str]]] = {}
        if self.T_base_cam is None:
            camera_frame = first_info.header.frame_id
            if not camera_frame:
                raise CameraError(f"camera 'rosbag': {info} in {self.bag} has no header.frame_id to look up in TF; "
                                  "give camera.T_base_cam")
            for conn, _, raw in self._messages(self._tf_conns[TF_STATIC_TOPIC]):
                self._tf.add(self._deserialize(raw, TF_STATIC_TOPIC, conn.msgtype))
            if self._tf.lookup(_frame_id(self.base_frame), _frame_id(camera_frame)) is None:
                # The chain needs /tf: its first values, read only as far as the chain needs.
                for conn, _, raw in self._messages(self._tf_conns[TF_TOPIC]):
                    self._tf.add(self._deserialize(raw, TF_TOPIC, conn.msgtype))
                    if self._tf.lookup(_frame_id(self.base_frame), _frame_id(camera_frame)) is not None:
                        break
            self._transform(camera_frame)  # a missing chain fails the open, not the first read

        self.dropped = 0
        self._first_stamp: int | None = None
        self._last_stamp: int | None = None
        self._started: float | None = None
        self._delivered = 0
        self._stream = self._triples()

    def _close_impl(self) -> None:
        if self._stream is not None:
            self._stream.close()
            self._stream = None
        if self._reader is not None:
            reader, self._reader = self._reader, None
            try:
                reader.close()
            except Exception:  # noqa: BLE001 - already closed: nothing to release
                pass

    # -- reading the bag -----------------------------------------------------------------------------
    def _register(self, conn) -> None:
        """Make ``conn``'s message type known to the typestore (from the bag's definition if need be)."""
        if conn.msgtype in self._typestore.fielddefs:
            return
        try:
            self._typestore.register(self._get_types(conn.msgdef.data, conn.msgtype))
        except (self._TypesysError, ValueError, KeyError) as exc:
            raise CameraError(f"camera 'rosbag': {self.bag}: {conn.topic}: cannot use the bag's definition of "
                              f"{conn.msgtype} ({exc})") from None

    def _messages(self, connections):
        """(connection, bag time ns, raw bytes) in recording order; nothing for no connections."""
        if not connections:
            return
        try:
            yield from self._reader.messages(connections=connections)
        except self._ReaderError as exc:
            raise CameraError(f"camera 'rosbag': {self.bag}: damaged bag ({exc})") from None

    def _deserialize(self, raw, topic: str, msgtype: str):
        try:
            return self._typestore.deserialize_ros1(raw, msgtype)
        except (self._SerdeError, ValueError, KeyError) as exc:
            raise CameraError(f"{topic}: a message that is not a valid {msgtype} ({exc})") from None

    def _transform(self, camera_frame: str) -> np.ndarray:
        """T_base_cam: the cell's, or the bag's TF chain base_frame <- camera_frame as of now."""
        if self.T_base_cam is not None:
            return self.T_base_cam
        cached = self._T_cache.get(camera_frame)
        if cached is not None and cached[0] == self._tf.version:
            return cached[1]
        found = self._tf.lookup(_frame_id(self.base_frame), _frame_id(camera_frame))
        if found is None:
            raise CameraError(f"camera 'rosbag': no TF from {self.base_frame!r} to the camera's {camera_frame!r} in "
                              f"{self.bag}'s {TF_STATIC_TOPIC} or {TF_TOPIC}; give camera.T_base_cam")
        self._T_cache[camera_frame] = (self._tf.version, found[0], found[1])
        return found[0]

    def _triples(self):
        """(colour index, colour, depth, info) messages in recording order, paired by header stamp."""
        color_t, depth_t, info_t = self._bag_names
        slop = int(round(self.slop_s * 1e9))
        colours: deque = deque()  # (bag time, index, stamp, msg)
        others = {depth_t: deque(), info_t: deque()}  # (stamp, msg)
        newest = {depth_t: -1 << 62, info_t: -1 << 62}
        tf_conns = self._tf_conns[TF_TOPIC] if self.T_base_cam is None else []
        tf_pending: deque = deque()  # (bag time, connection, raw) of /tf messages not applied yet
        index = 0

        def ready(bag_time: int | None) -> bool:
            bag_t, _, stamp, _ = colours[0]
            if bag_time is None or bag_time - bag_t > _LOOKAHEAD_NS:
                return True
            return all(newest[t] > stamp + slop for t in others)

        def pair():
            bag_t, i, stamp, colour = colours.popleft()
            while tf_pending and tf_pending[0][0] <= bag_t:  # TF as recorded up to this image, not after it
                _, conn, raw = tf_pending.popleft()
                self._tf.add(self._deserialize(raw, TF_TOPIC, conn.msgtype))
            picked = []
            for queue in others.values():
                while queue and queue[0][0] < stamp - slop:  # too old for this and every later colour image
                    queue.popleft()
                near = [m for m in queue if abs(m[0] - stamp) <= slop]
                picked.append(min(near, key=lambda m: abs(m[0] - stamp))[1] if near else None)
            if None in picked or (self._last_stamp is not None and stamp <= self._last_stamp):
                self.dropped += 1
                return None
            return i, stamp, colour, picked[0], picked[1]

        for conn, bag_time, raw in self._messages(self._conns + tf_conns):
            topic = conn.topic
            if topic == TF_TOPIC:
                tf_pending.append((bag_time, conn, raw))
                continue
            msg = self._deserialize(raw, topic, INFO_TYPE if topic == info_t else IMAGE_TYPE)
            stamp = _stamp_ns(msg)
            if topic == color_t:
                colours.append((bag_time, index, stamp, msg))
                index += 1
            if topic in others:
                others[topic].append((stamp, msg))
                newest[topic] = max(newest[topic], stamp)
            while colours and ready(bag_time):
                got = pair()
                if got is not None:
                    yield got
        while colours:
            got = pair()
            if got is not None:
                yield got

    def _read_impl(self) -> tuple[RGBDFrame, object]:
        from ...ros.convert import camera_info_to_intrinsics, check_sizes, image_to_depth, image_to_rgb

        got = next(self._stream, None) if self._stream is not None else None
        if got is None:
            raise EndOfStream(f"camera 'rosbag': {self.bag}: no frames after the {self._delivered} played"
                              + (f" ({self.dropped} colour images dropped: no depth or camera info within "
                                 f"slop_s = {self.slop_s} s, or not stamped after the last)" if self.dropped else ""))
        index, stamp, colour, depth, info = got
        if self._first_stamp is None:
            self._first_stamp = stamp
        ts = (stamp - self._first_stamp) / 1e9
        if self.realtime > 0:
            now = time.monotonic()
            if self._started is None:
                self._started = now
            due = self._started + ts / self.realtime
            if due > now:
                time.sleep(due - now)
        c_topic, d_topic, i_topic = self._bag_names
        rgb = image_to_rgb(colour, c_topic)
        dep = image_to_depth(depth, d_topic)
        intr, distortion = camera_info_to_intrinsics(info, i_topic)
        check_sizes(rgb, dep, intr, self._bag_names)
        T = self._transform(info.header.frame_id or colour.header.frame_id)
        try:
            frame = RGBDFrame(rgb, dep, intr, T, ts, distortion)
        except (ValueError, RuntimeError) as exc:
            raise CameraError(f"camera 'rosbag': {self.bag}: {exc}") from None
        self._last_stamp = stamp
        self._delivered += 1
        return frame, index
