"""The speech stage as the live loop uses it: ``poll(now) -> list[Utterance]`` on the loop's clock.

A :class:`SpeechListener` runs a streaming audio recogniser on a background thread, fed by the
microphone or, for tests and rehearsals, by a WAV file played out on the loop's clock (the file's
first sample is said at the first ``poll``, or at ``t0``). ``poll(now)`` returns the utterances
recognised since the last call with their times on the loop's clock; a stop word is reported from
the recogniser's partial hypothesis as soon as it is heard, before the utterance ends.

In a cell file::

    [backends]
    asr = "pocketsphinx"
    [asr.options]
    device = "USB"          # microphone (index or name substring); or wav = "rehearsal.wav"
    window = 0.3            # the remaining keys go to the recogniser
"""

from __future__ import annotations

import logging
import threading
import time
from dataclasses import replace
from pathlib import Path

from ..errors import ConfigError
from .audio import CHUNK_S, Microphone, open_wav, wav_chunks
from .base import AudioRecognizer, Recognition

log = logging.getLogger(__name__)

#: ``[asr.options]`` keys the listener takes; every other key goes to the recogniser.
LISTENER_OPTIONS = ("wav", "device", "t0", "chunk_s")


class SpeechListener:
    """A recogniser listening on a background thread; ``poll(now)`` gives what it heard.

    ``recognizer``: an :class:`AudioRecognizer`. ``wav``: a WAV file to play out on the loop's clock
    instead of the microphone ``device`` (index, name substring, or None for the default input).
    ``t0``: loop-clock seconds of the file's first sample (default: the first ``poll``). Times of the
    returned :class:`~nvp_hri.language.grammar.Utterance` are on the loop's clock (wall seconds, the
    clock ``poll`` is called with). An error on the listening thread is raised by the next ``poll``.
    """

    def __init__(self, recognizer: AudioRecognizer, wav: str | Path | None = None, device: int | str | None = None,
                 t0: float | None = None, chunk_s: float = CHUNK_S):
        if not isinstance(recognizer, AudioRecognizer):
            raise ConfigError(f"the listener needs an audio recogniser, got {type(recognizer).__name__}")
        self.recognizer = recognizer
        self.chunk_s = float(chunk_s)
        self._n = max(1, int(round(self.chunk_s * recognizer.sample_rate)))  # samples per file chunk
        # A bad file fails here, not later; its samples are read as they are played (a long file
        # streams: memory bounded by a block, not by the file).
        self._wav = open_wav(wav) if wav is not None else None
        self._mic = None if wav is not None else Microphone(device, chunk_s=self.chunk_s).open()
        self._t0 = t0
        self._offset: float | None = None  # loop clock - time.monotonic (microphone)
        self._horizon = float("-inf")  # loop-clock time up to which a file may be played
        self._cond = threading.Condition()
        self._heard: list[Recognition] = []
        self._error: BaseException | None = None
        self._busy = False
        self._stopping = False
        self.finished = False  # the file is played out (never for a microphone)
        self._thread: threading.Thread | None = None

    @classmethod
    def from_options(cls, recognizer_cls, options: dict) -> SpeechListener:
        opts = dict(options)
        mine = {k: opts.pop(k) for k in LISTENER_OPTIONS if k in opts}
        try:
            recognizer = recognizer_cls(**opts)
        except (TypeError, KeyError) as exc:  # an option neither the listener nor the recogniser knows
            raise ConfigError(f"[asr.options] for {recognizer_cls.name}: {exc}; the listener takes "
                              f"{', '.join(LISTENER_OPTIONS)}, the rest goes to the recogniser") from None
        return cls(recognizer, **mine)

    # -- the loop's side ------------------------------------------------------------------------
    #: Why nothing more will be heard (a microphone always may hear more).
    ended = "the listener stopped"

    def more(self) -> bool:
        """Whether anything more may be said: always, for a microphone or a file played out on the loop's clock."""
        return True

    def listen(self, now: float) -> None:
        """The loop listens for a command sequence from ``now`` (the listener runs all along)."""

    def exhausted(self, now: float) -> bool:
        """Whether the current command sequence is over without a finish word: never by itself."""
        return False

    def poll(self, now: float) -> list:
        """Utterances heard since the last call (``Utterance``, loop-clock times); never blocks long."""
        with self._cond:
            if self._thread is None:
                self._start(now)
            if self._error is not None:
                err, self._error = self._error, None
                raise err
            self._horizon = max(self._horizon, now)
            self._cond.notify_all()
            heard, self._heard = self._heard, []
        out = []
        shift = 0.0 if self._wav is not None else self._offset
        for rec in heard:
            if rec.utterance is None:
                continue  # dropped (logged by the recogniser)
            u = rec.utterance
            times = None if u.word_times is None else tuple(t + shift for t in u.word_times)
            out.append(replace(u, t_start=u.t_start + shift, t_end=u.t_end + shift, word_times=times))
        return out

    def wait_idle(self, timeout: float = 5.0) -> bool:
        """Block until the audio allowed so far is decoded (a file: up to the last ``poll``'s ``now``)."""
        deadline = time.monotonic() + timeout
        with self._cond:
            while self._error is None and (self._busy or self._can_play()):
                left = deadline - time.monotonic()
                if left <= 0:
                    return False
                self._cond.wait(left)
        return True

    def close(self) -> None:
        with self._cond:
            self._stopping = True
            self._cond.notify_all()
        if self._mic is not None:
            self._mic.close()
        if self._thread is not None:
            self._thread.join(timeout=2.0)

    def __enter__(self) -> SpeechListener:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # -- the listening thread -------------------------------------------------------------------
    def _start(self, now: float) -> None:
        self._offset = now - time.monotonic()
        if self._t0 is None:
            self._t0 = now
        self._next = 0  # index of the next chunk of a file
        target = self._play_file if self._wav is not None else self._listen_mic
        self._thread = threading.Thread(target=self._guard, args=(target,), name="speech-listener", daemon=True)
        self._thread.start()

    def _guard(self, target) -> None:
        try:
            target()
        except BaseException as exc:  # handed to the loop by the next poll
            log.error("speech listener stopped: %s", exc)
            with self._cond:
                self._error, self._busy = exc, False
                self._cond.notify_all()

    def _deliver(self, recs: list[Recognition]) -> None:
        if recs:
            with self._cond:
                self._heard += recs

    def _played_to(self) -> float:
        return self._t0 + self._next * self._n / self.recognizer.sample_rate

    def _can_play(self) -> bool:
        """A file chunk is due: the loop's clock has passed its last sample."""
        return (self._wav is not None and self._thread is not None and not self.finished
                and self._played_to() + self._n / self.recognizer.sample_rate <= self._horizon)

    def _play_file(self) -> None:
        parts = wav_chunks(self._wav.path, self._t0, self.recognizer.sample_rate, self.chunk_s)
        part = next(parts, None)
        while True:
            with self._cond:
                while not self._stopping and part is not None and not self._can_play():
                    self._busy = False
                    self._cond.notify_all()
                    self._cond.wait(0.5)
                if self._stopping or part is None:
                    break
                self._busy = True
            recs = self.recognizer.accept(part)
            with self._cond:
                self._next += 1
            self._deliver(recs)
            part = next(parts, None)
        self._deliver(self.recognizer.flush())
        with self._cond:
            self.finished, self._busy = True, False
            self._cond.notify_all()

    def _listen_mic(self) -> None:
        for chunk in self._mic:
            if self._stopping:
                break
            self._deliver(self.recognizer.accept(chunk))
