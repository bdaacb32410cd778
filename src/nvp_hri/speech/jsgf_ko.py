"""The Korean command grammar (JSGF), generated from :mod:`nvp_hri.language.korean`.

Korean clauses end in their verb: "이거 집어" (pick this), "거기 놔" (put it there), "구십 도 천천히
부어" (pour it ninety degrees slowly). Numbers are one Sino-Korean numeral word each: angles in 5°
steps to 195° ("사십오 도"), lengths in whole units below a hundred ("십 센티"). An utterance is one
command (one clause, with an optional connector before it), an approval, a finish, a cancel, a stop,
a measure said alone, or an answer to "which one?" ("왼쪽 거", "빨간 거", "이 번": number two).
"""

from __future__ import annotations

from ..language import korean as K
from .jsgf import GRAMMAR_NAME

#: Each action's clause before its verb.
CLAUSES_KO: dict[str, str] = {
    "pick": "[<object>] [<speed>]",
    "place": "[<object>] [<where>] [<speed>]",
    "pour": "[<object>] [<where>] [<setting>]",
    "give": "[<object>] [나한테] [<speed>]",
    "home": "",
    "drop": "[<object>]",
    "move": "[<object>] (<direction> [<setting>] | <where>)",
}


def _alt(forms) -> str:
    return " | ".join(sorted(set(forms)))


def _forms(table: dict) -> list[str]:
    return [f for forms in table.values() for f in forms]


def build_jsgf_ko() -> str:
    """The JSGF V1.0 text of the Korean command grammar; its public rule is ``<utterance>``."""
    deictic = K.DEICTICS
    rules = {
        "utterance": "<said>",
        "said": "<command> | <approval> | <finish> | <cancel> | <stop> | <measure> | <choice>",
        "command": "[<connector>] <clause>",
        "clause": " | ".join(f"<do_{a}>" for a in sorted(K.ACTIONS)),
        "object": "<pointed> | <thing>",
        "pointed": _alt(f for k in ("this", "that", "it") for f in deictic[k]),
        "where": _alt(f for k in ("here", "there") for f in deictic[k]),
        "thing": _alt(K.OBJECTS),
        "setting": "<metric> [<speed>] | <speed>",
        "metric": "<measure> | <angle_number>",
        "measure": "<angle> | <length> | <turn>",
        "angle": f"<angle_number> ({_alt(K.UNITS['deg'])})",
        "length": f"<count> ({_alt(_forms({k: K.UNITS[k] for k in ('cm', 'mm', 'm')}))})",
        "angle_number": _alt(K.numeral(v) for v in range(5, 200, 5)),
        "count": _alt(K.numeral(v) for v in range(1, 100)),
        "turn": _alt(_forms(K.TURNS)),
    }
    for a in sorted(K.ACTIONS):
        rules[f"do_{a}"] = f"{CLAUSES_KO[a]} ({_alt(K.ACTIONS[a])})".strip()
    for kind, table in (("approval", K.APPROVALS), ("finish", K.FINISHES), ("cancel", K.CANCELS), ("stop", K.STOPS),
                        ("speed", K.SPEEDS), ("direction", K.DIRECTIONS), ("connector", K.CONNECTORS),
                        ("choice", K.CHOICES)):
        rules[kind] = _alt(_forms(table))
    # "which one?" answered with the index the view shows: "이 번" (number two), "이 번 거"
    rules["choice"] = (_alt(_forms({k: v for k, v in K.CHOICES.items() if k != "number"}))
                       + f" | <index> {K.NUMBER_MARK} [거]")
    rules["index"] = _alt(K.numeral(v) for v in range(1, 100))
    lines = ["#JSGF V1.0 UTF-8;", "", f"grammar {GRAMMAR_NAME};", ""]
    lines += [f"{'public ' if name == 'utterance' else ''}<{name}> = {body};" for name, body in rules.items()]
    return "\n".join(lines) + "\n"
