"""The live loop on real backends: a recording of a real photo (camera = "recording"), MediaPipe
pose, the geometric segmenter, timed text for speech, the dry-run robot; and its feedback events."""

from __future__ import annotations

import json
import textwrap

import numpy as np
import pytest

from nvp_hri.app.run import build_loop, cmd_run, register
from nvp_hri.config import load_cell
from nvp_hri.errors import ConfigError

skdata = pytest.importorskip("skimage.data")
pytest.importorskip("mediapipe")

from nvp_hri.bench.photo_cell import BOXES, WALL_X, write_recording  # noqa: E402


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    folder = tmp_path_factory.mktemp("live") / "astronaut"
    write_recording(folder, skdata.astronaut(), frames=3, dt=3.0)
    return folder


def _cell(tmp_path, recording, speech: str, extra: str = "") -> str:
    (tmp_path / "speech.txt").write_text(speech)
    path = tmp_path / "cell.toml"
    path.write_text(textwrap.dedent(f"""
        [backends]
        camera = "recording"
        pose = "mediapipe"
        asr = "text"
        segmenter = "geometric"
        robot = "dry-run"
        tts = "none"

        [camera.options]
        folder = "{recording}"
        realtime = 1.0

        [asr.options]
        file = "speech.txt"
        {extra}
    """))
    return str(path)


class _Events(list):
    def __call__(self, event):
        self.append(event)


def test_live_loop_on_a_recorded_real_photo(tmp_path, recording, capsys):
    cell = load_cell(_cell(tmp_path, recording, "0.0 0.01 pick this\n0.01 0.02 confirm\n0.02 0.03 done\n"))
    events = _Events()
    log = tmp_path / "log.txt"
    with open(log, "w") as fh:
        report = build_loop(cell, log=fh, observers=[events]).run()
    text = log.read_text()
    # The scene: the two boxes, in the base frame (the recording's K and T_base_cam), people and wall ignored.
    (scene,) = [e for e in events if e.kind == "scene"]
    centres = sorted(np.round(o["center"], 2).tolist() for o in scene.data["gamma"])
    want = sorted(((np.add(lo, hi) / 2).round(2).tolist() for lo, hi, _ in BOXES))
    assert len(centres) == 2 and np.allclose(centres, want, atol=0.03), centres
    # The person: found by MediaPipe in the photo, lifted with the depth onto the wall plane (base frame).
    frames = [e for e in events if e.kind == "frame"]
    assert frames, text
    skel = frames[-1].objects["skeleton"]
    assert skel.frame == "base"
    for name in ("nose", "left_shoulder", "right_shoulder"):
        assert skel.joint(name)[0] == pytest.approx(WALL_X, abs=0.03)
    assert skel.joint("nose")[2] > skel.joint("left_shoulder")[2] > 0.0  # upright, above the table
    assert 0.0 < skel.timestamp < 30.0  # on the loop's clock (seconds since it started)
    # Her arms are down (wrists out of the photo): no ray, no target, so "confirm" binds nothing and
    # the sequence never completes; the loop ends cleanly at the end of the recording/text.
    assert "no arm in view" in text
    assert [e.data["text"] for e in events if e.kind == "utterance"] == ["pick this", "confirm", "done"], text
    assert report.commands == [] and report.incomplete == 1 and not report.ok
    assert report.ended and ("timed text" in report.ended or "camera" in report.ended)
    assert any("point" in p for p in report.prompts), report.prompts
    assert not [e for e in events if e.kind in ("plan", "execution_start")]
    assert "movel" not in text and "movel" not in capsys.readouterr().out  # the dry-run robot sent nothing
    assert events[-1].kind == "run_end" and events[-1].data["success"] is False


def test_run_command_records_events_and_exits_1(tmp_path, recording, capsys):
    import argparse

    path = _cell(tmp_path, recording, "0.1 0.3 pick this\n")
    parser = argparse.ArgumentParser()
    register(parser.add_subparsers())
    record = tmp_path / "run.jsonl"
    args = parser.parse_args(["run", "--config", path, "--record", str(record), "--quiet"])
    assert cmd_run(args) == 1  # the command sequence never completed
    out = json.loads(capsys.readouterr().out)
    assert out["incomplete"] == 1 and out["ended"]
    kinds = [json.loads(line)["kind"] for line in record.read_text().splitlines()]
    assert kinds[0] == "run_start" and kinds[-1] == "run_end"
    assert "scene" in kinds and "utterance" in kinds


def test_recording_cell_needs_no_calibration_but_timed_text_needs_its_file(tmp_path, recording):
    path = _cell(tmp_path, recording, "")
    cell = load_cell(path)
    assert cell.backends.camera == "recording" and cell.T_base_cam is None  # camera.json's calibration
    no_file = tmp_path / "nofile.toml"
    no_file.write_text(open(path).read().replace('file = "speech.txt"', ""))
    with pytest.raises(ConfigError, match="asr.options.file"):
        build_loop(load_cell(no_file))


def _run(tmp_path, recording, speech):
    cell = load_cell(_cell(tmp_path, recording, speech))
    log = tmp_path / "log.txt"
    with open(log, "w") as fh:
        report = build_loop(cell, log=fh).run()
    return report, log.read_text()


def test_a_command_without_a_target_reaches_the_dry_run_robot(tmp_path, recording):
    report, text = _run(tmp_path, recording, "0.0 0.01 move up five centimetres\n0.01 0.02 done\n")
    (up,) = report.commands
    assert up.result is not None and up.result["ok"], text
    # 5 cm up from home (0.22, 0, 0.48), in the controller's frame (base yaw 180°), at the capped speed.
    moves = [line for line in text.splitlines() if "movel(p[" in line]
    assert len(moves) == 1 and "movel(p[-0.22000, 0.00000, 0.53000," in moves[0] and "v=0.250" in moves[0], moves
    # the timed text (or the recording) is over: the loop ends on its own
    assert report.ended and ("camera" in report.ended or "timed text" in report.ended) and report.ok


def test_an_unsafe_command_is_refused_and_nothing_is_sent(tmp_path, recording):
    report, text = _run(tmp_path, recording, "0.0 0.01 go forward ten metres\n0.01 0.02 done\n")
    (forward,) = report.commands
    assert forward.result is None and forward.refused, text
    assert "movel" not in text
    assert any("cannot do that safely" in p for p in report.prompts) and not report.ok


def test_spoken_feedback_is_on_by_default_in_run_and_quiet_turns_it_off(tmp_path, recording, monkeypatch):
    import argparse
    import shutil

    from nvp_hri.app import run as live

    parser = argparse.ArgumentParser()
    register(parser.add_subparsers())
    path = _cell(tmp_path, recording, "")
    unnamed = tmp_path / "unnamed.toml"
    unnamed.write_text(open(path).read().replace('tts = "none"', ""))

    def choose(config, *flags, espeak=True):
        monkeypatch.setattr(shutil, "which", lambda name: "/usr/bin/espeak-ng" if espeak else None)
        args = parser.parse_args(["run", "--config", str(config), *flags])
        cell = live._choose_speech_output(args, load_cell(config))
        return args.speak, args.speaker, cell.backends.tts

    assert choose(unnamed) == (True, "espeak", "none")  # spoken through the feedback's events, once
    assert choose(unnamed, espeak=False) == (False, "print", "print")  # no espeak-ng: printed
    assert choose(unnamed, "--quiet") == (False, "none", "none")
    assert choose(path) == (False, "none", "none")  # the cell file says tts = "none"


def test_the_live_bench_runs_the_loop_on_the_photo_at_each_stride():
    """``bench --only live`` on a short recording: every stride's run handles frames through the
    loop (pose stage and tracker timed), and the Markdown table is made from its figures. No speed is
    asserted: speed is the bench's to report."""
    import shutil
    from argparse import Namespace

    from nvp_hri.bench import live

    speech = shutil.which("espeak-ng") is not None  # PocketSphinx decoding a spoken WAV beside the loop
    out = live.run(Namespace(live_seconds=1.5, live_strides=[1, 2], live_rounds=1, live_records=True, live_view=True,
                             live_speech=speech))
    assert out["speech"] == speech
    assert out["bare_pose_ms"]["n"] > 0 and set(out["runs"]) == {"1", "2", "thread"}
    for r in out["runs"].values():
        assert r["frames"] > 10 and 0 < r["fps"] and len(r["fps_each_run"]) == 1
        assert r["pointing_ms"]["n"] > 10 and r["pose_stage_ms"]["n"] >= r["pointing_ms"]["n"]
    # the pose thread: the model ran on some frames, every frame the loop handled got joints
    thread = out["runs"]["thread"]
    assert 0 < thread["model_runs"] < thread["predicted"] and out["runs"]["1"]["model_runs"] is None
    assert "every 2" in live.markdown(out) and "own thread" in live.markdown(out)
