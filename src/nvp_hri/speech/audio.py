"""Audio sources: WAV and raw files, and a microphone, each a stream of :class:`AudioChunk`.

All deliver 16 kHz mono int16 with chunk times on the session clock. A file's clock starts at
``t0`` (its first sample); the microphone stamps each block with ``clock()`` (default
``time.monotonic``, the clock the live loop stamps camera frames with) minus the input latency.
"""

from __future__ import annotations

import logging
import queue
import time
import wave
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np

from ..errors import ConfigError, DependencyMissing, DeviceNotConnected, InputFileError
from .base import SAMPLE_RATE, AudioChunk

log = logging.getLogger(__name__)

CHUNK_S = 0.03


def read_wav(path: str | Path, sample_rate: int = SAMPLE_RATE) -> np.ndarray:
    """A WAV file as (N,) int16 mono at ``sample_rate``: channels are averaged, other rates resampled."""
    path = Path(path)
    try:
        with wave.open(str(path), "rb") as w:
            rate, width, channels = w.getframerate(), w.getsampwidth(), w.getnchannels()
            data = w.readframes(w.getnframes())
    except (OSError, EOFError, wave.Error) as exc:
        raise InputFileError(f"{path}: not a readable WAV file ({exc})") from None
    if width != 2:
        raise InputFileError(f"{path}: {8 * width}-bit samples; expected 16-bit PCM "
                             f"(convert: sox {path.name} -b 16 out.wav)")
    x = np.frombuffer(data, "<i2").astype(np.float64)
    if channels > 1:
        x = x[: len(x) // channels * channels].reshape(-1, channels).mean(axis=1)
    if rate != sample_rate:
        from math import gcd

        from scipy.signal import resample_poly

        log.info("%s: resampling %d Hz to %d Hz", path, rate, sample_rate)
        g = gcd(rate, sample_rate)
        x = resample_poly(x, sample_rate // g, rate // g)
    return np.clip(np.round(x), -32768, 32767).astype(np.int16)


def read_raw(path: str | Path) -> np.ndarray:
    """Headerless 16 kHz mono little-endian int16 (the format of PocketSphinx's test recordings)."""
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise InputFileError(f"{path}: {exc.strerror}") from None
    if len(data) % 2:
        raise InputFileError(f"{path}: odd byte count; expected 16-bit samples")
    return np.frombuffer(data, "<i2").astype(np.int16)


def write_wav(path: str | Path, samples: np.ndarray, sample_rate: int = SAMPLE_RATE) -> None:
    with wave.open(str(path), "wb") as w:
        w.setnchannels(1)
        w.setsampwidth(2)
        w.setframerate(sample_rate)
        w.writeframes(np.asarray(samples, dtype="<i2").tobytes())


def chunks(samples: np.ndarray, t0: float = 0.0, sample_rate: int = SAMPLE_RATE,
           chunk_s: float = CHUNK_S) -> Iterator[AudioChunk]:
    """Cut a recording into the blocks a live stream would deliver."""
    n = max(1, int(round(chunk_s * sample_rate)))
    for k in range(0, len(samples), n):
        yield AudioChunk(np.ascontiguousarray(samples[k : k + n], dtype=np.int16), sample_rate, t0 + k / sample_rate)


def _sounddevice():
    try:
        import sounddevice
    except ImportError:
        raise DependencyMissing("the microphone needs `pip install sounddevice`") from None
    except OSError as exc:  # the Python package is there but PortAudio is not
        raise DependencyMissing(f"the microphone needs PortAudio: `apt-get install libportaudio2` ({exc})") from None
    return sounddevice


def input_devices() -> list[dict]:
    """The audio input devices PortAudio sees: ``[{"index", "name", "channels", "default_rate"}]``."""
    sd = _sounddevice()
    return [{"index": i, "name": d["name"], "channels": d["max_input_channels"],
             "default_rate": d["default_samplerate"]}
            for i, d in enumerate(sd.query_devices()) if d["max_input_channels"] > 0]


class Microphone:
    """A microphone as a stream of 16 kHz mono int16 chunks (``sounddevice`` / PortAudio).

    ``device``: index or name substring (None: the system default input). ``open()`` checks that the
    device exists and records at ``sample_rate`` mono, else raises :class:`DeviceNotConnected` or
    :class:`ConfigError` saying which devices there are. Use as a context manager.
    """

    def __init__(self, device: int | str | None = None, sample_rate: int = SAMPLE_RATE, chunk_s: float = CHUNK_S,
                 clock: Callable[[], float] = time.monotonic):
        if sample_rate != SAMPLE_RATE:
            raise ConfigError(f"the recognisers take {SAMPLE_RATE} Hz audio; sample_rate={sample_rate}")
        self.device, self.sample_rate, self.chunk_s, self.clock = device, sample_rate, chunk_s, clock
        self._stream = None
        self._queue: queue.Queue = queue.Queue()
        self.overflows = 0

    def open(self) -> Microphone:
        sd = _sounddevice()
        devices = input_devices()
        if not devices:
            raise DeviceNotConnected("no microphone: PortAudio lists no audio input device")
        known = "; ".join(f"{d['index']}: {d['name']}" for d in devices)
        try:
            sd.check_input_settings(device=self.device, channels=1, dtype="int16", samplerate=self.sample_rate)
        except ValueError as exc:
            msg = str(exc)
            if "sample rate" in msg.lower():
                raise ConfigError(f"microphone {self.device!r} cannot record {self.sample_rate} Hz mono: {msg}. "
                                  f"Input devices: {known}") from None
            raise DeviceNotConnected(f"microphone {self.device!r}: {msg}. Input devices: {known}") from None

        def callback(indata, frames, t, status):
            if status.input_overflow:
                self.overflows += 1
            # Session time of the block's first sample: now, less what the block and the ADC took.
            delay = max(0.0, t.currentTime - t.inputBufferAdcTime) if t.inputBufferAdcTime else 0.0
            self._queue.put((bytes(indata), self.clock() - delay - frames / self.sample_rate))

        self._stream = sd.RawInputStream(samplerate=self.sample_rate, blocksize=int(self.chunk_s * self.sample_rate),
                                         device=self.device, channels=1, dtype="int16", callback=callback)
        self._stream.start()
        return self

    def close(self) -> None:
        if self._stream is not None:
            self._stream.stop()
            self._stream.close()
            self._stream = None

    def __enter__(self) -> Microphone:
        return self.open()

    def __exit__(self, *exc) -> None:
        self.close()

    def __iter__(self) -> Iterator[AudioChunk]:
        if self._stream is None:
            raise DeviceNotConnected("Microphone.open() first (or use it as a context manager)")
        while self._stream is not None:
            try:
                data, t = self._queue.get(timeout=1.0)
            except queue.Empty:
                continue
            yield AudioChunk(np.frombuffer(data, "<i2").astype(np.int16), self.sample_rate, t)
