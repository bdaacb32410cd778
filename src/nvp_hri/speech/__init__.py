"""Stage 1 from sound: offline speech recognition against the command grammar.

``RECOGNIZERS`` names the backends; :func:`build_recognizer` builds one. Sources are in
:mod:`.audio` (WAV/raw files, microphone) and :mod:`.text` (timed text).
"""

from __future__ import annotations

import importlib.util

from ..registry import build_backend
from .base import SAMPLE_RATE, AudioChunk, Recognition, Recognizer, TimedText

RECOGNIZERS: dict[str, str] = {
    "pocketsphinx": "nvp_hri.speech.pocketsphinx_asr:PocketSphinxRecognizer",
    "vosk": "nvp_hri.speech.vosk_asr:VoskRecognizer",
    "whisper": "nvp_hri.speech.whisper_asr:WhisperRecognizer",
    "text": "nvp_hri.speech.text:TextRecognizer",
    "ros": "nvp_hri.speech.ros_topic:RosTopicRecognizer",
}

#: The name that picks :func:`default_recognizer` (``nvp-hri listen`` without ``--asr``; a cell
#: file's ``asr = "auto"``).
AUTO = "auto"
#: The recogniser of the base install (English).
DEFAULT_RECOGNIZER = "pocketsphinx"


def default_recognizer(language: str = "en") -> str:
    """The best measured recogniser that is installed for ``language`` (docs/speech.md,
    bench ``speech``): ``whisper`` held to the grammar when the ``whisper`` extra is installed — on
    English accents it was never tuned on it hears 77.6 % of commands exactly against PocketSphinx's
    22.4 % (55.2 % against 7.8 % at 15 dB) and asks rather than guesses; PocketSphinx otherwise
    (English), or Vosk with the ``korean`` extra (Korean). A language with nothing installed gets
    ``whisper``, whose error names the extra to install."""
    from .whisper_asr import bundled_available

    if bundled_available():
        return "whisper"
    if language == "en":
        return DEFAULT_RECOGNIZER
    from .vosk_asr import bundled_model

    if importlib.util.find_spec("vosk") is not None and bundled_model(language) is not None:
        return "vosk"
    return "whisper"


def build_recognizer(name: str = AUTO, **kwargs) -> Recognizer:
    """Build the recogniser ``name`` (``vosk`` takes ``model_path``, ``whisper`` ``model_path``;
    ``auto``: :func:`default_recognizer` for the ``language`` keyword, English if none)."""
    if name == AUTO:
        name = default_recognizer(kwargs.get("language", "en"))
    return build_backend(RECOGNIZERS, "recognizer", name, **kwargs)


__all__ = ["AUTO", "DEFAULT_RECOGNIZER", "RECOGNIZERS", "SAMPLE_RATE", "AudioChunk", "Recognition", "Recognizer",
           "TimedText", "build_recognizer", "default_recognizer"]
