"""camera = "rosbag": a ROS 1 bag of the simulated camera's frames plays back as the same frames.

The bags are written here with Debian's own ROS 1 writer (``rosbag.Bag``, what ``rosbag record``
uses) when ROS 1's Python packages are installed, and with ``rosbags``' writer otherwise; the
round trip runs with both where both are there. Reading needs only ``rosbags``.
"""

from __future__ import annotations

import time

import numpy as np
import pytest

pytest.importorskip("rosbags", reason="camera 'rosbag' needs rosbags: pip install 'nvp-hri[ros]'")

from nvp_hri.errors import CameraError, EndOfStream, InputFileError  # noqa: E402
from nvp_hri.perception.cameras import build_camera  # noqa: E402
from nvp_hri.perception.cameras.ros import COLOR_TOPIC, DEPTH_TOPIC, INFO_TOPIC  # noqa: E402
from nvp_hri.perception.cameras.rosbag import RosbagCamera  # noqa: E402

T0 = 1_700_000_000.0  # s, the bags' first header stamp (a plausible epoch time, far from 0)
OPTICAL = "camera_color_optical_frame"
LINK = "camera_link"


def _rospy():
    """(rospy, rosbag) from Debian's ROS 1, or None."""
    from nvp_hri.errors import DependencyMissing
    from nvp_hri.ros.runtime import import_rospy

    try:
        rospy = import_rospy()
        import geometry_msgs.msg  # noqa: F401
        import rosbag
        import sensor_msgs.msg  # noqa: F401
        import tf2_msgs.msg  # noqa: F401
    except (DependencyMissing, ImportError):
        return None
    return rospy, rosbag


WRITERS = ["rospy", "rosbags"]
#: The writer of the tests that take no parameter: None, Debian's where it is installed (found when
#: first needed, not at collection).
DEFAULT_WRITER = None


@pytest.fixture(scope="module")
def frames():
    with build_camera("sim", seed=0) as cam:
        return [cam.read() for _ in range(3)]


def split(T: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """T = T_base_link @ T_link_optical, through a camera_link frame (to test chaining)."""
    from scipy.spatial.transform import Rotation

    T_base_link = np.eye(4)
    T_base_link[:3, :3] = Rotation.from_euler("xyz", [0.1, -0.2, 0.3]).as_matrix()
    T_base_link[:3, 3] = (0.3, -0.1, 0.5)
    return T_base_link, np.linalg.inv(T_base_link) @ T


def events(frames, stamps=(0.0, 0.1, 0.2), depth_encoding="16UC1", tf=True, topics=(COLOR_TOPIC, DEPTH_TOPIC,
           INFO_TOPIC), skip_depth=()):
    """What a bag holds, writer-neutral: (topic, stamp s, kind, payload), in recording order."""
    out = []
    if tf:
        T1, T2 = split(frames[0].T_base_cam)
        out.append(("/tf_static", T0, "tf", [("base_link", LINK, T1), (LINK, OPTICAL, T2)]))
    for i, (f, s) in enumerate(zip(frames, stamps)):
        t = T0 + s
        out.append((topics[0], t, "rgb", f.rgb))
        if i not in skip_depth:
            out.append((topics[1], t + 0.002, "depth", (f.depth, depth_encoding)))
        out.append((topics[2], t, "info", f.intrinsics))
    return out


def write_rospy(path, evs) -> None:
    """With Debian's rosbag.Bag and nvp_hri.ros.convert's message builders."""
    rospy, rosbag = _rospy()
    from geometry_msgs.msg import TransformStamped
    from tf2_msgs.msg import TFMessage

    from nvp_hri.ros.convert import camera_info_message, depth_message, matrix_to_transform, rgb_message

    with rosbag.Bag(str(path), "w") as bag:
        for topic, t, kind, payload in evs:
            stamp = rospy.Time.from_sec(t)
            if kind == "rgb":
                msg = rgb_message(payload, stamp, OPTICAL)
            elif kind == "depth":
                depth, enc = payload
                msg = depth_message(depth, stamp, OPTICAL, "16UC1" if enc == "8UC1" else enc)
                if enc == "8UC1":
                    msg.encoding, msg.step, msg.data = "8UC1", msg.width, bytes(msg.width * msg.height)
            elif kind == "info":
                msg = camera_info_message(payload, stamp, OPTICAL)
            else:
                transforms = []
                for parent, child, T in payload:
                    ts = TransformStamped()
                    ts.header.stamp, ts.header.frame_id, ts.child_frame_id = stamp, parent, child
                    (ts.transform.translation.x, ts.transform.translation.y, ts.transform.translation.z), \
                        (ts.transform.rotation.x, ts.transform.rotation.y, ts.transform.rotation.z,
                         ts.transform.rotation.w) = matrix_to_transform(T)
                    transforms.append(ts)
                msg = TFMessage(transforms)
            bag.write(topic, msg, t=stamp)


def write_rosbags(path, evs) -> None:
    """With rosbags' writer and ROS 1 typestore (no ROS install)."""
    from rosbags.rosbag1 import Writer
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    from nvp_hri.ros.convert import matrix_to_transform

    store = get_typestore(Stores.ROS1_NOETIC)
    store.register(get_types_from_msg("geometry_msgs/TransformStamped[] transforms", "tf2_msgs/msg/TFMessage"))
    ty = store.types
    types = {"rgb": "sensor_msgs/msg/Image", "depth": "sensor_msgs/msg/Image", "info": "sensor_msgs/msg/CameraInfo",
             "tf": "tf2_msgs/msg/TFMessage"}

    def header(t, frame=OPTICAL):
        sec = int(t)
        return ty["std_msgs/msg/Header"](seq=0, stamp=ty["builtin_interfaces/msg/Time"](
            sec=sec, nanosec=int(round((t - sec) * 1e9))), frame_id=frame)

    def image(t, arr, enc, step):
        return ty["sensor_msgs/msg/Image"](header=header(t), height=arr.shape[0], width=arr.shape[1], encoding=enc,
                                           is_bigendian=0, step=step,
                                           data=np.frombuffer(np.ascontiguousarray(arr).tobytes(), np.uint8))

    with Writer(path) as writer:
        conns = {}
        for topic, t, kind, payload in evs:
            if topic not in conns:
                conns[topic] = writer.add_connection(topic, types[kind], typestore=store)
            if kind == "rgb":
                msg = image(t, payload, "rgb8", payload.shape[1] * 3)
            elif kind == "depth":
                depth, enc = payload
                d = np.nan_to_num(depth.astype(np.float32))
                if enc == "16UC1":
                    arr = np.round(d * 1000).astype("<u2")
                elif enc == "32FC1":
                    arr = d.astype("<f4")
                else:
                    arr = np.zeros(d.shape, np.uint8)
                msg = image(t, arr, enc, arr.shape[1] * arr.itemsize)
            elif kind == "info":
                K = payload
                msg = ty["sensor_msgs/msg/CameraInfo"](
                    header=header(t), height=K.height, width=K.width, distortion_model="plumb_bob",
                    D=np.zeros(5), K=np.array([K.fx, 0, K.cx, 0, K.fy, K.cy, 0, 0, 1], float),
                    R=np.eye(3).ravel(), P=np.array([K.fx, 0, K.cx, 0, 0, K.fy, K.cy, 0, 0, 0, 1, 0], float),
                    binning_x=0, binning_y=0, roi=ty["sensor_msgs/msg/RegionOfInterest"](
                        x_offset=0, y_offset=0, height=0, width=0, do_rectify=False))
            else:
                transforms = []
                for parent, child, T in payload:
                    (x, y, z), (qx, qy, qz, qw) = matrix_to_transform(T)
                    transforms.append(ty["geometry_msgs/msg/TransformStamped"](
                        header=header(t, parent), child_frame_id=child, transform=ty["geometry_msgs/msg/Transform"](
                            translation=ty["geometry_msgs/msg/Vector3"](x=x, y=y, z=z),
                            rotation=ty["geometry_msgs/msg/Quaternion"](x=qx, y=qy, z=qz, w=qw))))
                msg = ty["tf2_msgs/msg/TFMessage"](transforms=transforms)
            writer.write(conns[topic], int(round(t * 1e9)), store.serialize_ros1(msg, types[kind]))


def write_bag(path, evs, writer: str | None = DEFAULT_WRITER):
    evs = sorted(evs, key=lambda e: e[1])  # recording order
    if writer is None:
        writer = "rospy" if _rospy() is not None else "rosbags"
    if writer == "rospy":
        if _rospy() is None:
            pytest.skip("Debian's ROS 1 (python3-rosbag) is not installed")
        write_rospy(path, evs)
    else:
        write_rosbags(path, evs)
    return path


def read_all(cam) -> list:
    out = []
    with cam:
        while True:
            try:
                out.append(cam.read())
            except EndOfStream:
                return out


@pytest.mark.parametrize("writer", WRITERS)
def test_a_bag_plays_back_the_frames_it_was_recorded_from(tmp_path, frames, writer):
    bag = write_bag(tmp_path / "cam.bag", events(frames), writer)
    cam = RosbagCamera(bag)
    got = read_all(cam)
    assert len(got) == len(frames) and cam.dropped == 0
    for f, g in zip(frames, got):
        assert np.array_equal(g.rgb, f.rgb)
        valid = np.isfinite(f.depth) & (f.depth > 0)
        assert np.array_equal(g.depth > 0, valid)
        assert np.max(np.abs(g.depth[valid] - f.depth[valid])) <= 0.0005 + 1e-6  # 16UC1: whole millimetres
        assert g.intrinsics == f.intrinsics and g.distortion is None
        assert np.allclose(g.T_base_cam, f.T_base_cam, atol=1e-6)  # base_link <- camera_link <- optical
    assert [g.timestamp for g in got] == pytest.approx([0.0, 0.1, 0.2], abs=1e-6)
    with cam, pytest.raises(EndOfStream, match="no frames after the 3"):
        for _ in range(4):
            cam.read()


def test_the_bag_gives_the_same_scene_as_the_camera(tmp_path, frames):
    from nvp_hri.perception.scene_builder import build_scene
    from nvp_hri.perception.segmentation import build_segmenter

    def scene(frame):
        seg = build_segmenter("geometric")
        masks = seg.segment(frame)
        return build_scene(frame, masks, 0.085, seg.table_height)

    with RosbagCamera(write_bag(tmp_path / "cam.bag", events(frames[:1]))) as cam:
        from_bag = cam.read()
    direct, played = scene(frames[0]), scene(from_bag)
    assert len(direct.objects) == len(played.objects) > 0
    for a, b in zip(direct.objects, played.objects):
        assert np.linalg.norm(np.subtract(a.centroid, b.centroid)) < 0.002


def test_paced_playback_takes_the_recorded_time(tmp_path, frames):
    with RosbagCamera(write_bag(tmp_path / "cam.bag", events(frames[:2])), realtime=1.0) as cam:
        cam.read()
        t = time.monotonic()
        cam.read()
        took = time.monotonic() - t
    assert 0.08 <= took < 1.0


def test_32fc1_depth_plays_back_in_metres(tmp_path, frames):
    with RosbagCamera(write_bag(tmp_path / "cam.bag", events(frames[:1], depth_encoding="32FC1"))) as cam:
        g = cam.read()
    valid = np.isfinite(frames[0].depth) & (frames[0].depth > 0)
    assert np.allclose(g.depth[valid], frames[0].depth[valid], atol=1e-6)


def test_an_8uc1_depth_is_refused_naming_the_encodings(tmp_path, frames):
    with RosbagCamera(write_bag(tmp_path / "cam.bag", events(frames[:1], depth_encoding="8UC1"))) as cam:
        with pytest.raises(CameraError, match="16UC1") as err:
            cam.read()
    assert DEPTH_TOPIC in str(err.value)


def test_a_missing_topic_lists_the_bags_topics(tmp_path, frames):
    bag = write_bag(tmp_path / "cam.bag", events(frames[:1]))
    cam = RosbagCamera(bag, depth_topic="/camera/depth/image_rect_raw")
    with pytest.raises(CameraError, match="no topic '/camera/depth/image_rect_raw'") as err:
        cam.open()
    for topic in (COLOR_TOPIC, DEPTH_TOPIC, INFO_TOPIC, "/tf_static"):
        assert topic in str(err.value)
    assert not cam.is_open


def test_a_missing_or_foreign_file_is_one_line(tmp_path):
    with pytest.raises(InputFileError, match="nope.bag: bag file not found"):
        RosbagCamera(tmp_path / "nope.bag").open()
    (tmp_path / "text.bag").write_text("not a bag\n")
    with pytest.raises(InputFileError, match="text.bag: not a readable ROS 1 bag") as err:
        RosbagCamera(tmp_path / "text.bag").open()
    assert "\n" not in str(err.value)


def test_the_cells_T_base_cam_overrides_the_bags_tf(tmp_path, frames):
    bag = write_bag(tmp_path / "cam.bag", events(frames[:1]))
    T = np.eye(4)
    T[:3, 3] = (0.1, 0.2, 0.3)
    with RosbagCamera(bag, T_base_cam=T) as cam:
        assert np.array_equal(cam.read().T_base_cam, T)


def test_no_tf_chain_says_to_give_T_base_cam(tmp_path, frames):
    bag = write_bag(tmp_path / "cam.bag", events(frames[:1], tf=False))
    with pytest.raises(CameraError, match=f"'base_link'.*'{OPTICAL}'.*give camera.T_base_cam"):
        RosbagCamera(bag).open()
    with RosbagCamera(bag, T_base_cam=frames[0].T_base_cam) as cam:  # without TF, the cell's works
        assert np.array_equal(cam.read().rgb, frames[0].rgb)


def test_a_colour_image_without_depth_is_dropped(tmp_path, frames):
    cam = RosbagCamera(write_bag(tmp_path / "cam.bag", events(frames, skip_depth=(1,))))
    with cam:
        a, b = cam.read(), cam.read()
        with pytest.raises(EndOfStream, match="1 colour images dropped: no depth"):
            cam.read()
    assert cam.dropped == 1 and np.array_equal(b.rgb, frames[2].rgb)
    assert b.timestamp == pytest.approx(0.2, abs=1e-6) and a.timestamp == 0.0


def test_from_cell_resolves_the_bag_beside_the_cell_file(tmp_path, frames):
    from nvp_hri.config import load_cell
    from nvp_hri.errors import ConfigError

    (tmp_path / "data").mkdir()
    write_bag(tmp_path / "data" / "cam.bag", events(frames[:1]))
    cell = tmp_path / "cell.toml"
    head = '[backends]\ncamera = "rosbag"\nrobot = "dry-run"\n[camera.options]\nbag = "data/cam.bag"\n'
    cell.write_text(head + 'realtime = 0.0\nbase_frame = "base_link"\n')
    cam = RosbagCamera.from_cell(load_cell(cell))
    assert cam.bag == tmp_path / "data" / "cam.bag"
    with cam:
        assert np.allclose(cam.read().T_base_cam, frames[0].T_base_cam, atol=1e-6)
    cell.write_text(head + 'folder = "x"\n')
    with pytest.raises(ConfigError, match="unknown option"):
        RosbagCamera.from_cell(load_cell(cell))


def test_a_moving_camera_follows_tf_as_recorded(tmp_path, frames):
    """base_link <- camera_link on /tf (changing between the 2nd and 3rd image), camera_link <- optical static."""
    T1, T2 = split(frames[0].T_base_cam)
    T1b = T1.copy()
    T1b[:3, 3] += (0.05, 0.0, -0.02)
    evs = events(frames, tf=False) + [("/tf_static", T0, "tf", [(LINK, OPTICAL, T2)]),
                                      ("/tf", T0 + 0.05, "tf", [("base_link", LINK, T1)]),
                                      ("/tf", T0 + 0.15, "tf", [("base_link", LINK, T1b)])]
    got = read_all(RosbagCamera(write_bag(tmp_path / "cam.bag", evs)))
    assert len(got) == 3
    assert np.allclose(got[0].T_base_cam, T1 @ T2, atol=1e-6)  # before the first /tf: its first value
    assert np.allclose(got[1].T_base_cam, T1 @ T2, atol=1e-6)
    assert np.allclose(got[2].T_base_cam, T1b @ T2, atol=1e-6)


def test_without_rosbags_the_install_line_is_given(tmp_path, frames, monkeypatch):
    import sys

    from nvp_hri.errors import DependencyMissing

    bag = write_bag(tmp_path / "cam.bag", events(frames[:1]))
    monkeypatch.setitem(sys.modules, "rosbags.rosbag1", None)
    with pytest.raises(DependencyMissing, match=r"pip install 'nvp-hri\[ros\]'"):
        RosbagCamera(bag).open()
