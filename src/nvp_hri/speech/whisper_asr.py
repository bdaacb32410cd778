"""``whisper`` (optional): ``faster-whisper`` on each endpointed utterance, prompted with the command
vocabulary; its free text is then mapped onto the grammar's words.

Models are not downloaded at run time: convert or download a CTranslate2 model (e.g.
``Systran/faster-whisper-tiny.en`` or ``-base.en`` from https://huggingface.co/Systran) and pass its
folder as ``--whisper-model``.
"""

from __future__ import annotations

import difflib
from pathlib import Path

import numpy as np

from ..errors import ConfigError, DependencyMissing
from ..language.grammar import tokenize
from .base import AudioRecognizer
from .jsgf import grammar_words

MODELS_URL = "https://huggingface.co/Systran (faster-whisper-tiny.en, faster-whisper-base.en)"


def map_to_grammar(text: str, vocabulary: list[str] | None = None, cutoff: float = 0.8) -> str:
    """Whisper's words onto the grammar's: digits and known words kept, near misses ("confirmed",
    "stops") snapped to the closest vocabulary word, anything else left out."""
    vocab = vocabulary or grammar_words()
    known = set(vocab)
    out = []
    for tok in tokenize(text):
        if tok in known or tok[0].isdigit():
            out.append(tok)
        elif len(tok) >= 5:  # short words are too close to each other to snap ("for" is not "four")
            close = difflib.get_close_matches(tok, vocab, n=1, cutoff=cutoff)
            if close:
                out.append(close[0])
    return " ".join(out)


class WhisperRecognizer(AudioRecognizer):
    name = "whisper"

    def __init__(self, model_path: str | Path | None = None, window: float = 0.3, ratio: float = 0.9,
                 vad_mode: int = 2, max_utterance_s: float = 10.0, compute_type: str = "int8", beam_size: int = 1,
                 cpu_threads: int = 0):
        if not model_path:
            raise ConfigError(f"whisper needs a CTranslate2 model folder: pass --whisper-model PATH ({MODELS_URL})")
        path = Path(model_path)
        if not (path / "model.bin").exists():
            raise ConfigError(f"--whisper-model {path}: no model.bin there; get a faster-whisper model from {MODELS_URL}")
        try:
            from faster_whisper import WhisperModel
        except ImportError:
            raise DependencyMissing("whisper needs `pip install 'nvp-hri[whisper]'`") from None
        super().__init__(window, ratio, vad_mode, max_utterance_s)
        self._model = WhisperModel(str(path), device="cpu", compute_type=compute_type, cpu_threads=cpu_threads)
        self.beam_size = beam_size
        self._vocab = grammar_words()
        self._prompt = "Robot commands: pick this up, confirm, put it there, pour it ninety degrees, slowly, done, stop."
        self._buf: list[bytes] = []

    def _begin(self) -> None:
        self._buf = []

    def _feed(self, pcm: bytes) -> str | None:
        self._buf.append(pcm)
        return None

    def _end(self) -> tuple[str, list[tuple[str, float, float]]]:
        audio = np.frombuffer(b"".join(self._buf), "<i2").astype(np.float32) / 32768.0
        segments, _ = self._model.transcribe(audio, language="en", initial_prompt=self._prompt,
                                             beam_size=self.beam_size, condition_on_previous_text=False,
                                             vad_filter=False, without_timestamps=True)
        text = " ".join(s.text for s in segments)
        return map_to_grammar(text, self._vocab), []
