"""Hand-eye calibration in the simulated cell, where the true T_base_cam is known; the config writer."""

from __future__ import annotations

import tomllib

import numpy as np
import pytest

pytest.importorskip("cv2", reason="calibration needs opencv-contrib-python (the [calibration] extra)")

from nvp_hri.errors import InputFileError, PerceptionError  # noqa: E402
from nvp_hri.geometry import make_transform  # noqa: E402
from nvp_hri.perception.calibration import (  # noqa: E402
    BoardSpec,
    board_pose,
    calibrate_eye_to_hand,
    write_camera_config,
)

SPEC = BoardSpec(7, 5, 0.045, 0.034)


def test_eye_to_hand_recovers_the_simulated_camera_within_5mm_and_half_a_degree():
    from scipy.spatial.transform import Rotation

    from nvp_hri.sim.board import simulated_views
    from nvp_hri.sim.cell import CellConfig, SimCell

    cfg = CellConfig(image_width=1280, image_height=960)  # the board's corners need the pixels
    T_tcp_board = make_transform(Rotation.from_euler("xyz", [180, 0, 90], degrees=True).as_matrix(),
                                 [0.03, -0.12, 0.04])
    with SimCell(cfg, 0) as cell:
        views = simulated_views(cell, SPEC, T_tcp_board, 10, np.random.default_rng(0),
                                centre=(0.72, -0.22, 0.33), tilt_deg=35.0)
    robot, board = [], []
    for T_base_tcp, rgb in views:
        T_cam_board = board_pose(rgb, cfg.intrinsics, None, SPEC)
        if T_cam_board is not None:
            robot.append(T_base_tcp)
            board.append(T_cam_board)
    assert len(robot) >= 8
    result = calibrate_eye_to_hand(robot, board)
    d = np.linalg.inv(cfg.T_base_cam) @ result.T_base_cam
    angle = np.degrees(np.arccos(np.clip((np.trace(d[:3, :3]) - 1) / 2, -1, 1)))
    assert np.linalg.norm(d[:3, 3]) < 0.005, d
    assert angle < 0.5
    assert result.residual_mm < 3 and result.residual_deg < 0.5
    assert np.allclose(result.T_tcp_board[:3, 3], T_tcp_board[:3, 3], atol=0.006)


def test_too_few_views_is_a_clear_error():
    with pytest.raises(PerceptionError, match="at least 3"):
        calibrate_eye_to_hand([np.eye(4)] * 2, [np.eye(4)] * 2)


def test_a_blank_image_has_no_board():
    from nvp_hri.geometry import CameraIntrinsics

    K = CameraIntrinsics.from_fov(320, 240, 45)
    assert board_pose(np.full((240, 320, 3), 200, np.uint8), K, None, SPEC) is None


def test_camera_config_is_written_atomically_and_keeps_the_rest(tmp_path):
    path = tmp_path / "cell.toml"
    path.write_text('# my cell\n[robot]\nhost = "10.0.0.2"\n\n[camera]\nbackend = "realsense"\n'
                    'T_base_cam = [[1,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]]\n\n[camera.realsense]\nserial = "123"\n'
                    '\n[safety]\nmax_speed = 0.25\n')
    T = make_transform(np.eye(3)[[1, 0, 2]] * [[1], [1], [-1]], [1.2, -0.6, 0.7])
    write_camera_config(path, T, {"residual_mm": 0.6})
    data = tomllib.loads(path.read_text())
    assert np.allclose(data["camera"]["T_base_cam"], T)
    assert data["camera"]["backend"] == "realsense" and data["camera"]["residual_mm"] == 0.6
    assert data["robot"]["host"] == "10.0.0.2" and data["safety"]["max_speed"] == 0.25
    assert data["camera"]["realsense"]["serial"] == "123"
    assert path.read_text().startswith("# my cell")
    assert [p.name for p in tmp_path.iterdir()] == ["cell.toml"]  # no temporary left behind
    bad = tmp_path / "bad.toml"
    bad.write_text("[camera\n")
    with pytest.raises(InputFileError, match="not valid TOML"):
        write_camera_config(bad, T)
    assert bad.read_text() == "[camera\n"


def test_calibrate_refuses_a_negative_seed_in_one_line(capsys):
    from nvp_hri.cli import main

    assert main(["calibrate", "--sim", "--seed", "-3"]) == 2  # found by the CLI fuzzer: numpy's traceback
    err = capsys.readouterr().err
    assert err.strip() == "nvp-hri calibrate: ConfigError: --seed: expected an integer >= 0, got -3"


@pytest.mark.parametrize("dictionary", ["NOPE", "DICT_MAX", "CharucoBoard"])
def test_an_unknown_board_dictionary_is_one_line(capsys, dictionary):
    from nvp_hri.cli import main

    # found by the CLI fuzzer: getattr(cv2.aruco, 'NOPE') was an AttributeError traceback
    assert main(["calibrate", "--sim", "--views", "3", "--board", f"7x5,0.045,0.034,{dictionary}"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1] == (f"nvp-hri calibrate: ConfigError: BoardSpec.dictionary: {dictionary!r} is not an OpenCV "
                       "ArUco dictionary (e.g. DICT_4X4_50, DICT_5X5_100)")
