"""Stage 1 from sound: offline speech recognition against the command grammar.

``RECOGNIZERS`` names the backends; :func:`build_recognizer` builds one. Sources are in
:mod:`.audio` (WAV/raw files, microphone) and :mod:`.text` (timed text).
"""

from __future__ import annotations

from ..registry import build_backend
from .base import SAMPLE_RATE, AudioChunk, Recognition, Recognizer, TimedText

RECOGNIZERS: dict[str, str] = {
    "pocketsphinx": "nvp_hri.speech.pocketsphinx_asr:PocketSphinxRecognizer",
    "vosk": "nvp_hri.speech.vosk_asr:VoskRecognizer",
    "whisper": "nvp_hri.speech.whisper_asr:WhisperRecognizer",
    "text": "nvp_hri.speech.text:TextRecognizer",
    "ros": "nvp_hri.speech.ros_topic:RosTopicRecognizer",
}

DEFAULT_RECOGNIZER = "pocketsphinx"


def build_recognizer(name: str = DEFAULT_RECOGNIZER, **kwargs) -> Recognizer:
    """Build the recogniser ``name`` (``vosk`` takes ``model_path``, ``whisper`` ``model_path``)."""
    return build_backend(RECOGNIZERS, "recognizer", name, **kwargs)


__all__ = ["DEFAULT_RECOGNIZER", "RECOGNIZERS", "SAMPLE_RATE", "AudioChunk", "Recognition", "Recognizer",
           "TimedText", "build_recognizer"]
