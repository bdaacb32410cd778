"""The speech stage's interface: timed audio and text in, timed recognitions out.

Every recogniser is streaming: feed it items as they arrive (:class:`AudioChunk` from a microphone
or a file, :class:`TimedText` for the text backend) with :meth:`Recognizer.accept`, and it returns
each utterance once the speaker has stopped (an audio recogniser endpoints by voice activity).
Times are seconds on the session clock, the clock of the camera frames, so the fusion locks the
target that was pointed at when the approval word was said.
"""

from __future__ import annotations

import logging
import math
import time
from abc import ABC, abstractmethod
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field

import numpy as np

from ..errors import ConfigError
from ..language.grammar import CommandEvent, Utterance, parse_utterance, tokenize

log = logging.getLogger(__name__)

SAMPLE_RATE = 16000  # Hz; every recogniser here takes 16 kHz mono 16-bit audio


@dataclass(frozen=True)
class AudioChunk:
    """A block of mono audio. ``samples``: (N,) int16; ``t_start``: session-clock seconds of sample 0."""

    samples: np.ndarray
    sample_rate: int
    t_start: float

    def __post_init__(self) -> None:
        if self.samples.ndim != 1 or self.samples.dtype != np.int16:
            raise ConfigError(f"AudioChunk.samples must be (N,) int16 mono, got {self.samples.dtype} {self.samples.shape}")
        if not math.isfinite(self.t_start):
            raise ConfigError("AudioChunk.t_start must be finite seconds")

    @property
    def duration(self) -> float:
        return len(self.samples) / self.sample_rate


@dataclass(frozen=True)
class TimedText:
    """Text said from ``t_start`` to ``t_end`` (session-clock seconds): the simulated operator's speech."""

    text: str
    t_start: float
    t_end: float


@dataclass(frozen=True)
class Recognition:
    """One endpointed utterance.

    ``text``: the recogniser's words ('' if it heard none). ``utterance``: the same with its times,
    or None when it was dropped (``dropped`` says why: nothing heard, or no command word in it).
    ``t_start``/``t_end``: session-clock seconds of the speech. ``t_endpoint``: when the endpointer
    decided the speaker had stopped (stream time, the same clock). ``decode_s``: wall seconds the
    recogniser then took to produce this result; end of speech → command is
    ``t_endpoint - t_end + decode_s``. ``early``: a stop word reported before the utterance ended.
    """

    text: str
    t_start: float
    t_end: float
    events: tuple[CommandEvent, ...] = ()
    utterance: Utterance | None = None
    dropped: str | None = None
    t_endpoint: float = 0.0
    decode_s: float = 0.0
    backend: str = ""
    words: tuple[tuple[str, float, float], ...] = field(default=())
    early: bool = False

    @property
    def latency_s(self) -> float:
        """End of speech → command, seconds (endpointing delay plus decoding)."""
        return max(0.0, self.t_endpoint - self.t_end) + self.decode_s

    def to_dict(self) -> dict:
        def value(v):
            return [round(x, 4) for x in v] if isinstance(v, tuple) else v

        return {"text": self.text, "t_start": round(self.t_start, 3), "t_end": round(self.t_end, 3),
                "backend": self.backend, "dropped": self.dropped, "early": self.early,
                "latency_ms": round(self.latency_s * 1000.0, 1),
                "events": [{"kind": e.kind, "value": value(e.value), "unit": e.unit, "words": e.words,
                            "t": round(e.t, 3)} for e in self.events]}


def make_recognition(text: str, t_start: float, t_end: float, *, backend: str, t_endpoint: float | None = None,
                     decode_s: float = 0.0, words=(), early: bool = False) -> Recognition:
    """Parse ``text`` into events; an utterance with no command word is dropped with a log line."""
    t_endpoint = t_end if t_endpoint is None else t_endpoint
    common = dict(backend=backend, t_endpoint=t_endpoint, decode_s=decode_s, words=tuple(words), early=early)
    if not tokenize(text):
        return Recognition(text, t_start, t_end, dropped="nothing recognised", **common)
    starts = tuple(w[1] for w in words)
    aligned = len(starts) == len(tokenize(text)) and all(tokenize(w[0]) == [w[0]] for w in words)
    utt = Utterance(text, t_start, max(t_start, t_end), starts if aligned else None)
    events = tuple(parse_utterance(utt))
    if not events:
        log.info("dropped out-of-grammar speech %.2f-%.2f s: %r", t_start, t_end, text)
        return Recognition(text, t_start, t_end, dropped="no command word", **common)
    return Recognition(text, t_start, t_end, events, utt, **common)


class Recognizer(ABC):
    """A streaming recogniser. Feed items in time order with :meth:`accept`; call :meth:`flush` at
    the end of the stream to get the utterance still open."""

    name = "base"
    sample_rate = SAMPLE_RATE

    @abstractmethod
    def accept(self, item: AudioChunk | TimedText) -> list[Recognition]:
        """Take the next item; return the utterances that ended with it (usually none or one)."""

    def flush(self) -> list[Recognition]:
        """End of stream: return whatever utterance is still open."""
        return []

    def recognize(self, items: Iterable[AudioChunk | TimedText]) -> Iterator[Recognition]:
        """Every recognition of a whole stream, as each is made."""
        for item in items:
            yield from self.accept(item)
        yield from self.flush()


class AudioRecognizer(Recognizer):
    """A recogniser of 16 kHz audio that endpoints by voice activity (WebRTC VAD via pocketsphinx).

    An utterance starts when ``ratio`` of the last ``window`` seconds is speech and ends when
    ``ratio`` of it is not; ``vad_mode`` 0 (loose) .. 3 (strict). Subclasses decode while the person
    speaks (``_begin``, ``_feed``) and finish at the endpoint (``_end`` → text and word times).
    An utterance longer than ``max_utterance_s`` is cut there.
    """

    def __init__(self, window: float = 0.3, ratio: float = 0.9, vad_mode: int = 2, max_utterance_s: float = 10.0):
        from pocketsphinx import Endpointer

        if not 0 <= int(vad_mode) <= 3:
            raise ConfigError(f"vad_mode must be 0..3, got {vad_mode}")
        self._ep_args = dict(window=window, ratio=ratio, vad_mode=int(vad_mode), sample_rate=self.sample_rate)
        try:
            self._ep = Endpointer(**self._ep_args)
        except ValueError as exc:
            raise ConfigError(f"endpointer: window={window}, ratio={ratio}: {exc}") from None
        self.max_utterance_s = max_utterance_s
        self._frame_bytes = self._ep.frame_bytes
        self._pending = b""
        self._origin: float | None = None  # session time of stream time 0
        self._fed = 0  # samples given to the endpointer
        self._open = False
        self._opened_at = 0.0
        self._early_sent = False

    @classmethod
    def from_cell(cls, cell_file):
        """The live loop's speech stage: a :class:`~nvp_hri.speech.listener.SpeechListener` running this
        recogniser on the microphone (``[asr.options]`` ``device``) or a ``wav`` file; the other
        ``[asr.options]`` keys are this recogniser's keyword arguments."""
        from .listener import SpeechListener

        return SpeechListener.from_options(cls, cell_file.options.get("asr", {}))

    # -- subclass hooks ---------------------------------------------------------------------------
    @abstractmethod
    def _begin(self) -> None: ...

    @abstractmethod
    def _feed(self, pcm: bytes) -> str | None:
        """Decode more speech; may return a partial hypothesis (used to report a stop word early)."""

    @abstractmethod
    def _end(self) -> tuple[str, list[tuple[str, float, float]]]:
        """Finish the utterance: its text and (word, start, end) in seconds from the utterance start."""

    # -- streaming --------------------------------------------------------------------------------
    def _now(self) -> float:
        return self._origin + self._fed / self.sample_rate

    def accept(self, item) -> list[Recognition]:
        if not isinstance(item, AudioChunk):
            raise ConfigError(f"{self.name} recognises audio; got {type(item).__name__}")
        if item.sample_rate != self.sample_rate:
            raise ConfigError(f"{self.name} needs {self.sample_rate} Hz audio, got {item.sample_rate} Hz")
        if self._origin is None:
            self._origin = item.t_start
        data = self._pending + item.samples.tobytes()
        out: list[Recognition] = []
        n = len(data) // self._frame_bytes * self._frame_bytes
        for k in range(0, n, self._frame_bytes):
            out += self._step(data[k : k + self._frame_bytes])
        self._pending = data[n:]
        return out

    def _step(self, frame: bytes) -> list[Recognition]:
        out: list[Recognition] = []
        speech = self._ep.process(frame)
        self._fed += len(frame) // 2
        if self._ep.in_speech:
            if not self._open:
                self._open, self._opened_at = True, self._ep.speech_start
                self._begin()
                self._early_sent = False
            if speech is not None:
                partial = self._feed(speech)
                if partial and not self._early_sent and _has_stop(partial):
                    self._early_sent = True
                    t0 = self._origin + self._opened_at
                    out.append(make_recognition(partial, t0, self._now(), backend=self.name, early=True))
            if self._ep.speech_start is not None and self._now() - (self._origin + self._opened_at) > self.max_utterance_s:
                log.info("utterance cut at %.1f s", self.max_utterance_s)
                out.append(self._close(self._now()))
                self._ep = type(self._ep)(**self._ep_args)
                self._origin, self._fed = self._now(), 0
        elif self._open:
            if speech is not None:
                self._feed(speech)
            out.append(self._close(self._origin + self._ep.speech_end))
        return out

    def _close(self, t_end: float) -> Recognition:
        t_endpoint = self._now()
        t0 = time.perf_counter()
        text, words = self._end()
        decode_s = time.perf_counter() - t0
        self._open = False
        t_start = self._origin + self._opened_at
        words = [(w, t_start + a, t_start + b) for w, a, b in words]
        if words:  # the decoder's word times are better bounds than the VAD's padded ones
            t_start, t_end = words[0][1], words[-1][2]
        return make_recognition(text, t_start, t_end, backend=self.name, t_endpoint=t_endpoint,
                                decode_s=decode_s, words=words)

    def flush(self) -> list[Recognition]:
        if self._origin is None:
            return []
        out: list[Recognition] = []
        if self._open:
            rest = self._ep.end_stream(self._pending or bytes(2))  # it needs at least one sample
            self._fed += len(self._pending) // 2
            if rest:
                self._feed(rest)
            out.append(self._close(self._now()))
        self._pending = b""
        return out


def _has_stop(text: str) -> bool:
    from ..language.vocabulary import STOPS

    words = set(tokenize(text))
    return any(form in words for forms in STOPS.values() for form in forms)
