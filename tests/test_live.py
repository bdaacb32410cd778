"""`nvp-hri run`: the live loop on the simulated cell's backends — end to end, and stopping the arm
on the stop word, a lost operator and a lost camera while it moves."""

import json
import time
from dataclasses import replace

import numpy as np
import pytest

from nvp_hri.app.run import build_loop
from nvp_hri.cli import main
from nvp_hri.config import parse_cell
from nvp_hri.errors import ConfigError, PerceptionError

SCRIPT = """
[pick_then_stop]
description = "pick a cup, say stop while the arm approaches it, then send it home"
roles = { A = "cup" }
segments = [
  [ { at = 0.0, point = "A" }, { at = 0.1, say = "pick this", dur = 0.5 }, { at = 1.0, say = "confirm" },
    { at = 1.5, say = "done" }, { at = 2.6, say = "stop" } ],
  [ { at = 0.0, point = "none" }, { at = 0.2, say = "go home", dur = 0.5 }, { at = 1.0, say = "done" } ],
]
success = [{ home = true }]
"""


def cell(tmp_path, robot="sim", realtime=1.0, **live):
    script = tmp_path / "script.toml"
    script.write_text(SCRIPT)
    return parse_cell({"backends": {"camera": "sim", "pose": "skeleton", "asr": "text", "robot": robot, "tts": "none"},
                       "sim": {"seed": 1, "scenario": "pick_then_stop", "scenarios_file": str(script),
                               "realtime": realtime},
                       "live": {"person_timeout_s": 0.3, "camera_timeout_s": 0.6, **live}}, "test-cell")


def test_stop_word_during_motion_halts_the_sim_arm_then_home_runs(tmp_path):
    report = build_loop(cell(tmp_path)).run()
    first, second = report.commands
    assert first.stop_reason == "stop word" and first.result["stopped"] and not first.result["ok"]
    assert first.result["steps_done"] < len(first.plan["steps"])
    assert second.result["ok"] and second.plan["steps"][-1]["action"] == "home"
    assert [r for _, r in report.stops] == ["stop word"]


def test_pose_on_every_other_frame_still_locks_the_target_and_stops_the_arm(tmp_path):
    """[live] pose_stride = 2: the model runs on half the frames, the joints are predicted on the
    others, and the command sequence goes as with the model on every frame."""
    from nvp_hri.posture.prediction import StridedPose

    spec = cell(tmp_path, pose_stride=2)
    # An operator who aims well (σ = 1°): the test is of the wiring, not of a borderline layout.
    loop = build_loop(replace(spec, sim=replace(spec.sim, sigma_deg=1.0)))
    pose = loop.stages.pose
    assert isinstance(pose, StridedPose) and pose.stride == 2
    report = loop.run()
    first, second = report.commands
    assert first.stop_reason == "stop word" and first.result["steps_done"] < len(first.plan["steps"])
    assert second.result["ok"] and second.plan["steps"][-1]["action"] == "home"
    # About every other frame predicted (the model also runs at once after a frame with nobody in view).
    assert 0.3 * (pose.runs + pose.predicted) <= pose.predicted <= pose.runs, (pose.runs, pose.predicted)
    with pytest.raises(ConfigError, match="pose_prediction"):
        cell(tmp_path, pose_stride=2, pose_prediction="spline")
    with pytest.raises(ConfigError, match="pose_stride"):
        cell(tmp_path, pose_stride=0)


@pytest.mark.parametrize("lost", ["person", "camera", "leans in"])
def test_losing_the_operator_or_camera_stops_the_arm(tmp_path, lost):
    loop = build_loop(cell(tmp_path, robot="dry-run", max_commands=1))
    robot, pose, camera = loop.stages.robot, loop.stages.pose, loop.stages.camera

    class Flaky:
        def __getattr__(self, name):
            return getattr(pose if lost == "person" else camera, name)

        def operator(self, frame):
            choice = pose.operator(frame)
            if not robot.commands_sent:
                return choice
            if lost == "person":
                return replace(choice, skeleton=None, people=0, status="nobody in view")
            base = choice.skeleton  # the operator leans over the table, head first
            shift = np.array([-0.45, 0.0, 0.0])
            return replace(choice, skeleton=replace(base, joints={k: v + shift for k, v in base.joints.items()}))

        def read(self):
            if robot.commands_sent:
                raise PerceptionError("USB camera unplugged")
            return camera.read()

        read_watch = read

    if lost != "camera":
        loop.stages.pose = Flaky()
    else:
        loop.stages.camera = Flaky()
    t0 = time.perf_counter()
    report = loop.run()
    (rec,) = report.commands
    expected = {"person": "operator out of view", "camera": "camera lost", "leans in": "operator in the arm's path"}[lost]
    assert rec.stop_reason.startswith(expected) and rec.result["stopped"]
    assert rec.result["steps_done"] < len(rec.plan["steps"])
    assert time.perf_counter() - t0 < 60


def test_run_cli_with_the_dry_run_robot_prints_urscript(tmp_path, capsys):
    path = tmp_path / "cell.toml"
    path.write_text(f"""
[backends]
camera = "sim"
robot = "sim"
tts = "none"
[robot]
record = "{tmp_path / 'cmds.jsonl'}"
[sim]
seed = 1
scenario = "home"
realtime = 50.0
""")
    code = main(["run", "--config", str(path), "--robot", "dry-run", "--json", str(tmp_path / "report.json")])
    out = capsys.readouterr()
    report = json.loads((tmp_path / "report.json").read_text())
    assert code == 0 and report["ok"], out.err
    assert "movel(p[" in out.err and json.loads(out.out)["ok"]
    rows = [json.loads(line) for line in (tmp_path / "cmds.jsonl").read_text().splitlines()]
    assert rows and rows[-1]["phase"] == "home"


def test_run_cli_bad_config_exits_2_naming_the_field(tmp_path, capsys):
    path = tmp_path / "cell.toml"
    path.write_text('[backends]\nrobot = "kuka"\n')
    assert main(["run", "--config", str(path)]) == 2
    assert "backends.robot: unknown robot backend 'kuka'" in capsys.readouterr().err


@pytest.mark.parametrize("extra, host", [([], "192.168.0.10"), (["--robot-host", "10.1.2.3"], "10.1.2.3")])
def test_run_cli_connects_the_ur_backend_to_the_cell_files_host_or_the_override(tmp_path, capsys, monkeypatch,
                                                                                 extra, host):
    from fake_ur_rtde import FakeArm, install  # ur_rtde faked at its module boundary, as in test_ur
    from nvp_hri.robots.urscript import to_controller_pose

    arm = FakeArm(to_controller_pose((0.22, 0.0, 0.48), 0.0, 0.0, 180.0), time_scale=40.0)
    install(monkeypatch, arm)
    path = tmp_path / "cell.toml"
    path.write_text('[backends]\ncamera = "sim"\nrobot = "ur"\ntts = "none"\n[sim]\nscenario = "home"\n'
                    '[robot]\nhost = "192.168.0.10"\n')
    main(["run", "--config", str(path), *extra])
    connects = [c for c in arm.calls if c[0] in ("RTDEControlInterface", "RTDEReceiveInterface")]
    assert connects and {c[1] for c in connects} == {host}, (arm.calls[:5], capsys.readouterr().err)


def test_run_cli_without_ur_rtde_names_the_install_line(tmp_path, capsys, monkeypatch):
    import sys

    for name in ("rtde_control", "rtde_receive", "rtde_io"):
        monkeypatch.setitem(sys.modules, name, None)  # ur_rtde not installed
    path = tmp_path / "cell.toml"
    path.write_text('[backends]\ncamera = "sim"\nrobot = "dry-run"\ntts = "none"\n[sim]\nscenario = "home"\n')
    code = main(["run", "--config", str(path), "--robot", "ur", "--robot-host", "10.1.2.3"])
    err = capsys.readouterr().err
    assert code == 1 and "DependencyMissing" in err and "pip install ur_rtde" in err


def test_run_keeps_the_operators_aim_profile_across_sessions(tmp_path, capsys):
    """[pointing] ray = "mixture" with --aim-profile: a target the arm picked is evidence of how the
    operator aims; the profile is written back and read by the next session; a damaged one is one line."""
    path = tmp_path / "cell.toml"
    path.write_text("""
[backends]
camera = "sim"
robot = "sim"
tts = "none"
[pointing]
ray = "mixture"
[sim]
seed = 0
scenario = "S1"
realtime = 20.0
""")
    profile = tmp_path / "operator-aim.json"
    for session in (1, 2):
        code = main(["run", "--config", str(path), "--quiet", "--aim-profile", str(profile)])
        out = capsys.readouterr()
        assert code == 0, out.err
        saved = json.loads(profile.read_text())
        assert saved["confirmed"] == session  # one picked target per session, added to the last one's
        assert saved["offset_sums"]["eye_index"][2] == session  # and of the person's offset on that ray
    # The simulated operator aims through the eye: the evidence goes to that ray.
    assert saved["weights"]["eye_index"] > saved["weights"]["forearm"]
    profile.write_text('{"counts": {"eye_index": "lots"}}')
    assert main(["run", "--config", str(path), "--quiet", "--aim-profile", str(profile)]) == 2
    assert "counts" in capsys.readouterr().err


def test_a_stage_that_is_gone_is_waited_for_said_once_and_nothing_moves(tmp_path):
    """A camera in another process that is gone (StageUnavailable, as the distributed form's camera
    raises it) is not the end of the session: the loop emits 'waiting', says it once, and goes on
    when the stage is back."""
    from nvp_hri.errors import StageUnavailable

    loop = build_loop(cell(tmp_path, robot="dry-run", max_commands=1))
    camera, robot = loop.stages.camera, loop.stages.robot
    events, gone = [], {"reads": 0}
    loop.events.add(events.append)

    class Gone:
        def __getattr__(self, name):
            return getattr(camera, name)

        def read(self):
            gone["reads"] += 1
            if gone["reads"] <= 4:
                raise StageUnavailable("the camera node is gone (no liveliness token)")
            return camera.read()

    loop.stages.camera = Gone()
    report = loop.run()
    waiting = [e for e in events if e.kind == "waiting"]
    assert len(waiting) == 1 and "camera node is gone" in waiting[0].data["reason"]
    assert sum("I am waiting" in p for p in report.prompts) == 1
    first_command = next(k for k, e in enumerate(events) if e.kind == "execution_start")
    assert events.index(waiting[0]) < first_command  # nothing moved while it was gone
    assert report.commands and report.commands[0].plan is not None and robot.commands_sent  # then it ran


def test_the_loops_own_prompts_are_in_the_operators_language_and_the_detail_is_logged():
    from types import SimpleNamespace

    from nvp_hri.app.loop import InteractionLoop

    logged = []
    for language, said in (("en", "I am waiting: the camera node is gone"), ("ko", "기다리고 있습니다.")):
        me = SimpleNamespace(config=SimpleNamespace(language=language), info=logged.append)
        assert InteractionLoop._message(me, "loop.waiting", "the camera node is gone") == said
    assert logged == ["loop.waiting: the camera node is gone"] * 2
