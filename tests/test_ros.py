"""nvp-hri on ROS 1, against a real roscore the tests start (see ros_fixture.py): the camera's
topics and their bad input, the arm through its trajectory controller (stop, stale joint states,
the master killed mid-plan), S1 and S3 end to end with ``nvp-hri sim-node`` and ``nvp-hri run``
as processes, and the RViz markers as ``rosbag record`` saw them.

Not tested here: a real UR behind ur_robot_driver, a real realsense2_camera, RViz itself."""

from __future__ import annotations

import json
import math
import os
import subprocess
import time

import numpy as np
import pytest

from ros_fixture import cell_file, interrupt, nvp_hri, require_ros, shared_master, shared_sim_node, wait_for

pytestmark = pytest.mark.filterwarnings("ignore::DeprecationWarning")


@pytest.fixture(scope="module", autouse=True)
def _release_ros_sim_node():
    """The simulated cell that the ROS backends' tests share runs only while this module's do."""
    yield
    from ros_fixture import release_sim_node

    release_sim_node()


@pytest.fixture(scope="module", autouse=True)
def _ros():
    require_ros()


@pytest.fixture
def roscore(tmp_path):
    """A roscore of this test's own; its nodes run as processes (``env=core.env``)."""
    from nvp_hri.ros.runtime import Roscore

    core = Roscore(log_dir=str(tmp_path / "ros-log"), export=False).start()
    try:
        yield core
    finally:
        core.stop()


# == messages -> arrays, every field checked ===========================================================
def _frame_msgs(stamp=None, depth_encoding="16UC1", size=(48, 64), info_size=None, K=None):
    from nvp_hri.geometry import CameraIntrinsics
    from nvp_hri.ros.convert import camera_info_message, depth_message, rgb_message
    from nvp_hri.ros.runtime import import_rospy

    rospy = import_rospy()
    stamp = stamp if stamp is not None else rospy.Time.from_sec(100.0)
    h, w = size
    rgb = np.random.default_rng(0).integers(0, 255, (h, w, 3), dtype=np.uint8)
    depth = np.full((h, w), 0.8, np.float32)
    depth[0, 0] = 0.0  # a hole stays a hole
    ih, iw = info_size or size
    intr = CameraIntrinsics(iw, ih, 50.0, 50.0, iw / 2, ih / 2)
    info = camera_info_message(intr, stamp, "cam")
    if K is not None:
        info.K = K
    if depth_encoding in ("16UC1", "32FC1"):
        dmsg = depth_message(depth, stamp, "cam", depth_encoding)
    else:
        dmsg = depth_message(depth, stamp, "cam")
        dmsg.encoding = depth_encoding
    return rgb_message(rgb, stamp, "cam"), dmsg, info, rgb, depth


def test_messages_convert_both_ways_and_bad_fields_are_named():
    from nvp_hri.errors import CameraError
    from nvp_hri.ros.convert import camera_info_to_intrinsics, check_sizes, image_to_depth, image_to_rgb

    c, d, i, rgb, depth = _frame_msgs()
    assert np.array_equal(image_to_rgb(c), rgb)
    got = image_to_depth(d)
    assert got.dtype == np.float32 and got[0, 0] == 0 and np.allclose(got[1:, 1:], 0.8, atol=1e-3)
    _, d32, _, _, _ = _frame_msgs(depth_encoding="32FC1")
    assert np.allclose(image_to_depth(d32)[1:, 1:], 0.8)
    intr, dist = camera_info_to_intrinsics(i)
    assert (intr.width, intr.height, intr.fx, intr.cx) == (64, 48, 50.0, 32.0) and dist is None
    c.encoding = "bgr8"
    assert np.array_equal(image_to_rgb(c), rgb[:, :, ::-1])

    _, bad, _, _, _ = _frame_msgs(depth_encoding="8UC1")
    with pytest.raises(CameraError, match="depth encoding '8UC1'.*16UC1.*32FC1"):
        image_to_depth(bad, "/cam/depth")
    _, _, zero, _, _ = _frame_msgs(K=[0.0] * 9)
    with pytest.raises(CameraError, match="no positive focal lengths"):
        camera_info_to_intrinsics(zero, "/cam/info")
    _, d2, i2, _, _ = _frame_msgs(info_size=(24, 32))
    with pytest.raises(CameraError, match="image sizes disagree.*align_depth"):
        check_sizes(rgb, image_to_depth(d2), camera_info_to_intrinsics(i2)[0], ("/c", "/d", "/i"))
    d.data = d.data[: len(d.data) // 2]
    with pytest.raises(CameraError, match="truncated"):
        image_to_depth(d, "/cam/depth")


# == the camera on live topics =======================================================================
class _Publisher:
    """Colour, depth and camera info on three topics of the shared master, from this process."""

    def __init__(self, prefix: str):
        from sensor_msgs.msg import CameraInfo, Image

        from nvp_hri.ros.runtime import init_node

        shared_master()
        self.rospy = init_node("nvp_hri_test")
        self.topics = (f"{prefix}/color", f"{prefix}/depth", f"{prefix}/info")
        self.pubs = [self.rospy.Publisher(self.topics[0], Image, queue_size=2),
                     self.rospy.Publisher(self.topics[1], Image, queue_size=2),
                     self.rospy.Publisher(self.topics[2], CameraInfo, queue_size=2)]

    def send(self, age_s: float = 0.0, **kwargs):
        stamp = self.rospy.Time.from_sec(self.rospy.get_time() - age_s)
        c, d, i, _, _ = _frame_msgs(stamp, **kwargs)
        for p, m in zip(self.pubs, (c, d, i)):
            p.publish(m)

    def camera(self, **kwargs):
        from nvp_hri.perception.cameras import build_camera

        c, d, i = self.topics
        cam = build_camera("ros", color_topic=c, depth_topic=d, info_topic=i, T_base_cam=np.eye(4), **kwargs).open()
        assert wait_for(lambda: all(p.get_num_connections() for p in self.pubs), 5.0)
        return cam

    def close(self):
        for p in self.pubs:
            p.unregister()


def test_ros_camera_reads_frames_and_says_why_when_there_are_none():
    from nvp_hri.errors import CameraError, FrameTimeout, StaleFrame

    pub = _Publisher("/t_cam")
    cam = pub.camera(timeout_s=0.5)
    try:
        pub.send()
        frame = cam.read()
        assert frame.rgb.shape == (48, 64, 3) and frame.intrinsics.fx == 50.0 and np.allclose(frame.T_base_cam, np.eye(4))
        # The topics stop: a timeout that names them (the loop skips the tick and says so), never an old frame.
        with pytest.raises(FrameTimeout, match="no frame on /t_cam/color.*is the camera driver running"):
            cam.read()
        pub.send(age_s=2.0)  # a frame two seconds old when it arrives
        with pytest.raises(StaleFrame, match="ms old"):
            cam.read()
        pub.send(depth_encoding="8UC1")
        with pytest.raises(CameraError, match="/t_cam/depth: depth encoding '8UC1'"):
            cam.read()
        pub.send(K=[0.0] * 9)
        with pytest.raises(CameraError, match="/t_cam/info: K = .*no positive focal lengths"):
            cam.read()
        pub.send(info_size=(24, 32))
        with pytest.raises(CameraError, match="image sizes disagree"):
            cam.read()
    finally:
        cam.close()
        pub.close()


def test_ros_camera_without_a_transform_says_which_frames_it_looked_for():
    from nvp_hri.errors import CameraError
    from nvp_hri.perception.cameras import build_camera

    pub = _Publisher("/t_notf")
    c, d, i = pub.topics
    cam = build_camera("ros", color_topic=c, depth_topic=d, info_topic=i, base_frame="no_such_base").open()
    try:
        assert wait_for(lambda: all(p.get_num_connections() for p in pub.pubs), 5.0)
        pub.send()
        with pytest.raises(CameraError, match="no TF from 'no_such_base' to the camera's 'cam'.*T_base_cam"):
            cam.read()
    finally:
        cam.close()
        pub.close()


# == the arm through its trajectory controller =======================================================
def _sealed_move(robot, dz=-0.08, dx=0.0):
    from nvp_hri.actions import Move, Plan
    from nvp_hri.safety.crosscheck import Verdict, approve
    from nvp_hri.scene import Scene

    here = robot.state().tcp
    plan = Plan((Move((here[0] + dx, here[1], here[2] + dz)),), 0.2)
    return approve(plan, Verdict(True), Scene((), 0.085), here), here


def test_stop_halts_the_arm_within_200_ms_with_an_empty_trajectory():
    from nvp_hri.robots.base import build_robot

    node = shared_sim_node()
    with build_robot("ros") as robot:
        checked, here = _sealed_move(robot, dx=0.15, dz=0.0)
        run = robot.start(checked)
        assert wait_for(lambda: math.dist(robot.state().tcp, here) > 0.02, 5.0)
        stops = node.stops
        robot.stop()
        result = run.wait(5)
        assert result is not None and result.stopped and not result.ok
        assert (result.standstill_wall - result.stop_requested_wall) <= 0.2
        assert wait_for(lambda: node.stops == stops + 1, 1.0)
        assert node.trajectory_log[-1][1] == 0  # the stop: a trajectory of no points
        at_rest = robot.state().tcp
        time.sleep(0.3)
        assert math.dist(robot.state().tcp, at_rest) < 1e-3  # and it stays where it stopped
        assert 0.02 < math.dist(at_rest, here) < 0.15
        robot.resume()
        back = _sealed_move(robot, dx=here[0] - at_rest[0], dz=here[2] - at_rest[2])[0]
        assert robot.execute(back).ok


def test_stale_joint_states_stop_the_arm_and_nothing_is_sent_after_the_fault():
    from nvp_hri.robots.base import build_robot

    node = shared_sim_node()
    with build_robot("ros") as robot:
        checked, here = _sealed_move(robot, dz=-0.1)
        run = robot.start(checked)
        assert wait_for(lambda: math.dist(robot.state().tcp, here) > 0.01, 5.0)
        node.publish_joint_states = False  # the controller's state stream stalls
        try:
            result = run.wait(5)
            assert not result.ok and "joint state" in result.failure and "ms old" in result.failure
            assert wait_for(lambda: node.trajectory_log[-1][1] == 0, 2.0)  # it sent the stop
            sent = len(node.trajectory_log)
            assert robot.fault is not None
        finally:
            node.publish_joint_states = True
        time.sleep(0.2)
        again = robot._execute(_sealed_move(robot, dz=0.1)[0])  # a second plan on the faulted connection
        assert not again.ok and "after a fault" in again.failure and len(node.trajectory_log) == sent
    with build_robot("ros") as robot:  # a new connection: the arm goes back up
        checked, _ = _sealed_move(robot, dz=here[2] - robot.state().tcp[2])
        assert robot.execute(checked).ok


# == end to end: sim-node and run as processes ======================================================
def _wiring_cell(tmp_path, scenario, seed):
    """The cell file of one command, with an operator who aims well (σ = 2°, not the study's 5°): the
    end-to-end tests are of the ROS wiring, run in real time beside other processes, not of pointing
    at a layout's borderline pair."""
    cell = cell_file(tmp_path, scenario, seed, max_commands=1)
    text = cell.read_text()
    assert "[sim]" in text
    cell.write_text(text.replace("[sim]", "[sim]\nsigma_deg = 2.0", 1))
    return cell


def _run_scenario(core, tmp_path, scenario, seed, record_topics=()):
    """sim-node + run on ``core``; (run's report, sim-node's judgement, the bag of ``record_topics``)."""
    cell = _wiring_cell(tmp_path, scenario, seed)
    env = core.env
    sim = nvp_hri("sim-node", "--config", cell, "--report", tmp_path / "sim.json", env=env,
                  stdout=subprocess.DEVNULL, stderr=open(tmp_path / "sim.err", "w"))
    rec = None
    if record_topics:
        rec = subprocess.Popen(["rosbag", "record", "-q", "-O", str(tmp_path / "seen.bag"), *record_topics], env=env,
                               stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        run = subprocess.run([*_cli(), "run", "--config", str(cell), "--quiet", "--json", str(tmp_path / "run.json")],
                             env=env, capture_output=True, text=True, timeout=180)
    finally:
        if rec is not None:
            time.sleep(0.5)
            interrupt(rec)
        interrupt(sim)
    assert (tmp_path / "run.json").exists(), run.stderr[-3000:]
    return json.loads((tmp_path / "run.json").read_text()), json.loads((tmp_path / "sim.json").read_text()), run


def _what_happened(report: dict, judged: dict) -> dict:
    """What a failed end-to-end run did: the locked targets, each command's result, and the sim's view."""
    return {"commands": [{"steps": [(st["action"], st.get("target")) for st in c["intent"]["steps"]],
                          "result": c.get("result"), "stop": c.get("stop_reason")} for c in report.get("commands", [])],
            "sim": {k: judged.get(k) for k in ("error", "corrections", "stops", "protective_stop", "trajectories")}}


def _cli():
    import sys

    return [sys.executable, "-m", "nvp_hri.cli"]


def _read_bag(path):
    import rosbag

    with rosbag.Bag(str(path)) as bag:
        return [(topic, msg) for topic, msg, _ in bag.read_messages()]


def test_s1_over_ros_picks_the_object_and_rviz_sees_gamma(roscore, tmp_path):
    report, judged, run = _run_scenario(roscore, tmp_path, "S1", 0, ["/nvp_hri/markers", "/nvp_hri/events",
                                                                     "/nvp_hri/view"])
    assert judged["success"], (judged["criteria"], _what_happened(report, judged), run.stderr[-3000:])
    assert report["commands"][0]["result"]["ok"] and judged["trajectories"] >= 2
    seen = _read_bag(tmp_path / "seen.bag")
    events = [json.loads(m.data) for t, m in seen if t == "/nvp_hri/events"]
    scene = next(e for e in events if e["kind"] == "scene")
    gamma = scene["data"]["gamma"]
    boxes = [mk for t, arr in seen if t == "/nvp_hri/markers" for mk in arr.markers if mk.ns == "gamma" and mk.action == 0]
    first = boxes[: len(gamma)]
    assert len(first) == len(gamma) and {mk.id for mk in first} == {o["index"] for o in gamma}
    assert all(mk.header.frame_id == "base_link" for mk in first)
    for mk in first:
        o = next(o for o in gamma if o["index"] == mk.id)
        green = mk.color.g > 0.7 and mk.color.r < 0.3
        assert green == o["graspable"], (o, mk.color)  # graspable green, obstacles grey
    labels = [mk for t, arr in seen if t == "/nvp_hri/markers" for mk in arr.markers if mk.ns == "labels" and mk.action == 0]
    assert {mk.text for mk in labels} >= {str(o["index"]) for o in gamma}
    kinds = {mk.ns for t, arr in seen if t == "/nvp_hri/markers" for mk in arr.markers if mk.action == 0}
    # RViz 1 takes DELETEALL as "every namespace": one would wipe Γ with each frame's ray.
    assert not any(mk.action == 3 for t, arr in seen if t == "/nvp_hri/markers" for mk in arr.markers)
    assert {"ray", "highlight", "locked", "path", "swept"} <= kinds, kinds
    pictures = [m for t, m in seen if t == "/nvp_hri/view"]
    assert pictures and pictures[0].encoding == "rgb8" and pictures[0].width == 640
    assert [e["kind"] for e in events].count("execution") == 1


def test_s3_over_ros_pours_into_the_bowl(roscore, tmp_path):
    report, judged, run = _run_scenario(roscore, tmp_path, "S3", 2)
    assert judged["success"], (judged["criteria"], _what_happened(report, judged), run.stderr[-3000:])
    assert report["commands"][0]["result"]["ok"]


def test_killing_roscore_mid_plan_stops_the_arm_and_nothing_more_is_sent(roscore, tmp_path):
    # Seed 4: its S1 object stands 0.36 m out, far from the operator. Seed 0's stands at 0.68 m, where the
    # approach passes close to the person's head box: under load the live skeleton leaned into it once
    # and the plan was rightly refused, so nothing ran for the test to cut off.
    cell = _wiring_cell(tmp_path, "S1", 4)
    env = roscore.env
    sim = nvp_hri("sim-node", "--config", cell, "--report", tmp_path / "sim.json", env=env,
                  stdout=subprocess.DEVNULL, stderr=open(tmp_path / "sim.err", "w"))
    run = subprocess.Popen([*_cli(), "run", "--config", str(cell), "--quiet", "--json", str(tmp_path / "run.json")],
                           env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        lines = []
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:
            line = run.stderr.readline()
            lines.append(line)
            if "executing" in line or not line:
                break
        assert any("executing" in x for x in lines), "".join(lines[-20:])
        time.sleep(0.8)  # the arm is on its way down
        killed_at = time.time()
        roscore.kill()
        rest = run.communicate(timeout=60)[1]
    finally:
        if run.poll() is None:
            interrupt(run)
        interrupt(sim)
    report = json.loads((tmp_path / "run.json").read_text())
    failure = report["commands"][0]["result"]["failure"]
    assert "ROS master is gone" in failure and "nothing more is sent" in failure, failure + rest[-2000:]
    log = json.loads((tmp_path / "sim.json").read_text())["trajectory_log"]
    assert any(n == 0 and t >= killed_at for t, n in log), log  # the stop reached the controller
    assert not any(n > 0 and t > killed_at + 0.5 for t, n in log), log  # no motion after the fault


def test_sim_node_starts_its_own_roscore_and_takes_it_down_on_ctrl_c(tmp_path):
    from nvp_hri.ros.runtime import free_port, master_alive

    uri = f"http://127.0.0.1:{free_port()}"
    env = dict(os.environ, ROS_MASTER_URI=uri, ROS_IP="127.0.0.1", ROS_LOG_DIR=str(tmp_path / "log"))
    sim = nvp_hri("sim-node", "--config", cell_file(tmp_path, "S1", 0), "--start-roscore", "--no-operator",
                  "--report", tmp_path / "sim.json", env=env, stdout=subprocess.DEVNULL,
                  stderr=open(tmp_path / "sim.err", "w"))
    try:
        assert wait_for(lambda: master_alive(uri=uri), 30.0), (tmp_path / "sim.err").read_text()

        def topics():
            out = subprocess.run(["rostopic", "list"], env=env, capture_output=True, text=True, timeout=20)
            return set(out.stdout.split())

        assert wait_for(lambda: {"/joint_states", "/camera/color/image_raw", "/tf_static"} <= topics(), 30.0, every=0.5)
        assert "/nvp_hri/skeleton" not in topics()  # --no-operator: another node plays the person
    finally:
        rc = interrupt(sim)
    assert rc == 0 and not master_alive(uri=uri)
    assert json.loads((tmp_path / "sim.json").read_text())["trajectories"] == 0
