"""Language packs: everything language-specific about the command language in one object.

A pack holds the word classes (the same canonical commands in every language), how numbers are read,
the word order of a clause, the spoken grammar (JSGF) the recognisers are held to, the fusion's
prompts, and the voices and model languages the speech stages use. ``LANGUAGES`` names them:
``en`` (the default, :mod:`.vocabulary`) and ``ko`` (:mod:`.korean`). An :class:`Utterance` says
which language it is in (``language``), so it is parsed by its own pack wherever it goes.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from functools import cache

from ..errors import ConfigError


@dataclass(frozen=True)
class LanguagePack:
    """One language of the command language.

    ``word_classes``: class name → ``canonical → surface forms`` (the classes of
    :data:`~nvp_hri.language.vocabulary.WORD_CLASSES`; canonical values are shared by all packs).
    ``read_number(tokens, i)`` → (value, next index) or None. ``reorder(events)``: events into the
    order the fusion takes (verb first). ``direction_after_move``: direction words are directions only
    after "move" (English "pick this up"); False where they are always directions. ``messages``: the
    fusion's prompts (``str.format`` templates by key). ``espeak_voice``: the spoken feedback's and the
    test corpus's voice. ``whisper_language``: Whisper's language code. ``whisper_context``: commands
    written in this language, Whisper's previous text. ``jsgf``: builds the spoken grammar.
    """

    code: str
    name: str
    word_classes: dict
    read_number: Callable
    jsgf: Callable[[], str]
    messages: dict[str, str]
    espeak_voice: str
    whisper_language: str
    whisper_context: str
    reorder: Callable | None = None
    direction_after_move: bool = True
    #: word → other ways it is written: (text, attached) pairs, ``attached`` True for a form written
    #: onto the word before it without a space (Korean "구십" → ("90", False); "도" → ("도", True)).
    written_forms: Callable | None = None
    #: word → smaller written pieces that join back into it (no space), for a recogniser vocabulary
    #: that lacks the word (Vosk's Korean model: "왼쪽" + "으로"); None: none.
    pieces: Callable | None = None
    #: English canonical colour → this language's word for it (None: the English names).
    colours: dict | None = None

    def message(self, key: str, **values) -> str:
        """The prompt ``key`` in this language, with ``values`` filled in."""
        return self.messages[key].format(**values)

    def colour_word(self, colour: str) -> str:
        """The spoken feedback's colour ``colour`` (an English canonical name) in this language."""
        return (self.colours or {}).get(colour, colour)


MESSAGES_EN = {
    "slot.pick": "point at the object to pick and say 'confirm'",
    "slot.place": "point at where to put it and say 'confirm'",
    "slot.pour": "point at the container to pour into and say 'confirm'",
    "slot.give": "point at the object to hand over and say 'confirm'",
    "slot.move": "point at where to move and say 'confirm'",
    "no_action": "say what to do (pick, place, pour, give, move, home or drop)",
    "no_direction": "say which way to move (up, down, left, right, forward, back) "
                    "or point at where to move and say 'confirm'",
    "not_seen": "I don't see what you are pointing at — point at the object and say 'confirm' again.",
    "hold_first": "pick something first (e.g. 'pick this and {action} it there'): nothing is held to {verb}",
    "verb.place": "put down", "verb.pour": "pour",
    "stopping": "Stopping.",
    "cancelled": "Cancelled.",
    "too_many": "At most {n} steps per command: I ignored '{words}'. Say 'done' to run the others or 'cancel'.",
    "unsure": "I heard '{text}' — is that right? Say yes, or no to drop it.",
    "unsure_again": "Sorry, I did not catch that. {question}",
    "dropped": "Dropped '{text}'. Say it again.",
    "nothing_to_confirm": "Nothing is waiting for a confirmation; say 'done' to go ahead.",
    "which_unclear": "I could not tell which one from '{words}'. {question}",
    "bad_angle": "The tilt angle must be between 0 and 180 degrees; I ignored '{words}'.",
    "bad_distance": "A distance must be more than zero; I ignored '{words}'.",
    "not_yet": "Not yet: {missing}.",
    "which.lateral": "Which one: the left one or the right one? Say which, or point again and say 'confirm'.",
    "which.depth": "Which one: the nearer one or the farther one? Say which, or point again and say 'confirm'.",
    # the loop's own (``detail``: the stage's message, as it is logged)
    "loop.unreachable": "I cannot reach the arm: {detail}",
    "loop.waiting": "I am waiting: {detail}",
    "loop.unsafe": "I cannot do that safely: {detail}",
    "loop.refused": "I will not move: {detail}",
    "loop.arm_stopped": "The arm stopped: {detail}",
    # the spoken feedback (nvp_hri.feedback.tts.SpokenFeedback)
    "feedback.target": "{name} — say confirm",
    "feedback.approval": "got it",
    "feedback.stopping": "stopping",
    "feedback.moving": "moving",
    "feedback.unsafe": "I cannot do that safely; nothing moves",
    "feedback.arm_stopped": "the arm stopped",
    "object.colour": "the {colour} object",
    "object.index": "object {n}",
    "object.left": "{name} on the left",
    "object.right": "{name} on the right",
    "object.middle": "{name} in the middle",
    "object.number": "{name} number {n}",
}

MESSAGES_KO = {
    "slot.pick": "집을 물건을 가리키고 '확인'이라고 말하세요",
    "slot.place": "놓을 곳을 가리키고 '확인'이라고 말하세요",
    "slot.pour": "부을 그릇을 가리키고 '확인'이라고 말하세요",
    "slot.give": "건넬 물건을 가리키고 '확인'이라고 말하세요",
    "slot.move": "옮길 곳을 가리키고 '확인'이라고 말하세요",
    "no_action": "무엇을 할지 말하세요 (집어, 놔, 부어, 줘, 옮겨, 원위치, 버려)",
    "no_direction": "어느 쪽으로 옮길지 말하거나 (위로, 아래로, 왼쪽으로, 오른쪽으로, 앞으로, 뒤로) "
                    "옮길 곳을 가리키고 '확인'이라고 말하세요",
    "not_seen": "가리키는 물건이 보이지 않습니다. 물건을 가리키고 다시 '확인'이라고 말하세요.",
    "hold_first": "먼저 물건을 집으세요 ('이거 집어 그리고 거기 놔'처럼): {verb} 물건이 없습니다",
    "verb.place": "내려놓을", "verb.pour": "부을",
    "stopping": "멈춥니다.",
    "cancelled": "취소했습니다.",
    "too_many": "명령 하나에 최대 {n}단계입니다: '{words}'는 무시했습니다. '완료' 또는 '취소'라고 말하세요.",
    "unsure": "'{text}'라고 들었습니다. 맞습니까? '네' 또는 '아니'라고 말하세요.",
    "unsure_again": "잘 못 들었습니다. {question}",
    "dropped": "'{text}'는 버렸습니다. 다시 말하세요.",
    "nothing_to_confirm": "확인할 것이 없습니다. 진행하려면 '완료'라고 말하세요.",
    "which_unclear": "'{words}'로는 어느 것인지 모르겠습니다. {question}",
    "bad_angle": "기울기는 0도에서 180도 사이여야 합니다. '{words}'는 무시했습니다.",
    "bad_distance": "거리는 0보다 커야 합니다. '{words}'는 무시했습니다.",
    "not_yet": "아직입니다: {missing}.",
    "which.lateral": "어느 것입니까: 왼쪽 거, 오른쪽 거? 말하거나, 다시 가리키고 '확인'이라고 말하세요.",
    "which.depth": "어느 것입니까: 가까운 거, 먼 거? 말하거나, 다시 가리키고 '확인'이라고 말하세요.",
    # The stage's detail is logged and shown in English; it is not spoken in Korean.
    "loop.unreachable": "로봇 팔에 연결할 수 없습니다.",
    "loop.waiting": "기다리고 있습니다.",
    "loop.unsafe": "안전하게 할 수 없습니다. 다르게 말하거나 다시 가리키세요.",
    "loop.refused": "움직이지 않겠습니다.",
    "loop.arm_stopped": "로봇 팔이 멈췄습니다.",
    "feedback.target": "{name}, '확인'이라고 말하세요",
    "feedback.approval": "알겠습니다",
    "feedback.stopping": "멈춥니다",
    "feedback.moving": "움직입니다",
    "feedback.unsafe": "안전하게 할 수 없습니다. 움직이지 않습니다",
    "feedback.arm_stopped": "로봇 팔이 멈췄습니다",
    "object.colour": "{colour} 물건",
    "object.index": "{n}번 물건",
    "object.left": "왼쪽의 {name}",
    "object.right": "오른쪽의 {name}",
    "object.middle": "가운데의 {name}",
    "object.number": "{n}번 {name}",
}


def _english() -> LanguagePack:
    from ..speech.jsgf import build_jsgf
    from . import grammar
    from . import vocabulary as v

    return LanguagePack(
        code="en", name="English", word_classes=v.WORD_CLASSES, read_number=grammar.read_number_en,
        jsgf=build_jsgf, messages=MESSAGES_EN, espeak_voice="en", whisper_language="en",
        whisper_context=("Pick this up. Confirm. Put it there. Pour it, ninety degrees, slowly. Forty five degrees. "
                         "Move it left ten centimetres. Go home. Done. Stop."))


def _korean() -> LanguagePack:
    from ..speech.jsgf_ko import build_jsgf_ko
    from . import korean as k

    classes = {
        "action": k.ACTIONS, "deictic": k.DEICTICS, "approval": k.APPROVALS, "finish": k.FINISHES,
        "cancel": k.CANCELS, "stop": k.STOPS, "speed": k.SPEEDS, "direction": k.DIRECTIONS, "turn": k.TURNS,
        "unit": k.UNITS, "connector": k.CONNECTORS, "choice": k.CHOICES,
        "number": {v: (w,) for w, v in k.DIGITS.items()} | {10: (k.TEN,), 100: (k.HUNDRED,)},
    }
    return LanguagePack(
        code="ko", name="Korean", word_classes=classes, read_number=k.read_number,
        colours=k.COLOURS, jsgf=build_jsgf_ko, messages=MESSAGES_KO, espeak_voice="ko", whisper_language="ko",
        whisper_context="이거 집어. 확인. 거기 놔. 구십 도 천천히 부어. 사십오 도. 원위치. 완료. 멈춰.",
        reorder=k.verb_first, direction_after_move=False, written_forms=k.written_forms, pieces=k.pieces)


LANGUAGES: dict[str, Callable[[], LanguagePack]] = {"en": _english, "ko": _korean}
DEFAULT_LANGUAGE = "en"


@cache
def language_pack(code: str | None = None) -> LanguagePack:
    """The pack of ``code`` ("en", "ko"; None: English)."""
    code = code or DEFAULT_LANGUAGE
    if code not in LANGUAGES:
        raise ConfigError(f"language {code!r}; known: {', '.join(sorted(LANGUAGES))}")
    return LANGUAGES[code]()
