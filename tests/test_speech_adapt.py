"""Speaker adaptation of the PocketSphinx recogniser (SphinxTrain MAP / MLLR) on espeak-ng speakers."""

from __future__ import annotations

import json
import shutil
import subprocess
import wave
from pathlib import Path

import numpy as np
import pytest

from nvp_hri.errors import AdaptationFailed, ConfigError, DependencyMissing, InputFileError
from nvp_hri.speech import adapt as A
from nvp_hri.speech.audio import write_wav
from nvp_hri.speech.corpus import FLOOR_RMS, SPEECH_RMS, _level, command_texts, have_espeak, synthesize


def _have_sphinxtrain() -> bool:
    try:
        A.find_tools()
    except DependencyMissing:
        return False
    return True


needs_tools = pytest.mark.skipif(not (have_espeak() and _have_sphinxtrain()),
                                 reason=f"needs espeak-ng and SphinxTrain (apt-get install espeak-ng; {A.APT_LINE})")
VOICE = "en-gb"  # a voice the bundled en-US model fits poorly
HELD_OUT = ["pick this up", "put it there", "grab that", "ninety degrees", "pour it slowly", "confirm",
            "move it left ten centimetres", "throw it"]


def _clip(text: str, rng, snr_db: float | None = None) -> np.ndarray:
    x = _level(synthesize(text, VOICE, 175), SPEECH_RMS)
    y = np.concatenate([np.zeros(6000), x, np.zeros(6000)])
    y = y + FLOOR_RMS * rng.standard_normal(len(y))
    if snr_db is not None:  # white noise, as in the benchmark (the adaptation adds pink noise)
        y = y + rng.standard_normal(len(y)) * SPEECH_RMS / 10 ** (snr_db / 20)
    return np.clip(np.round(y * 32768.0), -32768, 32767).astype(np.int16)


@pytest.fixture(scope="module")
def enrolment(tmp_path_factory):
    folder = tmp_path_factory.mktemp("enrol")
    prompts = A.enrolment_prompts(16)[:16] + list(A.GENERAL_PROMPTS[:8])
    A.synthesize_enrolment(folder, VOICE, prompts)
    return folder


@pytest.fixture(scope="module")
def held_out():
    rng = np.random.default_rng(5)
    return [A.Utterance(f"h{k}", tuple(t.split()), _clip(t, rng)) for k, t in enumerate(HELD_OUT)]


@pytest.fixture(scope="module")
def held_out_noisy():
    rng = np.random.default_rng(6)
    return [A.Utterance(f"n{k}", tuple(t.split()), _clip(t, rng, 10.0)) for k, t in enumerate(HELD_OUT)]


@pytest.fixture(scope="module")
def base_fit(held_out):
    return A.acoustic_fit(held_out) if have_espeak() and _have_sphinxtrain() else None


@pytest.fixture(scope="module")
def map_adaptation(enrolment, tmp_path_factory):
    return A.adapt(A.read_enrolment(enrolment), tmp_path_factory.mktemp("map") / "speaker")


def _exact(held_out, **options) -> int:
    from nvp_hri.bench.speech import command_key
    from nvp_hri.speech.pocketsphinx_asr import PocketSphinxRecognizer

    rec = PocketSphinxRecognizer(**options)
    hits = 0
    for u in held_out:
        rec.decoder.start_utt()
        rec.decoder.process_raw(u.samples.tobytes(), False, True)
        text, _ = rec._end()
        hits += command_key(text) == command_key(" ".join(u.words))
    return hits


def test_prompts_cover_the_vocabulary_and_leave_the_benchmark_sentences_out():
    from nvp_hri.language.vocabulary import spoken_phrases

    prompts = A.enrolment_prompts()
    assert len(prompts) == 40 + len(A.GENERAL_PROMPTS) and len(set(prompts)) == len(prompts)
    assert not set(prompts) & set(command_texts())
    said = {w for t in prompts for w in t.split()}
    command_words = {w for kind in ("action", "direction", "speed", "unit", "number") for f in spoken_phrases()[kind]
                     for w in f.split()}
    assert len(said & command_words) >= 0.7 * len(command_words)
    known = A.read_dictionary(A.default_model()[1])
    assert said <= known
    assert A.enrolment_prompts(seed=3) != prompts and A.enrolment_prompts() == prompts  # seeded, repeatable


@needs_tools
def test_sendump_converts_to_mixture_weights_sphinxtrain_reads(tmp_path):
    model, _ = A.default_model()
    mixw = A.read_sendump(model / "sendump")
    assert mixw.shape == (5126, 3, 128)
    sums = mixw.sum(axis=2)
    assert 0.85 < sums.min() and sums.max() < 1.01
    A.write_s3(tmp_path / "mixture_weights", mixw / sums[..., None])
    # SphinxTrain reads the file back: quantised again, it is the sendump it came from.
    mdef = tmp_path / "mdef.txt"
    tools = A.find_tools()
    subprocess.run([tools["pocketsphinx_mdef_convert"], "-text", str(model / "mdef"), str(mdef)], check=True,
                   capture_output=True)
    subprocess.run([tools["mk_s2sendump"], "-pocketsphinx", "yes", "-moddeffn", str(mdef), "-mixwfn",
                    str(tmp_path / "mixture_weights"), "-sendumpfn", str(tmp_path / "sendump")], check=True,
                   capture_output=True)
    again = A.read_sendump(tmp_path / "sendump")
    assert again.shape == mixw.shape
    # Equal within the quantisation step (1.0001**1024 = e**0.1); mk_s2sendump floors the tiniest weights.
    big = mixw > 1e-4
    assert big.mean() > 0.5 and np.abs(np.log(again[big]) - np.log(mixw[big])).max() < 0.11


@needs_tools
def test_map_adaptation_fits_held_out_speech_of_the_speaker_better(map_adaptation, held_out, held_out_noisy,
                                                                     base_fit):
    res = map_adaptation  # method "auto", the default
    assert res.method == "map" and res.utterances == 24 and not res.failed
    assert res.fit_after > res.fit_before
    for name in A.MODEL_FILES + (A.ADAPTATION_FILE,):
        assert (res.folder / name).is_file(), name
    assert not (res.folder / "mixture_weights").exists()
    record = json.loads((res.folder / A.ADAPTATION_FILE).read_text())
    assert record["options"] == {"hmm": str(res.folder)} and record["augment_snr_db"] == 10.0
    # "auto" chose MAP because it fitted held-out enrolment recordings better than MLLR did.
    fits = record["validation"]
    assert fits["map"] > fits["mllr"] and fits["map"] > fits["unadapted"]
    assert A.load_adaptation(res.folder) == res
    # Sentences the model was not adapted on, said by the same voice.
    after = A.acoustic_fit(held_out, hmm=res.folder)
    assert after > base_fit + 3.0, (base_fit, after)
    # ... and the recogniser hears more of them (out-of-grammar model on, as by default), also in noise.
    assert _exact(held_out, **res.options) > _exact(held_out)
    assert _exact(held_out_noisy, **res.options) > _exact(held_out_noisy)


@needs_tools
def test_a_cell_file_loads_the_adaptation_through_asr_options(map_adaptation, enrolment):
    from types import SimpleNamespace

    from nvp_hri.speech.pocketsphinx_asr import PocketSphinxRecognizer

    cell = SimpleNamespace(options={"asr": {"wav": str(enrolment / "e000.wav"), **map_adaptation.options}})
    listener = PocketSphinxRecognizer.from_cell(cell)
    assert listener.recognizer.decoder.config["hmm"] == str(map_adaptation.folder)
    listener.close()


LIBRIVOX = Path("/usr/share/pocketsphinx/test/data/librivox")


@needs_tools
@pytest.mark.skipif(not (LIBRIVOX / "transcription").is_file(), reason="pocketsphinx-testdata not installed")
def test_auto_takes_mllr_for_25_seconds_of_a_real_reader(tmp_path):
    """Five real LibriVox sentences of one reader: too little speech for MAP, which fits the held-out
    sentence worse than MLLR does, so "auto" writes an MLLR transform."""
    enrol = tmp_path / "enrol"
    enrol.mkdir()
    for line in (LIBRIVOX / "transcription").read_text().splitlines():
        words, name = line.replace("<s>", "").replace("</s>", "").rsplit("(", 1)
        name = name.strip(" )")
        shutil.copy(LIBRIVOX / f"{name}.wav", enrol / f"{name}.wav")
        (enrol / f"{name}.txt").write_text(words.strip() + "\n")
    res = A.adapt(A.read_enrolment(enrol), tmp_path / "reader")
    fits = json.loads((res.folder / A.ADAPTATION_FILE).read_text())["validation"]
    assert res.method == "mllr" and fits["map"] < fits["mllr"], fits
    assert res.utterances == 5 and res.fit_after > res.fit_before


@needs_tools
def test_mllr_adaptation_writes_a_transform_the_recogniser_loads(enrolment, held_out, base_fit, tmp_path):
    from nvp_hri.speech.pocketsphinx_asr import PocketSphinxRecognizer

    res = A.adapt(A.read_enrolment(enrolment), tmp_path / "mllr", method="mllr", augment_snr_db=None)
    assert sorted(p.name for p in res.folder.iterdir()) == [A.ADAPTATION_FILE, "mllr_matrix"]
    assert res.fit_after > res.fit_before
    mllr = res.options["mllr"]
    assert A.acoustic_fit(held_out, mllr=mllr) > base_fit
    PocketSphinxRecognizer(mllr=mllr)


@needs_tools
def test_bad_enrolments_are_refused_and_nothing_is_written(enrolment, tmp_path):
    def copy(name="bad"):
        d = tmp_path / name
        shutil.copytree(enrolment, d)
        return d

    out = tmp_path / "out"
    d = copy("unknown")
    (d / "e001.txt").write_text("pick up the zorblax\n")
    with pytest.raises(InputFileError, match="zorblax.*e001"):
        A.adapt(A.read_enrolment(d), out)
    d = copy("rate")
    write_wav(d / "e002.wav", np.zeros(8000, np.int16) + 100, sample_rate=8000)
    (d / "e003.wav").unlink()
    (d / "e004.wav").write_bytes(b"")
    write_wav(d / "e005.wav", np.zeros(16000, np.int16))
    with wave.open(str(d / "e007.wav"), "wb") as w:  # 24-bit
        w.setnchannels(1), w.setsampwidth(3), w.setframerate(16000), w.writeframes(b"\x00\x10\x00" * 16000)
    (d / "e006.txt").write_text("  \n")
    with pytest.raises(InputFileError) as err:
        A.read_enrolment(d)
    msg = str(err.value)
    assert "e002.wav is sampled at 8000 Hz" in msg and "e003.txt has no recording" in msg
    assert "e004.wav is not a readable WAV" in msg and "e005.wav is silent" in msg and "e006.txt is empty" in msg
    assert "e007.wav: 24-bit samples" in msg
    with pytest.raises(InputFileError, match="no such enrolment folder"):
        A.read_enrolment(tmp_path / "nowhere")
    few = A.read_enrolment(enrolment)[:3]
    with pytest.raises(InputFileError, match="at least"):
        A.adapt(few, out)
    with pytest.raises(ConfigError, match="method"):
        A.adapt(few, out, method="vtln")
    assert not out.exists() and not list(tmp_path.glob(".out*"))


@needs_tools
def test_a_failing_tool_leaves_no_half_written_adaptation(enrolment, tmp_path, monkeypatch):
    items = A.read_enrolment(enrolment)[:6]
    out = tmp_path / "speaker"
    out.mkdir()
    (out / "keep").write_text("an earlier adaptation")
    with pytest.raises(ConfigError, match="exists"):
        A.adapt(items, out)
    tools = A.find_tools()
    monkeypatch.setattr(A, "find_tools", lambda: {**tools, "map_adapt": shutil.which("false")})
    with pytest.raises(AdaptationFailed, match=r"failed \(exit 1\)"):
        A.adapt(items, out, force=True)
    assert [p.name for p in tmp_path.iterdir()] == ["speaker"] and (out / "keep").is_file()


def test_missing_sphinxtrain_names_the_apt_line(monkeypatch):
    monkeypatch.setattr(A.shutil, "which", lambda name: None)
    monkeypatch.setattr(A, "SPHINXTRAIN_DIRS", ())
    with pytest.raises(DependencyMissing, match="apt-get install sphinxtrain sphinxbase-utils pocketsphinx"):
        A.find_tools()


@needs_tools
def test_adapt_command_prompts_and_synthetic_speaker(tmp_path, capsys):
    from nvp_hri.cli import main

    assert main(["adapt", str(tmp_path / "prompts"), "--prompts", "--commands", "5"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert len(lines) == 5 + len(A.GENERAL_PROMPTS) and lines[0].startswith("e000.wav\t")
    assert (tmp_path / "prompts" / "e000.txt").read_text().strip() == lines[0].split("\t")[1]
    assert main(["adapt", str(tmp_path / "prompts"), "--prompts"]) == 2  # prompts already there
    assert main(["adapt", str(tmp_path / "enrol")]) == 2  # no --out
    assert main(["adapt", str(tmp_path / "enrol"), "--espeak", VOICE, "--commands", "3", "--method", "mllr",
                 "--no-augment", "--out", str(tmp_path / "speaker")]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["asr_options"] == {"mllr": str(tmp_path / "speaker" / "mllr_matrix")}
    assert summary["fit_after"] > summary["fit_before"]
    wav = tmp_path / "enrol" / "e000.wav"
    assert main(["listen", "--wav", str(wav), "--adaptation", str(tmp_path / "speaker"), "--no-garbage"]) == 0
    assert capsys.readouterr().out.strip()


@pytest.mark.parametrize("argv, message", [
    (["{file}", "--prompts"], "exists and is not a folder"),  # found by the CLI fuzzer
    (["{missing}", "--out", "{out}", "--augment-snr", "3e99"], "--augment-snr: expected -20 to 80 dB"),
    (["{missing}", "--out", "{out}", "--augment-snr", "nan"], "--augment-snr"),
])
def test_adapt_refuses_bad_arguments_in_one_line_before_writing(tmp_path, capsys, argv, message):
    from nvp_hri.cli import main

    file = tmp_path / "a_file"
    file.write_text("x")
    names = {"file": str(file), "missing": str(tmp_path / "enrol"), "out": str(tmp_path / "adapted")}
    assert main(["adapt", *(a.format(**names) for a in argv)]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err and message in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a_file"] and file.read_text() == "x"
