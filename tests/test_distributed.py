"""The distributed form over Zenoh in ROS 2's rmw_zenoh format: what goes on the wire (key
expressions, attachments, liveliness tokens, CDR decoded by rosbags as the type it claims), what a
subscription drops, the robot node's own checks against a rogue plan, and the nodes as processes.

Everything runs on 127.0.0.1 with a router the test starts on a free port. No ROS 2 install is
available here: the format is checked against rmw_zenoh's design notes, the values the helper
research verified by hand (the attachment bytes, the RIHS01 hash of std_msgs/msg/String) and by
decoding with rosbags.
"""

from __future__ import annotations

import json
import socket
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest

zenoh = pytest.importorskip("zenoh", reason="the distributed nodes need Zenoh: pip install 'nvp-hri[distributed]'")
pytest.importorskip("rosbags", reason="the distributed nodes' CDR is rosbags': pip install 'nvp-hri[distributed]'")
pytest.importorskip("xxhash", reason="the publishers' GIDs: pip install 'nvp-hri[distributed]'")

from nvp_hri.distributed import topics, wire  # noqa: E402
from nvp_hri.distributed.bus import Bus, DistributedConfig, NodeWatch, Router  # noqa: E402
from nvp_hri.errors import ConfigError  # noqa: E402
from nvp_hri.geometry import CameraIntrinsics  # noqa: E402


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def net():
    """A router on a free port of 127.0.0.1 and the config that names it."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    config = DistributedConfig(router=(endpoint,))
    router = Router(endpoint, config)
    yield config
    router.close()


def wait_until(cond, timeout=5.0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if cond():
            return True
        time.sleep(0.02)
    return cond()


# -- the format ------------------------------------------------------------------------------------------
def test_key_expression_and_type_hash_are_rmw_zenohs():
    assert wire.type_hash("std_msgs/msg/String") == \
        "RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18"  # design.md's example
    key = wire.topic_key(0, "/camera/color/image_raw", "sensor_msgs/msg/Image")
    assert key == ("0/camera/color/image_raw/sensor_msgs::msg::dds_::Image_/"
                   "RIHS01_d31d41a9a4c4bc8eae9be757b0beed306564f7526c88ea6a4588fb9582527d47")
    assert wire.topic_key(7, "chatter", "std_msgs/msg/String").startswith("7/chatter/std_msgs::msg::dds_::String_/")
    for bad in ("", "/", "a//b", "a/*", "a b"):
        with pytest.raises(wire.WireError):
            wire.topic_name(bad)


def test_attachment_bytes():
    att = wire.Attachment(1, 2, bytes(range(16)))
    assert att.encode().hex() == "0100000000000000" "0200000000000000" "10" "000102030405060708090a0b0c0d0e0f"
    assert wire.Attachment.decode(att.encode()) == att
    with pytest.raises(wire.WireError):
        wire.Attachment.decode(att.encode()[:-1])
    with pytest.raises(wire.WireError):  # the pre-2025 format with string labels is not this one
        wire.Attachment.decode(b"\x0fsequence_number" + att.encode())


def test_liveliness_tokens_round_trip():
    zid = "aac3178e146ba6f1fc6e6a4085e77f21"
    node = wire.Entity(0, zid, 0, 0, "NN", "", "cam_node")
    assert wire.liveliness_key(node) == f"@ros2_lv/0/{zid}/0/0/NN/%/%/cam_node"
    pub = wire.Entity(0, zid, 0, 1, "MP", "", "cam_node", topic="/camera/color/image_raw",
                      typename="sensor_msgs/msg/Image", qos="::,10:,:,:,,")
    key = wire.liveliness_key(pub)
    assert key == (f"@ros2_lv/0/{zid}/0/1/MP/%/%/cam_node/%camera%color%image_raw/sensor_msgs::msg::dds_::Image_/"
                   "RIHS01_d31d41a9a4c4bc8eae9be757b0beed306564f7526c88ea6a4588fb9582527d47/::,10:,:,:,,")
    back = wire.parse_liveliness_key(key)
    assert (back.kind, back.topic, back.typename, back.node_name, back.namespace) == \
        ("MP", "/camera/color/image_raw", "sensor_msgs/msg/Image", "cam_node", "")
    assert wire.parse_liveliness_key(wire.liveliness_key(node)) == node
    for bad in ("@ros2_lv/0/z/0/0/NN/%/%", "x/0/z/0/0/NN/%/%/n", "@ros2_lv/a/z/0/0/NN/%/%/n"):
        with pytest.raises(wire.WireError):
            wire.parse_liveliness_key(bad)
    assert len(wire.gid_of(key)) == 16 and wire.gid_of(key) != wire.gid_of(key + "x")


def _messages():
    K = CameraIntrinsics(64, 48, 50.0, 51.0, 32.0, 24.0)
    rgb = np.random.default_rng(0).integers(0, 255, (48, 64, 3), dtype=np.uint8)
    depth = np.full((48, 64), 0.734, np.float32)
    T = np.eye(4)
    T[:3, 3] = (1.0, 0.2, 0.5)
    return K, rgb, depth, T, {
        "sensor_msgs/msg/Image": wire.image(rgb, "rgb8", 12.5, topics.OPTICAL_FRAME),
        "sensor_msgs/msg/CameraInfo": wire.camera_info(K, (0.1, -0.05, 0.0, 0.0, 0.01), 12.5, topics.OPTICAL_FRAME),
        "tf2_msgs/msg/TFMessage": wire.tf_message(T, topics.BASE_FRAME, topics.OPTICAL_FRAME, 12.5),
        "std_msgs/msg/String": wire.string('{"a": 1}'),
        "sensor_msgs/msg/JointState": wire.joint_state(["a", "b"], [0.1, 0.2], [0.0, 0.0], 12.5),
    }


def test_every_message_decodes_with_rosbags_as_its_type():
    from rosbags.typesys import Stores, get_typestore

    from nvp_hri.ros.convert import camera_info_to_intrinsics, image_to_depth, image_to_rgb

    K, rgb, depth, T, msgs = _messages()
    store = get_typestore(Stores.ROS2_JAZZY)  # a fresh typestore, not the one that wrote them
    for typename, msg in msgs.items():
        raw = wire.encode(msg, typename)
        assert raw[:4] == b"\x00\x01\x00\x00"  # little-endian CDR's encapsulation header
        back = store.deserialize_cdr(raw, typename)
        assert type(back).__name__ == typename.replace("/", "__")
    img = store.deserialize_cdr(wire.encode(msgs["sensor_msgs/msg/Image"], "sensor_msgs/msg/Image"), "sensor_msgs/msg/Image")
    assert np.array_equal(image_to_rgb(img), rgb) and wire.stamp_seconds(img.header.stamp) == pytest.approx(12.5)
    d = wire.image(wire.depth_mm(depth), "16UC1", 0.0, "x")
    assert image_to_depth(store.deserialize_cdr(wire.encode(d, "sensor_msgs/msg/Image"), "sensor_msgs/msg/Image")) \
        == pytest.approx(depth, abs=5e-4)
    info = store.deserialize_cdr(wire.encode(msgs["sensor_msgs/msg/CameraInfo"], "sensor_msgs/msg/CameraInfo"),
                                 "sensor_msgs/msg/CameraInfo")
    intr, dist = camera_info_to_intrinsics(info)
    assert (intr.fx, intr.fy, intr.cx, intr.cy) == (50.0, 51.0, 32.0, 24.0) and dist[:2] == (0.1, -0.05)
    tf = store.deserialize_cdr(wire.encode(msgs["tf2_msgs/msg/TFMessage"], "tf2_msgs/msg/TFMessage"),
                               "tf2_msgs/msg/TFMessage")
    assert wire.tf_matrix(tf, topics.BASE_FRAME, topics.OPTICAL_FRAME) == pytest.approx(T)
    with pytest.raises(wire.WireError):
        wire.decode(b"\x00\x01\x00\x00\x05", "sensor_msgs/msg/Image")


def test_config_table_is_checked():
    c = DistributedConfig.from_table({"router": "tcp/10.0.0.2:7447", "domain_id": 3, "frame_max_age_s": 0.2})
    assert c.router == ("tcp/10.0.0.2:7447",) and c.domain_id == 3 and c.listen == ("tcp/127.0.0.1:0",)
    for bad in ({"router": 5}, {"domain_id": 300}, {"frame_max_age_s": -1}, {"nodes": 1}, {"shared_memory": "yes"}):
        with pytest.raises(ConfigError):
            DistributedConfig.from_table(bad)
    with pytest.raises(ConfigError):
        DistributedConfig.from_table([1])


# -- the bus -----------------------------------------------------------------------------------------------
def test_samples_carry_the_format_and_duplicates_and_bad_samples_are_dropped(net):
    with Bus("nvp_hri_test_a", net) as a, Bus("nvp_hri_test_b", net) as b:
        raw_samples = []
        key = wire.topic_key(0, "/t", "std_msgs/msg/String")
        raw_sub = b.session.declare_subscriber(key, lambda s: raw_samples.append(
            (bytes(s.payload.to_bytes()), bytes(s.attachment.to_bytes()) if s.attachment is not None else None)))
        got = []
        sub = b.subscribe("/t", "std_msgs/msg/String", lambda m, att, r: got.append((m.data, att.sequence_number)))
        tokens = []
        b.session.liveliness().declare_subscriber("@ros2_lv/0/**", lambda s: tokens.append(str(s.key_expr)), history=True)
        pub = a.publisher("/t", "std_msgs/msg/String")
        assert wait_until(lambda: any("/MP/" in t and "%t/" in t for t in tokens))
        time.sleep(0.2)
        for k in range(3):
            pub.publish(wire.string(f"m{k}"))
        assert wait_until(lambda: len(got) == 3)
        assert got == [("m0", 1), ("m1", 2), ("m2", 3)]
        payload, att = raw_samples[0]
        assert wire.decode(payload, "std_msgs/msg/String").data == "m0"
        a_att = wire.Attachment.decode(att)
        assert a_att.gid == pub.gid and abs(a_att.source_time - time.time()) < 5
        # the publisher's token names it as rmw_zenoh would, and its GID is that token's hash
        mp = [t for t in tokens if "/MP/" in t and "%t/" in t][0]
        assert wire.gid_of(mp) == pub.gid and wire.parse_liveliness_key(mp).node_name == "nvp_hri_test_a"
        # replayed (same sequence number), out of order, without an attachment, not CDR: dropped
        raw = a.session.declare_publisher(key)
        raw.put(wire.encode(wire.string("replay"), "std_msgs/msg/String"),
                attachment=wire.Attachment(2, time.time_ns(), pub.gid).encode())
        raw.put(wire.encode(wire.string("no attachment"), "std_msgs/msg/String"))
        raw.put(b"\x00\x01\x00\x00\xff", attachment=wire.Attachment(1, time.time_ns(), bytes(16)).encode())
        assert wait_until(lambda: sub.duplicates == 1 and sub.bad == 2)
        assert [g[0] for g in got] == ["m0", "m1", "m2"]
        raw.undeclare()
        raw_sub.undeclare()


def _certificates(folder, names):
    """A CA and, for each name, a certificate of that common name (localhost, 127.0.0.1) signed by
    it; plus one CA-less self-signed 'other' certificate."""
    import shutil
    import subprocess

    if not shutil.which("openssl"):
        pytest.skip("openssl makes the test's certificates: apt-get install openssl")

    def run(*args):
        subprocess.run(["openssl", *args], cwd=folder, check=True, capture_output=True)

    run("req", "-x509", "-newkey", "rsa:2048", "-nodes", "-keyout", "ca.key", "-out", "ca.pem", "-days", "1",
        "-subj", "/CN=nvp-hri test CA")
    (folder / "ext.cnf").write_text("subjectAltName=DNS:localhost,IP:127.0.0.1\n")
    for name in names:
        run("req", "-newkey", "rsa:2048", "-nodes", "-keyout", f"{name}.key", "-out", f"{name}.csr", "-subj", f"/CN={name}")
        run("x509", "-req", "-in", f"{name}.csr", "-CA", "ca.pem", "-CAkey", "ca.key", "-CAcreateserial", "-out",
            f"{name}.pem", "-days", "1", "-extfile", "ext.cnf")
    run("req", "-x509", "-newkey", "rsa:2048", "-nodes", "-keyout", "other.key", "-out", "other.pem", "-days", "1",
        "-subj", "/CN=someone else")


def _tls(folder, name, ca="ca.pem"):
    return {"root_ca_certificate": str(folder / ca), "listen_certificate": str(folder / f"{name}.pem"),
            "listen_private_key": str(folder / f"{name}.key"), "connect_certificate": str(folder / f"{name}.pem"),
            "connect_private_key": str(folder / f"{name}.key"), "enable_mtls": True}


def test_nodes_on_tls_endpoints_talk_and_a_peer_without_the_ca_does_not_join(tmp_path):
    """The multi-host setup of docs/distributed.md on one host: a router and peers on tls/ endpoints
    with mutual TLS and a CA the test makes; a peer that does not trust the CA hears nothing; with
    [distributed.access_control] a node takes no plan from a certificate the policy does not allow."""
    _certificates(tmp_path, ["router", "planner", "robot", "rogue"])
    endpoint = f"tls/localhost:{free_port()}"
    table = {"router": endpoint, "listen": "tls/localhost:0"}
    with pytest.raises(ConfigError, match="distributed.tls"):
        DistributedConfig.from_table({**table, "tls": {"no_such_setting": "x"}}).zenoh_config()
    with pytest.raises(ConfigError, match="distributed.access_control"):
        DistributedConfig.from_table({**table, "access_control": {"enabled": "very"}}).zenoh_config()
    plans_only_from_the_planner = {
        "enabled": True, "default_permission": "allow",
        "rules": [{"id": "no-plans", "messages": ["put"], "flows": ["ingress"], "permission": "deny",
                   "key_exprs": ["*/nvp_hri/plan/**"]}],
        "subjects": [{"id": "not-the-planner", "cert_common_names": ["rogue"]}],
        "policies": [{"rules": ["no-plans"], "subjects": ["not-the-planner"]}]}
    router = Router(endpoint, DistributedConfig.from_table({**table, "tls": _tls(tmp_path, "router")}))
    try:
        robot_cfg = DistributedConfig.from_table({**table, "tls": _tls(tmp_path, "robot"),
                                                  "access_control": plans_only_from_the_planner})
        with Bus("nvp_hri_robot", robot_cfg) as robot, \
                Bus("nvp_hri_planner", DistributedConfig.from_table({**table, "tls": _tls(tmp_path, "planner")})) as planner, \
                Bus("nvp_hri_rogue", DistributedConfig.from_table({**table, "tls": _tls(tmp_path, "rogue")})) as rogue, \
                Bus("nvp_hri_c", DistributedConfig.from_table({**table, "tls": _tls(tmp_path, "rogue", "other.pem")})) as c:
            plans, overheard, rogue_heard = [], [], []
            robot.subscribe(topics.PLAN.name, topics.PLAN.typename, lambda m, att, r: plans.append(m.data))
            c.subscribe(topics.PLAN.name, topics.PLAN.typename, lambda m, att, r: overheard.append(m.data))
            rogue.subscribe("/t", "std_msgs/msg/String", lambda m, att, r: rogue_heard.append(m.data))
            ours, theirs = (b.publisher(topics.PLAN.name, topics.PLAN.typename) for b in (planner, rogue))
            chatter = planner.publisher("/t", "std_msgs/msg/String")
            assert wait_until(lambda: (ours.publish(wire.string("plan")), bool(plans))[1], 10.0)
            assert wait_until(lambda: (chatter.publish(wire.string("hi")), bool(rogue_heard))[1], 10.0)
            for _ in range(5):
                theirs.publish(wire.string("rogue plan"))
                time.sleep(0.05)
            time.sleep(0.5)
            assert set(plans) == {"plan"}  # the rogue's certificate may talk, not put plans
            assert overheard == []  # no trust in the CA, no way in
    finally:
        router.close()


def test_a_node_that_leaves_is_seen(net):
    with Bus("nvp_hri_watcher", net) as w:
        changes = []
        watch = NodeWatch(w, lambda name, alive: changes.append((name, alive)))
        other = Bus("nvp_hri_camera", net)
        assert wait_until(lambda: watch.alive("nvp_hri_camera"))
        other.close()
        assert wait_until(lambda: not watch.alive("nvp_hri_camera"))
        assert ("nvp_hri_camera", True) in changes and changes[-1] == ("nvp_hri_camera", False)
        assert watch.seen("nvp_hri_camera")


def test_camera_frames_cross_with_their_calibration(net):
    from nvp_hri.distributed.remote import SOURCE_STAMPS, ZenohCamera
    from nvp_hri.errors import FrameTimeout, StaleFrame
    from nvp_hri.perception.frame import RGBDFrame

    K, rgb, depth, T, _ = _messages()
    frame = RGBDFrame(rgb, depth, K, T, 0.0, (0.1, -0.05, 0.0, 0.0, 0.01))
    with Bus("nvp_hri_camera", net) as a, Bus("nvp_hri_planner", net) as b:
        cam = ZenohCamera(b, timeout_s=0.3).open()
        with pytest.raises(FrameTimeout, match="no new frame"):
            cam.read()
        pubs = {k: a.publisher(t.name, t.typename, t.qos) for k, t in
                (("color", topics.COLOR), ("depth", topics.DEPTH), ("info", topics.CAMERA_INFO), ("tf", topics.TF_STATIC))}
        time.sleep(0.3)

        def send(stamp):
            pubs["tf"].publish(wire.tf_message(T, topics.BASE_FRAME, topics.OPTICAL_FRAME, stamp))
            pubs["color"].publish(wire.image(rgb, "rgb8", stamp, topics.OPTICAL_FRAME))
            pubs["depth"].publish(wire.image(wire.depth_mm(depth), "16UC1", stamp, topics.OPTICAL_FRAME))
            pubs["info"].publish(wire.camera_info(K, frame.distortion, stamp, topics.OPTICAL_FRAME))

        cam.timeout_s = 3.0
        send(time.time() - 5.0)  # captured 5 s ago: refused
        with pytest.raises(StaleFrame, match="old"):
            cam.read()
        now = time.time()
        send(now)
        got = cam.read()
        assert np.array_equal(got.rgb, rgb) and got.depth == pytest.approx(depth, abs=5e-4)
        assert got.T_base_cam == pytest.approx(T) and got.distortion[:2] == (0.1, -0.05)
        assert SOURCE_STAMPS[got] == pytest.approx(now, abs=1e-6)
        send(now - 0.01)  # older than the frame already read: out of order, never given out
        with pytest.raises(FrameTimeout):
            cam.read_watch()
        cam.close()


# -- the robot node trusts nothing on the wire -----------------------------------------------------------
def _sim_cell(tmp_path, router: str, scenario: str = "S1", realtime: float = 4.0, nodes=None):
    text = (Path(__file__).resolve().parents[1] / "examples" / "cell-distributed.toml").read_text()
    text += "node_timeout_s = 90.0\n"  # five Python processes starting at once on a busy 2-core machine
    if nodes is not None:
        text += f"nodes = {json.dumps(list(nodes))}\n"
    text = text.replace('router = "tcp/127.0.0.1:7447"', f'router = "{router}"')
    text = text.replace('scenario = "S1"', f'scenario = "{scenario}"').replace("realtime = 1.0 ", f"realtime = {realtime} ")
    # An operator who aims well (σ = 2°, not the study's 5°), as in the ROS end-to-end tests: these test
    # the wiring of five processes on a busy 2-core machine, not pointing at a layout's borderline pair.
    assert "[sim]\n" in text
    text = text.replace("[sim]\n", "[sim]\nsigma_deg = 2.0\n", 1)
    path = tmp_path / f"cell-{scenario}.toml"
    path.write_text(text)
    from nvp_hri.config import load_cell

    return path, load_cell(path)


def test_a_rogue_plan_through_an_obstacle_is_refused_and_nothing_moves(net, tmp_path):
    import threading

    from nvp_hri.distributed.nodes import RobotNode
    from nvp_hri.scene import Scene, SceneObject

    _, cell = _sim_cell(tmp_path, net.router[0])
    node = RobotNode(cell, log=None).start()
    stop = threading.Event()
    runner = threading.Thread(target=node.run, args=(stop,), daemon=True)
    runner.start()
    try:
        with Bus("nvp_hri_rogue", net) as rogue:
            scenes = rogue.publisher(topics.SCENE.name, topics.SCENE.typename)
            plans = rogue.publisher(topics.PLAN.name, topics.PLAN.typename)
            results = rogue.subscribe(topics.EXECUTION.name, topics.EXECUTION.typename)
            time.sleep(0.5)
            q0 = np.array(node.robot.state().joints)
            # a wide box standing on the table between home and the goal
            wall = SceneObject(0, np.array([0.45, 0.0, 0.15]), np.array([0.08, 0.6, 0.3]), False)
            scene = Scene((wall,), 0.085, table_height=0.0)
            scenes.publish(wire.string(json.dumps({"scene_id": "s1", "stamp": time.time(), "scene": scene.to_dict()})))
            through = {"planner": "rogue", "safe_height": 0.1, "carried": None, "scene_summary": {},
                       "steps": [{"action": "move", "position": [0.65, 0.0, 0.12]}]}
            plans.publish(wire.string(json.dumps({"id": "r1", "scene_id": "s1", "plan": through})))
            got = results.wait(0, 10.0)
            assert got is not None, "the robot node never answered"
            answer = json.loads(got[0].data)
            assert answer["id"] == "r1" and answer["ok"] is False and "cross-check" in answer["refused"]
            # a plan naming a scene the node never received, and one that is not a plan at all
            plans.publish(wire.string(json.dumps({"id": "r2", "scene_id": "forged", "plan": through})))
            plans.publish(wire.string('{"id": "r3", "plan": {"steps": "rm -rf"}}'))
            assert wait_until(lambda: len(node.refused) == 3, 10.0)
            assert "names scene 'forged'" in node.refused[1] and "not a plan request" in node.refused[2]
            node._busy = "another plan"  # a plan arriving during a motion is refused, not queued
            plans.publish(wire.string(json.dumps({"id": "r4", "scene_id": "s1", "plan": through})))
            assert wait_until(lambda: len(node.refused) == 4, 10.0) and "busy with plan" in node.refused[3]
            node._busy = None
            assert np.abs(np.array(node.robot.state().joints) - q0).max() < 1e-9  # nothing moved
            assert node.executed == 0
    finally:
        stop.set()
        runner.join(10)
        node.close()


# -- the nodes as processes --------------------------------------------------------------------------------
def _node(path, kind, *extra):
    import subprocess
    import sys

    return subprocess.Popen([sys.executable, "-m", "nvp_hri.cli", "node", kind, "--config", str(path), *extra],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _type_of(key: str) -> str:
    """The ROS 2 type a key expression claims (``.../pkg::msg::dds_::Name_/RIHS01_...``)."""
    dds = key.split("/")[-2]
    pkg, kind, _, name = dds.split("::")
    return f"{pkg}/{kind}/{name[:-1]}"


@pytest.mark.parametrize("scenario", ["S1", "S3"])
def test_a_scenario_succeeds_with_the_stages_as_five_processes(tmp_path, scenario):
    """Camera, posture (the simulated operator), perception, robot and planner as processes on
    127.0.0.1 (and the router); the planner's loop ends with the scenario's command, the robot node
    judges the run. Every sample any node put on the network decodes with a fresh rosbags typestore
    as the type its key expression claims, carries an rmw_zenoh attachment whose GID is the hash of
    a publisher's liveliness token, and every token is in rmw_zenoh's format."""
    import signal

    from rosbags.typesys import Stores, get_typestore

    endpoint = f"tcp/127.0.0.1:{free_port()}"
    path, cell = _sim_cell(tmp_path, endpoint, scenario, nodes=["camera", "posture", "perception", "robot"])
    procs = [_node(path, "router")]
    try:
        time.sleep(0.5)
        samples, tokens = [], set()
        probe = zenoh.open(cell.distributed.zenoh_config())
        probe.declare_subscriber("0/**", lambda s: samples.append(
            (str(s.key_expr), bytes(s.payload.to_bytes()), None if s.attachment is None else bytes(s.attachment.to_bytes()))))
        probe.liveliness().declare_subscriber("@ros2_lv/0/**", lambda s: tokens.add(str(s.key_expr)), history=True)
        reports = {k: tmp_path / f"{k}-{scenario}.json" for k in ("camera", "posture", "perception", "robot")}
        procs += [_node(path, k, "--report", str(reports[k])) for k in reports]
        planner = _node(path, "planner", "--report", str(tmp_path / "planner.json"))
        try:
            out, err = planner.communicate(timeout=150)
        except subprocess.TimeoutExpired:
            planner.kill()
            out, err = planner.communicate()
            pytest.fail(f"the planner node did not finish in 150 s:\n{err[-3000:]}")
        assert planner.returncode == 0, err[-3000:]
        report = json.loads(out)["report"]
        assert report["ok"] and len(report["commands"]) == 1, err[-3000:]
        for p in procs[1:]:
            p.send_signal(signal.SIGTERM)
        for p in procs[1:]:
            p.communicate(timeout=30)
        probe.close()
        robot = json.loads(reports["robot"].read_text())
        assert robot["success"], robot["criteria"]
        assert robot["executed"] == 1 and robot["refused"] == []
        assert json.loads(reports["camera"].read_text())["published"] > 10
        assert json.loads(reports["perception"].read_text())["segmented"] == 1
        # the wire
        store = get_typestore(Stores.ROS2_JAZZY)
        entities = [wire.parse_liveliness_key(t) for t in tokens]  # each parses, or this raises
        nodes = {e.node_name for e in entities if e.is_node}
        assert {"nvp_hri_camera", "nvp_hri_posture", "nvp_hri_perception", "nvp_hri_robot", "nvp_hri_planner"} <= nodes
        gids = {wire.gid_of(t) for t in tokens if "/MP/" in t}
        seen_types = set()
        for key, payload, att in samples:
            typename = _type_of(key)
            assert key == wire.topic_key(0, "/" + key.split("/", 1)[1].rsplit("/", 2)[0], typename)
            msg = store.deserialize_cdr(payload, typename)
            assert type(msg).__name__ == typename.replace("/", "__")
            assert att is not None and wire.Attachment.decode(att).gid in gids
            seen_types.add(typename)
        assert {"sensor_msgs/msg/Image", "sensor_msgs/msg/CameraInfo", "tf2_msgs/msg/TFMessage", "std_msgs/msg/String",
                "sensor_msgs/msg/JointState"} <= seen_types
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
                p.communicate()


def test_killing_the_perception_node_holds_the_arm_and_its_restart_lets_the_next_command_run(tmp_path):
    """'throw': pick A, then throw it. The perception node is killed once the pick has run (before
    the loop asks it for the next scene): the planner says it is waiting and why, the view shows
    it, the robot node holds still (a plan sent now is refused, nothing moves); the node is started
    again and the second command runs."""
    killed = "perception"
    import signal

    endpoint = f"tcp/127.0.0.1:{free_port()}"
    path, cell = _sim_cell(tmp_path, endpoint, "throw", nodes=["camera", "posture", "perception", "robot"])
    procs = {"router": _node(path, "router")}
    try:
        time.sleep(0.5)
        with Bus("probe", cell.distributed) as probe:
            results = probe.subscribe(topics.EXECUTION.name, topics.EXECUTION.typename)
            states = probe.subscribe(topics.ROBOT_STATE.name, topics.ROBOT_STATE.typename)
            events = []
            probe.subscribe(topics.EVENTS.name, topics.EVENTS.typename, lambda m, a, r: events.append(json.loads(m.data)))
            plans = probe.publisher(topics.PLAN.name, topics.PLAN.typename)
            report = tmp_path / "robot.json"
            markers = []
            probe.subscribe(topics.MARKERS.name, topics.MARKERS.typename, lambda m, a, r: markers.append(m))
            for k in ("camera", "posture", "perception", "view"):
                procs[k] = _node(path, k)
            procs["robot"] = _node(path, "robot", "--report", str(report))
            procs["planner"] = _node(path, "planner")
            first = results.wait(0, 120.0)
            assert first is not None and json.loads(first[0].data)["ok"], "the pick never ran"
            procs[killed].kill()
            procs[killed].communicate()
            assert wait_until(lambda: any(e["kind"] == "waiting" for e in events), 30.0), [e["kind"] for e in events][-10:]
            why = next(e for e in events if e["kind"] == "waiting")["data"]["reason"]
            assert f"{killed} node" in why
            # the view says why (RViz 2's status line)
            assert wait_until(lambda: any(mk.ns == "status" and f"{killed} node" in mk.text
                                          for arr in markers for mk in arr.markers), 10.0)
            assert wait_until(lambda: f"nvp_hri_{killed}" in (json.loads(states.latest()[0].data)["holding_still"] or ""))
            q_held = json.loads(states.latest()[0].data)["joints"]
            plans.publish(wire.string(json.dumps({"id": "while-gone", "scene_id": None, "plan": {
                "planner": "x", "safe_height": 0.2, "steps": [{"action": "home"}]}})))
            refused = results.wait(first[1].sequence_number, 10.0)
            answer = json.loads(refused[0].data)
            assert answer["id"] == "while-gone" and "holding still" in answer["refused"]
            time.sleep(1.0)
            assert np.abs(np.array(json.loads(states.latest()[0].data)["joints"]) - q_held).max() < 1e-6
            procs[killed] = _node(path, killed)  # back: the session goes on
            try:
                out, err = procs["planner"].communicate(timeout=120)
            except subprocess.TimeoutExpired:
                procs["planner"].kill()
                restarted = procs[killed]
                restarted.kill()
                pytest.fail("the planner did not finish after the restart:\n" + procs["planner"].communicate()[1][-3000:]
                            + f"\nthe restarted {killed} node:\n" + restarted.communicate()[1][-2000:])
            assert procs["planner"].returncode == 0, err[-3000:]
            loop = json.loads(out)["report"]
            assert len(loop["commands"]) == 2 and all(c["result"]["ok"] for c in loop["commands"]), err[-3000:]
        for k in ("camera", "posture", "perception", "robot", "view"):
            procs[k].send_signal(signal.SIGTERM)
        for k in ("camera", "posture", "perception", "robot", "view"):
            procs[k].communicate(timeout=30)
        gamma = [mk for arr in markers for mk in arr.markers if mk.ns == "gamma"]
        assert gamma and all(mk.header.frame_id == "base_link" and mk.type == 1 for mk in gamma)
        assert any(mk.ns == "path" and len(mk.points) >= 2 for arr in markers for mk in arr.markers)
        judged = json.loads(report.read_text())
        assert judged["success"], judged["criteria"]
    finally:
        for p in procs.values():
            if p.poll() is None:
                p.kill()
                p.communicate()


def test_no_frame_while_the_camera_node_is_gone_is_stage_unavailable(net):
    from nvp_hri.distributed.remote import ZenohCamera
    from nvp_hri.errors import FrameTimeout, StageUnavailable

    with Bus("nvp_hri_planner", net) as b:
        watch = NodeWatch(b)
        with pytest.raises(StageUnavailable, match="camera node is gone"):
            ZenohCamera(b, timeout_s=0.3, watch=watch).open().read()
        with Bus("nvp_hri_camera", net):  # there, but silent: a timeout, not a lost node
            assert wait_until(lambda: watch.alive("nvp_hri_camera"))
            with pytest.raises(FrameTimeout):
                ZenohCamera(b, timeout_s=0.3, watch=watch).open().read()
