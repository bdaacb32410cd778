"""Audio sources: WAV and raw files, and a microphone, each a stream of :class:`AudioChunk`.

All deliver 16 kHz mono int16 with chunk times on the session clock. A file's clock starts at
``t0`` (its first sample); the microphone stamps each block with ``clock()`` (default
``time.monotonic``, the clock the live loop stamps camera frames with) minus the input latency.
"""

from __future__ import annotations

import logging
import queue
import struct
import time
import wave
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import ConfigError, DependencyMissing, DeviceNotConnected, InputFileError
from .base import SAMPLE_RATE, AudioChunk

log = logging.getLogger(__name__)

CHUNK_S = 0.03


#: The sample rates (Hz) a WAV file may declare: below 4 kHz there is no speech band left to
#: recognise (and a 400 kB file at 1 Hz would resample into 24 GiB); above 192 kHz no recorder writes.
WAV_RATES = (4000, 192000)
#: Resampling ratios are exact up to this many in numerator and denominator (44.1 kHz → 16 kHz is
#: 160/441); a rate with no common factor (44101 Hz) is taken as the nearest such ratio (< 2 ppm
#: off), which keeps the filter a few hundred kB instead of tens of MB.
MAX_RATIO_TERMS = 1000
#: Bytes read from a WAV file at a time: memory is bounded by this and the resampler's block, not
#: by the file (a one-hour file streams through a few MB).
READ_BYTES = 1 << 16


@dataclass(frozen=True)
class WavInfo:
    """A WAV file's header, checked: 16-bit PCM, ``channels`` ≥ 1, ``rate`` within :data:`WAV_RATES`.
    ``frames``: what the header declares (a file may hold fewer: see :func:`wav_blocks`)."""

    path: Path
    rate: int
    channels: int
    frames: int


def open_wav(path: str | Path) -> WavInfo:
    """Check a WAV file's header (InputFileError naming the file) without reading its samples."""
    path = Path(path)
    try:
        with wave.open(str(path), "rb") as w:
            rate, width, channels, frames = w.getframerate(), w.getsampwidth(), w.getnchannels(), w.getnframes()
    except (OSError, EOFError, wave.Error, struct.error, ValueError, OverflowError) as exc:
        why = exc.strerror if isinstance(exc, OSError) and exc.strerror else exc
        raise InputFileError(f"{path}: not a readable WAV file ({why or type(exc).__name__})") from None
    if width != 2:
        raise InputFileError(f"{path}: {8 * width}-bit samples; expected 16-bit PCM "
                             f"(convert: sox {path.name} -b 16 out.wav)")
    if not WAV_RATES[0] <= rate <= WAV_RATES[1]:
        raise InputFileError(f"{path}: the header says {rate} Hz; expected a sample rate of "
                             f"{WAV_RATES[0]}-{WAV_RATES[1]} Hz (is the header damaged?)")
    return WavInfo(path, rate, channels, frames)


def wav_blocks(path: str | Path, sample_rate: int = SAMPLE_RATE, block_s: float = 1.0) -> Iterator[np.ndarray]:
    """A WAV file as consecutive (N,) int16 mono blocks at ``sample_rate`` (about ``block_s`` long):
    channels averaged, other rates resampled (``scipy.signal.resample_poly``'s filter, the same
    samples as resampling the whole file at once). The header is checked now; the samples are read as
    the blocks are taken, so memory does not grow with the file. A file that holds fewer frames than
    its header declares (cut short, or a stream's placeholder length) gives the frames it holds."""
    info = open_wav(path)
    return _wav_blocks(info, sample_rate, block_s)


def _mono_pieces(info: WavInfo) -> Iterator[np.ndarray]:
    """The file's frames as float64 mono pieces of at most READ_BYTES."""
    frame_bytes = 2 * info.channels
    per_read = max(1, READ_BYTES // frame_bytes)
    got = 0
    try:
        with wave.open(str(info.path), "rb") as w:
            while True:
                data = w.readframes(per_read)
                usable = len(data) // frame_bytes * frame_bytes  # a frame cut at the end of the file: dropped
                if not usable:
                    break
                x = np.frombuffer(data[:usable], "<i2").astype(np.float64)
                if info.channels > 1:
                    x = x.reshape(-1, info.channels).mean(axis=1)
                got += len(x)
                yield x
    except (OSError, EOFError, wave.Error, struct.error) as exc:
        raise InputFileError(f"{info.path}: not a readable WAV file ({exc})") from None
    if got < info.frames:
        log.warning("%s: the header declares %d frames, the file holds %d (cut short?); read those",
                    info.path, info.frames, got)


def _wav_blocks(info: WavInfo, sample_rate: int, block_s: float) -> Iterator[np.ndarray]:
    pieces = _mono_pieces(info)
    if info.rate == sample_rate:
        for x in pieces:
            yield np.round(x).astype(np.int16)  # the channels' mean, rounded half to even
        return
    from fractions import Fraction

    from scipy.signal import firwin, resample_poly

    ratio = Fraction(sample_rate, info.rate)
    if max(ratio.numerator, ratio.denominator) > MAX_RATIO_TERMS:
        ratio = ratio.limit_denominator(MAX_RATIO_TERMS)
    up, down = ratio.numerator, ratio.denominator
    log.info("%s: resampling %d Hz to %d Hz (x %d/%d)", info.path, info.rate, sample_rate, up, down)
    max_rate = max(up, down)
    taps = firwin(2 * 10 * max_rate + 1, 1.0 / max_rate, window=("kaiser", 5.0))  # resample_poly's own
    # Blocks of L input samples, each resampled with C samples of context on either side (more than
    # the filter's half-length), both multiples of `down` so each block starts on an output sample.
    context = -(-(10 * max_rate // up + 2) // down) * down
    block = max(down, int(block_s * info.rate) // down * down)
    buf = np.zeros(0)
    buf_start = start = 0  # input index of buf[0], of the next block
    done = False
    while True:
        while not done and buf_start + len(buf) < start + block + context:
            x = next(pieces, None)
            if x is None:
                done = True
            else:
                buf = np.concatenate([buf, x])
        end = buf_start + len(buf)
        if start >= end:
            return
        lo, hi = max(0, start - context), min(end, start + block + context)
        y = resample_poly(buf[lo - buf_start : hi - buf_start], up, down, window=taps)
        first = (start - lo) * up // down
        last = None if done and start + block >= end else first + block * up // down
        yield np.clip(np.round(y[first:last]), -32768, 32767).astype(np.int16)
        start += block
        keep = max(0, start - context - buf_start)
        buf, buf_start = buf[keep:], buf_start + keep


def read_wav(path: str | Path, sample_rate: int = SAMPLE_RATE) -> np.ndarray:
    """A WAV file as (N,) int16 mono at ``sample_rate``: channels are averaged, other rates resampled.
    The whole file in memory (as 16 kHz int16); a long one is better taken by :func:`wav_chunks`."""
    parts = list(wav_blocks(path, sample_rate))
    return np.concatenate(parts) if parts else np.zeros(0, np.int16)


def wav_chunks(path: str | Path, t0: float = 0.0, sample_rate: int = SAMPLE_RATE,
               chunk_s: float = CHUNK_S) -> Iterator[AudioChunk]:
    """A WAV file cut into the blocks a live stream would deliver, read as they are taken (the same
    chunks as ``chunks(read_wav(path), ...)``, in memory bounded by a block, not by the file). The
    header is checked now: a bad file fails here, not at the first chunk."""
    blocks = wav_blocks(path, sample_rate)
    return _rechunk(blocks, t0, sample_rate, chunk_s)


def _rechunk(blocks: Iterator[np.ndarray], t0: float, sample_rate: int, chunk_s: float) -> Iterator[AudioChunk]:
    n = max(1, int(round(chunk_s * sample_rate)))
    pending, k = np.zeros(0, np.int16), 0
    for b in blocks:
        pending = np.concatenate([pending, b]) if len(pending) else b
        whole = len(pending) // n * n
        for i in range(0, whole, n):
            yield AudioChunk(np.ascontiguousarray(pending[i : i + n]), sample_rate, t0 + (k + i) / sample_rate)
        k += whole
        pending = pending[whole:]
    if len(pending):
        yield AudioChunk(np.ascontiguousarray(pending), sample_rate, t0 + k / sample_rate)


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
