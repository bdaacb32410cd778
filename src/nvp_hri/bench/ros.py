"""``nvp-hri bench --only ros``: what ROS 1 adds, on a roscore of the bench's own (127.0.0.1).

``nvp-hri sim-node`` runs as its own process (its camera publishing 640×480 at 30 FPS, its
trajectory controller and joint states at 100 Hz); this process is the nvp-hri node, as in
``nvp-hri run --config examples/cell-ros.toml``.

* **camera topic → frame**: the age of each frame when :class:`~nvp_hri.perception.cameras.ros.RosCamera`
  hands it over (ROS time − the header stamp: serialisation, TCPROS on loopback, deserialisation, the
  approximate-time pairing, our conversion to an ``RGBDFrame``); beside it, our conversion alone.
  Goal: adds ≤ 5 ms to the pointing loop.
* **markers per frame**: building and publishing the per-frame MarkerArray (ray, highlight, locked).
* **finish word → first trajectory message**: through the whole loop on ROS (camera, skeleton and
  utterance topics, plan, cross-check, ``robot = "ros"``), S1 seeds; cold is the process's first
  command. Goal ≤ 250 ms cold.
* **stop → standstill** in sim-node: ``stop()`` mid-motion until the joint states stand still. Goal ≤ 200 ms.
"""

from __future__ import annotations

import sys
import time

SECTION = "ros"
GOALS_MS = {"topic_to_frame": 5.0, "finish_to_first_trajectory_cold": 250.0, "stop_to_standstill": 200.0}


def add_arguments(parser) -> None:
    parser.add_argument("--ros-frames", type=int, default=150, help="ros section: camera frames read (default 150)")
    parser.add_argument("--ros-runs", type=int, default=2, help="ros section: S1 runs through the loop (default 2)")


def _sim_node(cell, env, camera_rate: float):
    import subprocess

    return subprocess.Popen([sys.executable, "-m", "nvp_hri.cli", "sim-node", "--config", str(cell),
                             "--camera-rate", str(camera_rate)], env=env, stdin=subprocess.DEVNULL,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)


def _stop(proc) -> None:
    import os
    import signal
    import subprocess

    if proc.poll() is None:
        os.killpg(proc.pid, signal.SIGINT)
        try:
            proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)


CELL = """[backends]
camera = "ros"
pose = "ros"
asr = "ros"
robot = "ros"
tts = "none"

[sim]
scenario = "{scenario}"
seed = {seed}
realtime = 1.0

[live]
max_commands = {max_commands}
camera_timeout_s = 1.5
"""


def _cell(folder, scenario: str, seed: int, max_commands: int = 1):
    """A cell file of ROS backends for the bench's loop and for sim-node's ``[sim]``."""
    from pathlib import Path

    path = Path(folder) / f"cell-ros-{scenario}-{seed}.toml"
    path.write_text(CELL.format(scenario=scenario, seed=seed, max_commands=max_commands))
    return path


def run(args) -> dict:
    import tempfile

    from ..ros.runtime import Roscore, ros_available
    from .core import summary

    why = ros_available()
    if why is not None:
        print(f"ros: skipped: {why}", file=sys.stderr)
        return {"skipped": why}
    print("ros: a roscore, nvp-hri sim-node as a process, this process as the nvp-hri node ...", file=sys.stderr,
          flush=True)
    with tempfile.TemporaryDirectory() as tmp, Roscore(log_dir=tmp) as core:
        out = {"frames": _frames(tmp, core, max(10, args.ros_frames)),
               "loop": _loop(tmp, core, max(1, args.ros_runs)),
               "goals_ms": GOALS_MS}
    out["frames"] = {k: summary(v) if isinstance(v, list) else v for k, v in out["frames"].items()}
    out["loop"] = {k: summary(v) if isinstance(v, list) else v for k, v in out["loop"].items()}
    print(markdown(out))
    return out


def _frames(tmp, core, n: int) -> dict:
    """Camera topic → frame, our conversion alone, and the per-frame markers."""
    import numpy as np

    from ..feedback.ros_markers import RosFeedback
    from ..perception.cameras.ros import RosCamera
    from ..posture.pointing import PointingRay
    from ..ros.convert import camera_info_to_intrinsics, check_sizes, image_to_depth, image_to_rgb
    from ..ros.runtime import import_rospy

    sim = _sim_node(_cell(tmp, "S1", 0), core.env, camera_rate=30.0)
    ages, transport, convert, markers, intervals = [], [], [], [], []
    try:
        cam = RosCamera(timeout_s=20.0).open()
        try:
            cam.read()  # the first frame waits for the sim-node to come up
            cam.timeout_s = 2.0
            last = None
            for _ in range(n):
                cam.read()
                ages.append(cam.last_latency_ms)
                transport.append(cam.last_transport_ms)
                now = time.perf_counter()
                if last is not None:
                    intervals.append((now - last) * 1000)
                last = now
            # Our own share: the conversion of one triple, timed on messages taken off the topics.
            rospy = import_rospy()
            from sensor_msgs.msg import CameraInfo, Image

            c, d, i = (rospy.wait_for_message(t, k, timeout=5.0) for t, k in zip(cam.topics, (Image, Image, CameraInfo)))
            for _ in range(30):
                t0 = time.perf_counter()
                rgb, dep = image_to_rgb(c), image_to_depth(d)
                intr, _ = camera_info_to_intrinsics(i)
                check_sizes(rgb, dep, intr, cam.topics)
                convert.append((time.perf_counter() - t0) * 1000)
            view = RosFeedback(pictures=False)
            ray = PointingRay(np.array([1.0, 0.2, 0.3]), np.array([-0.8, -0.2, -0.56]) / np.linalg.norm([-0.8, -0.2, -0.56]),
                              np.zeros(3), np.zeros(3))
            for _ in range(100):
                t0 = time.perf_counter()
                view.markers.publish(view.frame_markers(ray, None))
                markers.append((time.perf_counter() - t0) * 1000)
            view.close()
        finally:
            cam.close()
    finally:
        _stop(sim)
    return {"topic_to_frame_ms": ages, "topic_to_pairing_ms": transport, "convert_ms": convert, "markers_per_frame_ms": markers,
            "frame_interval_ms": intervals, "frames": n}


def _loop(tmp, core, runs: int) -> dict:
    """Finish word → first trajectory message through the loop on ROS; stop → standstill in sim-node."""
    import math

    from ..actions import Move, Plan
    from ..app.run import build_loop
    from ..config import load_cell
    from ..feedback.ros_markers import RosFeedback
    from ..robots.ros import RosRobot
    from ..safety.crosscheck import Verdict, approve
    from ..safety.motion import ToolPose
    from ..scene import Scene

    firsts, stops, ok = [], [], 0
    for seed in range(runs):
        cell = _cell(tmp, "S1", seed)
        sim = _sim_node(cell, core.env, camera_rate=15.0)
        try:
            times: list[float] = []

            def collect(event, times=times):
                if event.kind == "execution" and event.data.get("finish_to_first_command_ms") is not None:
                    times.append(float(event.data["finish_to_first_command_ms"]))

            view = RosFeedback()
            try:
                loop = build_loop(load_cell(cell), log=_Quiet(), observers=[collect, view])
                report = loop.run()
            finally:
                view.close()
            ok += int(report.ok)
            firsts += times
            # Then stops: the arm sent sideways from where the run left it, stopped part way, three times.
            with RosRobot(connect_timeout_s=10.0) as robot:
                import random

                for _ in range(3):
                    st = robot.state()
                    here = st.tcp
                    goal = (here[0], here[1] + (0.12 if here[1] < 0 else -0.12), here[2])
                    plan = Plan((Move(goal, st.yaw_deg, st.tilt_deg),), 0.2)
                    start = ToolPose(here, st.yaw_deg, st.tilt_deg, st.quat)
                    run = robot.start(approve(plan, Verdict(True, start=start, held=st.held), Scene((), 0.085)))
                    end = time.monotonic() + 5
                    while math.dist(robot.state().tcp, here) < 0.02 and time.monotonic() < end:
                        time.sleep(0.005)
                    time.sleep(random.uniform(0.0, 0.1))
                    robot.stop()
                    res = run.wait(5)
                    if res is not None and res.stopped and res.standstill_wall is not None:
                        stops.append((res.standstill_wall - res.stop_requested_wall) * 1000)
                    robot.resume()
        finally:
            _stop(sim)
    return {"finish_to_first_trajectory_cold_ms": firsts[:1], "finish_to_first_trajectory_ms": firsts,
            "stop_to_standstill_ms": stops, "runs": runs, "succeeded": ok}


class _Quiet:
    def write(self, text):
        return len(text)

    def flush(self):
        pass


def markdown(figures: dict) -> str:
    from .core import _row
    from .report import table

    if "skipped" in figures:
        return f"ROS: skipped ({figures['skipped']}).\n"
    f, lp, goals = figures["frames"], figures["loop"], figures.get("goals_ms", {})
    rows = [_row("camera topic → frame (640×480 RGB-D)", f["topic_to_frame_ms"], goals.get("topic_to_frame")),
            _row("of which: topic → paired by the synchroniser", f["topic_to_pairing_ms"]),
            _row("of which: our conversion (timed alone)", f["convert_ms"]),
            _row("frame interval (sim-node asked for 30 FPS)", f["frame_interval_ms"]),
            _row("markers per frame (build + publish)", f["markers_per_frame_ms"]),
            _row("finish → first trajectory, cold", lp["finish_to_first_trajectory_cold_ms"],
                 goals.get("finish_to_first_trajectory_cold")),
            _row("finish → first trajectory, all", lp["finish_to_first_trajectory_ms"]),
            _row("stop → standstill (sim-node)", lp["stop_to_standstill_ms"], goals.get("stop_to_standstill"))]
    return (f"ROS 1 on 127.0.0.1: {f['frames']} frames; {lp['runs']} S1 runs through the loop "
            f"({lp['succeeded']} succeeded).\n\n" + table(["figure", "median ms", "p10–p90 ms", "n", "goal ms"], rows))
