"""Spoken feedback: short confirmations the operator can follow without reading the screen.

``SPEAKERS``: ``espeak`` (Debian's ``espeak-ng``, offline), ``print`` (a line on the console) and
``none`` (silent). Build one with
:func:`build_speaker` and attach :class:`SpokenFeedback` to an interaction loop as an event observer
(see :mod:`nvp_hri.app.events`): it says "the red object — say confirm" when a new target is
highlighted, "got it" on an approval, the fuser's prompts ("point at what to pick..."), the
cross-check's refusal and the outcome. Speaking never blocks the loop: phrases go to a worker
thread, and a newer phrase replaces one not yet started (a stop is always said).

Objects have no names (no detector knows them), so they are described by colour (the mean colour
of their mask in the camera image) and, when several share it, by side as the operator sees it.
"""

from __future__ import annotations

import colorsys
import queue
import shutil
import subprocess
import threading
from abc import ABC, abstractmethod

import numpy as np

from ..errors import ConfigError, DependencyMissing
from ..registry import build_backend, build_from_options, refuse_options

SPEAKERS = {
    "espeak": "nvp_hri.feedback.tts:EspeakSpeaker",
    "print": "nvp_hri.feedback.tts:PrintSpeaker",
    "none": "nvp_hri.feedback.tts:SilentSpeaker",
}


class Speaker(ABC):
    """Says a phrase; ``say`` returns when it has been spoken (or written, with ``wav_path``)."""

    @abstractmethod
    def say(self, text: str) -> None: ...

    def close(self) -> None:
        pass

    @classmethod
    def from_cell(cls, cell_file, context=None) -> Speaker:
        """The speaker a cell file names, from its ``[tts.options]``."""
        return build_from_options(cls, cell_file, "tts", (TypeError, ValueError))


class PrintSpeaker(Speaker):
    """Writes each phrase as a line ``robot says: ...`` (stderr unless ``stream`` is given)."""

    def __init__(self, stream=None):
        self.stream = stream

    @classmethod
    def from_cell(cls, cell_file, context=None) -> PrintSpeaker:
        refuse_options(cell_file, "tts", "the 'print' speaker")
        return cls(getattr(context, "log", None))

    def say(self, text: str) -> None:
        import sys

        print(f"robot says: {text}", file=self.stream or sys.stderr, flush=True)


class SilentSpeaker(Speaker):
    """Says nothing; keeps what it was asked to say in ``said`` (for logs and tests)."""

    def __init__(self, **_):
        self.said: list[str] = []

    def say(self, text: str) -> None:
        self.said.append(text)


class EspeakSpeaker(Speaker):
    """``espeak-ng`` (apt install espeak-ng). ``rate``: words per minute (slower helps older users);
    ``wav_path``: write the speech to this WAV file instead of the sound card."""

    def __init__(self, voice: str = "en", rate: int = 150, wav_path: str | None = None, executable: str = "espeak-ng"):
        if not 80 <= int(rate) <= 450:
            raise ConfigError("EspeakSpeaker.rate: words per minute in [80, 450]")
        exe = shutil.which(executable)
        if exe is None:
            raise DependencyMissing(f"spoken feedback needs {executable!r}, which is not on PATH: "
                                    "apt-get install espeak-ng (or pass --speaker none)")
        self.cmd = [exe, "-v", voice, "-s", str(int(rate))]
        self.wav_path = wav_path
        self.said: list[str] = []

    @classmethod
    def from_cell(cls, cell_file, context=None) -> Speaker:
        """From ``[tts.options]``; the voice defaults to the cell's language's (Korean: "ko")."""
        from ..language.packs import language_pack
        from ..registry import build_from_options

        voice = language_pack(getattr(cell_file, "language", "en")).espeak_voice
        if "voice" in cell_file.options.get("tts", {}):
            return build_from_options(cls, cell_file, "tts", (TypeError, ValueError))
        return build_from_options(cls, cell_file, "tts", (TypeError, ValueError), voice=voice)

    def say(self, text: str) -> None:
        cmd = self.cmd + (["-w", self.wav_path] if self.wav_path else []) + ["--", text]
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=30)
        if proc.returncode != 0:
            raise RuntimeError(f"espeak-ng failed ({proc.returncode}): {proc.stderr.strip()[:200]}")
        self.said.append(text)


def build_speaker(name: str = "espeak", **kwargs) -> Speaker:
    """A speaker from ``SPEAKERS`` by name; an unknown name lists the known ones."""
    return build_backend(SPEAKERS, "speaker", name, **kwargs)


# -- what to say --------------------------------------------------------------------------------
_HUES = [(15, "red"), (40, "orange"), (70, "yellow"), (165, "green"), (200, "cyan"), (260, "blue"),
         (300, "purple"), (345, "pink"), (360, "red")]


def colour_name(rgb) -> str:
    """A plain colour word for an RGB triple (0–255)."""
    r, g, b = (float(v) / 255.0 for v in rgb)
    h, s, v = colorsys.rgb_to_hsv(r, g, b)
    if v < 0.2:
        return "black"
    if s < 0.18:
        return "white" if v > 0.8 else "grey"
    hue = h * 360.0
    if 15 <= hue < 45 and v < 0.6:
        return "brown"
    return next(name for limit, name in _HUES if hue < limit)


def object_colours(scene, frame) -> dict[int, str | None]:
    """{Γ index: the colour word of its mask's mean colour (None without a mask)}: what the spoken
    feedback calls each object, and what "the red one" is matched against."""
    return {o.index: colour_name(frame.rgb[o.mask].mean(axis=0)) if o.mask is not None and o.mask.any() else None
            for o in scene.objects}


def describe_objects(scene, frame, language: str = "en") -> dict[int, str]:
    """{Γ index: "the red object" / "the red object on the left"} from the masks' mean colours, in
    ``language`` (a language pack's code; the pack's ``object.*`` messages and colour words)."""
    from ..language.packs import language_pack

    pack = language_pack(language)
    colours = object_colours(scene, frame)
    out = {}
    for o in scene.objects:
        c = colours[o.index]
        same = [p for p in scene.objects if colours[p.index] == c]
        colour = pack.colour_word(c) if c else None
        base = pack.message("object.colour", colour=colour) if colour else pack.message("object.index", n=o.index)
        where = None
        if len(same) > 1 and o.mask is not None and o.mask.any():
            cols = {p.index: np.nonzero(p.mask)[1].mean() for p in same if p.mask is not None and p.mask.any()}
            rank = sorted(cols, key=cols.get)
            if o.index == rank[0]:
                where = "object.left"
            elif o.index == rank[-1]:
                where = "object.right"
            else:
                where = "object.middle" if len(rank) == 3 else "object.number"
        out[o.index] = pack.message(where, name=base, n=o.index) if where else base
    return out


class SpokenFeedback:
    """Event observer that speaks short confirmations on a worker thread.

    ``close()`` lets what is queued be said, then stops the worker (waiting at most ``timeout`` s).
    """

    def __init__(self, speaker: Speaker, say_prompts: bool = True, language: str = "en"):
        from ..language.packs import language_pack

        self.speaker = speaker
        self.say_prompts = say_prompts
        self.language = language
        self._pack = language_pack(language)
        self.names: dict[int, str] = {}
        self.errors: list[str] = []
        self._q: queue.Queue = queue.Queue()
        self._thread = threading.Thread(target=self._work, name="spoken-feedback", daemon=True)
        self._thread.start()

    def _work(self) -> None:
        while True:
            text = self._q.get()
            if text is None:
                return
            try:
                self.speaker.say(text)
            except Exception as exc:  # a sound problem must not stop the loop: note it once
                if not self.errors:
                    import sys
                    print(f"nvp-hri: spoken feedback failed: {exc}", file=sys.stderr)
                self.errors.append(str(exc))

    def _say(self, text: str, urgent: bool = False) -> None:
        if not urgent:  # a newer phrase makes an unsaid older one pointless
            try:
                while True:
                    self._q.get_nowait()
            except queue.Empty:
                pass
        self._q.put(text)

    def phrase(self, event) -> str | None:
        """What to say for one event (None: nothing)."""
        k, d = event.kind, event.data
        if k == "scene" and "scene" in event.objects and "frame" in event.objects:
            self.names = describe_objects(event.objects["scene"], event.objects["frame"], self.language)
            return None
        m = self._pack.message
        if k == "target" and d.get("target") is not None and d.get("action"):
            name = self.names.get(d["target"]) or m("object.index", n=d["target"])
            return m("feedback.target", name=name)
        if k == "approval":
            return m("feedback.approval")
        if k == "stop":
            return m("feedback.stopping")
        if k == "utterance" and self.say_prompts and d.get("prompt") and d.get("source") != "button":
            prompt = d["prompt"]
            return prompt if len(prompt) <= 80 else prompt.split(":")[0].split("(")[0].strip()
        if k == "plan":
            return m("feedback.moving") if d.get("ok") else m("feedback.unsafe")
        if k == "execution" and not d.get("result", {}).get("ok", True):
            return m("feedback.arm_stopped")
        return None

    def __call__(self, event) -> None:
        text = self.phrase(event)
        if text:
            self._say(text, urgent=event.kind == "stop")

    def close(self, timeout: float = 10.0) -> None:
        self._q.put(None)
        self._thread.join(timeout)
        self.speaker.close()
