"""Utterances that arrive as messages on a topic (ROS 1, Zenoh): another recogniser did the hearing.

Each message is one utterance: plain text (``"pick this up"``), or JSON ``{"text": "...",
"duration_s": 0.8}`` when the sender knows how long it took to say. The message's arrival is the
utterance's end on the loop's clock; its start is that minus ``duration_s`` (0 for plain text).
An empty, over-long or unreadable message is dropped and counted in ``rejected``. The topic never
runs out: a live session ends with ``live.max_commands`` or Ctrl-C.
"""

from __future__ import annotations

import json
import threading
import time

from ..language.grammar import Utterance

MAX_TEXT = 1000  # characters; a longer message is not speech


class TopicListener:
    """The speech stage's listener interface (``more``, ``listen``, ``poll``, ``exhausted``,
    ``close``) over messages a subclass subscribes to and hands to :meth:`hear`; its
    ``_unsubscribe`` ends the subscription."""

    ended = "speech: the utterance topic's session is over"

    def __init__(self, clock=None):
        self._clock = clock
        self._lock = threading.Lock()
        self._heard: list[Utterance] = []
        self._open = True
        self.received = self.rejected = 0

    def _now(self) -> float:
        return float(self._clock()) if self._clock is not None else time.monotonic()

    def hear(self, text: str) -> bool:
        """One message: an utterance ending now, or dropped (counted); whether it was taken."""
        t_end = self._now()
        dur = 0.0
        if isinstance(text, str) and text.lstrip().startswith("{"):
            try:
                data = json.loads(text)
                text, dur = data["text"], float(data.get("duration_s", 0.0))
            except (ValueError, KeyError, TypeError, AttributeError):
                text = None
        if not isinstance(text, str) or not text.strip() or len(text) > MAX_TEXT or not 0 <= dur <= 30:
            self.rejected += 1
            return False
        with self._lock:
            self.received += 1
            self._heard.append(Utterance(text.strip(), t_end - dur, t_end))
        return True

    # -- the listener interface -------------------------------------------------------------------
    def more(self) -> bool:
        return self._open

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
        if self._open:
            self._open = False
            self._unsubscribe()

    def _unsubscribe(self) -> None:  # noqa: B027 - a subclass with a subscription ends it
        pass
