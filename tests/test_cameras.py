"""Cameras: one lifecycle, typed errors, recordings written atomically and read back exactly."""

from __future__ import annotations

import json
import time

import numpy as np
import pytest

from nvp_hri.errors import (
    ConfigError,
    DependencyMissing,
    DeviceNotConnected,
    EndOfStream,
    InputFileError,
    StaleFrame,
)
from nvp_hri.perception import RGBDFrame
from nvp_hri.perception.cameras import CAMERAS, Camera, build_camera
from nvp_hri.perception.cameras.recording import RecordingWriter
from test_perception import T_BASE_CAM, K, render_depth


def frames(n=3):
    depth = render_depth([(np.array([0.4, -0.2, 0.0]), np.array([0.47, -0.13, 0.1]))], noise=0.0015)
    depth[100:120, 200:260] = np.nan
    rgb = np.random.default_rng(0).integers(0, 255, (*depth.shape, 3), dtype=np.uint8)
    return [RGBDFrame(rgb, depth, K, T_BASE_CAM, 0.1 * i, distortion=(0.01, -0.002, 0, 0, 0)) for i in range(n)]


def test_recording_round_trip(tmp_path):
    out = tmp_path / "rec"
    with RecordingWriter(out) as w:
        for f in frames():
            w.add(f)
    meta = json.loads((out / "camera.json").read_text())
    assert meta["depth_scale"] == pytest.approx(1e-4) and len(meta["frames"]) == 3
    with build_camera("recording", folder=out) as cam:
        got = [cam.read() for _ in range(3)]
        with pytest.raises(EndOfStream):
            cam.read()
    src = frames()[0]
    f = got[0]
    assert np.array_equal(f.rgb, src.rgb)
    ok = src.valid_depth()
    assert np.allclose(f.depth[ok], src.depth[ok], atol=6e-5)  # 0.1 mm units
    assert not f.valid_depth()[~ok].any()  # holes stay holes
    assert f.distortion == src.distortion and np.allclose(f.T_base_cam, T_BASE_CAM)
    assert [g.timestamp for g in got] == pytest.approx([0.0, 0.1, 0.2])


@pytest.mark.parametrize("prefetch", [0, 1, 3])
def test_frames_decoded_ahead_are_the_same_frames_and_a_bad_one_is_named(tmp_path, prefetch):
    """A recording read with its frames decoded ahead on the camera's own thread gives the same
    frames in the same order as one decoded in read(); a frame that cannot be decoded is the
    CameraError naming its file when its turn comes (the frames before it are still read), and a
    camera closed halfway leaves no thread waiting."""
    import threading

    from nvp_hri.errors import CameraError

    out = tmp_path / "rec"
    with RecordingWriter(out) as w:
        for f in frames(5):
            w.add(f)
    with build_camera("recording", folder=out, prefetch=0) as cam:
        want = [cam.read() for _ in range(5)]
    with build_camera("recording", folder=out, prefetch=prefetch) as cam:
        got = [cam.read() for _ in range(5)]
        with pytest.raises(EndOfStream):
            cam.read()
    for a, b in zip(want, got):
        assert a.timestamp == b.timestamp and np.array_equal(a.rgb, b.rgb) and np.array_equal(a.depth, b.depth, True)
    (out / "rgb" / "000003.png").write_bytes(b"not a png")
    with build_camera("recording", folder=out, prefetch=prefetch) as cam:
        assert [cam.read().timestamp for _ in range(3)] == pytest.approx([0.0, 0.1, 0.2])
        with pytest.raises(CameraError, match="000003.png"):
            cam.read()
    with build_camera("recording", folder=out, prefetch=prefetch) as cam:
        cam.read()
    time.sleep(0.3)
    assert not [t for t in threading.enumerate() if t.name == "recording-decode"]
    with pytest.raises(ConfigError, match="prefetch"):
        build_camera("recording", folder=out, prefetch=-1)


def test_a_failed_recording_leaves_nothing(tmp_path):
    out = tmp_path / "rec"
    with pytest.raises(RuntimeError, match="boom"):
        with RecordingWriter(out) as w:
            w.add(frames(1)[0])
            raise RuntimeError("boom")
    assert list(tmp_path.iterdir()) == []
    with pytest.raises(ConfigError, match="timestamps must increase"):
        with RecordingWriter(out) as w:
            f = frames(1)[0]
            w.add(f)
            w.add(f)
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("bad, match", [
    (None, "camera.json: missing"),
    ("{not json", "not valid JSON"),
    ({"width": 640, "height": 480, "K": [[1, 0], [0, 1]], "depth_scale": 0.001, "T_base_cam": np.eye(4).tolist()},
     "K: expected a finite 3x3"),
    ({"width": 640, "height": 480, "K": np.eye(3).tolist(), "T_base_cam": np.eye(4).tolist()}, "depth_scale: missing"),
    ({"width": 640, "height": 480, "K": np.eye(3).tolist(), "depth_scale": 5, "T_base_cam": np.eye(4).tolist()},
     "depth_scale: expected"),
    ({"width": 640, "height": 480, "K": np.eye(3).tolist(), "depth_scale": 0.001, "T_base_cam": np.eye(4).tolist(),
      "distortion": [1, 2]}, "distortion"),
    ({"width": 640, "height": 480, "K": np.eye(3).tolist(), "depth_scale": 0.001, "T_base_cam": np.eye(4).tolist()},
     "no frames"),
])
def test_missing_or_malformed_camera_json(tmp_path, bad, match):
    if bad is not None:
        (tmp_path / "camera.json").write_text(bad if isinstance(bad, str) else json.dumps(bad))
    cam = build_camera("recording", folder=tmp_path)
    with pytest.raises(InputFileError, match=match):
        cam.open()
    assert not cam.is_open
    with pytest.raises(DeviceNotConnected):
        cam.read()


def test_recording_without_a_frame_list_pairs_by_name(tmp_path):
    from PIL import Image

    (tmp_path / "rgb").mkdir()
    (tmp_path / "depth").mkdir()
    Image.fromarray(np.zeros((4, 6, 3), np.uint8)).save(tmp_path / "rgb" / "a.png")
    np.save(tmp_path / "depth" / "a.npy", np.full((4, 6), 1.5, np.float32))
    (tmp_path / "camera.json").write_text(json.dumps({
        "width": 6, "height": 4, "K": [[5, 0, 3], [0, 5, 2], [0, 0, 1]], "depth_scale": 0.5,
        "T_base_cam": np.eye(4).tolist()}))
    with build_camera("recording", folder=tmp_path) as cam:
        assert np.allclose(cam.read().depth, 0.75)


class Repeating(Camera):
    """A device that hands the same frame number twice."""

    name = "repeating"

    def _open_impl(self):
        self.f = frames(1)[0]

    def _close_impl(self):
        pass

    def _read_impl(self):
        return self.f, 7


def test_a_stale_frame_is_an_error_not_a_reuse():
    with Repeating() as cam:
        cam.read()
        with pytest.raises(StaleFrame):
            cam.read()


def test_sim_camera_and_registry():
    assert set(CAMERAS) == {"sim", "recording", "realsense", "ros", "rosbag"}
    with pytest.raises(ConfigError, match="known: realsense, recording, ros, rosbag, sim"):
        build_camera("kinect")
    with build_camera("sim", seed=2) as cam:
        a, b = cam.read(), cam.read()
    assert b.timestamp > a.timestamp and a.shape == (480, 640) and not cam.is_open


def test_realsense_without_its_package_says_how_to_install():
    pytest.importorskip("numpy")
    try:
        import pyrealsense2  # noqa: F401
        pytest.skip("pyrealsense2 is installed")
    except ImportError:
        pass
    cam = build_camera("realsense", T_base_cam=np.eye(4))
    with pytest.raises(DependencyMissing, match=r"nvp-hri\[realsense\]"):
        cam.open()


@pytest.mark.parametrize("raw, message", [
    (b'{"intrinsics": {}}\xff\xfe', "camera.json: not UTF-8 text"),  # both found by the CLI fuzzer
    (b"[" * 100_000 + b"]" * 100_000, "camera.json: not readable JSON"),
    (b"{", "camera.json: not valid JSON"),
])
def test_a_recording_whose_camera_json_is_unreadable_is_one_line(tmp_path, capsys, raw, message):
    from nvp_hri.cli import main

    (tmp_path / "rec").mkdir()
    (tmp_path / "rec" / "camera.json").write_bytes(raw)
    assert main(["record", str(tmp_path / "out"), "--camera", "recording", "--source", str(tmp_path / "rec")]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err and message in err
    assert not (tmp_path / "out").exists()


def test_record_refuses_a_negative_seed_in_one_line(tmp_path, capsys):
    from nvp_hri.cli import main

    assert main(["record", str(tmp_path / "out"), "--camera", "sim", "--seed", "-1"]) == 2  # was numpy's ValueError
    assert capsys.readouterr().err.strip() == "nvp-hri record: ConfigError: --seed: expected an integer >= 0, got -1"
    assert not (tmp_path / "out").exists()
