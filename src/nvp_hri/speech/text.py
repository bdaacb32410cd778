"""The text recogniser: a stream of timed text, as the simulated operator speaks it."""

from __future__ import annotations

import json
import math
from collections.abc import Iterator
from pathlib import Path

from ..errors import ConfigError, InputFileError
from ..registry import refuse_options
from .base import Recognition, Recognizer, TimedText, make_recognition


class TextRecognizer(Recognizer):
    """``text``: each :class:`TimedText` is one utterance, heard exactly as written (in ``language``)."""

    name = "text"

    def __init__(self, language: str = "en"):
        from ..language.packs import language_pack

        self.language = language_pack(language).code

    @classmethod
    def from_cell(cls, cell_file, context=None):
        """The loop's speech stage: in the simulated cell the operator's script (the scenario's
        utterances at their times); beside a real camera the timed text of ``[asr.options] file``
        (:class:`TimedTextListener`)."""
        if context is not None and context.world is not None:
            refuse_options(cell_file, "asr", "the 'text' recogniser in the simulated cell (the operator's script)")
            return context.world.script
        return TimedTextListener.from_cell(cell_file, context)

    def accept(self, item) -> list[Recognition]:
        if not isinstance(item, TimedText):
            raise ConfigError(f"the text recogniser takes TimedText, got {type(item).__name__}")
        return [make_recognition(item.text, item.t_start, item.t_end, backend=self.name, language=self.language)]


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


class TimedTextListener:
    """``asr = "text"`` beside a real camera: the timed text of ``[asr.options] file`` (``T_START T_END
    words`` lines or JSON lines, as :func:`read_text_stream` reads them; relative paths from the cell
    file's folder). Times are seconds from the moment the loop first listens (after the first
    scene), put on the loop's clock; each utterance is delivered once its end has passed."""

    ended = "speech: the timed text is over"

    def __init__(self, file, base_dir=".", language: str = "en"):
        path = Path(file)
        if not path.is_absolute():
            path = Path(base_dir) / path
        self._items = sorted(read_text_stream(path), key=lambda i: i.t_end)
        self._recognizer = TextRecognizer(language)
        self._t0: float | None = None
        self._last_end = -float("inf")

    @classmethod
    def from_cell(cls, cell_file, context=None) -> TimedTextListener:
        opts = dict(cell_file.options.get("asr", {}))
        if "file" not in opts:
            raise ConfigError(f"{cell_file.source}: asr.options.file: asr = \"text\" beside a real camera needs "
                              "a file of timed text ('T_START T_END words' lines)")
        try:
            opts.setdefault("language", getattr(cell_file, "language", "en"))
            return cls(opts.pop("file"), Path(cell_file.source).parent, **opts)
        except TypeError as exc:
            raise ConfigError(f"{cell_file.source}: asr.options: {exc}") from None

    def more(self) -> bool:
        """Whether anything is left to say."""
        return self._t0 is None or bool(self._items)

    def listen(self, now: float) -> None:
        if self._t0 is None:
            self._t0 = now

    def poll(self, now: float) -> list:
        out = []
        while self._t0 is not None and self._items and self._t0 + self._items[0].t_end <= now:
            item = self._items.pop(0)
            timed = TimedText(item.text, self._t0 + item.t_start, self._t0 + item.t_end)
            self._last_end = timed.t_end
            out += [r.utterance for r in self._recognizer.accept(timed) if r.utterance is not None]
        return out

    def exhausted(self, now: float) -> bool:
        """Everything has been said, a second ago: nothing more will be heard."""
        return self._t0 is not None and not self._items and now - self._last_end > 1.0

    def close(self) -> None: ...
