"""``camera = "ros"``: colour, aligned depth and camera info from ROS 1 topics.

The defaults are ``realsense2_camera``'s names (launched with ``align_depth:=true``):
``/camera/color/image_raw``, ``/camera/aligned_depth_to_color/image_raw`` and
``/camera/color/camera_info``. The three are paired by ``message_filters``' approximate-time
synchroniser (``slop_s``); intrinsics and distortion come from each frame's ``CameraInfo``;
``T_base_cam`` from the cell file's ``[camera] T_base_cam`` or, without one, from TF
(``base_frame`` ← the camera info's optical frame, looked up for every frame so a moving camera
stays right).

:meth:`read` waits for a triple newer than the last one delivered: none within ``timeout_s`` is a
:class:`~nvp_hri.errors.FrameTimeout` ("no frame on /camera/color/image_raw for 1.0 s: is the
driver running?"), a triple older than ``max_age_s`` when it arrives is a
:class:`~nvp_hri.errors.StaleFrame`, and a message the pipeline cannot use is a
:class:`~nvp_hri.errors.CameraError` naming the topic and field (:mod:`nvp_hri.ros.convert`).
Frame timestamps are on the loop's clock: the clock now minus the frame's age (ROS time −
header stamp).
"""

from __future__ import annotations

import threading
import time

import numpy as np

from ...errors import CameraError, ConfigError, FrameTimeout, StaleFrame
from ..frame import RGBDFrame
from .base import Camera

COLOR_TOPIC = "/camera/color/image_raw"
DEPTH_TOPIC = "/camera/aligned_depth_to_color/image_raw"
INFO_TOPIC = "/camera/color/camera_info"


class RosCamera(Camera):
    """RGB-D frames from three ROS topics (see the module docstring). ``T_base_cam``: camera optical
    frame -> robot base frame (4x4, m), or None to look it up in TF. ``clock``: the loop's clock
    (seconds), for the frames' timestamps; None stamps them with ROS time."""

    name = "ros"

    def __init__(self, color_topic: str = COLOR_TOPIC, depth_topic: str = DEPTH_TOPIC, info_topic: str = INFO_TOPIC,
                 T_base_cam=None, base_frame: str = "base_link", timeout_s: float = 1.0, max_age_s: float = 0.5,
                 slop_s: float = 0.02, clock=None):
        super().__init__()
        for name, v, hi in (("timeout_s", timeout_s, 3600), ("max_age_s", max_age_s, 3600), ("slop_s", slop_s, 10)):
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not 0 < v <= hi:
                raise ConfigError(f"RosCamera.{name}: expected seconds in (0, {hi}], got {v!r}")
        for name, topic in (("color_topic", color_topic), ("depth_topic", depth_topic), ("info_topic", info_topic)):
            if not isinstance(topic, str) or not topic.strip():
                raise ConfigError(f"RosCamera.{name}: expected a topic name, got {topic!r}")
        self.topics = (color_topic, depth_topic, info_topic)
        self.T_base_cam = None if T_base_cam is None else np.asarray(T_base_cam, dtype=float)
        if self.T_base_cam is not None and self.T_base_cam.shape != (4, 4):
            raise ConfigError("RosCamera.T_base_cam: expected a 4x4 matrix")
        self.base_frame = base_frame
        self.timeout_s, self.max_age_s, self.slop_s = float(timeout_s), float(max_age_s), float(slop_s)
        self._clock = clock
        self._cond = threading.Condition()
        self._latest = None  # (color, depth, info, received wall)
        self._subs: list = []
        self._sync = None
        self._tf = None
        self.frames_received = 0
        #: ms from the last triple's header stamp to its arrival here, and to its RGBDFrame being
        #: ready (conversion included): bench probes.
        self.last_transport_ms: float | None = None
        self.last_latency_ms: float | None = None

    @classmethod
    def from_cell(cls, cell_file, context=None) -> RosCamera:
        """``[camera.options]`` (topics, base_frame, timeouts) and ``[camera] T_base_cam`` if given."""
        from ...registry import build_from_options

        return build_from_options(cls, cell_file, "camera", errors=(TypeError, ValueError),
                                  T_base_cam=cell_file.T_base_cam, clock=getattr(context, "clock", None))

    def _open_impl(self) -> None:
        from ...ros.runtime import init_node

        rospy = init_node("nvp_hri")
        import message_filters
        from sensor_msgs.msg import CameraInfo, Image

        color, depth, info = self.topics
        self._subs = [message_filters.Subscriber(color, Image, queue_size=2, buff_size=2 ** 24),
                      message_filters.Subscriber(depth, Image, queue_size=2, buff_size=2 ** 24),
                      message_filters.Subscriber(info, CameraInfo, queue_size=2)]
        self._sync = message_filters.ApproximateTimeSynchronizer(self._subs, queue_size=5, slop=self.slop_s)
        self._sync.registerCallback(self._on_triple)
        if self.T_base_cam is None:
            import tf2_ros

            self._tf = tf2_ros.Buffer(cache_time=rospy.Duration(10.0))
            self._tf_listener = tf2_ros.TransformListener(self._tf)
        self._rospy = rospy

    def _close_impl(self) -> None:
        for s in self._subs:
            s.sub.unregister()
        self._subs, self._sync = [], None
        if self._tf is not None:
            self._tf_listener.unregister()
            self._tf = None
        with self._cond:
            self._latest = None

    def _on_triple(self, color, depth, info) -> None:
        with self._cond:
            self._latest = (color, depth, info, time.perf_counter())
            self.frames_received += 1
            self._cond.notify_all()

    def _wait_new(self):
        deadline = time.monotonic() + self.timeout_s
        with self._cond:
            while True:
                got = self._latest
                if got is not None:
                    self._latest = None
                    return got
                left = deadline - time.monotonic()
                if left <= 0:
                    raise FrameTimeout(f"camera 'ros': no frame on {', '.join(self.topics)} for {self.timeout_s:.1f} s "
                                       "(is the camera driver running, with aligned depth?)")
                self._cond.wait(left)

    def _transform(self, optical_frame: str) -> np.ndarray:
        if self.T_base_cam is not None:
            return self.T_base_cam
        import tf2_ros

        from ...ros.convert import transform_matrix

        try:
            tf = self._tf.lookup_transform(self.base_frame, optical_frame, self._rospy.Time(0),
                                           self._rospy.Duration(min(self.timeout_s, 0.5)))
        except (tf2_ros.LookupException, tf2_ros.ConnectivityException, tf2_ros.ExtrapolationException) as exc:
            raise CameraError(f"camera 'ros': no TF from {self.base_frame!r} to the camera's {optical_frame!r} "
                              f"({type(exc).__name__}: {exc}); publish it, or give camera.T_base_cam") from None
        t, q = tf.transform.translation, tf.transform.rotation
        return transform_matrix((t.x, t.y, t.z), (q.x, q.y, q.z, q.w))

    def _read_impl(self):
        from ...ros.convert import camera_info_to_intrinsics, check_sizes, image_to_depth, image_to_rgb

        color, depth, info, received = self._wait_new()
        rospy = self._rospy
        stamp = color.header.stamp
        age = max(0.0, rospy.get_time() - stamp.to_sec())
        self.last_transport_ms = max(0.0, (age - (time.perf_counter() - received)) * 1000)
        if age > self.max_age_s:
            raise StaleFrame(f"camera 'ros': the newest frame is {age * 1000:.0f} ms old (limit "
                             f"{self.max_age_s * 1000:.0f} ms); refused")
        c_topic, d_topic, i_topic = self.topics
        rgb = image_to_rgb(color, c_topic)
        dep = image_to_depth(depth, d_topic)
        intr, distortion = camera_info_to_intrinsics(info, i_topic)
        check_sizes(rgb, dep, intr, self.topics)
        T = self._transform(info.header.frame_id or color.header.frame_id)
        t = (float(self._clock()) - age) if self._clock is not None else stamp.to_sec()
        try:
            frame = RGBDFrame(rgb, dep, intr, T, t, distortion)
        except (ValueError, RuntimeError) as exc:
            raise CameraError(f"camera 'ros': {exc}") from None
        self.last_latency_ms = max(0.0, (rospy.get_time() - stamp.to_sec()) * 1000)
        return frame, (stamp.secs, stamp.nsecs)
