"""Scenario files: the operator's scripted command sequences and what success looks like."""

from __future__ import annotations

import tomllib
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

from ..errors import InputFileError
from ..files import read_toml

KINDS = ("cup", "other cup", "bowl", "plate", "unknown")
CRITERIA = ("held", "on", "poured", "dropped", "handed", "home", "free")
#: How many roles each success criterion names (0: it takes ``true``).
CRITERION_ROLES = {"held": 1, "on": 2, "poured": 2, "dropped": 1, "handed": 1, "home": 0, "free": 0}


@dataclass(frozen=True)
class Cue:
    at: float  # seconds from the segment's start
    say: str | None = None
    dur: float = 0.3  # how long the utterance lasts (s)
    point: str | None = None  # a role name, or "none" to lower the arm


@dataclass(frozen=True)
class Scenario:
    name: str
    description: str
    roles: dict
    segments: tuple[tuple[Cue, ...], ...]
    success: tuple[dict, ...]
    language: str = "en"  # the language pack the operator's words are in (nvp_hri.language.packs)


#: The paper's scenarios shipped per language: the same scenes and timing, the words in that language.
SHIPPED = {"en": "scenarios/paper.toml", "ko": "scenarios/paper_ko.toml"}


def load_scenarios(path: str | Path | None = None, language: str = "en") -> dict[str, Scenario]:
    """Read a scenario TOML (default: the paper's in ``language``, shipped with the package); errors
    name the field."""
    if path is None:
        if language not in SHIPPED:
            raise InputFileError(f"no shipped scenarios in {language!r}; shipped: {', '.join(SHIPPED)}")
        text = resources.files("nvp_hri").joinpath(SHIPPED[language]).read_text(encoding="utf-8")
        data, source = tomllib.loads(text), SHIPPED[language]
    else:
        data, source = read_toml(path), str(path)
    if not data:
        raise InputFileError(f"{source}: no scenario in it (each is a [name] table)")
    return {name: _scenario(name, s, f"{source}: [{name}]") for name, s in data.items()}


def _number(value, where: str, low: float = 0.0, high: float = 3600.0) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not low <= value <= high:
        raise InputFileError(f"{where}: expected seconds in {low:g}..{high:g}, got {value!r}")
    return float(value)


def _scenario(name: str, s, where: str) -> Scenario:
    if not isinstance(s, dict):
        raise InputFileError(f"{where}: expected a table of roles, segments and success, got {type(s).__name__}")
    unknown = sorted(set(s) - {"description", "roles", "segments", "success", "language"})
    if unknown:
        raise InputFileError(f"{where}: unknown field(s) {unknown}; known: description, roles, segments, success, "
                             "language")
    from ..language.packs import LANGUAGES

    language = s.get("language", "en")
    if language not in LANGUAGES:
        raise InputFileError(f"{where}.language: {language!r}; known: {', '.join(sorted(LANGUAGES))}")
    description = s.get("description", "")
    if not isinstance(description, str):
        raise InputFileError(f"{where}.description: expected text")
    roles = s.get("roles", {})
    if not isinstance(roles, dict):
        raise InputFileError(f"{where}.roles: expected a table of role = kind")
    for role, kind in roles.items():
        if not isinstance(kind, str) or kind not in KINDS:
            raise InputFileError(f"{where}.roles.{role}: unknown kind {kind!r}; known: {', '.join(KINDS)}")
    raw_segments = s.get("segments", [])
    if not isinstance(raw_segments, list):
        raise InputFileError(f"{where}.segments: expected a list of command sequences (lists of cues)")
    segments = []
    for i, seg in enumerate(raw_segments):
        if not isinstance(seg, list):
            raise InputFileError(f"{where}.segments[{i}]: expected a list of cues")
        cues = []
        for j, c in enumerate(seg):
            at = f"{where}.segments[{i}][{j}]"
            if not isinstance(c, dict) or "at" not in c:
                raise InputFileError(f"{at}: each cue needs 'at' (seconds)")
            extra = sorted(set(c) - {"at", "say", "dur", "point"})
            if extra:
                raise InputFileError(f"{at}: unknown field(s) {extra}; known: at, say, dur, point")
            point, say = c.get("point"), c.get("say")
            if point is not None and (not isinstance(point, str) or (point != "none" and point not in roles)):
                raise InputFileError(f"{at}.point: {point!r} is not a role")
            if say is not None and not isinstance(say, str):
                raise InputFileError(f"{at}.say: expected text, got {say!r}")
            cues.append(Cue(_number(c["at"], f"{at}.at"), say, _number(c.get("dur", 0.3), f"{at}.dur", 0.0, 60.0),
                            point))
        segments.append(tuple(sorted(cues, key=lambda c: c.at)))
    if not segments:
        raise InputFileError(f"{where}.segments: at least one command sequence is needed")
    success = s.get("success", [])
    if not isinstance(success, list):
        raise InputFileError(f"{where}.success: expected a list of criteria")
    for k, crit in enumerate(success):
        if not isinstance(crit, dict) or len(crit) != 1 or next(iter(crit)) not in CRITERIA:
            raise InputFileError(f"{where}.success[{k}]: expected one of {', '.join(CRITERIA)}")
        (kind, arg), = crit.items()
        needs = CRITERION_ROLES[kind]
        named = [arg] if needs == 1 else arg if isinstance(arg, list) else None
        if needs == 0:
            ok = arg is True
        else:
            ok = named is not None and len(named) == needs and all(isinstance(r, str) and r in roles for r in named)
        if not ok:
            shape = "true" if needs == 0 else '"ROLE"' if needs == 1 else '["ROLE", "ROLE"]'
            raise InputFileError(f"{where}.success[{k}].{kind}: expected {shape} (roles: {', '.join(roles) or 'none'}),"
                                 f" got {arg!r}")
    return Scenario(name, description, dict(roles), tuple(segments), tuple(success), language)
