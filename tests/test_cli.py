import json
import warnings
from pathlib import Path

import pytest

from nvp_hri.cli import main

SCENE = {"frame": "base", "gripper_max_opening": 0.085, "objects": [
    {"index": 0, "centroid": [0.45, -0.1, 0.045], "size": [0.07, 0.10, 0.09], "graspable": True},
    {"index": 1, "centroid": [0.55, 0.25, 0.028], "size": [0.16, 0.16, 0.056], "graspable": False},
]}


def run(capsys, *argv):
    code = main(list(argv))
    out = capsys.readouterr()
    return code, (json.loads(out.out) if out.out.strip() else None), out.err


def test_parse(capsys):
    code, out, _ = run(capsys, "parse", "pick this and pour it there", "ninety degrees")
    assert code == 0 and [s["action"] for s in out["steps"]] == ["pick", "pour"]
    assert out["metrics"]["angle_deg"] == 90 and out["complete"] is False


def test_target_plan_check_chain(tmp_path, capsys):
    scene = tmp_path / "scene.json"
    scene.write_text(json.dumps(SCENE))
    skel = tmp_path / "skel.json"
    # The forearm points from (1.0, -0.1, 0.3) at the cup at (0.45, -0.1, 0.045).
    skel.write_text(json.dumps({"frame": "base", "joints": {"right_elbow": [1.0, -0.1, 0.30],
                                                            "right_wrist": [0.78, -0.1, 0.198]}}))
    code, out, _ = run(capsys, "target", "--scene", str(scene), "--skeleton", str(skel))
    assert code == 0 and out["target"] == 0 and len(out["distances"]) == 2

    intent = tmp_path / "intent.json"
    intent.write_text(json.dumps({"steps": [{"action": "pick", "target": 0}, {"action": "pour", "target": 1}],
                                  "metrics": {"angle_deg": 90}, "complete": True}))
    code, plan, _ = run(capsys, "plan", "--scene", str(scene), "--intent", str(intent))
    assert code == 0 and plan["steps"][-1]["action"] == "pour"
    plan_file = tmp_path / "plan.json"
    plan.pop("attempts")
    plan_file.write_text(json.dumps(plan))
    code, verdict, _ = run(capsys, "check", "--scene", str(scene), "--plan", str(plan_file))
    assert code == 0 and verdict == {"ok": True, "collisions": [], "problems": [],
                                     "envelope": {"ok": True, "reasons": [], "steps": []}}

    plan["steps"] = [{"action": "move", "position": [0.45, -0.1, 0.04]}]  # straight down into the cup
    plan_file.write_text(json.dumps(plan))
    code, verdict, _ = run(capsys, "check", "--scene", str(scene), "--plan", str(plan_file))
    assert code == 1 and verdict["collisions"][0]["obstacle"] == 0 and verdict["collisions"][0]["step"] == 0


@pytest.mark.parametrize("mutate, field", [
    (lambda s: s["objects"][0].pop("size"), "objects[0].size"),
    (lambda s: s.update(gripper_max_opening="wide"), "gripper_max_opening"),
    (lambda s: s["objects"][1].update(index=0), "duplicate index"),
])
def test_bad_scene_file_names_the_field(tmp_path, capsys, mutate, field):
    bad = json.loads(json.dumps(SCENE))
    mutate(bad)
    path = tmp_path / "scene.json"
    path.write_text(json.dumps(bad))
    skel = tmp_path / "skel.json"
    skel.write_text(json.dumps({"frame": "base", "joints": {"right_elbow": [1, 0, 0.3], "right_wrist": [0.8, 0, 0.2]}}))
    code, _, err = run(capsys, "target", "--scene", str(path), "--skeleton", str(skel))
    assert code == 2 and field in err


@pytest.mark.parametrize("matrix, message", [("notjson", "4x4 JSON"), ("[1, 2]", "4x4 matrix"),
                                             ("[[2,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]]", "rigid")])
def test_bad_camera_transform_is_an_input_error(tmp_path, capsys, matrix, message):
    scene = tmp_path / "scene.json"
    scene.write_text(json.dumps(SCENE))
    skel = tmp_path / "skel.json"
    skel.write_text(json.dumps({"frame": "camera", "joints": {"right_elbow": [0, 0, 1], "right_wrist": [0, 0.1, 1.2]}}))
    code, _, err = run(capsys, "target", "--scene", str(scene), "--skeleton", str(skel), "--T-base-cam", matrix)
    assert code == 2 and message in err


def test_bad_intent_and_plan_files_are_input_errors(tmp_path, capsys):
    scene = tmp_path / "scene.json"
    scene.write_text(json.dumps(SCENE))
    intent = tmp_path / "intent.json"
    intent.write_text(json.dumps({"steps": [{"action": "pick", "target": 0}], "metrics": {"angle_deg": 10 ** 400},
                                  "complete": True}))
    code, _, err = run(capsys, "plan", "--scene", str(scene), "--intent", str(intent))
    assert code == 2 and "intent.metrics.angle_deg" in err
    plan = tmp_path / "plan.json"
    plan.write_text(json.dumps({"safe_height": 0.3, "steps": [{"action": "move", "position": [0.5, 0, 0.3],
                                                                "yaw_deg": 1e308}]}))
    code, _, err = run(capsys, "check", "--scene", str(scene), "--plan", str(plan))
    assert code == 2 and "yaw_deg" in err
    plan.write_text("{not json")
    code, _, err = run(capsys, "check", "--scene", str(scene), "--plan", str(plan))
    assert code == 2 and "not valid JSON" in err


def test_bench_reports_every_stage_and_the_loops_cold_first_command(tmp_path, capsys):
    out, md = tmp_path / "bench.json", tmp_path / "bench.md"
    assert main(["bench", "--repeat", "1", "--only", "core", "--json", str(out), "--markdown", str(md)]) == 0
    everything = json.loads(out.read_text())
    stamp = everything["stamp"]
    assert stamp["machine"]["cores"] >= 1 and stamp["machine"]["cpu"] and stamp["utc"].endswith("+00:00")
    assert stamp["commit"] is None or len(stamp["commit"]) == 40
    figures = everything["core"]
    stages = figures["stages_ms"]
    assert set(stages) >= {"segmentation", "target_per_frame", "parse_fuse", "plan_and_check", "cross_check",
                           "robot_reach_check"}
    assert all(s["n"] > 0 and s["p10"] <= s["median"] <= s["p90"] for s in stages.values())
    loop = figures["loop"]
    assert loop["runs"] == 3 and loop["succeeded"] == 3  # S1, S3, add water and pass, on seed 0
    first = loop["finish_to_first_command_ms"]
    assert first["cold"]["n"] == 3 and first["first_of_process"] > 0
    assert first["warm"]["n"] == 1  # the hand-over, the second command of "add water and pass"
    page = md.read_text()
    assert stamp["utc"] in page and "finish → first command, cold" in page and "| stage |" in page
    assert "finish → first command, cold" in capsys.readouterr().out
    again = tmp_path / "again.md"  # the page is regenerated from the JSON alone
    assert main(["bench", "--from-json", str(out), "--markdown", str(again)]) == 0
    assert again.read_text() == page


@pytest.mark.parametrize("argv, message", [
    (["--json", "{tmp}/no/such/folder/b.json"], "does not exist"),
    (["--markdown", "{tmp}"], "is a folder"),
    (["--from-json", "{tmp}/b.json"], "needs --markdown"),
    (["--from-json", "{tmp}/missing.json", "--markdown", "{tmp}/b.md"], "missing.json"),
    (["--repeat", "0"], "at least 1"),
])
def test_bench_refuses_bad_paths_before_running_anything(tmp_path, capsys, argv, message):
    argv = [a.replace("{tmp}", str(tmp_path)) for a in argv]
    assert main(["bench", "--only", "core", *argv]) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err and len(err.strip().splitlines()) == 1


def test_demo_with_an_unreachable_llm_moves_nothing_unless_the_grammar_planner_may_take_over(tmp_path, capsys):
    pytest.importorskip("openai", reason="the openai planner is the llm extra: pip install 'nvp-hri[llm]'")
    base = ["demo", "--scenario", "S1", "--out", "", "--planner", "openai", "--llm-base-url",
            "http://127.0.0.1:9/v1", "--llm-model", "any", "--llm-timeout", "5"]
    out = tmp_path / "runs.json"
    assert main(base + ["--json", str(out)]) == 1
    (run,) = json.loads(out.read_text())
    assert not run["success"] and "cannot reach the LLM server" in run["failure"]
    assert run["executions"] == []  # the robot was never asked to move
    assert main(base + ["--llm-fallback", "grammar", "--json", str(out)]) == 0
    (run,) = json.loads(out.read_text())
    assert run["success"] and run["executions"]


@pytest.mark.parametrize("make, text", [
    (lambda p: p.write_bytes(b'{"frame": "base", "gripper_max_opening": 0.085, "objects": [], "x": "\xff"}'), "not UTF-8"),
    (lambda p: p.mkdir(), "is a folder"),
    (lambda p: p.write_text("[" * 100_000 + "]" * 100_000), "not readable JSON"),
    (lambda p: p.write_text('{"frame": "base", "gripper_max_opening": ' + "9" * 5000 + ', "objects": []}'), "not readable JSON"),
])
def test_unreadable_json_inputs_get_one_line(tmp_path, capsys, make, text):
    scene = tmp_path / "scene.json"
    make(scene)
    plan = tmp_path / "plan.json"
    plan.write_text('{"safe_height": 0.3, "steps": [{"action": "home"}]}')
    code, _, err = run(capsys, "check", "--scene", str(scene), "--plan", str(plan))
    assert code == 2 and text in err and "Traceback" not in err and len(err.strip().splitlines()) == 1


@pytest.mark.parametrize("flags", [["--margin", "-1"], ["--margin", "nan"], ["--action", "fly"]])
def test_target_refuses_bad_flags(tmp_path, capsys, flags):
    scene = tmp_path / "scene.json"
    scene.write_text(json.dumps(SCENE))
    skel = tmp_path / "skel.json"
    skel.write_text(json.dumps({"frame": "base", "joints": {"right_elbow": [1.0, -0.1, 0.3], "right_wrist": [0.8, -0.1, 0.2]}}))
    with pytest.raises(SystemExit) as exc:
        main(["target", "--scene", str(scene), "--skeleton", str(skel), *flags])
    assert exc.value.code == 2 and flags[0] in capsys.readouterr().err


def test_what_parse_prints_plan_reads(tmp_path, capsys):
    code, intent, _ = run(capsys, "parse", "go home", "done")
    assert code == 0 and "prompts" in intent
    (tmp_path / "intent.json").write_text(json.dumps(intent))
    (tmp_path / "scene.json").write_text(json.dumps(SCENE))
    code, plan, _ = run(capsys, "plan", "--scene", str(tmp_path / "scene.json"), "--intent", str(tmp_path / "intent.json"))
    assert code == 0 and plan["steps"][-1]["action"] == "home"


def test_demo_json_into_a_missing_folder_is_refused_before_the_runs(tmp_path, capsys):
    code = main(["demo", "--scenario", "home", "--out", "", "--json", str(tmp_path / "nowhere" / "runs.json")])
    err = capsys.readouterr().err
    assert code == 2 and "does not exist" in err and "[  1/1]" not in err


@pytest.mark.parametrize("frame", ["base", "camera"])
@pytest.mark.parametrize("joint, value, field", [
    ("right_elbow", [1e300, 0.0, 0.3], "joints.right_elbow"),
    ("right_wrist", [0.8, -1e300, 1e300], "joints.right_wrist"),
    ("right_wrist", [0.8, 0.0, 10 ** 400], "joints.right_wrist"),  # an integer beyond a float
    ("right_elbow", [150.0, 0.0, 0.3], "joints.right_elbow"),
])
def test_skeleton_coordinates_beyond_the_cell_are_one_line_naming_the_joint(tmp_path, capsys, frame, joint, value,
                                                                             field):
    scene = tmp_path / "scene.json"
    scene.write_text(json.dumps(SCENE))
    joints = {"right_elbow": [1.0, -0.1, 0.3], "right_wrist": [0.8, -0.1, 0.2], joint: value}
    skel = tmp_path / "skel.json"
    skel.write_text(json.dumps({"frame": frame, "joints": joints}))
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a numpy overflow warning would fail the test here
        code, out, err = run(capsys, "target", "--scene", str(scene), "--skeleton", str(skel))
    assert code == 2 and out is None and "Traceback" not in err
    assert len(err.strip().splitlines()) == 1 and f"skel.json: {field}: expected metres within ±100" in err


def test_scene_coordinates_beyond_the_cell_are_one_line_naming_the_field(tmp_path, capsys):
    bad = json.loads(json.dumps(SCENE))
    bad["objects"][1]["centroid"] = [1e300, 0.0, 0.03]
    (tmp_path / "scene.json").write_text(json.dumps(bad))
    skel = tmp_path / "skel.json"
    skel.write_text(json.dumps({"frame": "base", "joints": {"right_elbow": [1, 0, 0.3], "right_wrist": [0.8, 0, 0.2]}}))
    code, _, err = run(capsys, "target", "--scene", str(tmp_path / "scene.json"), "--skeleton", str(skel))
    assert code == 2 and "objects[1].centroid: expected metres within ±100" in err



@pytest.mark.parametrize("step, field", [
    ({"action": ["move"]}, "plan.steps[1].action: unknown action"),
    ({"action": {"move": 1}}, "plan.steps[1].action: unknown action"),
    ({"action": 3}, "plan.steps[1].action: unknown action"),
    ({"action": "move", "position": [0.45, -0.1, 1e308]}, "plan.steps[1].position[2]: 1e+308 m is beyond ±100 m"),
    ({"action": "grasp", "target": 0, "width": 1e300}, "plan.steps[1].width: 1e+300 m is beyond"),
])
def test_a_plan_step_found_by_the_fuzzer_is_one_line(tmp_path, capsys, step, field):
    (tmp_path / "scene.json").write_text(json.dumps(SCENE))
    plan = {"safe_height": 0.3, "steps": [{"action": "home"}, step]}
    (tmp_path / "plan.json").write_text(json.dumps(plan))
    code, _, err = run(capsys, "check", "--scene", str(tmp_path / "scene.json"), "--plan", str(tmp_path / "plan.json"))
    assert code == 2 and "Traceback" not in err and len(err.strip().splitlines()) == 1
    assert field in err


def test_plan_inputs_found_by_the_fuzzer_are_one_line(tmp_path, capsys):
    (tmp_path / "scene.json").write_text(json.dumps(SCENE))
    intent = {"steps": [{"action": "pick", "target": 0}, {"action": ["pour"], "target": 1}], "complete": True,
              "metrics": {"angle_deg": 90.0}}
    (tmp_path / "intent.json").write_text(json.dumps(intent))
    scene, path = str(tmp_path / "scene.json"), str(tmp_path / "intent.json")
    code, _, err = run(capsys, "plan", "--scene", scene, "--intent", path)
    assert code == 2 and len(err.strip().splitlines()) == 1 and "steps[1].action: unknown action" in err

    intent["steps"][1]["action"] = "pour"
    (tmp_path / "intent.json").write_text(json.dumps(intent))
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # rounding 1e308 for the message overflowed into inf
        code, _, err = run(capsys, "plan", "--scene", scene, "--intent", path, "--start", "0", "1e308", "0")
    assert code == 1 and "start TCP [0.0, 1e+308, 0.0] is outside the workspace" in err


@pytest.mark.parametrize("value", ["6.5e-279", "-1", "nan", "inf", "1e9"])
def test_demo_realtime_out_of_range_is_refused_by_the_parser(capsys, value):
    with pytest.raises(SystemExit) as exc:  # 6.5e-279 overflowed the pacing clock (found by the CLI fuzzer)
        main(["demo", "--scenario", "home", "--out", "", f"--realtime={value}"])
    assert exc.value.code == 2 and "--realtime" in capsys.readouterr().err


@pytest.mark.parametrize("days", ["-1", "nan"])
def test_demo_retention_days_are_checked_before_the_runs(tmp_path, capsys, days):
    record = tmp_path / "r.jsonl"
    code = main(["demo", "--scenario", "home", "--out", "", "--record", str(record), f"--retention-days={days}"])
    err = capsys.readouterr().err
    assert code == 2 and "older_than_days" in err and "[  1/1]" not in err and not record.exists()


@pytest.mark.parametrize("flag, value", [("--pointing-scenes", "0"), ("--pointing-frames", "-3"),
                                         ("--pointing-margin", "nan")])
def test_bench_pointing_counts_are_refused_by_the_parser(capsys, flag, value):
    with pytest.raises(SystemExit) as exc:  # 0 scenes gave NaN means (found by the CLI fuzzer)
        main(["bench", "--only", "pointing", f"{flag}={value}"])
    assert exc.value.code == 2 and flag in capsys.readouterr().err


@pytest.mark.parametrize("value", ["nan", "1e308", "-1", "inf", "x"])
def test_demo_sigma_outside_0_to_45_degrees_is_refused(capsys, value):
    with pytest.raises(SystemExit) as caught:
        main(["demo", "--scenario", "home", "--out", "", f"--sigma={value}"])
    assert caught.value.code == 2 and "--sigma: expected degrees in 0..45" in capsys.readouterr().err


def test_an_argument_error_stays_on_one_line_when_a_value_holds_a_line_break(capsys):
    with pytest.raises(SystemExit):
        main(["parse", "pick this", "--bogus", "x\ny"])
    last = capsys.readouterr().err.strip().splitlines()[-1]
    assert last.startswith("nvp-hri") and "x\\ny" in last


def test_run_checks_its_json_path_before_the_run(tmp_path, capsys):
    cell = Path(__file__).resolve().parents[1] / "examples" / "cell-sim.toml"
    assert main(["run", "--config", str(cell), "--json", str(tmp_path / "no" / "r.json")]) == 2
    out = capsys.readouterr()
    assert "--json" in out.err and "does not exist" in out.err and out.out == ""


def test_an_error_that_quotes_a_line_break_stays_on_one_line(tmp_path, capsys):
    scene = tmp_path / "scene.json"
    scene.write_text(json.dumps({"frame": "base", "gripper_max_opening": 0.085, "objects": []}))
    intent = tmp_path / "intent.json"
    intent.write_text(json.dumps({"steps": [], "metrics": {}, "complete": True, "bad\nkey": 1}))
    assert main(["plan", "--scene", str(scene), "--intent", str(intent)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and err.startswith("nvp-hri plan:") and "bad\\nkey" in err


@pytest.mark.parametrize("argv, message", [
    (["demo", "--scenario", "home", "--out", "", "--seed", "-5"], "--seed: expected an integer in 0..2147483647"),
    (["demo", "--scenario", "home", "--out", "", "--seeds", "0"], "--seeds: expected an integer in 1..100000"),
    (["study", "simulate", "--participants", "1", "--seed", "-4", "--record", "r.jsonl"], "--seed: expected an integer"),
])
def test_seeds_outside_their_range_are_one_line(capsys, argv, message):
    with pytest.raises(SystemExit) as caught:
        main(argv)
    assert caught.value.code == 2 and message in capsys.readouterr().err


@pytest.mark.parametrize("speed", [["slow"], {"a": 1}, 3, "warp"])
def test_an_intent_speed_that_is_not_a_known_name_is_one_line(tmp_path, capsys, speed):
    scene = tmp_path / "scene.json"
    scene.write_text(json.dumps(SCENE))
    intent = tmp_path / "intent.json"
    intent.write_text(json.dumps({"steps": [{"action": "pick", "target": 0}], "metrics": {"speed": speed},
                                  "complete": True}))
    code, _, err = run(capsys, "plan", "--scene", str(scene), "--intent", str(intent))
    assert code == 2 and "intent.metrics.speed" in err and len(err.strip().splitlines()) == 1


def test_target_eye_picks_the_sighting_eye(tmp_path, capsys):
    """Eyes 6 cm apart, the fingertip on the line from the left eye to object 0: --eye left finds it;
    the right eye's line through the same fingertip ends on object 1, 7 cm further to the side."""
    scene = tmp_path / "scene.json"
    scene.write_text(json.dumps({"frame": "base", "gripper_max_opening": 0.085, "objects": [
        {"index": 0, "centroid": [0.45, -0.10, 0.045], "size": [0.05, 0.05, 0.09], "graspable": True},
        {"index": 1, "centroid": [0.45, -0.173, 0.045], "size": [0.05, 0.05, 0.09], "graspable": True}]}))
    import numpy as np

    left_eye, right_eye = np.array([1.10, -0.03, 0.55]), np.array([1.10, 0.03, 0.55])
    cup = np.array([0.45, -0.10, 0.045])
    tip = left_eye + 0.45 * (cup - left_eye)
    joints = {"left_eye": left_eye, "right_eye": right_eye, "right_shoulder": [1.05, 0.15, 0.40],
              "right_elbow": [0.95, 0.10, 0.35], "right_wrist": (tip + [0.05, 0.0, 0.02]), "right_index": tip}
    skel = tmp_path / "skel.json"
    skel.write_text(json.dumps({"frame": "base", "joints": {k: [float(x) for x in v] for k, v in joints.items()}}))
    targets = {}
    for eye in ("left", "right"):
        code, out, _ = run(capsys, "target", "--scene", str(scene), "--skeleton", str(skel), "--ray", "eye_index",
                           "--metric", "angle", "--eye", eye)
        assert code == 0
        targets[eye] = out["target"]
    assert targets == {"left": 0, "right": 1}
    with pytest.raises(SystemExit) as exc:
        main(["target", "--scene", str(scene), "--skeleton", str(skel), "--eye", "nose"])
    assert exc.value.code == 2 and "--eye" in capsys.readouterr().err
