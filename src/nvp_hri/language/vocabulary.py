"""Every word the command language knows: the single source for the parser and for a JSGF generator.

Each word class is a dict ``canonical -> tuple of surface forms``; a surface form is one word or a
space-separated phrase, written exactly as :func:`nvp_hri.language.grammar.tokenize` splits text
(lower case, no punctuation except ``°``).

Directions are in the operator's frame. The operator faces the robot, and the robot base frame has
+x towards the operator, +y to the robot's left, +z up, so the operator's left is -y.
"""

from __future__ import annotations

ACTIONS: dict[str, tuple[str, ...]] = {
    "pick": ("pick", "pick up", "take", "grab", "lift", "get"),
    "place": ("put", "place", "set", "put down"),
    # "add water" means pour.
    "pour": ("pour", "tilt", "add"),
    "give": ("give", "pass", "hand"),
    # "go back home" is going home, not a move towards the operator first.
    "home": ("home", "reset", "go home", "go back home", "back home"),
    "drop": ("throw", "drop"),
    # "go forward ten meters": a bare "go" moves; "go home" and "go ahead" are longer and win.
    "move": ("move", "shift", "go"),
}

DEICTICS: dict[str, tuple[str, ...]] = {w: (w,) for w in ("this", "that", "here", "there", "it")}

APPROVALS: dict[str, tuple[str, ...]] = {
    "confirm": ("confirm", "yes", "okay", "ok", "correct", "that one", "this one"),
}

FINISHES: dict[str, tuple[str, ...]] = {
    "done": ("done", "finish", "finished", "execute", "go ahead"),
}

CANCELS: dict[str, tuple[str, ...]] = {
    "cancel": ("cancel", "never mind", "forget it", "no"),
}

STOPS: dict[str, tuple[str, ...]] = {
    "stop": ("stop", "halt", "freeze"),
}

SPEEDS: dict[str, tuple[str, ...]] = {
    "slow": ("slowly", "slow", "gently", "carefully"),
    "fast": ("fast", "quickly", "quick"),
    "normal": ("normal",),
}

DIRECTIONS: dict[str, tuple[str, ...]] = {
    "up": ("up",),
    "down": ("down",),
    "left": ("left",),
    "right": ("right",),
    "forward": ("forward", "away"),
    "back": ("back", "toward me", "towards me", "closer"),
}

#: Unit vector of each direction in the robot base frame.
DIRECTION_VECTORS: dict[str, tuple[float, float, float]] = {
    "up": (0.0, 0.0, 1.0),
    "down": (0.0, 0.0, -1.0),
    "left": (0.0, -1.0, 0.0),
    "right": (0.0, 1.0, 0.0),
    "forward": (-1.0, 0.0, 0.0),
    "back": (1.0, 0.0, 0.0),
}

_NUMBER_NAMES = (
    "zero one two three four five six seven eight nine ten eleven twelve thirteen fourteen "
    "fifteen sixteen seventeen eighteen nineteen"
).split()
_TENS_NAMES = "twenty thirty forty fifty sixty seventy eighty ninety".split()

#: Number words by value; compound numbers ("forty five", "one hundred and eighty") are built by the parser.
NUMBER_WORDS: dict[int, tuple[str, ...]] = {
    **{v: (w,) for v, w in enumerate(_NUMBER_NAMES)},
    **{20 + 10 * k: (w,) for k, w in enumerate(_TENS_NAMES)},
    100: ("hundred",),
}

#: Rotations said as fractions of a turn, in degrees.
TURNS: dict[float, tuple[str, ...]] = {
    90.0: ("a quarter turn", "quarter turn", "quarter of a turn"),
    180.0: ("half turn", "a half turn", "half a turn"),
}

UNITS: dict[str, tuple[str, ...]] = {
    "deg": ("degrees", "degree", "deg", "°"),
    "cm": ("centimetres", "centimeters", "centimetre", "centimeter", "cm"),
    "mm": ("millimetres", "millimeters", "millimetre", "millimeter", "mm"),
    "m": ("metres", "meters", "metre", "meter", "m"),
}

#: How each unit is reported: (event unit, factor to that unit). Lengths become metres.
UNIT_SCALE: dict[str, tuple[str, float]] = {
    "deg": ("deg", 1.0),
    "cm": ("m", 0.01),
    "mm": ("m", 0.001),
    "m": ("m", 1.0),
}

#: The colour words the spoken feedback names objects by (:func:`nvp_hri.feedback.tts.colour_name`).
COLOUR_WORDS: tuple[str, ...] = ("black", "blue", "brown", "cyan", "green", "grey", "orange", "pink", "purple",
                                 "red", "white", "yellow")

#: Answers to "which one?": the operator's left or right one, the nearer or the farther one (seen
#: along their pointing), the one of a colour, or "number N" (the index the view shows: the parser
#: reads the number after "number"). "back one" and "left one" are choices only when no unit follows
#: ("move back one metre" stays a move).
CHOICES: dict[str, tuple[str, ...]] = {
    "left": ("left one",),
    "right": ("right one",),
    "nearer": ("nearer one", "near one", "closer one", "front one"),
    "farther": ("farther one", "further one", "far one", "back one"),
    "number": ("number",),
    **{c: (f"{c} one",) for c in COLOUR_WORDS},
}

CONNECTORS: dict[str, tuple[str, ...]] = {
    "and": ("and",),
    "then": ("then", "and then"),
}

#: Words a speaker says around commands that carry nothing for the parser ("now pass it to me",
#: "add water here"). Speech recognisers accept them, so that a carrier word is heard as itself and
#: not forced onto a command word; the parser skips them like any unknown word.
FILLERS: tuple[str, ...] = (
    "a", "again", "at", "cup", "bowl", "in", "into", "me", "milk", "no", "now", "of", "on", "onto",
    "object", "plate", "please", "robot", "the", "to", "water",
)

#: Written forms nobody says aloud: the parser reads them in typed text, recognisers leave them out.
WRITTEN_ONLY: frozenset[str] = frozenset({"°", "cm", "mm", "m", "deg", "ok"})

#: Word class name -> its table; the event kind the parser emits has the same name where one exists.
WORD_CLASSES: dict[str, dict] = {
    "action": ACTIONS,
    "deictic": DEICTICS,
    "approval": APPROVALS,
    "finish": FINISHES,
    "cancel": CANCELS,
    "stop": STOPS,
    "speed": SPEEDS,
    "direction": DIRECTIONS,
    "turn": TURNS,
    "unit": UNITS,
    "connector": CONNECTORS,
    "choice": CHOICES,
    "number": NUMBER_WORDS,
}


def all_phrases() -> list[str]:
    """Every surface form of every word class, sorted and without duplicates."""
    return sorted({form for table in WORD_CLASSES.values() for forms in table.values() for form in forms})


def spoken_phrases() -> dict[str, list[str]]:
    """Per word class, every surface form a person can say (written-only forms left out), sorted.

    Number words are returned one word each; :mod:`nvp_hri.speech.jsgf` composes them into numbers.
    """
    out: dict[str, list[str]] = {}
    for kind, table in WORD_CLASSES.items():
        forms = {f for fs in table.values() for f in fs if not (set(f.split()) & WRITTEN_ONLY)}
        out[kind] = sorted(forms)
    out["filler"] = sorted(set(FILLERS))
    return out


def phrase_table(word_classes: dict | None = None) -> dict[tuple[str, ...], tuple[str, object]]:
    """Map each phrase (as a token tuple) to ``(word class, canonical)``; number words are left out.
    ``word_classes``: a language pack's (default: English, :data:`WORD_CLASSES`).

    Raises ``ValueError`` if one surface form belongs to two classes, because the parser could then
    not tell which one was meant.
    """
    table: dict[tuple[str, ...], tuple[str, object]] = {}
    for kind, words in (WORD_CLASSES if word_classes is None else word_classes).items():
        if kind == "number":
            continue
        for canonical, forms in words.items():
            for form in forms:
                key = tuple(form.split())
                if key in table and table[key] != (kind, canonical):
                    raise ValueError(f"vocabulary: '{form}' is both {table[key]} and {(kind, canonical)}")
                table[key] = (kind, canonical)
    return table
