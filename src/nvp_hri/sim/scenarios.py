"""Scenario files: the operator's scripted command sequences and what success looks like."""

from __future__ import annotations

import tomllib
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

from ..errors import InputFileError

KINDS = ("cup", "other cup", "bowl", "plate", "unknown")
CRITERIA = ("held", "on", "poured", "dropped", "handed", "home", "free")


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


def load_scenarios(path: str | Path | None = None) -> dict[str, Scenario]:
    """Read a scenario TOML (default: the paper's, shipped with the package); errors name the field."""
    if path is None:
        text = resources.files("nvp_hri").joinpath("scenarios/paper.toml").read_text()
        source = "scenarios/paper.toml"
    else:
        try:
            text = Path(path).read_text()
        except FileNotFoundError:
            raise InputFileError(f"{path}: file not found") from None
        source = str(path)
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise InputFileError(f"{source}: not valid TOML ({exc})") from None
    out = {}
    for name, s in data.items():
        where = f"{source}: [{name}]"
        roles = s.get("roles", {})
        for role, kind in roles.items():
            if kind not in KINDS:
                raise InputFileError(f"{where}.roles.{role}: unknown kind {kind!r}; known: {', '.join(KINDS)}")
        segments = []
        for i, seg in enumerate(s.get("segments", [])):
            cues = []
            for j, c in enumerate(seg):
                if not isinstance(c, dict) or "at" not in c:
                    raise InputFileError(f"{where}.segments[{i}][{j}]: each cue needs 'at' (seconds)")
                point = c.get("point")
                if point is not None and point != "none" and point not in roles:
                    raise InputFileError(f"{where}.segments[{i}][{j}].point: {point!r} is not a role")
                cues.append(Cue(float(c["at"]), c.get("say"), float(c.get("dur", 0.3)), point))
            segments.append(tuple(sorted(cues, key=lambda c: c.at)))
        if not segments:
            raise InputFileError(f"{where}.segments: at least one command sequence is needed")
        success = tuple(s.get("success", []))
        for k, crit in enumerate(success):
            if len(crit) != 1 or next(iter(crit)) not in CRITERIA:
                raise InputFileError(f"{where}.success[{k}]: expected one of {', '.join(CRITERIA)}")
        out[name] = Scenario(name, s.get("description", ""), dict(roles), tuple(segments), success)
    return out
