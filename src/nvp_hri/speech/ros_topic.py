"""``asr = "ros"``: utterances from a ROS topic, so another recogniser node (or the paper's own
keyword node, or ``rostopic pub``) drives the fusion.

Each ``std_msgs/String`` is one utterance: plain text (``"pick this up"``), or JSON
``{"text": "...", "duration_s": 0.8}`` when the sender knows how long it took to say. The message's
arrival is the utterance's end on the loop's clock; its start is that minus ``duration_s`` (0 for
plain text). Text is parsed like any recogniser's output: unknown words are ignored by the grammar,
and an empty or unreadable message is dropped and counted in ``rejected``. The topic never runs
out: a live session ends with ``live.max_commands`` or Ctrl-C.
"""

from __future__ import annotations

import json
import threading

from ..errors import ConfigError
from ..language.grammar import Utterance
from .text import TextRecognizer

UTTERANCE_TOPIC = "/nvp_hri/utterance"
MAX_TEXT = 1000  # characters; a longer message is not speech


class RosTopicListener:
    """The speech stage's listener interface over a ``std_msgs/String`` topic."""

    ended = "speech: the utterance topic's session is over"

    def __init__(self, topic: str = UTTERANCE_TOPIC, clock=None):
        if not isinstance(topic, str) or not topic.strip():
            raise ConfigError(f"asr 'ros': topic: expected a topic name, got {topic!r}")
        from ..ros.runtime import init_node

        rospy = init_node("nvp_hri")
        from std_msgs.msg import String

        self.topic = topic
        self._clock = clock
        self._lock = threading.Lock()
        self._heard: list[Utterance] = []
        self.received = self.rejected = 0
        self._sub = rospy.Subscriber(topic, String, self._on_message, queue_size=20)

    @classmethod
    def from_cell(cls, cell_file, context=None) -> RosTopicListener:
        from ..registry import build_from_options

        return build_from_options(cls, cell_file, "asr", clock=getattr(context, "clock", None))

    def _now(self) -> float:
        import time

        return float(self._clock()) if self._clock is not None else time.monotonic()

    def _on_message(self, msg) -> None:
        t_end = self._now()
        text, dur = msg.data, 0.0
        if text.lstrip().startswith("{"):
            try:
                data = json.loads(text)
                text = data["text"]
                dur = float(data.get("duration_s", 0.0))
            except (ValueError, KeyError, TypeError):
                self.rejected += 1
                return
        if not isinstance(text, str) or not text.strip() or len(text) > MAX_TEXT or not 0 <= dur <= 30:
            self.rejected += 1
            return
        with self._lock:
            self.received += 1
            self._heard.append(Utterance(text.strip(), t_end - dur, t_end))

    # -- the listener interface -------------------------------------------------------------------
    def more(self) -> bool:
        return self._sub is not None

    def listen(self, now: float) -> None:
        """A new command sequence: what was said before it is not part of it."""
        with self._lock:
            self._heard = [u for u in self._heard if u.t_end >= now]

    def poll(self, now: float) -> list[Utterance]:
        with self._lock:
            heard, self._heard = self._heard, []
        return heard

    def exhausted(self, now: float) -> bool:
        return False

    def close(self) -> None:
        if self._sub is not None:
            self._sub.unregister()
            self._sub = None


class RosTopicRecognizer(TextRecognizer):
    """``asr = "ros"``: the text on the topic is heard as written (a recogniser node upstream did
    the hearing); the loop's speech stage is a :class:`RosTopicListener`."""

    name = "ros"

    @classmethod
    def from_cell(cls, cell_file, context=None) -> RosTopicListener:
        return RosTopicListener.from_cell(cell_file, context)
