"""A speech test corpus made with ``espeak-ng``: the paper's command sequences, several voices and
rates, with noise mixed in at a chosen SNR. Nothing is checked in; everything is regenerated.

Levels are set like a real close-talk recording (PocketSphinx's own test recordings): speech peaks
near -20 dBFS and a noise floor near -65 dBFS, so "clean" still has a microphone's hiss.

``python -m nvp_hri.speech.corpus OUT_DIR`` writes the corpus as WAV files and a ``manifest.json``.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
import tempfile
import tomllib
import wave
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numpy as np

from ..errors import DependencyMissing
from .base import SAMPLE_RATE

VOICES = ("en-us", "en-gb", "en+f3", "en-us+m3")
#: espeak-ng English accents the corpus and the adaptation prompts never use: two to tune new-voice
#: settings on, four held apart from all tuning and reported on their own (accents and pitch variants).
NEW_VOICES_TUNING = ("en-gb-x-rp", "en-gb-scotland")
NEW_VOICES_HELD_APART = ("en-029", "en-us-nyc+f2", "en-gb-x-gbcwmd+m3", "en-gb-x-gbclan+f4")
RATES = (150, 175)  # words per minute
SPEECH_RMS = 0.3 * 3000.0 / 32768.0  # full-scale fraction
FLOOR_RMS = 20.0 / 32768.0

#: Words said beside the paper's scenarios: metrics, speeds, cancel and stop.
EXTRA_COMMANDS = (
    "forty five degrees", "a quarter turn", "pour it slowly", "move it left ten centimetres",
    "move it up five centimetres", "pour it fast", "cancel", "stop", "yes", "finish", "halt",
    "one hundred and eighty degrees", "put it down gently",
)

#: Speech with no command in it, for babble and out-of-grammar checks.
OUT_OF_GRAMMAR = (
    "the weather was lovely this morning", "i would like a cup of coffee", "what time is the meeting",
    "she walked along the river bank", "my brother lives in a big city", "could you open the window",
    "the train leaves at noon from platform four", "we watched a film about whales",
)


#: Korean words said beside the paper's scenarios (``command_texts("ko")``).
EXTRA_COMMANDS_KO = (
    "사십오 도", "천천히 부어", "위로 오 센티 옮겨", "왼쪽으로 십 센티 옮겨", "빨리 부어", "취소", "정지", "네",
    "끝", "그만", "백팔십 도", "반 바퀴", "왼쪽 거", "빨간 거",
)


def scenario_utterances(language: str = "en") -> list[str]:
    """Every distinct thing the operator says in the paper's scenarios (in ``language``), in scenario order."""
    from ..sim.scenarios import SHIPPED

    data = tomllib.loads(resources.files("nvp_hri").joinpath(SHIPPED[language]).read_text(encoding="utf-8"))
    out: list[str] = []
    for scen in data.values():
        for seg in scen["segments"]:
            for step in seg:
                if "say" in step and step["say"] not in out:
                    out.append(step["say"])
    return out


def command_texts(language: str = "en") -> list[str]:
    """The corpus's commands: the scenarios' utterances, then the extra ones (in ``language``)."""
    said = scenario_utterances(language)
    extra = EXTRA_COMMANDS if language == "en" else EXTRA_COMMANDS_KO
    return said + [t for t in extra if t not in said]


def have_espeak() -> bool:
    return shutil.which("espeak-ng") is not None


def synthesize(text: str, voice: str = "en-us", rate: int = 175) -> np.ndarray:
    """``text`` spoken by espeak-ng as float64 samples at 16 kHz, full scale ±1, trimmed of silence."""
    if not have_espeak():
        raise DependencyMissing("the speech corpus needs espeak-ng: `apt-get install espeak-ng`")
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "say.wav"
        subprocess.run(["espeak-ng", "-v", voice, "-s", str(rate), "-w", str(path), text], check=True,
                       capture_output=True)
        with wave.open(str(path)) as w:
            rate_in = w.getframerate()
            x = np.frombuffer(w.readframes(w.getnframes()), "<i2").astype(np.float64) / 32768.0
    if rate_in != SAMPLE_RATE:
        from math import gcd

        from scipy.signal import resample_poly

        g = gcd(rate_in, SAMPLE_RATE)
        x = resample_poly(x, SAMPLE_RATE // g, rate_in // g)
    loud = np.flatnonzero(np.abs(x) > 1e-3)
    return x[loud[0] : loud[-1] + 1] if len(loud) else x


def _level(x: np.ndarray, rms: float) -> np.ndarray:
    r = np.sqrt(np.mean(x**2)) if len(x) else 0.0
    return x * (rms / r) if r > 0 else x


def noise(kind: str, n: int, rng: np.random.Generator, babble_voices: int = 4) -> np.ndarray:
    """Unit-RMS noise of ``kind``: "white", "pink" (1/f), or "babble" (overlapping espeak talkers)."""
    if kind == "white":
        x = rng.standard_normal(n)
    elif kind == "pink":
        spec = np.fft.rfft(rng.standard_normal(n))
        f = np.arange(len(spec), dtype=float)
        f[0] = 1.0
        x = np.fft.irfft(spec / np.sqrt(f), n)
    elif kind == "babble":
        x = np.zeros(n)
        for _ in range(babble_voices):
            talker = np.zeros(0)
            while len(talker) < n:
                text = OUT_OF_GRAMMAR[int(rng.integers(len(OUT_OF_GRAMMAR)))]
                voice = VOICES[int(rng.integers(len(VOICES)))]
                talker = np.concatenate([talker, synthesize(text, voice, int(rng.integers(140, 200)))])
            x += np.roll(talker[:n], int(rng.integers(n)))
    else:
        raise ValueError(f"noise kind {kind!r}; known: white, pink, babble")
    return _level(x, 1.0)


@dataclass(frozen=True)
class Segment:
    """One utterance in a generated stream: what was said and when (seconds from the stream start)."""

    text: str
    t_start: float
    t_end: float
    voice: str
    rate: int


def make_stream(texts: list[str], rng: np.random.Generator, voice: str = "en-us", rate: int = 175,
                snr_db: float | None = None, noise_kind: str = "white", gap_s: float = 1.0,
                lead_s: float = 0.8) -> tuple[np.ndarray, list[Segment]]:
    """``texts`` said one after another with ``gap_s`` of pause, as int16 at 16 kHz, with the truth.

    ``snr_db``: noise power relative to the speech's average power (None: only the noise floor).
    """
    parts, segments, t = [np.zeros(int(lead_s * SAMPLE_RATE))], [], lead_s
    for text in texts:
        x = _level(synthesize(text, voice, rate), SPEECH_RMS)
        segments.append(Segment(text, t, t + len(x) / SAMPLE_RATE, voice, rate))
        parts += [x, np.zeros(int(gap_s * SAMPLE_RATE))]
        t += len(x) / SAMPLE_RATE + gap_s
    y = np.concatenate(parts)
    y += FLOOR_RMS * rng.standard_normal(len(y))
    if snr_db is not None:
        y += noise(noise_kind, len(y), rng) * SPEECH_RMS / 10 ** (snr_db / 20)
    return np.clip(np.round(y * 32768.0), -32768, 32767).astype(np.int16), segments


def main(argv: list[str] | None = None) -> int:
    from .audio import write_wav

    argv = sys.argv[1:] if argv is None else argv
    if len(argv) != 1:
        print("usage: python -m nvp_hri.speech.corpus OUT_DIR", file=sys.stderr)
        return 2
    out = Path(argv[0])
    out.mkdir(parents=True, exist_ok=True)
    manifest = []
    rng = np.random.default_rng(0)
    for snr in (None, 20, 10, 5):
        for voice in VOICES:
            for rate in RATES:
                samples, segs = make_stream(command_texts(), rng, voice, rate, snr)
                name = f"commands_{voice.replace('+', '_')}_{rate}_{'clean' if snr is None else f'{snr}dB'}.wav"
                write_wav(out / name, samples)
                manifest.append({"file": name, "snr_db": snr, "voice": voice, "rate": rate,
                                 "segments": [s.__dict__ for s in segs]})
    (out / "manifest.json").write_text(json.dumps(manifest, indent=1))
    print(f"wrote {len(manifest)} streams to {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
