"""``vosk`` (the paper's recogniser): Kaldi models through ``vosk``, restricted to the command words.

No English model ships in any package registry: download one (e.g. ``vosk-model-small-en-us-0.15``)
from https://alphacephei.com/vosk/models, unpack it, and pass its folder as ``--vosk-model``.
"""

from __future__ import annotations

import json
from pathlib import Path

from ..errors import ConfigError, DependencyMissing
from .base import AudioRecognizer
from .jsgf import grammar_words

MODELS_URL = "https://alphacephei.com/vosk/models"


class VoskRecognizer(AudioRecognizer):
    name = "vosk"

    def __init__(self, model_path: str | Path | None = None, window: float = 0.3, ratio: float = 0.9,
                 vad_mode: int = 2, max_utterance_s: float = 10.0):
        if not model_path:
            raise ConfigError(f"vosk needs a model folder: pass --vosk-model PATH (English models, e.g. "
                              f"vosk-model-small-en-us-0.15, are at {MODELS_URL})")
        path = Path(model_path)
        if not (path / "am").is_dir() and not (path / "final.mdl").exists():
            raise ConfigError(f"--vosk-model {path}: not an unpacked Vosk model folder (no am/ inside); "
                              f"get one from {MODELS_URL}")
        try:
            import vosk
        except ImportError:
            raise DependencyMissing("vosk needs `pip install 'nvp-hri[vosk]'`") from None
        super().__init__(window, ratio, vad_mode, max_utterance_s)
        vosk.SetLogLevel(-1)
        self._model = vosk.Model(str(path))
        # "[unk]" lets out-of-vocabulary speech fall out instead of onto a command word.
        self._grammar = json.dumps(grammar_words() + ["[unk]"])
        self._vosk = vosk
        self._rec = None

    def _begin(self) -> None:
        self._rec = self._vosk.KaldiRecognizer(self._model, self.sample_rate, self._grammar)
        self._rec.SetWords(True)

    def _feed(self, pcm: bytes) -> str | None:
        self._rec.AcceptWaveform(pcm)
        return json.loads(self._rec.PartialResult()).get("partial")

    def _end(self) -> tuple[str, list[tuple[str, float, float]]]:
        result = json.loads(self._rec.FinalResult())
        words = [(w["word"], float(w["start"]), float(w["end"])) for w in result.get("result", [])
                 if w.get("word") != "[unk]"]
        text = " ".join(w for w, _, _ in words)
        # Vosk's word times count from the recogniser's start, which is this utterance's start.
        return text, words
