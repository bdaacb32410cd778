"""The ``realsense`` camera through the real SDK: recordings made by the SDK's software device and
recorder, played back by its pipeline, aligned by ``rs.align``, filtered by its depth filters.
A live D4xx is the one thing not tested here."""

from __future__ import annotations

import time

import numpy as np
import pytest

pytest.importorskip("pyrealsense2", reason="the realsense extra: pip install 'nvp-hri[realsense]'")

from nvp_hri.errors import CameraError, ConfigError, EndOfStream  # noqa: E402
from nvp_hri.perception import RGBDFrame, build_scene, build_segmenter  # noqa: E402
from nvp_hri.perception.cameras import build_camera  # noqa: E402
from nvp_hri.perception.cameras.realsense import recording_streams, write_recording  # noqa: E402
from nvp_hri.sim.cell import CellConfig, SimCell  # noqa: E402

CFG = CellConfig()
DISTORTION = (0.02, -0.01, 0.0, 0.0, 0.0)


@pytest.fixture(scope="module")
def sim_frames():
    with SimCell(CFG, 3) as cell:
        out = []
        for i in range(4):
            rgb, depth, _ = cell.render()
            out.append(RGBDFrame(rgb, depth, CFG.intrinsics, CFG.T_base_cam, i / 30, DISTORTION))
        return out


@pytest.fixture(scope="module")
def recording(sim_frames, tmp_path_factory):
    return write_recording(tmp_path_factory.mktemp("rs") / "cell.db3", sim_frames)


def _gamma(frame):
    seg = build_segmenter("geometric")
    return build_scene(frame, seg.segment(frame), CFG.gripper_max_opening, seg.table_height)


def test_an_sdk_recording_plays_back_with_its_intrinsics_scale_and_the_same_gamma(sim_frames, recording):
    assert recording_streams(recording) == {"depth": (640, 480, 30), "color": (640, 480, 30)}
    with build_camera("realsense", T_base_cam=CFG.T_base_cam, bag=recording) as cam:
        frames = [cam.read() for _ in sim_frames]
        with pytest.raises(EndOfStream):
            cam.read()
    got = frames[0]
    K = CFG.intrinsics
    assert (got.intrinsics.width, got.intrinsics.height) == (K.width, K.height)
    assert got.intrinsics.fx == pytest.approx(K.fx, abs=1e-3) and got.intrinsics.cy == pytest.approx(K.cy, abs=1e-3)
    assert got.distortion == pytest.approx(DISTORTION, abs=1e-6)
    assert np.array_equal(got.rgb, sim_frames[0].rgb)
    both = (got.depth > 0) & (sim_frames[0].depth > 0)
    assert both.mean() > 0.85  # rs.align leaves a few pixels unmapped
    assert np.median(np.abs(got.depth[both] - sim_frames[0].depth[both])) <= 0.0006  # 1 mm steps
    direct, played = _gamma(sim_frames[0]), _gamma(got)
    assert len(played.objects) == len(direct.objects) >= 5
    for a, b in zip(direct.objects, played.objects):
        assert np.linalg.norm(a.box_center - b.box_center) < 0.004
        assert a.graspable == b.graspable


def test_paced_playback_keeps_the_recorded_rate_and_unpaced_gives_every_frame(sim_frames, tmp_path):
    path = write_recording(tmp_path / "ten.db3", sim_frames * 3)  # 12 frames, 0.4 s at 30 fps
    with build_camera("realsense", T_base_cam=CFG.T_base_cam, bag=path) as cam:
        n = 0
        while True:
            try:
                cam.read()
            except EndOfStream:
                break
            n += 1
    assert n == 12
    with build_camera("realsense", T_base_cam=CFG.T_base_cam, bag=path, realtime=True) as cam:
        t0, stamps = time.monotonic(), []
        while True:
            try:
                stamps.append(cam.read().timestamp)
            except EndOfStream:
                break
        wall = time.monotonic() - t0
    assert len(stamps) >= 6 and wall >= 0.25  # like a camera: frames at their pace, the first may be missed
    assert np.all(np.diff(stamps) > 0)


def test_depth_filters_fill_holes(sim_frames, tmp_path):
    rng = np.random.default_rng(0)
    holed = []
    for f in sim_frames[:2]:
        depth = f.depth.copy()
        depth[rng.uniform(size=depth.shape) < 0.3] = 0.0  # 30 % of the pixels without a reading
        holed.append(RGBDFrame(f.rgb, depth, f.intrinsics, f.T_base_cam, f.timestamp, None))
    path = write_recording(tmp_path / "holes.db3", holed)
    valid = {}
    for filters in ((), ("hole_filling",), ("spatial", "temporal", "hole_filling")):
        with build_camera("realsense", T_base_cam=CFG.T_base_cam, bag=path, filters=list(filters)) as cam:
            frame = cam.read()
        valid[filters] = float((frame.depth > 0).mean())
        assert len(_gamma(frame).objects) >= 5
    assert valid[()] < 0.72 and valid[("hole_filling",)] > 0.9


def test_bad_recordings_and_settings_are_clear_errors(recording, tmp_path):
    with pytest.raises(ConfigError, match="width = 1280.*640x480"):
        build_camera("realsense", T_base_cam=CFG.T_base_cam, bag=recording, width=1280).open()
    junk = tmp_path / "junk.db3"
    junk.write_bytes(b"not a recording")
    with pytest.raises(CameraError, match="cannot read the recording"):
        build_camera("realsense", T_base_cam=CFG.T_base_cam, bag=junk).open()
    with pytest.raises(ConfigError, match="unknown.*known: spatial"):
        build_camera("realsense", T_base_cam=CFG.T_base_cam, bag=recording, filters=["blur"])
    for bad in (5, "spatial", [3]):
        with pytest.raises(ConfigError, match="filters"):
            build_camera("realsense", T_base_cam=CFG.T_base_cam, bag=recording, filters=bad)
    with pytest.raises(ConfigError, match="timeout_s"):
        build_camera("realsense", T_base_cam=CFG.T_base_cam, bag=recording, timeout_s="1")
    with pytest.raises(ConfigError, match="realtime"):
        build_camera("realsense", T_base_cam=CFG.T_base_cam, bag=recording, realtime="yes")
    with pytest.raises(ConfigError, match=".db3"):
        write_recording(tmp_path / "x.bag", [])


def test_a_recording_without_depth_is_refused(tmp_path):
    import pyrealsense2 as rs

    device = rs.software_device()
    sensor = device.add_sensor("Color")
    vs = rs.video_stream()
    vs.type, vs.index, vs.uid, vs.width, vs.height, vs.fps, vs.bpp, vs.fmt = (
        rs.stream.color, 0, 0, 64, 48, 30, 3, rs.format.rgb8)
    intr = rs.intrinsics()
    intr.width, intr.height, intr.fx, intr.fy, intr.ppx, intr.ppy = 64, 48, 50.0, 50.0, 31.5, 23.5
    vs.intrinsics = intr
    profile = sensor.add_video_stream(vs, True)
    path = tmp_path / "colour_only.db3"
    recorder = rs.recorder(str(path), device)
    sensor.open(profile)
    sensor.start(lambda f: None)
    pixels = np.zeros((48, 64, 3), np.uint8)
    f = rs.software_video_frame()
    f.pixels, f.bpp, f.stride, f.timestamp, f.frame_number = pixels, 3, 64 * 3, 0.0, 0
    f.domain, f.profile = rs.timestamp_domain.hardware_clock, profile.as_video_stream_profile()
    sensor.on_video_frame(f)
    time.sleep(0.05)
    sensor.stop()
    sensor.close()
    del recorder
    with pytest.raises(CameraError, match="no depth stream"):
        build_camera("realsense", T_base_cam=CFG.T_base_cam, bag=path).open()
