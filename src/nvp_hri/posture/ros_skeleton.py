"""``pose = "ros"``: the operator's 3D skeleton from a ROS topic — a body tracker node, a mocap
bridge, or ``nvp-hri sim-node``'s simulated operator.

The topic carries ``std_msgs/String`` messages of the JSON that :meth:`Skeleton.from_dict` reads
(``{"frame": "camera" | "base", "joints": {"right_wrist": [x, y, z], ...}}``, metres; camera =
the colour camera's optical frame). A skeleton older than ``max_age_s`` when a frame is read counts
as nobody in view (the loop then says so and, while the arm moves, stops it). A message that is not
such JSON is dropped and counted in ``rejected``, with its reason in ``last_error``.
"""

from __future__ import annotations

import json
import threading
import time

from ..errors import ConfigError, InputFileError
from .pose import SkeletonSource
from .skeleton import Skeleton

SKELETON_TOPIC = "/nvp_hri/skeleton"


class RosSkeletonSource(SkeletonSource):
    """The newest skeleton on ``topic`` (see the module docstring)."""

    name = "ros"

    def __init__(self, topic: str = SKELETON_TOPIC, max_age_s: float = 0.5):
        if isinstance(max_age_s, bool) or not isinstance(max_age_s, (int, float)) or not 0 < max_age_s <= 60:
            raise ConfigError(f"pose 'ros': max_age_s: expected seconds in (0, 60], got {max_age_s!r}")
        super().__init__(self._newest)
        from ..ros.runtime import init_node

        rospy = init_node("nvp_hri")
        from std_msgs.msg import String

        self.topic, self.max_age_s = topic, float(max_age_s)
        self._lock = threading.Lock()
        self._latest: tuple[Skeleton, float] | None = None
        self.rejected = 0
        self.last_error: str | None = None
        self._sub = rospy.Subscriber(topic, String, self._on_message, queue_size=2)

    @classmethod
    def from_cell(cls, cell_file, context=None) -> RosSkeletonSource:
        from ..registry import build_from_options

        return build_from_options(cls, cell_file, "pose")

    def _on_message(self, msg) -> None:
        try:
            data = json.loads(msg.data)
            skel = Skeleton.from_dict(data, self.topic)
        except (ValueError, InputFileError) as exc:
            self.rejected += 1
            self.last_error = f"{self.topic}: {exc}"
            return
        with self._lock:
            self._latest = (Skeleton(skel.joints, skel.frame, 0.0), time.perf_counter())

    def _newest(self, frame):
        with self._lock:
            got = self._latest
        if got is None or time.perf_counter() - got[1] > self.max_age_s:
            return None
        return got[0]

    def close(self) -> None:
        if self._sub is not None:
            self._sub.unregister()
            self._sub = None
