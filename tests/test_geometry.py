import numpy as np
import pytest

from nvp_hri.errors import ConfigError
from nvp_hri.geometry import (
    CameraIntrinsics,
    deproject,
    invert_transform,
    look_at,
    make_transform,
    point_line_distance,
    project,
    rotation_about_axis,
    transform_points,
)


def test_deprojection_round_trip():
    K = CameraIntrinsics(640, 480, 525.0, 520.0, 319.5, 239.5)
    rng = np.random.default_rng(0)
    pts = np.column_stack([rng.uniform(-0.5, 0.5, 50), rng.uniform(-0.4, 0.4, 50), rng.uniform(0.4, 2.0, 50)])
    uv = project(pts, K)
    px = np.round(uv).astype(int)
    ok = (px[:, 0] >= 0) & (px[:, 0] < 640) & (px[:, 1] >= 0) & (px[:, 1] < 480)
    back = deproject(np.full((480, 640), 1.0), K, px[ok])
    # The ray through each pixel, scaled to the point's depth, lands within a pixel of the point.
    rays = back / back[:, 2:3] * pts[ok, 2:3]
    assert np.max(np.linalg.norm(rays - pts[ok], axis=1)) < 2.0 * pts[ok, 2].max() / 520.0


def test_deproject_marks_holes_nan():
    K = CameraIntrinsics.from_fov(4, 3, 60.0)
    depth = np.array([[1.0, 0.0, np.nan, 2.0]] * 3)
    pts = deproject(depth, K)
    assert np.isnan(pts[1]).all() and np.isnan(pts[2]).all()
    assert pts[3, 2] == pytest.approx(2.0)


def test_transforms_invert_and_compose():
    R = rotation_about_axis([1, 2, 3], 0.7)
    T = make_transform(R, [0.1, -0.2, 0.3])
    pts = np.random.default_rng(1).normal(size=(10, 3))
    assert np.allclose(transform_points(invert_transform(T), transform_points(T, pts)), pts)
    assert np.allclose(R @ R.T, np.eye(3))


def test_look_at_is_an_optical_frame_looking_at_the_target():
    T = look_at([1.0, -0.5, 0.8], [0.4, 0.0, 0.0])
    target_cam = transform_points(invert_transform(T), np.array([[0.4, 0.0, 0.0]]))[0]
    assert target_cam[0] == pytest.approx(0.0, abs=1e-9) and target_cam[1] == pytest.approx(0.0, abs=1e-9)
    assert target_cam[2] > 0
    # Optical +y is down: a point above the target appears with negative y.
    above = transform_points(invert_transform(T), np.array([[0.4, 0.0, 0.2]]))[0]
    assert above[1] < 0


def test_point_line_distance_matches_the_paper_formula():
    d = point_line_distance(np.array([[0.0, 1.0, 0.0], [3.0, 0.0, 2.0]]), [0, 0, 0], [1, 0, 0])
    assert d == pytest.approx([1.0, 2.0])
    with pytest.raises(ValueError):
        point_line_distance(np.zeros((1, 3)), [1, 1, 1], [1, 1, 1])


def test_intrinsics_validate():
    with pytest.raises(ConfigError, match="fx"):
        CameraIntrinsics(640, 480, -1.0, 500.0, 320, 240)
