"""Language packs: the Korean pack parses, fuses and runs the paper's scenarios as English does."""

from __future__ import annotations

import pytest

from nvp_hri.errors import ConfigError, InputFileError
from nvp_hri.intent import IntentFuser
from nvp_hri.language import Utterance, parse_text
from nvp_hri.language.korean import numeral, read_number, verb_first
from nvp_hri.language.packs import LANGUAGES, language_pack


def kinds(text, language="ko"):
    return [(e.kind, e.value, e.unit) for e in parse_text(text, language=language)]


def test_sino_korean_numerals_read_and_write_back():
    for value in (1, 5, 10, 15, 45, 90, 100, 105, 180, 195, 999):
        assert read_number([numeral(value)], 0) == (float(value), 1)
    assert read_number(["이삼"], 0) is None and read_number(["십백"], 0) is None and read_number(["이거"], 0) is None
    with pytest.raises(ValueError):
        numeral(0)


def test_korean_clauses_are_parsed_verb_first_for_the_fusion():
    assert kinds("이거 집어") == [("action", "pick", None), ("deictic", "this", None)]
    assert kinds("그리고 거기 부어") == [("connector", None, None), ("action", "pour", None), ("deictic", "there", None)]
    assert kinds("구십 도 천천히 부어") == [("action", "pour", None), ("metric", 90.0, "deg"), ("metric", "slow", "speed")]
    assert kinds("구십도") == [("metric", 90.0, "deg")]  # a numeral written with its unit
    assert kinds("위로 십 센티 옮겨") == [("action", "move", None), ("direction", (0.0, 0.0, 1.0), None),
                                       ("metric", 0.1, "m")]
    assert kinds("빨간 거") == [("choice", "red", None)] and kinds("멈춰") == [("stop", None, None)]
    assert kinds("오늘 날씨가 좋네요") == []  # unknown words are skipped, never an error
    # the same text is nothing in English, and English is unchanged
    assert kinds("이거 집어", "en") == [] and kinds("pick this up", "en")[0] == ("action", "pick", None)


def test_verb_first_keeps_everything_and_moves_each_verb_before_its_object():
    events = parse_text("이거 집어 그리고 거기 놔 완료", language="ko")
    assert len(verb_first(list(events))) == len(events)
    assert [e.kind for e in events] == ["action", "deictic", "connector", "action", "deictic", "finish"]


def test_a_korean_command_sequence_fuses_and_prompts_in_korean():
    fuser = IntentFuser(lambda t, action: 4 if t < 2 else 9, language="ko")
    say = lambda text, t: fuser.feed_utterance(Utterance(text, t, t + 0.4, language="ko"))  # noqa: E731
    assert say("이거 집어", 0.2)[-1].prompt == "집을 물건을 가리키고 '확인'이라고 말하세요."
    say("확인", 1.0)
    say("그리고 거기 부어", 2.0)
    say("확인", 3.0)
    say("구십 도", 3.5)
    (done,) = say("완료", 4.0)
    steps = done.intent.steps
    assert [(s.action, s.target) for s in steps] == [("pick", 4), ("pour", 9)]
    assert done.intent.metrics.angle_deg == 90.0
    assert say("완료", 5.0)[-1].prompt.startswith("무엇을 할지")


def test_every_pack_has_every_message_and_word_class():
    en = language_pack("en")
    for code in LANGUAGES:
        pack = language_pack(code)
        assert set(pack.messages) == set(en.messages), code
        assert set(pack.word_classes) == set(en.word_classes), code
        for kind in ("action", "approval", "finish", "cancel", "stop", "direction"):
            assert set(pack.word_classes[kind]) == set(en.word_classes[kind]), (code, kind)
    with pytest.raises(ConfigError, match="known: en, ko"):
        language_pack("xx")


def test_the_korean_grammar_accepts_the_scenarios_and_nothing_else():
    from nvp_hri.speech.corpus import command_texts
    from nvp_hri.speech.word_graph import language_graph

    graph = language_graph("ko")
    for text in command_texts("ko"):
        assert graph.accepts(text), text
    for text in ("이거 이거", "집어 이거", "구십", "pick this up"):
        assert not graph.accepts(text), text


def test_the_demo_runs_the_paper_scenarios_in_korean():
    from nvp_hri.app.demo import DemoSession
    from nvp_hri.sim.scenarios import load_scenarios

    scenarios = load_scenarios(language="ko")
    assert {s.language for s in scenarios.values()} == {"ko"}
    assert set(scenarios) == set(load_scenarios())
    session = DemoSession()
    for name in ("S1", "S3", "stop"):
        rec = session.run(scenarios[name], 0)
        assert rec.success, (name, rec.failure)


def test_a_scenario_names_a_known_language(tmp_path):
    from nvp_hri.sim.scenarios import load_scenarios

    path = tmp_path / "s.toml"
    path.write_text('[x]\nlanguage = "fr"\nsegments = [[{ at = 0.0, say = "stop" }]]\n')
    with pytest.raises(InputFileError, match=r"\[x\].language: 'fr'; known: en, ko"):
        load_scenarios(path)
    with pytest.raises(InputFileError, match="no shipped scenarios in 'fr'"):
        load_scenarios(language="fr")


def test_which_one_is_asked_and_answered_in_korean():
    from nvp_hri.language.packs import language_pack
    from nvp_hri.posture.pointing import AmbiguousTarget

    question = AmbiguousTarget((3, 5), language_pack("en").message("which.lateral"), 0.5, axis="lateral")
    fuser = IntentFuser(lambda t, action: question, language="ko")
    fuser.choose = lambda q, choice, action: {"left": 3, "right": 5}.get(choice)
    fuser.feed_utterance(Utterance("이거 집어", 0.0, 0.5, language="ko"))
    (asked,) = fuser.feed_utterance(Utterance("확인", 1.0, 1.3, language="ko"))
    assert asked.ambiguous == (3, 5) and asked.prompt.startswith("어느 것입니까: 왼쪽 거, 오른쪽 거?")
    fuser.feed_utterance(Utterance("오른쪽 거", 2.0, 2.5, language="ko"))
    step = fuser.current().steps[0]
    assert step.target == 5 and step.approved_at == 1.0


@pytest.mark.parametrize("said", ["삼 번", "3번", "삼 번 거"])
def test_which_one_is_answered_with_the_index_the_view_shows_in_korean(said):
    """"Number three" in Korean: the number first, then 번 (also written "3번"); in the grammar too."""
    from nvp_hri.posture.pointing import AmbiguousTarget
    from nvp_hri.speech.word_graph import language_graph

    question = AmbiguousTarget((3, 5), "?", 0.5, axis="lateral")
    fuser = IntentFuser(lambda t, action: question, language="ko")
    fuser.choose = lambda q, choice, action: choice[1] if isinstance(choice, tuple) else None
    fuser.feed_utterance(Utterance("이거 집어", 0.0, 0.5, language="ko"))
    fuser.feed_utterance(Utterance("확인", 1.0, 1.3, language="ko"))
    fuser.feed_utterance(Utterance(said, 2.0, 2.5, language="ko"))
    assert fuser.current().steps[0].target == 3
    graph = language_graph("ko")
    assert graph.accepts("삼 번") and graph.accepts("삼 번 거") and not graph.accepts("번")
    assert kinds("번") == []  # the mark with no number says nothing


def test_a_cell_file_names_its_language_and_a_recogniser_that_hears_it():
    from nvp_hri.config import parse_cell

    assert parse_cell({}).language == "en"
    cell = parse_cell({"language": "ko", "backends": {"asr": "whisper"}, "live": {"confirm_below": 0.4}})
    assert cell.language == "ko" and cell.live.confirm_below == 0.4
    with pytest.raises(ConfigError, match="pocketsphinx hears English only"):
        parse_cell({"language": "ko", "backends": {"asr": "pocketsphinx"}})
    with pytest.raises(ConfigError, match="unknown language 'fr'; known: en, ko"):
        parse_cell({"language": "fr"})
    with pytest.raises(ConfigError, match="confirm_below"):
        parse_cell({"live": {"confirm_below": 2}})
    from nvp_hri.app.loop import LoopConfig

    config = LoopConfig.from_cell(cell)
    assert config.language == "ko" and config.confirm_below == 0.4


def test_listen_refuses_an_english_only_recogniser_for_korean(capsys):
    from nvp_hri.cli import main

    assert main(["listen", "--language", "ko", "--asr", "pocketsphinx", "--raw", "/dev/null"]) == 2
    assert "hears English only" in capsys.readouterr().err
