"""Turn a recognised utterance into timed command events; unknown words are skipped, never an error."""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from functools import lru_cache

from ..errors import ConfigError
from .vocabulary import DIRECTION_VECTORS, NUMBER_WORDS, UNIT_SCALE, phrase_table

EVENT_KINDS = (
    "action", "deictic", "approval", "metric", "direction", "finish", "cancel", "stop", "connector", "choice",
)


@dataclass(frozen=True)
class Utterance:
    """Recognised text with its start and end time in seconds on the session clock (the camera's clock).

    ``word_times``: optional start time of each word (as :func:`tokenize` splits ``text``), from a
    recogniser's alignment; without them the parser spreads the words evenly over the utterance.
    ``confidence``: the recogniser's belief in ``text`` (0..1; typed text and the simulated
    operator: 1.0). Below the fusion's ``confirm_below`` it asks before it applies the words.
    ``language``: the language pack that parses it (:mod:`nvp_hri.language.packs`: "en", "ko").
    """

    text: str
    t_start: float
    t_end: float
    word_times: tuple[float, ...] | None = None
    confidence: float = 1.0
    language: str = "en"

    def __post_init__(self) -> None:
        if not (math.isfinite(self.t_start) and math.isfinite(self.t_end)):
            raise ConfigError("Utterance.t_start and t_end must be finite seconds")
        if self.t_end < self.t_start:
            raise ConfigError(f"Utterance.t_end ({self.t_end}) must be >= t_start ({self.t_start})")


@dataclass(frozen=True)
class CommandEvent:
    """One meaningful piece of an utterance.

    ``value``: action canonical name, deictic word, metric value (degrees, metres, or a speed name),
    direction unit vector in the base frame, a choice ("left", "right", "nearer", "farther", a colour
    word, or ("number", N)), or None. ``unit``: "deg" | "m" | "speed" for metrics,
    else None. ``t``: seconds, when the first of ``words`` was said.
    """

    kind: str
    value: str | float | tuple | None
    unit: str | None
    words: str
    t: float


_SMALL = {w: v for v, forms in NUMBER_WORDS.items() if v < 20 for w in forms}
_TENS = {w: v for v, forms in NUMBER_WORDS.items() if 20 <= v < 100 for w in forms}
_HUNDRED = set(NUMBER_WORDS[100])
_TOKEN = re.compile(r"\d+(?:\.\d+)?|[a-z]+|[\uac00-\ud7a3]+|°")


def tokenize(text: str) -> list[str]:
    """Lower-case words (Latin or Hangul), digit numbers and ``°``; other punctuation (and hyphens)
    separate words. A Korean numeral written together with its unit ("구십도") is two words."""
    from .korean import split_attached

    # Apostrophes are dropped, not split on, so "don't" stays one (unknown) word.
    text = text.lower().replace("'", "").replace("\u2019", "").replace("\u00ba", "°")
    return [w for tok in _TOKEN.findall(text) for w in (split_attached(tok) if tok[0] >= "\uac00" else (tok,))]


@lru_cache(maxsize=8)
def _phrases(language: str) -> tuple[dict, int]:
    from .packs import language_pack

    table = phrase_table(language_pack(language).word_classes)
    return table, max(len(k) for k in table)


def _match_phrase(tokens: list[str], i: int, longest: int | None = None,
                  language: str = "en") -> tuple[str, object, int] | None:
    table, most = _phrases(language)
    for length in range(min(most if longest is None else longest, len(tokens) - i), 0, -1):
        hit = table.get(tuple(tokens[i : i + length]))
        if hit is not None:
            return hit[0], hit[1], i + length
    return None


def read_number_en(tokens: list[str], i: int) -> tuple[float, int] | None:
    """Read a number at ``tokens[i]``: digits, or words like "forty five", "a hundred and eighty"."""
    if tokens[i][0].isdigit():
        return float(tokens[i]), i + 1
    total, last, j = 0, None, i
    if tokens[i] == "a" and i + 1 < len(tokens) and tokens[i + 1] in _HUNDRED:
        total, last, j = 1, "small", i + 1
    while j < len(tokens):
        w = tokens[j]
        if w in _HUNDRED and (last is None or (last == "small" and 0 < total < 10)):
            total, last = max(total, 1) * 100, "hundred"
        elif w in _TENS and last in (None, "hundred"):
            total, last = total + _TENS[w], "tens"
        elif w in _SMALL and (last in (None, "hundred") or (last == "tens" and 0 < _SMALL[w] < 10)):
            total, last = total + _SMALL[w], "small"
        elif w == "and" and last == "hundred" and j + 1 < len(tokens) and (
            tokens[j + 1] in _SMALL or tokens[j + 1] in _TENS
        ):
            pass
        else:
            break
        j += 1
    return None if last is None else (float(total), j)


def parse_utterance(utt: Utterance) -> list[CommandEvent]:
    """Events of ``utt``, each timed by linear interpolation over the word positions (or the
    recogniser's word times), in spoken order, or the order its language pack puts them in for the
    fusion (Korean: each verb before its object)."""
    from .packs import language_pack

    pack = language_pack(utt.language)
    lang = pack.code
    read_number = pack.read_number

    def match(tokens, i, longest=None):
        return _match_phrase(tokens, i, longest, lang)

    tokens = tokenize(utt.text)
    span = utt.t_end - utt.t_start

    aligned = utt.word_times is not None and len(utt.word_times) == len(tokens)

    def when(k: int) -> float:
        if aligned:
            return float(utt.word_times[k])
        return utt.t_start if len(tokens) < 2 else utt.t_start + span * k / (len(tokens) - 1)

    events: list[CommandEvent] = []
    last_action: str | None = None
    i = 0
    while i < len(tokens):
        hit = match(tokens, i)
        if hit is not None and hit[0] == "choice" and hit[1] != "number" and hit[2] < len(tokens):
            after = match(tokens, hit[2])
            if after is not None and after[0] == "unit":  # "move left one metre": not "the left one"
                hit = match(tokens, i, hit[2] - i - 1)
        if hit is not None and hit[0] == "choice" and hit[1] == "number":
            number = read_number(tokens, hit[2]) if hit[2] < len(tokens) else None
            if number is not None and number[0] == int(number[0]):
                events.append(CommandEvent("choice", ("number", int(number[0])), None,
                                           " ".join(tokens[i:number[1]]), when(i)))
                i = number[1]
            else:
                i = hit[2]  # "number" with no number after it says nothing
            continue
        if hit is not None:
            kind, canonical, j = hit
            words, t = " ".join(tokens[i:j]), when(i)
            if kind == "action":
                last_action = canonical
                events.append(CommandEvent("action", canonical, None, words, t))
            elif kind == "deictic":
                events.append(CommandEvent("deictic", canonical, None, words, t))
            elif kind == "direction":
                # "pick this up", "put it down": only after "move" is up/down a direction.
                if last_action == "move" or not pack.direction_after_move:
                    events.append(CommandEvent("direction", DIRECTION_VECTORS[canonical], None, words, t))
            elif kind == "speed":
                events.append(CommandEvent("metric", canonical, "speed", words, t))
            elif kind == "turn":
                events.append(CommandEvent("metric", float(canonical), "deg", words, t))
            elif kind == "choice":
                events.append(CommandEvent("choice", canonical, None, words, t))
            elif kind != "unit":  # a unit with no number before it carries nothing
                events.append(CommandEvent(kind, None, None, words, t))
            i = j
            continue
        number = read_number(tokens, i)
        if number is None:
            i += 1
            continue
        value, j = number
        unit_hit = match(tokens, j) if j < len(tokens) else None
        if unit_hit is not None and unit_hit[0] == "choice" and unit_hit[1] == "number" and value == int(value):
            # "이 번" (Korean: the number before its mark): "number two"
            events.append(CommandEvent("choice", ("number", int(value)), None, " ".join(tokens[i:unit_hit[2]]),
                                       when(i)))
            i = unit_hit[2]
            continue
        if unit_hit is not None and unit_hit[0] == "unit":
            unit, factor = UNIT_SCALE[unit_hit[1]]
            value, j = value * factor, unit_hit[2]
        elif tokens[i:j] == ["one"]:
            # "the red one": a lone unit-less "one" is a pronoun far more often than an angle.
            i = j
            continue
        else:
            unit = "deg"  # the only unit-less metric of the command language is the pour angle
        events.append(CommandEvent("metric", value, unit, " ".join(tokens[i:j]), when(i)))
        i = j
    return pack.reorder(events) if pack.reorder else events


def parse_text(text: str, t: float = 0.0, language: str = "en") -> list[CommandEvent]:
    """Parse ``text`` (in ``language``) as an utterance said in an instant at ``t`` seconds."""
    return parse_utterance(Utterance(text, t, t, language=language))
