"""The text recogniser: a stream of timed text, as the simulated operator speaks it."""

from __future__ import annotations

import json
import math
from collections.abc import Iterator
from pathlib import Path

from ..errors import ConfigError, InputFileError
from .base import Recognition, Recognizer, TimedText, make_recognition


class TextRecognizer(Recognizer):
    """``text``: each :class:`TimedText` is one utterance, heard exactly as written."""

    name = "text"

    def accept(self, item) -> list[Recognition]:
        if not isinstance(item, TimedText):
            raise ConfigError(f"the text recogniser takes TimedText, got {type(item).__name__}")
        return [make_recognition(item.text, item.t_start, item.t_end, backend=self.name)]


def read_text_stream(path: str | Path) -> Iterator[TimedText]:
    """Timed text from a file: one utterance per line, either ``T_START T_END words...`` or a JSON
    object ``{"text": ..., "t_start": s, "t_end": s}``. Blank lines and ``#`` comments are skipped."""
    path = Path(path)
    try:
        lines = path.read_text(encoding="utf-8").splitlines()
    except UnicodeDecodeError as exc:
        raise InputFileError(f"{path}: not UTF-8 text (byte {exc.start})") from None
    except OSError as exc:
        raise InputFileError(f"{path}: {exc.strerror or exc}") from None
    for n, line in enumerate(lines, 1):
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        try:
            if line.startswith("{"):
                obj = json.loads(line)
                item = TimedText(str(obj["text"]), float(obj["t_start"]), float(obj.get("t_end", obj["t_start"])))
            else:
                t0, t1, text = line.split(maxsplit=2)
                item = TimedText(text, float(t0), float(t1))
        except (ValueError, KeyError, TypeError, OverflowError, RecursionError):
            raise InputFileError(f"{path}:{n}: expected 'T_START T_END words' or JSON with text, t_start, t_end") from None
        if not (math.isfinite(item.t_start) and math.isfinite(item.t_end)):
            raise InputFileError(f"{path}:{n}: times must be finite seconds, got {item.t_start} and {item.t_end}")
        if item.t_end < item.t_start:
            raise InputFileError(f"{path}:{n}: t_end {item.t_end} is before t_start {item.t_start}")
        yield item
