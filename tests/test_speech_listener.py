"""The live loop's speech stage: a listener fed by a WAV file, polled on the loop's clock."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from nvp_hri.errors import ConfigError, DeviceNotConnected, InputFileError
from nvp_hri.language.grammar import parse_utterance
from nvp_hri.speech import RECOGNIZERS
from nvp_hri.speech.audio import write_wav
from nvp_hri.speech.corpus import have_espeak, make_stream
from nvp_hri.speech.listener import SpeechListener
from nvp_hri.speech.pocketsphinx_asr import PocketSphinxRecognizer

needs_espeak = pytest.mark.skipif(not have_espeak(), reason="espeak-ng not installed (apt-get install espeak-ng)")


def _cell(**options):
    return SimpleNamespace(options={"asr": options})


@needs_espeak
def test_wav_through_poll_gives_loop_clock_utterances_and_an_early_stop(tmp_path):
    samples, truth = make_stream(["pick this up", "stop", "confirm"], np.random.default_rng(1), "en-us", 175)
    wav = tmp_path / "rehearsal.wav"
    write_wav(wav, samples)
    from nvp_hri.config import stage_registry
    from nvp_hri.registry import resolve_backend

    cls = resolve_backend(stage_registry("asr"), "asr", "pocketsphinx")  # as the live loop builds it
    assert RECOGNIZERS["pocketsphinx"].endswith(cls.__name__)
    # Recogniser options pass through [asr.options]; the out-of-grammar model off, as the espeak
    # voice's "pick this up" and "confirm" fall to it (see docs/benchmarks.md#speech).
    listener = cls.from_cell(_cell(wav=str(wav), window=0.3, garbage_weight=0))
    t0 = 100.0  # the loop's clock at the first poll: the file's first sample
    got, stop_seen_at = [], None
    with listener:
        now = t0
        while now < t0 + len(samples) / 16000 + 0.5:
            for u in listener.poll(now):
                got.append((now, u))
                if stop_seen_at is None and any(e.kind == "stop" for e in parse_utterance(u)):
                    stop_seen_at = now
            listener.wait_idle()
            now += 0.05
        got += [(now, u) for u in listener.poll(now)]
        assert listener.finished
    kinds = [[e.kind for e in parse_utterance(u)] for _, u in got]
    assert ["action", "deictic"] in [k[:2] for k in kinds]
    assert ["approval"] in kinds
    stop_truth = truth[1]
    # Times are on the loop's clock (the file starts at t0), and nothing is delivered before it is said.
    for now, u in got:
        assert t0 <= u.t_start <= u.t_end <= now + 1e-6
    stops = [u for _, u in got if any(e.kind == "stop" for e in parse_utterance(u))]
    assert stops and abs(stops[0].t_start - (t0 + stop_truth.t_start)) < 0.3
    # The stop word is reported within the endpointer's window after the word ends (early when it can).
    assert stop_seen_at - (t0 + stop_truth.t_end) < 0.45


def test_listener_bad_options(tmp_path):
    with pytest.raises(InputFileError):
        PocketSphinxRecognizer.from_cell(_cell(wav=str(tmp_path / "missing.wav")))
    with pytest.raises(ConfigError, match="no_such_option"):
        PocketSphinxRecognizer.from_cell(_cell(wav=str(tmp_path / "x.wav"), no_such_option=1))
    with pytest.raises(ConfigError, match="audio recogniser"):
        SpeechListener(object(), wav="x.wav")


def test_listener_without_a_microphone_is_a_clear_error(monkeypatch):
    import nvp_hri.speech.audio as audio

    monkeypatch.setattr(audio, "input_devices", lambda: [])
    monkeypatch.setattr(audio, "_sounddevice", lambda: None)
    with pytest.raises(DeviceNotConnected, match="no microphone"):
        PocketSphinxRecognizer.from_cell(_cell(device="USB"))
