"""The Korean language pack's words: the same canonical commands as :mod:`.vocabulary`, as Korean
speakers say them to a robot (plain imperative, object before the verb: "이거 집어", "거기 놔",
"구십 도 천천히 부어").

Numbers are Sino-Korean numerals written as one word ("구십" 90, "사십오" 45, "백팔십" 180), read by
:func:`read_number`. Korean puts the object before the verb; :func:`verb_first` reorders each
clause's events into the order the fusion takes (action, then its object, place and metrics).
"""

from __future__ import annotations

ACTIONS: dict[str, tuple[str, ...]] = {
    "pick": ("집어", "잡아", "들어"),
    "place": ("놔", "놓아", "내려놔"),
    "pour": ("부어", "따라"),
    "give": ("줘", "건네줘"),
    "home": ("원위치", "처음으로 가"),
    "drop": ("버려",),
    "move": ("옮겨", "움직여"),
}

DEICTICS: dict[str, tuple[str, ...]] = {
    "this": ("이거", "이것"),
    "that": ("저거", "저것"),
    "it": ("그거", "그것"),
    "here": ("여기",),
    "there": ("거기", "저기"),
}

APPROVALS = {"confirm": ("확인", "네", "좋아", "맞아")}
FINISHES = {"done": ("완료", "끝", "실행")}
CANCELS = {"cancel": ("취소", "아니", "아니요")}
STOPS = {"stop": ("멈춰", "정지", "그만")}
SPEEDS = {"slow": ("천천히", "살살"), "fast": ("빨리",), "normal": ("보통",)}
DIRECTIONS = {
    "up": ("위로",), "down": ("아래로",), "left": ("왼쪽으로",), "right": ("오른쪽으로",),
    "forward": ("앞으로",), "back": ("뒤로",),
}
UNITS = {"deg": ("도",), "cm": ("센티", "센티미터"), "mm": ("밀리", "밀리미터"), "m": ("미터",)}
TURNS = {180.0: ("반 바퀴",)}
#: The spoken feedback's colour words (English canonical → Korean adjective before "거", "the ... one").
COLOURS = {"black": "검은", "blue": "파란", "brown": "갈색", "cyan": "청록색", "green": "초록색", "grey": "회색",
           "orange": "주황색", "pink": "분홍색", "purple": "보라색", "red": "빨간", "white": "흰", "yellow": "노란"}
#: "Number N" (the index the view shows) is said after its number: "이 번" / "2번" (number two),
#: optionally "이 번 거" (the number-two one).
NUMBER_MARK = "번"
CHOICES = {
    "left": ("왼쪽 거",), "right": ("오른쪽 거",), "nearer": ("가까운 거",), "farther": ("먼 거",),
    **{c: (f"{k} 거",) for c, k in COLOURS.items()},
    "number": (NUMBER_MARK,),
}
CONNECTORS = {"and": ("그리고",), "then": ("그 다음",)}
#: Things named in a clause instead of pointed at ("물 여기 부어", pour water here): the grammar hears
#: them; the parser skips them, as it skips every word that is not a command word.
OBJECTS = ("물", "우유", "컵", "그릇", "접시")

#: Sino-Korean numerals.
DIGITS = {"일": 1, "이": 2, "삼": 3, "사": 4, "오": 5, "육": 6, "칠": 7, "팔": 8, "구": 9}
TEN, HUNDRED = "십", "백"


def numeral(value: int) -> str:
    """``value`` (1..999) as one Sino-Korean numeral word: 45 → "사십오", 180 → "백팔십", 10 → "십"."""
    if not 0 < value < 1000:
        raise ValueError(f"numeral: {value} is not in 1..999")
    by_value = {v: k for k, v in DIGITS.items()}
    out = ""
    for unit, word in ((100, HUNDRED), (10, TEN)):
        d, value = divmod(value, unit)
        if d:
            out += ("" if d == 1 else by_value[d]) + word
    return out + (by_value[value] if value else "")


def read_number(tokens: list[str], i: int) -> tuple[float, int] | None:
    """A number at ``tokens[i]``: digits, or one Sino-Korean numeral word ("구십" → 90)."""
    tok = tokens[i]
    if tok[0].isdigit():
        return float(tok), i + 1
    if not tok or any(ch not in DIGITS and ch not in (TEN, HUNDRED) for ch in tok):
        return None
    total, current, last_unit = 0, 0, 1000
    for ch in tok:
        if ch in DIGITS:
            if current:
                return None  # two digits in a row ("이삼") is not a numeral
            current = DIGITS[ch]
        else:
            unit = 100 if ch == HUNDRED else 10
            if unit >= last_unit:
                return None
            total, current, last_unit = total + (current or 1) * unit, 0, unit
    return float(total + current), i + 1


#: Unit words a numeral is written together with ("구십도"): split off by the tokenizer.
ATTACHED_UNITS = ("센티미터", "밀리미터", "센티", "밀리", "미터", "도")
#: Every word written onto a numeral: the units and "번" ("2번", "이번").
ATTACHED_AFTER_NUMBERS = (*ATTACHED_UNITS, NUMBER_MARK)


def split_attached(token: str) -> list[str]:
    """"구십도" → ["구십", "도"], "2번" → ["2", "번"]; any other word unchanged."""
    for unit in ATTACHED_AFTER_NUMBERS:
        head = token[: -len(unit)]
        if token.endswith(unit) and head and read_number([head], 0) is not None:
            return [head, unit]
    return [token]


def written_forms(word: str) -> tuple[tuple[str, bool], ...]:
    """Other ways ``word`` is written: a numeral in digits ("구십" → "90"), a unit written onto its
    numeral ("90도", "구십도"). (text, attached) pairs; ``attached``: no space before it."""
    out: list[tuple[str, bool]] = []
    number = read_number([word], 0)
    if number is not None:
        out.append((str(int(number[0])), False))
    if word in ATTACHED_AFTER_NUMBERS:
        out.append((word, True))
    return tuple(out)


#: Endings a recogniser's vocabulary may hold apart from their word ("왼쪽으로" → "왼쪽" + "으로").
ENDINGS = ("으로", "한테", "줘", "놔")


def pieces(word: str) -> list[str] | None:
    """``word`` in smaller written pieces that join back into it, for a recogniser whose vocabulary
    lacks it: a numeral by its places ("백팔십오" → "백", "팔십", "오"), a word and its ending
    ("왼쪽으로" → "왼쪽", "으로"). None: no smaller pieces."""
    value = read_number([word], 0)
    if value is not None and len(word) > 1:
        v, out = int(value[0]), []
        for unit in (100, 10, 1):
            d, v = divmod(v, unit)
            if d:
                out.append(numeral(d * unit))
        return out if len(out) > 1 else None
    for ending in ENDINGS:
        if word.endswith(ending) and len(word) > len(ending):
            return [word[: -len(ending)], ending]
    return None


def verb_first(events: list) -> list:
    """Korean clauses end in their verb ("이거 집어": this, pick). The fusion binds an object, a place
    and metrics to the action before them, so each action moves before the run of object, place,
    direction and metric events that precede it since the last action or connector."""
    out: list = []
    pending: list = []
    for e in events:
        if e.kind in ("deictic", "metric", "direction"):
            pending.append(e)
        elif e.kind == "action":
            out += [e, *pending]
            pending = []
        else:
            out += pending + [e]
            pending = []
    return out + pending
