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
from collections import deque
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
    ``confidence``: the recogniser's belief in ``text`` among what it weighed (0..1; 1.0 from a
    recogniser that gives none); ``alternatives``: the next best texts it weighed, best first.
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
    confidence: float = 1.0
    alternatives: tuple[str, ...] = ()

    @property
    def latency_s(self) -> float:
        """End of speech → command, seconds (endpointing delay plus decoding)."""
        return max(0.0, self.t_endpoint - self.t_end) + self.decode_s

    def to_dict(self) -> dict:
        def value(v):
            return [round(x, 4) for x in v] if isinstance(v, tuple) else v

        return {"text": self.text, "t_start": round(self.t_start, 3), "t_end": round(self.t_end, 3),
                "backend": self.backend, "dropped": self.dropped, "early": self.early,
                "latency_ms": round(self.latency_s * 1000.0, 1), "confidence": round(self.confidence, 3),
                "alternatives": list(self.alternatives),
                "events": [{"kind": e.kind, "value": value(e.value), "unit": e.unit, "words": e.words,
                            "t": round(e.t, 3)} for e in self.events]}


def make_recognition(text: str, t_start: float, t_end: float, *, backend: str, t_endpoint: float | None = None,
                     decode_s: float = 0.0, words=(), early: bool = False, confidence: float = 1.0,
                     alternatives: tuple[str, ...] = (), language: str = "en") -> Recognition:
    """Parse ``text`` (in ``language``) into events; an utterance with no command word is dropped with a log line."""
    t_endpoint = t_end if t_endpoint is None else t_endpoint
    common = dict(backend=backend, t_endpoint=t_endpoint, decode_s=decode_s, words=tuple(words), early=early,
                  confidence=float(confidence), alternatives=tuple(alternatives))
    if not tokenize(text):
        return Recognition(text, t_start, t_end, dropped="nothing recognised", **common)
    starts = tuple(w[1] for w in words)
    aligned = len(starts) == len(tokenize(text)) and all(tokenize(w[0]) == [w[0]] for w in words)
    utt = Utterance(text, t_start, max(t_start, t_end), starts if aligned else None,
                    confidence=min(1.0, max(0.0, float(confidence))), language=language)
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

    @classmethod
    def from_cell(cls, cell_file, context=None):
        """The interaction loop's speech stage for this recogniser: a listener (``more()``,
        ``listen(now)``, ``poll(now) -> list[Utterance]``, ``exhausted(now)``, ``close()``)."""
        raise ConfigError(f"{cell_file.source}: backends.asr: {cls.name!r} has no listener for the interaction loop")

    def recognize(self, items: Iterable[AudioChunk | TimedText]) -> Iterator[Recognition]:
        """Every recognition of a whole stream, as each is made."""
        for item in items:
            yield from self.accept(item)
        yield from self.flush()


#: The longest endpointer window, final silence or pre-roll (s): more is no endpointing at all.
MAX_WINDOW_S = 60.0


class AudioRecognizer(Recognizer):
    """A recogniser of 16 kHz audio that endpoints by voice activity (WebRTC VAD via pocketsphinx).

    Each ``frame_s`` frame is classified speech or not (``vad_mode`` 0 loose .. 3 strict). An
    utterance starts when ``ratio`` of the last ``window`` seconds is speech; those frames and every
    later one are decoded as they arrive, so the decoder never lags the audio. It ends either

    - early, once ``final_silence_s`` of quiet follows a hypothesis that is already a whole sentence
      of the grammar (:meth:`_complete`; a recogniser without a grammar never ends early). Quiet is
      frame energy near the noise floor (below ``floor + max(6 dB, 30 % of peak − floor)``, the floor
      the 10th percentile of the last 2 s of frame energies, the peak the utterance's loudest frame): the
      VAD itself holds "speech" for up to ~0.1 s after the voice stops, which is the whole latency
      budget; or
    - when ``ratio`` of the last ``window`` seconds is not speech (any hypothesis, out-of-grammar
      speech included).

    Decoding starts ``preroll_s`` before the window that opened the utterance. Subclasses decode
    (``_begin``, ``_feed``) and finish (``_end`` → text and word times). An
    utterance longer than ``max_utterance_s`` is cut there.
    """

    quiet_min_db = 6.0
    #: The language pack of what this recogniser hears (its utterances are parsed in it).
    language = "en"
    quiet_fraction = 0.3
    clear_db = 30.0
    noisy_final_silence_s = 0.2

    def __init__(self, window: float = 0.3, ratio: float = 0.9, vad_mode: int = 2, max_utterance_s: float = 10.0,
                 final_silence_s: float | None = 0.06, frame_s: float = 0.01, preroll_s: float = 0.2):
        from pocketsphinx import Vad

        if vad_mode not in (0, 1, 2, 3):
            raise ConfigError(f"vad_mode must be 0..3, got {vad_mode}")
        if not (0 < ratio <= 1 and 0 < window <= MAX_WINDOW_S):
            raise ConfigError(f"endpointer: window={window} s must be in (0, {MAX_WINDOW_S:g}] and ratio={ratio} "
                              "in (0, 1]")
        if final_silence_s is not None and not 0 <= final_silence_s <= MAX_WINDOW_S:
            raise ConfigError(f"final_silence_s must be 0..{MAX_WINDOW_S:g} seconds or None, got {final_silence_s}")
        if not (0 < max_utterance_s < float("inf") and 0 <= preroll_s <= MAX_WINDOW_S):
            raise ConfigError(f"endpointer: max_utterance_s={max_utterance_s} must be finite seconds > 0 and "
                              f"preroll_s={preroll_s} 0..{MAX_WINDOW_S:g} s")
        try:
            self._vad = Vad(int(vad_mode), self.sample_rate, frame_s)
        except ValueError as exc:
            raise ConfigError(f"voice activity detector: frame_s={frame_s}: {exc}") from None
        self._frame_bytes = self._vad.frame_bytes
        self._frame_samples = self._frame_bytes // 2
        self._window_frames = max(1, round(window / self._vad.frame_length))
        self.ratio = ratio
        self.final_silence_s = final_silence_s
        self.max_utterance_s = max_utterance_s
        self._ring: deque[tuple[bytes, bool]] = deque(maxlen=self._window_frames)
        # Audio just before the window: a soft first sound the VAD missed ("f", "h") is still decoded.
        self._preroll: deque[bytes] = deque(maxlen=max(0, round(preroll_s / self._vad.frame_length)))
        self._pending = b""
        self._origin: float | None = None  # session time of stream time 0
        self._fed = 0  # samples classified so far
        self._open = False
        self._opened_at = 0.0  # session time of the utterance's first decoded sample
        self._speech_from = 0.0  # session time the VAD's window (after the pre-roll) began
        self._trailing = 0  # non-speech frames since the last speech frame of the open utterance
        self._quiet_run = 0  # quiet frames (energy near the floor) since the last loud one
        self._floor: deque[float] = deque(maxlen=200)  # dBFS of the last 2 s of frames
        self._peak = -90.0  # dBFS of the open utterance's loudest frame
        self._early_sent = False

    @classmethod
    def from_cell(cls, cell_file, context=None):
        """The live loop's speech stage: a :class:`~nvp_hri.speech.listener.SpeechListener` running this
        recogniser on the microphone (``[asr.options]`` ``device``) or a ``wav`` file; the other
        ``[asr.options]`` keys are this recogniser's keyword arguments."""
        import inspect

        from .listener import SpeechListener

        options = dict(cell_file.options.get("asr", {}))
        language = getattr(cell_file, "language", "en")
        if language != "en":
            if "language" not in inspect.signature(cls.__init__).parameters:
                raise ConfigError(f"{cell_file.source}: backends.asr: {cls.name!r} hears English only; with "
                                  f"language = {language!r} use asr = \"whisper\" or \"vosk\"")
            options.setdefault("language", language)
        return SpeechListener.from_options(cls, options)

    # -- subclass hooks ---------------------------------------------------------------------------
    @abstractmethod
    def _begin(self) -> None: ...

    @abstractmethod
    def _feed(self, pcm: bytes) -> str | None:
        """Decode more speech; may return a partial hypothesis (used to report a stop word early)."""

    @abstractmethod
    def _end(self) -> tuple[str, list[tuple[str, float, float]]]:
        """Finish the utterance: its text and (word, start, end) in seconds from the utterance start."""

    def _details(self) -> dict:
        """Extra :class:`Recognition` fields for the utterance :meth:`_end` just finished
        (``confidence``, ``alternatives``); none by default."""
        return {}

    def _complete(self) -> str | None:
        """Whether the words decoded so far already form a whole command sentence: "final" when no
        word can follow, "open" when more may ("go forward" → "go forward ten metres"), None if not."""
        return None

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
        speech = self._vad.is_speech(frame)
        x = np.frombuffer(frame, np.int16).astype(np.float32)
        energy_db = 10.0 * math.log10(float(np.dot(x, x)) / len(x) / 32768.0**2 + 1e-12)
        self._floor.append(energy_db)
        self._fed += self._frame_samples
        if len(self._ring) == self._window_frames and self._preroll.maxlen:
            self._preroll.append(self._ring[0][0])
        self._ring.append((frame, speech))
        need = self.ratio * self._window_frames
        if not self._open:
            if len(self._ring) == self._window_frames and sum(s for _, s in self._ring) >= need:
                self._open, self._early_sent, self._trailing, self._quiet_run = True, False, 0, 0
                self._peak = energy_db
                preroll = b"".join(self._preroll)
                audio = preroll + b"".join(f for f, _ in self._ring)
                self._opened_at = self._now() - len(audio) / 2 / self.sample_rate
                self._speech_from = self._opened_at + len(preroll) / 2 / self.sample_rate
                self._begin()
                return self._decode(audio)
            return []
        out = self._decode(frame)
        self._trailing = 0 if speech else self._trailing + 1
        self._peak = max(self._peak, energy_db)
        floor = float(np.percentile(self._floor, 10))
        quiet = energy_db < floor + max(self.quiet_min_db, self.quiet_fraction * (self._peak - floor))
        self._quiet_run = self._quiet_run + 1 if quiet else 0
        frame_s = self._frame_samples / self.sample_rate
        quiet_s = self._quiet_run * frame_s
        # Over noise, weak sounds (the "th" of "there") sink to the floor: wait longer before ending.
        needed = self.final_silence_s if self._peak - floor >= self.clear_db else self.noisy_final_silence_s
        if len(self._ring) - sum(s for _, s in self._ring) >= need:
            out.append(self._close(self._now() - self._trailing * frame_s))
        elif self.final_silence_s is not None and self._quiet_run and quiet_s >= max(needed, self.final_silence_s) \
                and (verdict := self._complete()) and (verdict == "final" or self._trailing):
            # An "open" sentence also waits for the VAD to hear the pause (its hangover, ~0.1 s).
            out.append(self._close(self._now() - quiet_s))
        elif self._now() - self._opened_at > self.max_utterance_s:
            log.info("utterance cut at %.1f s", self.max_utterance_s)
            out.append(self._close(self._now()))
        return out

    def _decode(self, pcm: bytes) -> list[Recognition]:
        partial = self._feed(pcm)
        if partial and not self._early_sent and _has_stop(partial, self.language):
            self._early_sent = True
            return [make_recognition(partial, self._speech_from, self._now(), backend=self.name, early=True,
                                     language=self.language)]
        return []

    def _close(self, t_end: float) -> Recognition:
        t_endpoint = self._now()
        t0 = time.perf_counter()
        text, words = self._end()
        decode_s = time.perf_counter() - t0
        self._open = False
        self._ring.clear()  # decoded audio never starts another utterance
        self._preroll.clear()
        words = [(w, self._opened_at + a, self._opened_at + b) for w, a, b in words]
        t_start = self._speech_from  # the VAD's start, or better, the decoder's word times:
        if words:
            t_start, t_end = words[0][1], words[-1][2]
        return make_recognition(text, t_start, t_end, backend=self.name, t_endpoint=t_endpoint,
                                decode_s=decode_s, words=words, language=self.language, **self._details())

    def flush(self) -> list[Recognition]:
        if self._origin is None:
            return []
        out: list[Recognition] = []
        if self._open:
            if self._pending:
                self._fed += len(self._pending) // 2
                out += self._decode(self._pending)
            out.append(self._close(self._now()))
        self._pending = b""
        return out


def _has_stop(text: str, language: str = "en") -> bool:
    from ..language.packs import language_pack

    words = set(tokenize(text))
    stops = language_pack(language).word_classes["stop"]
    return any(form in words for forms in stops.values() for form in forms)
