"""The recognisers' command grammar (JSGF), generated from :mod:`nvp_hri.language.vocabulary`.

The vocabulary is the one source of truth: a word added there is parsed in text and heard in speech.
The grammar accepts a sequence of phrases, each one a command word (an action, deictic, approval,
finish, cancel, stop, speed, direction, connector), a metric ("forty five degrees", "ten
centimetres", "a quarter turn") or a filler word that carries nothing ("now", "to me"). Numbers are
composed from the number words as people say them: zero to nine hundred and ninety nine.
"""

from __future__ import annotations

from ..language.vocabulary import ACTIONS, NUMBER_WORDS, spoken_phrases

GRAMMAR_NAME = "nvp_hri"


def _alternatives(forms) -> str:
    return " | ".join(sorted(forms))


def _number_rules() -> list[str]:
    small = [NUMBER_WORDS[v][0] for v in range(1, 10)]
    teens = [NUMBER_WORDS[v][0] for v in range(10, 20)]
    tens = [NUMBER_WORDS[v][0] for v in range(20, 100, 10)]
    hundred = NUMBER_WORDS[100][0]
    # Up to a hundred and ninety nine: angles to 180 degrees, lengths in centimetres.
    return [
        f"<digit> = {' | '.join(small)};",
        f"<teen> = {' | '.join(teens)};",
        f"<tens> = {' | '.join(tens)};",
        "<below_hundred> = <digit> | <teen> | <tens> [<digit>];",
        f"<number> = {NUMBER_WORDS[0][0]} | <below_hundred>"
        f" | (a | one) {hundred} [[and] <below_hundred>];",
    ]


def grammar_words() -> list[str]:
    """Every word the grammar can produce, sorted (what a recogniser's dictionary must hold)."""
    phrases = spoken_phrases()
    words = {w for kind, forms in phrases.items() for f in forms for w in f.split()}
    words.add("a")
    return sorted(words)


#: How each action is said: the words after its verb, as a JSGF expansion over the rules below.
#: An action added to the vocabulary without an entry here gets ``GENERIC_CLAUSE``. Keeping each
#: action to its own shape is what keeps a grammar decoder from inserting words (measured on the
#: espeak corpus: a free "any phrase in any order" grammar got under half the commands right).
CLAUSES: dict[str, str] = {
    "pick": "<object> [up] [<speed>]",
    "place": "<object> [down] [<where>] [<speed>]",
    "pour": "[<object> | <thing>] [<where>] [<setting>]",
    "give": "<object> [to me | <where>] [<speed>]",
    "home": "",
    "drop": "<object> [away]",
    "move": "[<object>] (<direction> [<setting>] | <where>)",
}
GENERIC_CLAUSE = "[<object>] [<direction>] [<where>] [<setting>]"


def build_jsgf(garbage: tuple[str, ...] = (), garbage_weight: float = 1.0) -> str:
    """The JSGF V1.0 text of the command grammar; its public rule is ``<utterance>``.

    An utterance is one of: a command (one or two action clauses joined by a connector, each clause
    shaped per action by ``CLAUSES``); an approval; a finish; a cancel; a stop ("stop", "no stop");
    a metric or a speed said on its own. Each is said as its own utterance, the way the paper's
    users speak.

    ``garbage``: words (one per phone, say) whose loop is offered beside the commands, weighted
    ``garbage_weight`` against them, so that out-of-grammar speech has somewhere to go.
    """
    p = spoken_phrases()
    fillers = set(p["filler"])
    deictics = set(p["deictic"])
    objects = sorted(fillers & {"cup", "bowl", "plate", "object", "water", "milk"})
    lead = sorted(fillers & {"now", "please", "again"})
    preps = sorted(fillers & {"at", "in", "into", "on", "onto", "to"})
    actions = sorted(ACTIONS)
    rules = {
        "utterance": "<said>",
        "said": "<command> | <approval> | <finish> | <cancel> | [no] <stop> | <setting>",
        "command": "[<connector>] [<lead>] <clause>",
        "clause": " | ".join(f"<do_{a}>" for a in actions),
        "object": "<pointed> | the <thing>",
        "where": "<place> | <prep> the <thing>",
        "setting": "<metric> [<speed>] | <speed>",
        "metric": "<number> [<unit>] | <turn>",
        "pointed": _alternatives(deictics & {"this", "that", "it"}),
        "place": _alternatives(deictics - {"this", "that", "it"}),
        "lead": _alternatives(lead),
        "thing": _alternatives(objects),
        "prep": _alternatives(preps),
    }
    for a in actions:
        verbs = sorted(ACTIONS[a])
        rules[f"do_{a}"] = f"({_alternatives(verbs)}) {CLAUSES.get(a, GENERIC_CLAUSE)}".strip()
    for kind in ("approval", "finish", "cancel", "stop", "speed", "direction", "connector", "unit", "turn"):
        rules[kind] = _alternatives(p[kind])
    if garbage:
        rules["utterance"] = f"/{garbage_weight:g}/ <garbage> | /1/ <said>"
        rules["garbage"] = f"({_alternatives(garbage)})+"
    lines = ["#JSGF V1.0;", "", f"grammar {GRAMMAR_NAME};", ""]
    lines += [f"{'public ' if name == 'utterance' else ''}<{name}> = {body};" for name, body in rules.items()]
    lines += _number_rules()
    return "\n".join(lines) + "\n"
