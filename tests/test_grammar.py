import pytest

from nvp_hri.errors import ConfigError
from nvp_hri.language import (
    WORD_CLASSES,
    Utterance,
    all_phrases,
    parse_text,
    parse_utterance,
    phrase_table,
    tokenize,
)


def kinds(text):
    return [(e.kind, e.value) for e in parse_text(text)]


def test_pick_this_up_confirm_done():
    assert kinds("Pick this up.") == [("action", "pick"), ("deictic", "this")]
    assert kinds("confirm") == [("approval", None)]
    assert kinds("done") == [("finish", None)]


def test_pick_up_phrase_is_one_action():
    events = parse_text("pick up that")
    assert [(e.kind, e.value, e.words) for e in events] == [
        ("action", "pick", "pick up"),
        ("deictic", "that", "that"),
    ]


def test_pick_this_up_gives_no_direction():
    assert all(e.kind != "direction" for e in parse_text("pick this up"))
    assert all(e.kind != "direction" for e in parse_text("put it down"))


def test_chained_pick_and_place():
    assert kinds("pick this and put it there") == [
        ("action", "pick"),
        ("deictic", "this"),
        ("connector", None),
        ("action", "place"),
        ("deictic", "it"),
        ("deictic", "there"),
    ]


@pytest.mark.parametrize(
    "text, value",
    [
        ("pour it ninety degrees", 90.0),
        ("pour 45°", 45.0),
        ("pour 45.5 degrees", 45.5),
        ("tilt it 90deg", 90.0),
        ("pour forty-five", 45.0),
        ("pour forty five degrees", 45.0),
        ("pour one hundred and eighty degrees", 180.0),
        ("pour a hundred twenty", 120.0),
        ("pour 30", 30.0),
        ("pour nineteen", 19.0),
    ],
)
def test_pour_angles(text, value):
    events = parse_text(text)
    assert events[0].kind == "action" and events[0].value == "pour"
    metrics = [e for e in events if e.kind == "metric"]
    assert len(metrics) == 1
    assert metrics[0].unit == "deg"
    assert metrics[0].value == pytest.approx(value)


def test_turn_phrases():
    assert [(e.kind, e.value, e.unit) for e in parse_text("a quarter turn")] == [("metric", 90.0, "deg")]
    assert [(e.kind, e.value, e.unit) for e in parse_text("half turn")] == [("metric", 180.0, "deg")]


def test_add_water_means_pour():
    assert kinds("add water") == [("action", "pour")]


def test_move_up_ten_centimetres():
    events = parse_text("move up ten centimetres")
    assert [e.kind for e in events] == ["action", "direction", "metric"]
    assert events[1].value == (0.0, 0.0, 1.0)
    assert events[2].unit == "m" and events[2].value == pytest.approx(0.10)
    assert events[2].words == "ten centimetres"


@pytest.mark.parametrize(
    "text, vector",
    [
        ("move left", (0.0, -1.0, 0.0)),
        ("move right", (0.0, 1.0, 0.0)),
        ("move forward", (-1.0, 0.0, 0.0)),
        ("shift away", (-1.0, 0.0, 0.0)),
        ("move it toward me", (1.0, 0.0, 0.0)),
        ("move closer", (1.0, 0.0, 0.0)),
        ("move down", (0.0, 0.0, -1.0)),
    ],
)
def test_directions_in_operator_frame(text, vector):
    directions = [e.value for e in parse_text(text) if e.kind == "direction"]
    assert directions == [vector]


@pytest.mark.parametrize("text, metres", [("move up 5 mm", 0.005), ("move up 1.5m", 1.5), ("move up two metres", 2.0)])
def test_length_units_become_metres(text, metres):
    (metric,) = [e for e in parse_text(text) if e.kind == "metric"]
    assert metric.unit == "m" and metric.value == pytest.approx(metres)


def test_go_home_and_throw_it():
    assert kinds("go home") == [("action", "home")]
    assert kinds("throw it") == [("action", "drop"), ("deictic", "it")]


def test_stop_in_the_middle_of_a_sentence():
    events = parse_text("pick this stop stop no wait")
    assert ("stop", None) in [(e.kind, e.value) for e in events]
    assert [e.kind for e in events][:3] == ["action", "deictic", "stop"]


def test_unknown_words_are_ignored():
    assert parse_text("") == []
    assert parse_text("the weather is lovely today") == []
    assert kinds("um could you please grab the mug") == [("action", "pick")]


def test_approval_and_cancel_phrases_win_over_single_words():
    assert kinds("that one") == [("approval", None)]
    assert kinds("never mind") == [("cancel", None)]
    assert kinds("forget it") == [("cancel", None)]
    assert kinds("go ahead") == [("finish", None)]


def test_lone_one_is_a_pronoun_not_an_angle():
    # "the blue one" is an answer to "which one?" (the fuser ignores it when nothing was asked)
    assert kinds("pour it into the blue one") == [("action", "pour"), ("deictic", "it"), ("choice", "blue")]
    assert kinds("pour it into one") == [("action", "pour"), ("deictic", "it")]
    assert kinds("pour one degree")[1] == ("metric", 1.0)


@pytest.mark.parametrize("text, value", [
    ("the left one", "left"), ("the right one", "right"), ("the nearer one", "nearer"), ("the closer one", "nearer"),
    ("the farther one", "farther"), ("the further one", "farther"), ("the back one", "farther"),
    ("the red one", "red"), ("the grey one please", "grey"), ("number two", ("number", 2)),
    ("number twelve", ("number", 12)), ("number 3", ("number", 3)),
])
def test_answers_to_which_one(text, value):
    assert kinds(text) == [("choice", value)]


def test_a_choice_word_before_a_unit_stays_a_move():
    assert kinds("move left one metre") == [("action", "move"), ("direction", (0.0, -1.0, 0.0)), ("metric", 1.0)]
    assert kinds("move back one centimetre")[1:] == [("direction", (1.0, 0.0, 0.0)), ("metric", 0.01)]
    assert kinds("number") == [] and kinds("number one point") == [("choice", ("number", 1))]


def test_speed_words():
    events = parse_text("pick this slowly")
    assert (events[-1].kind, events[-1].value, events[-1].unit) == ("metric", "slow", "speed")


def test_event_times_are_interpolated_over_words():
    # 5 tokens over 2..4 s: word k is said at 2 + 0.5 k.
    events = parse_utterance(Utterance("pick this please then confirm", 2.0, 4.0))
    assert [(e.kind, e.t) for e in events] == [
        ("action", 2.0),
        ("deictic", 2.5),
        ("connector", 3.5),
        ("approval", 4.0),
    ]
    (single,) = parse_utterance(Utterance("confirm", 7.0, 7.5))
    assert single.t == 7.0
    assert all(e.t == 3.0 for e in parse_text("pick this", t=3.0))


def test_utterance_rejects_reversed_times():
    with pytest.raises(ConfigError):
        Utterance("pick", 2.0, 1.0)


def test_tokenize_splits_units_and_hyphens():
    assert tokenize("Forty-five°, OK?") == ["forty", "five", "°", "ok"]
    assert tokenize("90deg 10cm 45.5") == ["90", "deg", "10", "cm", "45.5"]


def test_vocabulary_is_consistent():
    phrases = all_phrases()
    for word in ("pick up", "go home", "never mind", "a quarter turn", "ninety", "°", "toward me"):
        assert word in phrases
    assert len(phrases) == len(set(phrases))
    # every form must survive the tokenizer unchanged, or the parser could never match it
    for table in WORD_CLASSES.values():
        for forms in table.values():
            for form in forms:
                assert tokenize(form) == form.split(), form
    assert phrase_table()[("pick", "up")] == ("action", "pick")


def test_go_back_home_is_going_home():
    from nvp_hri.intent import IntentFuser
    from nvp_hri.language.grammar import Utterance

    def intent_of(*texts):
        fuser, done = IntentFuser(None), None
        for i, text in enumerate(texts):
            for e in fuser.feed_utterance(Utterance(text, float(i), float(i) + 0.5)):
                done = e.intent or done
        return done

    assert [s.action for s in intent_of("go back home", "done").steps] == ["home"]
    (step,) = intent_of("move back ten centimeters", "done").steps
    assert step.action == "move" and tuple(step.direction) == (1.0, 0.0, 0.0)
