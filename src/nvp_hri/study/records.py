"""Interaction records: one JSON line per event of every session, appended to a file the user names.

A *session* is one command run (a scenario in simulation, a task in the live loop). Its lines share
a ``session`` id; the first is ``run_start`` (with the participant's id, age group, method and
method order when given, and the wall-clock ``wall`` time in UTC), the last ``run_end``. Between
them: ``scene`` (Γ as numbers), ``target`` changes, ``utterance`` (text and times), ``approval``,
``stop``, ``intent``, ``plan`` (every attempt's verdict), ``execution``; ``run_end`` carries the
per-stage latency (ms), the interaction duration (s) and, where known, whether the targets were the
intended ones. Per-frame events are not written (only target changes).

Privacy: the record holds text and numbers only. No audio and no images are written unless asked
(``media=("images",)`` / ``("audio",)``: files beside the record, named in its lines). Nothing is
deleted unless asked: :func:`prune_records` (``nvp-hri study prune --older-than-days N``, or
``--retention-days N`` on a run) drops whole sessions older than N days and their media files.
"""

from __future__ import annotations

import json
import logging
import math
import os
import tempfile
import threading
import uuid
from dataclasses import asdict, dataclass
from datetime import UTC, datetime, timedelta
from pathlib import Path

from ..errors import ConfigError, InputFileError

log = logging.getLogger(__name__)

FORMAT = "nvp-hri-record/1"
#: The paper's age groups (years).
AGE_GROUPS = {"Y": (18, 35), "M": (36, 50), "O": (51, 65)}
MEDIA = ("images", "audio")
_SKIPPED = frozenset({"frame", "execution_start"})  # per-frame and bookkeeping events


def age_group_of(age: int) -> str:
    """The paper's group for an age in years (Y 18–35, M 36–50, O 51–65); ConfigError outside."""
    for g, (lo, hi) in AGE_GROUPS.items():
        if lo <= age <= hi:
            return g
    raise ConfigError(f"age {age}: outside the study's groups {AGE_GROUPS} (years)")


@dataclass(frozen=True)
class Participant:
    """Who is interacting. ``age_group``: Y, M or O (the paper's); ``method``: the interaction method
    tested in this session; ``method_order``: its position among the methods this participant tried
    (1 = first), the paper's *interaction order* factor."""

    id: str
    age_group: str | None = None
    method: str = "NVP-HRI"
    method_order: int | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.id, str) or not self.id.strip():
            raise ConfigError("Participant.id: a non-empty string is needed")
        if self.age_group is not None and self.age_group not in AGE_GROUPS:
            raise ConfigError(f"Participant.age_group: {self.age_group!r}; known: "
                              + ", ".join(f"{g} ({lo}-{hi})" for g, (lo, hi) in AGE_GROUPS.items()))
        if self.method_order is not None and (isinstance(self.method_order, bool)
                                              or not isinstance(self.method_order, int) or self.method_order < 1):
            raise ConfigError("Participant.method_order: an integer >= 1 (1 = the method tried first)")

    def to_dict(self) -> dict:
        return asdict(self)


def _jsonable(value):
    """Plain JSON types only (numpy scalars/arrays become numbers/lists; NaN becomes null)."""
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if hasattr(value, "tolist"):  # numpy
        return _jsonable(value.tolist())
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if value is None or isinstance(value, (str, int, float, bool)):
        return value
    raise TypeError(f"not recordable: {type(value).__name__}")


class InteractionRecorder:
    """An event observer (see :mod:`nvp_hri.app.events`) that appends each session to ``path``.

    Each line is written whole and flushed, so a crash loses at most the line being written and
    never corrupts earlier sessions. ``media`` opts in to writing camera images / audio beside the
    record (in ``<path stem>_media/``); by default none are written.
    """

    def __init__(self, path: str | Path, participant: Participant | None = None, media: tuple[str, ...] = ()):
        self.path = Path(path)
        unknown = [m for m in media if m not in MEDIA]
        if unknown:
            raise ConfigError(f"InteractionRecorder.media: unknown {unknown}; known: {', '.join(MEDIA)}")
        if not self.path.parent.is_dir():
            raise ConfigError(f"{self.path}: the folder {self.path.parent} does not exist")
        self.participant = participant
        self.media = tuple(media)
        self.session: str | None = None
        self._lock = threading.Lock()
        self._n_media = 0

    def __call__(self, event) -> None:
        if event.kind in _SKIPPED:
            return
        with self._lock:
            if event.kind == "run_start" or self.session is None:
                self.session = uuid.uuid4().hex[:12]
            line = {"format": FORMAT, "session": self.session, "kind": event.kind, "t": round(event.t, 4)}
            if event.kind == "run_start":
                line["wall"] = datetime.now(UTC).isoformat(timespec="seconds")
                line["participant"] = self.participant.to_dict() if self.participant else None
            line.update(_jsonable(event.data))
            if event.kind == "scene" and "images" in self.media and "frame" in event.objects:
                line["image"] = self._save_image(event.objects["frame"])
            if "audio" in self.media and "audio" in event.objects:
                line["audio"] = self._save_audio(*event.objects["audio"])
            with open(self.path, "a", encoding="utf-8") as fh:
                fh.write(json.dumps(line, separators=(",", ":")) + "\n")
            if event.kind == "run_end":
                self.session = None

    def _media_dir(self) -> Path:
        d = self.path.with_name(self.path.stem + "_media")
        d.mkdir(exist_ok=True)
        return d

    def _save_image(self, frame) -> str:
        from PIL import Image

        self._n_media += 1
        p = self._media_dir() / f"{self.session}_{self._n_media:04d}.png"
        Image.fromarray(frame.rgb).save(p)
        return p.name

    def _save_audio(self, samples, rate: int) -> str:
        import wave

        import numpy as np

        self._n_media += 1
        p = self._media_dir() / f"{self.session}_{self._n_media:04d}.wav"
        pcm = np.asarray(samples)
        if pcm.dtype != np.int16:
            pcm = (np.clip(pcm, -1.0, 1.0) * 32767).astype(np.int16)
        with wave.open(str(p), "wb") as w:
            w.setnchannels(1)
            w.setsampwidth(2)
            w.setframerate(int(rate))
            w.writeframes(pcm.tobytes())
        return p.name


# -- reading ------------------------------------------------------------------------------------
@dataclass(frozen=True)
class SessionSummary:
    """One session as the statistics see it. ``correct``: the targets were the intended ones (None
    when nobody knows, e.g. a live session the experimenter did not mark)."""

    session: str
    source: str
    scenario: str | None
    participant: str | None
    age_group: str | None
    method: str
    method_order: int | None
    duration_s: float | None
    correct: bool | None
    success: bool | None
    wall: str | None


def read_lines(path: str | Path, notes: list[str] | None = None) -> list[dict]:
    """Every line of one record file; InputFileError naming file and line on bad input.

    A last line that is cut short (no newline at its end and not JSON: the recorder crashed while
    writing it) is skipped, with a note appended to ``notes`` (or logged when ``notes`` is None)."""
    return [d for _, d in _numbered_lines(path, notes)]


def _numbered_lines(path: str | Path, notes: list[str] | None = None) -> list[tuple[int, dict]]:
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise InputFileError(f"{path}: file not found") from None
    except IsADirectoryError:
        raise InputFileError(f"{path}: is a folder, not a record file") from None
    except UnicodeDecodeError:
        raise InputFileError(f"{path}: not a UTF-8 text file (expected JSON lines)") from None
    except OSError as exc:
        raise InputFileError(f"{path}: cannot be read ({exc.strerror or exc})") from None
    raws = text.split("\n")  # only "\n" ends a line: the recorder writes nothing else
    lines = []
    for n, raw in enumerate(raws, 1):
        if not raw.strip():
            continue
        try:
            d = json.loads(raw)
        except (ValueError, RecursionError) as exc:  # JSONDecodeError, a number too long, nesting too deep
            if n == len(raws):  # the last line, without its newline: cut short by a crash
                note = f"{path}:{n}: the last line is cut short (a crash while it was written?); skipped"
                if notes is None:
                    log.warning(note)
                else:
                    notes.append(note)
                continue
            raise InputFileError(f"{path}:{n}: not a JSON line ({getattr(exc, 'msg', type(exc).__name__)})") from None
        if not isinstance(d, dict) or d.get("format") != FORMAT or not isinstance(d.get("session"), str) \
                or not isinstance(d.get("kind"), str):
            raise InputFileError(f"{path}:{n}: not an interaction record line "
                                 f"(expected an object with format {FORMAT!r}, session and kind)")
        lines.append((n, d))
    return lines


def _number(value) -> bool:
    """A finite number a float can hold (an integer of 400 digits is not: float() overflows)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return False
    try:
        return math.isfinite(float(value))
    except OverflowError:
        return False


def _check_types(path, n: int, d: dict, fields: dict) -> None:
    """InputFileError naming ``path:n`` and the field when a present, non-null field has the wrong type."""
    for key, (ok, expected) in fields.items():
        v = d.get(key)
        if v is not None and not ok(v):
            raise InputFileError(f"{path}:{n}: {d['kind']}.{key}: expected {expected}, got {json.dumps(v)[:60]}")


_START_FIELDS = {"scenario": (lambda v: isinstance(v, str), "a scenario name"),
                 "wall": (lambda v: isinstance(v, str), "an ISO 8601 time"),
                 "participant": (lambda v: isinstance(v, dict), "an object (id, age_group, method, method_order)")}
_PARTICIPANT_FIELDS = {
    "id": (lambda v: isinstance(v, str), "a string"),
    "age_group": (lambda v: isinstance(v, str) and v in AGE_GROUPS, "one of " + ", ".join(AGE_GROUPS)),
    "method": (lambda v: isinstance(v, str), "a string"),
    "method_order": (lambda v: not isinstance(v, bool) and isinstance(v, int) and v >= 1, "an integer >= 1")}
#: A trial lasts less than this (s); the session clock stays within this of its start (s). Larger
#: values are damaged records, and would overflow the plots.
MAX_TRIAL_S, MAX_CLOCK_S = 1e6, 1e9
_END_FIELDS = {"interaction_s": (lambda v: _number(v) and 0 <= v <= MAX_TRIAL_S, f"seconds in 0..{MAX_TRIAL_S:g}"),
               "target_correct": (lambda v: isinstance(v, bool), "true or false"),
               "success": (lambda v: isinstance(v, bool), "true or false")}
_TIME_FIELDS = {"t": (lambda v: _number(v) and abs(v) <= MAX_CLOCK_S, f"seconds within ±{MAX_CLOCK_S:g}"),
                "t_start": (lambda v: _number(v) and abs(v) <= MAX_CLOCK_S, f"seconds within ±{MAX_CLOCK_S:g}")}


def _duration_from_utterances(lines: list[tuple[int, dict]]) -> float | None:
    """Sum over command sequences of (finish word's end − the sequence's first utterance start)."""
    total, start, any_seq = 0.0, None, False
    for _, d in lines:
        if d["kind"] == "utterance" and start is None:
            start = d.get("t_start")
        elif d["kind"] == "intent" and start is not None:
            total += float(d["t"]) - float(start)
            start, any_seq = None, True
    return round(total, 3) if any_seq else None


def read_sessions(paths) -> tuple[list[SessionSummary], list[str]]:
    """Summaries of every complete session in ``paths``, and a note for each one left out (or each
    cut-short last line skipped). InputFileError naming file:line when a field has the wrong type."""
    sessions, notes = [], []
    for path in paths:
        by: dict[str, list[tuple[int, dict]]] = {}
        for n, d in _numbered_lines(path, notes):
            by.setdefault(d["session"], []).append((n, d))
        for sid, lines in by.items():
            start = next(((n, d) for n, d in lines if d["kind"] == "run_start"), None)
            end = next(((n, d) for n, d in lines if d["kind"] == "run_end"), None)
            if start is None or end is None:
                notes.append(f"{path}: session {sid} has no {'run_start' if start is None else 'run_end'} "
                             "(interrupted?); left out")
                continue
            (n_start, start), (n_end, end) = start, end
            _check_types(path, n_start, start, _START_FIELDS)
            p = start.get("participant") or {}
            _check_types(path, n_start, {"kind": "run_start.participant", **p}, _PARTICIPANT_FIELDS)
            _check_types(path, n_end, end, _END_FIELDS)
            for n, d in lines:
                if d["kind"] in ("utterance", "intent"):
                    _check_types(path, n, d, _TIME_FIELDS)
            duration = end.get("interaction_s")
            if duration is None:
                duration = _duration_from_utterances(lines)
            sessions.append(SessionSummary(
                sid, str(path), start.get("scenario"), p.get("id"), p.get("age_group"),
                p.get("method") or "NVP-HRI", p.get("method_order"),
                None if duration is None else float(duration), end.get("target_correct"), end.get("success"),
                start.get("wall")))
    return sessions, notes


def check_retention_days(days) -> float:
    """``older_than_days`` as a float: a number of days >= 0 (inf: nothing is that old), else ConfigError."""
    if isinstance(days, bool) or not isinstance(days, (int, float)) or not days >= 0:
        raise ConfigError(f"older_than_days: expected a number of days >= 0, got {days!r}")
    return float(days)


def prune_records(path: str | Path, older_than_days: float, now: datetime | None = None,
                  notes: list[str] | None = None) -> int:
    """Drop every session of ``path`` whose ``run_start`` is older than ``older_than_days`` (and its
    media files); the file is replaced atomically. Returns how many sessions were dropped.

    A cut-short last line (see :func:`read_lines`) is noted in ``notes`` and not written back."""
    days = check_retention_days(older_than_days)
    path = Path(path)
    lines = read_lines(path, notes)
    now = now or datetime.now(UTC)
    try:
        cutoff = now - timedelta(days=days)
    except OverflowError:  # further back than a datetime goes: no session is that old
        cutoff = None
    old = set()
    for d in lines:
        if d["kind"] == "run_start":
            try:
                wall = datetime.fromisoformat(d["wall"])
            except (KeyError, TypeError, ValueError):
                raise InputFileError(f"{path}: session {d['session']}: run_start has no valid 'wall' time") from None
            if wall.tzinfo is None:  # the recorder writes UTC with its offset; a bare time is taken as UTC
                wall = wall.replace(tzinfo=UTC)
            if cutoff is not None and wall < cutoff:
                old.add(d["session"])
    if not old:
        return 0
    keep = [d for d in lines if d["session"] not in old]
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.name, suffix=".tmp")
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            for d in keep:
                fh.write(json.dumps(d, separators=(",", ":")) + "\n")
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    media = path.with_name(path.stem + "_media")
    for d in lines:
        if d["session"] in old:
            for key in MEDIA_KEYS:
                name = d.get(key)
                if not isinstance(name, str) or not name or Path(name).name != name:
                    continue  # only a file inside the media folder is ever deleted
                try:
                    (media / name).unlink(missing_ok=True)
                except OSError as exc:
                    log.warning("%s: cannot delete %s: %s", path, media / name, exc.strerror or exc)
    return len(old)


MEDIA_KEYS = ("image", "audio")
