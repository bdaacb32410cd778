"""``asr = "ros"``: utterances from a ROS topic, so another recogniser node (or the paper's own
keyword node, or ``rostopic pub``) drives the fusion.

Each ``std_msgs/String`` is one utterance, plain text or JSON with its duration
(:mod:`nvp_hri.speech.topic`). Text is parsed like any recogniser's output: unknown words are
ignored by the grammar.
"""

from __future__ import annotations

from ..errors import ConfigError
from .text import TextRecognizer
from .topic import TopicListener

UTTERANCE_TOPIC = "/nvp_hri/utterance"


class RosTopicListener(TopicListener):
    """The speech stage's listener interface over a ``std_msgs/String`` topic."""

    def __init__(self, topic: str = UTTERANCE_TOPIC, clock=None):
        if not isinstance(topic, str) or not topic.strip():
            raise ConfigError(f"asr 'ros': topic: expected a topic name, got {topic!r}")
        super().__init__(clock)
        from ..ros.runtime import init_node

        rospy = init_node("nvp_hri")
        from std_msgs.msg import String

        self.topic = topic
        self._sub = rospy.Subscriber(topic, String, lambda msg: self.hear(msg.data), queue_size=20)

    @classmethod
    def from_cell(cls, cell_file, context=None) -> RosTopicListener:
        from ..registry import build_from_options

        return build_from_options(cls, cell_file, "asr", clock=getattr(context, "clock", None))

    def _unsubscribe(self) -> None:
        self._sub.unregister()


class RosTopicRecognizer(TextRecognizer):
    """``asr = "ros"``: the text on the topic is heard as written (a recogniser node upstream did
    the hearing); the loop's speech stage is a :class:`RosTopicListener`."""

    name = "ros"

    @classmethod
    def from_cell(cls, cell_file, context=None) -> RosTopicListener:
        return RosTopicListener.from_cell(cell_file, context)
