"""The recognisers' command grammar (JSGF), generated from :mod:`nvp_hri.language.vocabulary`.

The vocabulary is the one source of truth: a word added there is parsed in text and heard in speech
(except the few verb forms in ``UNHEARD``). An utterance is one command (each action's clause shaped
by ``CLAUSES``, two joined by a connector), an approval, a finish, a cancel, a stop, or a metric with
its unit ("forty five degrees", "ten centimetres", "a quarter turn"). Numbers are composed from the
number words as people say them for metrics: angles in 5° steps to 195°, lengths in whole units
below a hundred. Every restriction here was measured to cut misrecognitions on the espeak corpus
(README, "Voice commands"); the text parser still reads any number in typed text.
"""

from __future__ import annotations

from ..language.vocabulary import ACTIONS, NUMBER_WORDS, spoken_phrases

GRAMMAR_NAME = "nvp_hri"


def _alternatives(forms) -> str:
    return " | ".join(sorted(forms))


def _number_rules() -> list[str]:
    """Numbers as people say them for the metrics: angles in 5° steps up to a hundred and ninety five,
    lengths in whole units below a hundred, "one" with a singular unit and every other number plural.

    A grammar that also offers "eighty one degrees" or "one degrees" hears them where none were said
    (measured on the espeak corpus: "take this" → "eight degrees", "ninety degrees" → "one degrees").
    """
    small = [NUMBER_WORDS[v][0] for v in range(2, 10)]
    teens = [NUMBER_WORDS[v][0] for v in range(10, 20)]
    tens = [NUMBER_WORDS[v][0] for v in range(20, 100, 10)]
    five, ten, fifteen = NUMBER_WORDS[5][0], NUMBER_WORDS[10][0], NUMBER_WORDS[15][0]
    hundred = NUMBER_WORDS[100][0]
    one = NUMBER_WORDS[1][0]
    return [
        f"<digit> = {' | '.join(small)};",
        f"<teen> = {' | '.join(teens)};",
        f"<tens> = {' | '.join(tens)};",
        f"<by_five> = {five} | {ten} | {fifteen} | <tens> [{five}];",
        f"<angle_number> = <by_five> | (a | {one}) {hundred} [[and] <by_five>];",
        "<count> = <digit> | <teen> | <tens> [<digit> | " + one + "];",
    ]


def _unit_forms(p, canonical: str) -> tuple[list[str], list[str]]:
    """The singular and plural spoken forms of one unit ("degree", "degrees")."""
    from ..language.vocabulary import UNITS

    forms = [f for f in UNITS[canonical] if f in set(p["unit"])]
    plural = sorted(f for f in forms if f.endswith("s"))
    return sorted(set(forms) - set(plural)), plural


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

#: Verb forms the parser reads in text but the grammar does not offer: the en-US model hears them for
#: other words (espeak corpus: "stop" and "halt" → "home", "put" and "stop" → "tilt"). "Go home",
#: "reset", "pour" and "add" say the same.
UNHEARD = frozenset({"home", "tilt"})


def build_jsgf(garbage: tuple[str, ...] = (), garbage_weight: float = 1.0) -> str:
    """The JSGF V1.0 text of the command grammar; its public rule is ``<utterance>``.

    An utterance is one of: a command (one or two action clauses joined by a connector, each clause
    shaped per action by ``CLAUSES``); an approval; a finish; a cancel; a stop ("stop", "no stop");
    a metric or a speed said on its own; an answer to "which one?" ("the left one", "number two").
    Each is said as its own utterance, the way the paper's users speak.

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
        "said": "<command> | <approval> | <finish> | <cancel> | [no] <stop> | <measure> | <choice>",
        "command": "[<connector>] [<lead>] <clause>",
        "clause": " | ".join(f"<do_{a}>" for a in actions),
        "object": "<pointed> | the <thing>",
        "where": "<place> | <prep> the <thing>",
        "setting": "<metric> [<speed>] | <speed>",
        "metric": "<measure> | <angle_number>",
        "measure": "<angle> | <length> | <turn>",
        "pointed": _alternatives(deictics & {"this", "that", "it"}),
        "place": _alternatives(deictics - {"this", "that", "it"}),
        "lead": _alternatives(lead),
        "thing": _alternatives(objects),
        "prep": _alternatives(preps),
    }
    for a in actions:
        verbs = sorted(set(ACTIONS[a]) - UNHEARD)
        rules[f"do_{a}"] = f"({_alternatives(verbs)}) {CLAUSES.get(a, GENERIC_CLAUSE)}".strip()
    for kind in ("approval", "finish", "cancel", "stop", "speed", "direction", "connector", "turn"):
        rules[kind] = _alternatives(p[kind])
    # The answer to "which one?": "the left one", "the red one", "number two".
    one = NUMBER_WORDS[1][0]
    rules["choice"] = f"[the] ({_alternatives(set(p['choice']) - {'number'})}) | number ({one} | <count>)"
    deg_one, deg_many = _unit_forms(p, "deg")
    rules["angle"] = f"{NUMBER_WORDS[1][0]} ({_alternatives(deg_one)}) | <angle_number> ({_alternatives(deg_many)})"
    one_length, many_length = [], []
    for unit in ("cm", "mm", "m"):
        a, b = _unit_forms(p, unit)
        one_length += a
        many_length += b
    rules["length"] = (f"{NUMBER_WORDS[1][0]} ({_alternatives(one_length)}) | <count> ({_alternatives(many_length)})")
    if garbage:
        rules["utterance"] = f"/{garbage_weight:g}/ <garbage> | /1/ <said>"
        rules["garbage"] = f"({_alternatives(garbage)})+"
    lines = ["#JSGF V1.0;", "", f"grammar {GRAMMAR_NAME};", ""]
    lines += [f"{'public ' if name == 'utterance' else ''}<{name}> = {body};" for name, body in rules.items()]
    lines += _number_rules()
    return "\n".join(lines) + "\n"
