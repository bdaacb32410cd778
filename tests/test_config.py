"""The cell file: validated at load, every error naming the field."""

import tomllib
from pathlib import Path

import pytest

from nvp_hri.config import known_backends, load_cell, parse_cell
from nvp_hri.errors import ConfigError, InputFileError

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def test_shipped_sim_examples_load():
    cell = load_cell(EXAMPLES / "cell-sim.toml")
    assert cell.backends.robot == "sim" and cell.envelope.max_tcp_speed == 0.25
    assert cell.envelope.keep_out[0].name == "camera tripod"
    assert load_cell(EXAMPLES / "cell-dry-run.toml").backends.robot == "dry-run"


def test_ur_example_is_valid_or_names_the_missing_backend():
    try:
        cell = load_cell(EXAMPLES / "cell-ur.toml")
    except ConfigError as exc:  # camera/pose/asr backends of a real cell not installed here
        assert "backends." in str(exc) and "known:" in str(exc)
    else:
        assert cell.robot.host == "192.168.0.10" and cell.robot.tcp_offset[2] == pytest.approx(0.174)
    data = tomllib.loads((EXAMPLES / "cell-ur.toml").read_text())
    data["backends"].update(camera="sim", pose="skeleton", asr="text")
    cell = parse_cell(data, "cell-ur.toml")
    assert cell.robot.payload_kg == pytest.approx(1.1) and cell.robot.gripper.close_output == 0


@pytest.mark.parametrize("data, field", [
    ({"backends": {"robot": "kuka"}}, "backends.robot: unknown robot backend 'kuka'; known: dry-run, ros, sim, ur"),
    ({"backends": {"planner": "gpt"}}, "backends.planner: unknown planner backend 'gpt'; known:"),
    ({"backends": {"camera": "webcam"}}, "backends.camera: unknown camera backend"),
    ({"backends": {"robot": "ur"}}, "robot.host"),
    ({"robot": {"gripper": {"max_width": 0.5}}}, "robot.gripper.max_width"),
    ({"robot": {"gripper": {"min_width": 0.09}}}, "robot.gripper.max_width: must exceed min_width"),
    ({"robot": {"tcp_offset": [0, 0, 0.1]}}, "robot.tcp_offset: expected 6 finite numbers"),
    ({"robot": {"speed": 0.5}}, "robot.speed: 0.5 m/s exceeds envelope.max_tcp_speed"),
    ({"robot": {"colour": "red"}}, "robot.colour: unknown field"),
    ({"envelope": {"max_tcp_speed": -1}}, "envelope.max_tcp_speed"),
    ({"envelope": {"workspace_min": [0, 0, "a"]}}, "envelope.workspace_min: expected 3 finite numbers"),
    ({"envelope": {"keep_out": [{"name": "bin", "min": [0, 0, 0], "max": [1, -1, 1]}]}},
     "envelope.keep_out[0]: bin: min"),
    ({"camera": {"T_base_cam": [[1, 0, 0, 0], [0, 2, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]}}, "camera.T_base_cam: not a rigid transform"),
    ({"camera": {"intrinsics": {"width": 640, "height": 480, "fx": -1, "fy": 1, "cx": 0, "cy": 0}}}, "camera.intrinsics.fx"),
    ({"sim": {"seed": 1.5}}, "sim.seed: expected an integer"),
    ({"live": {"person_timeout_s": 0}}, "live.person_timeout_s"),
    ({"lights": {}}, "lights: unknown field"),
])
def test_bad_fields_are_named(data, field):
    with pytest.raises(ConfigError) as exc:
        parse_cell(data, "cell.toml")
    assert str(exc.value).startswith("cell.toml: ") and field in str(exc.value)


def test_sim_backends_need_the_simulated_cell():
    data = {"backends": {"camera": "sim", "robot": "sim"}}
    assert parse_cell(data).backends.robot == "sim"
    assert "sim" in known_backends("robot") and "skeleton" in known_backends("pose")


def test_unreadable_files(tmp_path):
    with pytest.raises(InputFileError, match="file not found"):
        load_cell(tmp_path / "missing.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("[backends\nrobot = 1")
    with pytest.raises(InputFileError, match="not valid TOML"):
        load_cell(bad)


def test_a_calibrated_cell_file_still_loads(tmp_path):
    """``nvp-hri calibrate`` writes T_base_cam and its residuals into [camera]; the loader takes both."""
    import numpy as np

    from nvp_hri.perception.calibration import write_camera_config

    path = tmp_path / "cell.toml"
    path.write_text((EXAMPLES / "cell-dry-run.toml").read_text())
    T = np.eye(4)
    T[:3, 3] = [1.2, -0.6, 0.7]
    write_camera_config(path, T, {"calibration_residual_mm": 0.5, "calibration_residual_deg": 0.17,
                                  "calibration_views": 10})
    cell = load_cell(path)
    assert np.allclose(cell.T_base_cam, T)
    assert cell.backends.robot == "dry-run"


def test_the_pointing_table_sets_the_live_loops_tracker():
    cell = parse_cell({"pointing": {"preset": "paper", "ambiguity_margin": 2.0}, "live": {"plan_attempts": 2}}, "cell.toml")
    assert cell.pointing.ray == "forearm" and cell.pointing.ambiguity_margin == 2.0 and not cell.pointing.filtered
    assert cell.live.plan_attempts == 2
    assert parse_cell({"pointing": {"ambiguity_margin": False}}, "c.toml").pointing.ambiguity_margin is None
    adapted = parse_cell({"pointing": {"adapted_ambiguity_margin": 2.5, "adapted_after": 6}}, "c.toml").pointing
    assert (adapted.adapted_ambiguity_margin, adapted.adapted_after) == (2.5, 6)
    assert parse_cell({"pointing": {"adapted_ambiguity_margin": False}}, "c.toml").pointing.adapted_ambiguity_margin is None
    assert parse_cell({}, "c.toml").pointing.ray == "mixture"
    for bad, text in (({"ray": "nose"}, "pointing: ray: unknown ray 'nose'"), ({"preset": "x"}, "pointing.preset"),
                      ({"filtered": 1}, "pointing.filtered"), ({"gaze": 1}, "pointing.gaze: unknown field")):
        with pytest.raises(ConfigError, match=text):
            parse_cell({"pointing": bad}, "cell.toml")


def test_an_error_names_the_file_once():
    with pytest.raises(ConfigError) as err:
        parse_cell({"robot": {"speed": 5.0}}, "case.toml")
    assert str(err.value).count("case.toml") == 1 and "robot.speed" in str(err.value)


def test_a_cell_file_that_is_not_utf8_or_a_folder_is_one_line(tmp_path):
    bad = tmp_path / "latin1.toml"
    bad.write_bytes(b'[robot]\nhost = "caf\xe9"\n')
    with pytest.raises(InputFileError, match="not UTF-8"):
        load_cell(bad)
    with pytest.raises(InputFileError, match="is a folder"):
        load_cell(tmp_path)


@pytest.mark.parametrize("text, message", [
    ('[camera]\noptions = 5', "camera.options: expected a table"),
    ('[segmenter.options]\nbogus = 1', "segmenter.options: unknown option(s) ['bogus']; known: "),
    ('[segmenter.options]\nmerge_gap = "x"', "segmenter.options: SegmenterConfig.merge_gap"),
    ('[planner.options]\nbogus = 1', "planner.options: unknown option(s) ['bogus']; known: drop_zone"),
    ('[planner.options]\ntravel_margin = -1', "planner.options: PlannerConfig.travel_margin must be >= 0"),
    ('[robot.options]\nbogus = 1', "robot.options: the 'sim' robot"),
    ('[camera.options]\nbogus = 1', "camera.options: the 'sim' camera"),
    ('[pose.options]\nbogus = 1', "pose.options: the 'skeleton' pose in the simulated cell"),
    ('[asr.options]\nbogus = 1', "asr.options: the 'text' recogniser in the simulated cell"),
])
def test_stage_options_that_no_backend_takes_are_refused_before_the_run(tmp_path, capsys, text, message):
    from nvp_hri.cli import main

    path = tmp_path / "cell.toml"
    path.write_text(text + "\n")
    assert main(["run", "--config", str(path)]) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1 and "Traceback" not in err


def test_segmenter_and_planner_options_reach_their_backends(tmp_path):
    from nvp_hri.app.loop import WallClock
    from nvp_hri.app.stages import stages_from_cell

    cell = parse_cell({"segmenter": {"options": {"min_pixels": 77, "roi_max": [0.9, 0.5, 0.3]}},
                       "planner": {"options": {"travel_margin": 0.08}}}, "cell.toml")
    stages, _ = stages_from_cell(cell, WallClock().now)
    try:
        assert stages.segmenter.config.min_pixels == 77 and stages.segmenter.config.roi_max == (0.9, 0.5, 0.3)
        assert stages.planner.config.travel_margin == 0.08
    finally:
        stages.close()


@pytest.mark.parametrize("record, message", [("{tmp}/no/such/folder/cmds.jsonl", "the folder"),
                                             ("{tmp}", "is a folder")])
def test_a_dry_run_record_path_is_checked_before_anything_moves(tmp_path, capsys, record, message):
    from nvp_hri.cli import main

    path = tmp_path / "cell.toml"
    path.write_text(f'[backends]\nrobot = "dry-run"\n[robot]\nrecord = "{record.format(tmp=tmp_path)}"\n'
                    '[sim]\nscenario = "S1"\n')
    assert main(["run", "--config", str(path)]) == 2
    out = capsys.readouterr()
    assert "robot.record" in out.err and message in out.err
    assert "movel" not in out.out + out.err  # refused before the first motion, not after it


@pytest.mark.parametrize("text, message", [
    ("x = 5", "[x]: expected a table"),
    ("", "no scenario in it"),
    ('[a]\nsegments = 5', "[a].segments: expected a list"),
    ('[a]\nroles = 3\nsegments = [[{at = 1}]]', "[a].roles: expected a table"),
    ('[a]\nroles = {A = "cup"}\nsegments = [[{at = "1"}]]', "[a].segments[0][0].at: expected seconds"),
    ('[a]\nroles = {A = "cup"}\nsegments = [[{at = 1, say = 5}]]', "[a].segments[0][0].say: expected text"),
    ('[a]\nroles = {A = "cup"}\nsegments = [[{at = 1, wave = true}]]', "unknown field(s) ['wave']"),
    ('[a]\nroles = {A = "cup"}\nsegments = [[{at = 1}]]\nsuccess = [{on = "A"}]', '[a].success[0].on: expected ['),
    ('[a]\nroles = {A = "cup"}\nsegments = [[{at = 1}]]\nsuccess = [{held = "Z"}]', "[a].success[0].held"),
    ('[a]\nroles = {A = "cup"}\nsegments = [[{at = 1}]]\nsuccess = 3', "[a].success: expected a list"),
])
def test_a_bad_scenario_file_names_the_scenario_and_field(tmp_path, text, message):
    from nvp_hri.sim.scenarios import load_scenarios

    path = tmp_path / "scenarios.toml"
    path.write_text(text + "\n")
    with pytest.raises(InputFileError) as caught:
        load_scenarios(path)
    assert message in str(caught.value) and str(caught.value).startswith(str(path))
    path.write_bytes(b"[a]\ndescription = \"\xff\"\n")
    with pytest.raises(InputFileError, match="not UTF-8"):
        load_scenarios(path)
