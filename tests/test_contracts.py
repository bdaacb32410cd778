"""Contracts written once on the ground floor and used by every caller."""

import numpy as np
import pytest

from nvp_hri.errors import ConfigError, InputFileError, PerceptionError
from nvp_hri.geometry import rigid_transform_from_json, rigid_transform_problem
from nvp_hri.safety.envelope import commanded_speed

MIRROR = [[-1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]  # orthonormal, determinant -1


@pytest.mark.parametrize("T, text", [(np.eye(3), "4x4"), ([[1, 0, 0, float("nan")]] + np.eye(4)[1:].tolist(), "finite"),
                                     (MIRROR, "determinant"), ([[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 1, 1]], "last row"),
                                     ("eye", "numbers")])
def test_a_transform_that_is_not_rigid_is_named(T, text):
    assert text in rigid_transform_problem(T)
    assert rigid_transform_problem(np.eye(4)) is None


def test_every_reader_of_a_transform_refuses_a_mirror():
    """The cell file, the command line and an RGB-D frame: one check, the determinant included."""
    import json

    from nvp_hri.config import parse_cell
    from nvp_hri.perception.frame import RGBDFrame

    with pytest.raises(InputFileError, match="--T-base-cam: .*determinant"):
        rigid_transform_from_json(json.dumps(MIRROR))
    with pytest.raises(ConfigError, match="camera.T_base_cam: .*determinant"):
        parse_cell({"camera": {"T_base_cam": MIRROR}}, "cell.toml")
    from nvp_hri.geometry import CameraIntrinsics

    with pytest.raises(PerceptionError, match="determinant"):
        RGBDFrame(np.zeros((4, 4, 3), np.uint8), np.ones((4, 4), np.float32), CameraIntrinsics(4, 4, 2, 2, 2, 2),
                  np.asarray(MIRROR, float))


@pytest.mark.parametrize("requested, robot, cap, expected", [(None, 0.2, 0.25, 0.2), (None, None, 0.25, 0.25),
                                                             (0.1, 0.2, 0.25, 0.1), (0.5, 0.3, 0.25, 0.25),
                                                             (0.22, 0.2, 0.25, 0.2)])
def test_one_rule_for_the_commanded_speed(requested, robot, cap, expected):
    assert commanded_speed(requested, robot, cap) == pytest.approx(expected)
