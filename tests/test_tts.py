"""Spoken feedback: what is said, when, and that espeak-ng really speaks it."""

import shutil
import wave

import numpy as np
import pytest

from nvp_hri.app.events import Event
from nvp_hri.errors import ConfigError, DependencyMissing
from nvp_hri.feedback.tts import SPEAKERS, SpokenFeedback, build_speaker, colour_name, describe_objects


def test_registry_and_a_missing_engine_fail_clearly():
    assert set(SPEAKERS) == {"espeak", "print", "none"}
    with pytest.raises(ConfigError, match="known: espeak, none"):
        build_speaker("festival")
    with pytest.raises(DependencyMissing, match="apt-get install espeak-ng"):
        build_speaker("espeak", executable="espeak-ng-not-installed")


@pytest.mark.skipif(shutil.which("espeak-ng") is None, reason="needs espeak-ng (apt-get install espeak-ng)")
def test_espeak_speaks_the_confirmation(tmp_path):
    wav = tmp_path / "said.wav"
    build_speaker("espeak", wav_path=str(wav)).say("the red object, say confirm")
    with wave.open(str(wav)) as w:
        seconds = w.getnframes() / w.getframerate()
        pcm = np.frombuffer(w.readframes(w.getnframes()), np.int16)
    assert 1.0 < seconds < 5.0 and np.abs(pcm).max() > 1000  # audible speech of about the right length


def test_colours_and_names_of_objects_no_detector_knows():
    assert [colour_name(c) for c in ((200, 30, 30), (30, 40, 200), (40, 180, 60), (230, 220, 40), (128, 128, 128))] \
        == ["red", "blue", "green", "yellow", "grey"]

    class Obj:
        def __init__(self, i, mask):
            self.index, self.mask = i, mask

    class S:
        objects = []

    class F:
        rgb = np.zeros((10, 30, 3), np.uint8)

    F.rgb[:, :10] = (200, 20, 20)
    F.rgb[:, 10:20] = (20, 20, 200)
    F.rgb[:, 20:] = (210, 30, 25)
    masks = [np.zeros((10, 30), bool) for _ in range(3)]
    for k, m in enumerate(masks):
        m[:, k * 10:(k + 1) * 10] = True
    S.objects = [Obj(k, m) for k, m in enumerate(masks)]
    assert describe_objects(S, F) == {0: "the red object on the left", 1: "the blue object",
                                      2: "the red object on the right"}
    # in Korean: the pack's colour words and places ("the red one" is "빨간 거" in its answers)
    assert describe_objects(S, F, "ko") == {0: "왼쪽의 빨간 물건", 1: "파란 물건", 2: "오른쪽의 빨간 물건"}


def test_a_run_is_confirmed_aloud_in_order():
    from nvp_hri.app.demo import DemoSession
    from nvp_hri.sim.scenarios import load_scenarios

    speaker = build_speaker("none")
    feedback = SpokenFeedback(speaker)
    feedback._say = lambda text, urgent=False: speaker.say(text)  # in order, no dropping: what was meant
    rec = DemoSession(observers=[feedback]).run(load_scenarios()["S2"], 1)
    feedback.close()
    said = speaker.said
    assert rec.success
    confirms = [s for s in said if s.endswith("— say confirm")]
    assert confirms and all(s.startswith("the ") for s in confirms)
    assert said.count("got it") == 2 and "moving" in said
    assert said.index("got it") > said.index(confirms[0])
    stop = SpokenFeedback(build_speaker("none"))
    assert stop.phrase(Event("stop", 0.0)) == "stopping"
    assert stop.phrase(Event("plan", 0.0, {"ok": False})).startswith("I cannot do that safely")
    stop.close()
    ko = SpokenFeedback(build_speaker("none"), language="ko")
    assert ko.phrase(Event("stop", 0.0)) == "멈춥니다" and ko.phrase(Event("approval", 0.0)) == "알겠습니다"
    assert ko.phrase(Event("target", 0.0, {"target": 3, "action": "pick"})) == "3번 물건, '확인'이라고 말하세요"
    assert ko.phrase(Event("plan", 0.0, {"ok": False})).startswith("안전하게 할 수 없습니다")
    ko.close()


def test_every_colour_the_feedback_names_is_a_word_an_answer_can_use():
    """'The red one' answers "which one?": the vocabulary's colour words are the ones colour_name gives."""
    import colorsys

    from nvp_hri.feedback.tts import colour_name
    from nvp_hri.language.vocabulary import COLOUR_WORDS

    named = {colour_name([255 * c for c in colorsys.hsv_to_rgb(h / 360, s, v)])
             for h in range(0, 360, 2) for s in (0.0, 0.1, 0.5, 1.0) for v in (0.1, 0.5, 0.9, 1.0)}
    assert named == set(COLOUR_WORDS)
