"""``nvp-hri bench --only distributed``: what separate processes over Zenoh cost (127.0.0.1).

A router of the bench's own; this process is the camera node (:class:`~nvp_hri.distributed.nodes.CameraNode`'s
``publish``: colour rgb8, aligned depth 16UC1, camera info, ``/tf_static``, each serialised to CDR
with the rmw_zenoh attachment), a second process the receiving node
(:class:`~nvp_hri.distributed.remote.ZenohCamera`: the three topics paired, decoded and made an
``RGBDFrame``). For each frame size, frames go out at 30 FPS for ``--distributed-seconds``:

* **per hop**: from the frame's stamp (taken just before serialising) to the ``RGBDFrame`` in the
  other process — serialisation, Zenoh on loopback, deserialisation, pairing, our conversion.
  Goal at 640×480: median ≤ 5 ms.
* **lost**: frames published whose three messages never all arrived there (goal 0 at 30 FPS);
  **superseded**: frames that arrived whole but were dropped unread because three newer ones were
  waiting (the receiver reads as the posture node does: a queue of 3; the loop itself takes the
  newest frame only); counted after the first frame is read (before it, frames wait for the
  camera's first ``/tf_static`` and the oldest are dropped: ``superseded_at_start``).
* **CPU** of each side (% of one core) while it runs; with Zenoh's shared memory and without.
"""

from __future__ import annotations

import json
import subprocess
import sys
import time

SECTION = "distributed"
GOALS = {"hop_ms_640x480": 5.0, "lost": 0}
SIZES = ((320, 240), (640, 480), (1280, 720))


def add_arguments(parser) -> None:
    parser.add_argument("--distributed-seconds", type=float, default=5.0,
                        help="distributed section: seconds of 30 FPS frames per configuration (default 5; the "
                             "sustained figure is 60)")
    parser.add_argument("--distributed-runs", type=int, default=2,
                        help="distributed section: S1 runs through the nodes as processes (default 2)")


RECEIVER = """
import json, sys, time
from nvp_hri.distributed.bus import Bus, DistributedConfig
from nvp_hri.distributed.remote import ZenohCamera, SOURCE_STAMPS
from nvp_hri.errors import FrameTimeout, StaleFrame
cfg = DistributedConfig(router=(sys.argv[1],), shared_memory=sys.argv[2] == "1", frame_max_age_s=5.0)
bus = Bus("nvp_hri_posture", cfg)
cam = ZenohCamera(bus, timeout_s=3.0, queue=3).open()  # as the posture node reads
print("ready", flush=True)
hops, cpu0, t0, stale, at_start = [], time.process_time(), time.monotonic(), 0, None
while True:
    try:
        f = cam.read()
    except FrameTimeout:
        break
    except StaleFrame:
        stale += 1
        continue
    if at_start is None:  # frames that came before the camera's first /tf_static are not steady state
        at_start = cam.superseded
    hops.append((time.time() - SOURCE_STAMPS[f]) * 1000.0)
wall = time.monotonic() - t0 - 3.0
print(json.dumps({"hops_ms": hops, "stale": stale, "completed": cam.completed, "superseded": cam.superseded - (at_start or 0),
                  "superseded_at_start": at_start or 0,
                  "cpu_percent": 100 * (time.process_time() - cpu0) / max(wall, 1e-9)}))
cam.close(); bus.close()
"""


def _frame(w: int, h: int):
    import numpy as np

    from ..geometry import CameraIntrinsics
    from ..perception.frame import RGBDFrame

    rng = np.random.default_rng(w)
    rgb = rng.integers(0, 255, (h, w, 3), dtype=np.uint8)
    depth = rng.uniform(0.3, 2.0, (h, w)).astype(np.float32)
    return RGBDFrame(rgb, depth, CameraIntrinsics(w, h, 0.9 * w, 0.9 * w, w / 2, h / 2), np.eye(4), 0.0)


def _one(endpoint: str, w: int, h: int, shm: bool, seconds: float, depth_encoding: str = "16UC1") -> dict:
    from types import SimpleNamespace

    from ..distributed.bus import DistributedConfig
    from ..distributed.nodes import CameraNode

    child = subprocess.Popen([sys.executable, "-c", RECEIVER, endpoint, "1" if shm else "0"],
                             stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    try:
        assert child.stdout.readline().strip() == "ready"
        cell = SimpleNamespace(distributed=DistributedConfig(router=(endpoint,), shared_memory=shm))
        node = CameraNode(cell, log=None, depth_encoding=depth_encoding)
        node.open_publishers(node.open_bus())
        frame = _frame(w, h)
        time.sleep(1.0)  # the receiver's subscriptions are known to the router
        n = max(10, int(seconds * 30))
        cpu0, t0 = time.process_time(), time.monotonic()
        for k in range(n):
            node.publish(frame)
            time.sleep(max(0.0, t0 + (k + 1) / 30.0 - time.monotonic()))
        cpu = 100 * (time.process_time() - cpu0) / max(1e-9, time.monotonic() - t0)
        out, _ = child.communicate(timeout=60)
        node.close()
        got = json.loads(out.strip().splitlines()[-1])
        return {"size": f"{w}x{h}", "shared_memory": shm, "depth": depth_encoding, "published": n, "received": len(got["hops_ms"]),
                "lost": n - got["completed"], "superseded": got["superseded"],
                "superseded_at_start": got["superseded_at_start"],
                "hop_ms": got["hops_ms"], "publish_ms": node.publish_ms,
                "cpu_camera_percent": round(cpu, 1), "cpu_receiver_percent": round(got["cpu_percent"], 1),
                "megabytes_per_s": round(30 * w * h * (3 + (2 if depth_encoding == "16UC1" else 4)) / 1e6, 1)}
    finally:
        if child.poll() is None:
            child.kill()
            child.communicate()


def run(args) -> dict:
    import socket

    from .core import summary

    try:
        import rosbags  # noqa: F401
        import xxhash  # noqa: F401
        import zenoh  # noqa: F401
    except ImportError as exc:
        why = f"{exc.name} is not installed: pip install 'nvp-hri[distributed]'"
        print(f"distributed: skipped: {why}", file=sys.stderr)
        return {"skipped": why}
    from ..distributed.bus import DistributedConfig, Router

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        endpoint = f"tcp/127.0.0.1:{s.getsockname()[1]}"
    router = Router(endpoint, DistributedConfig())
    runs = []
    try:
        configs = [(w, h, False, "16UC1") for w, h in SIZES] + [(640, 480, False, "32FC1"), (640, 480, True, "16UC1")]
        for w, h, shm, enc in configs:
            print(f"distributed: {w}x{h} ({enc} depth) at 30 FPS for {args.distributed_seconds:.0f} s"
                  f"{' (shared memory)' if shm else ''} ...", file=sys.stderr, flush=True)
            r = _one(endpoint, w, h, shm, args.distributed_seconds, enc)
            r["hop_ms"], r["publish_ms"] = summary(r["hop_ms"]), summary(r["publish_ms"])
            runs.append(r)
    finally:
        router.close()
    out = {"runs": runs, "goals": GOALS, "loop": _loop(args.distributed_runs)}
    print(markdown(out))
    return out


def _loop(runs: int) -> dict:
    """S1 with router, camera, posture, perception, robot and planner as processes, ``runs`` times
    (fresh processes each: every first command is cold): finish → the robot node's first command,
    and each node's CPU over the run."""
    import signal
    import socket
    import tempfile
    from pathlib import Path

    from .core import summary

    first, cpu, ok = [], {}, 0
    example = Path(__file__).resolve().parents[3] / "examples" / "cell-distributed.toml"
    with tempfile.TemporaryDirectory() as tmp:
        for k in range(max(0, runs)):
            with socket.socket() as s:
                s.bind(("127.0.0.1", 0))
                endpoint = f"tcp/127.0.0.1:{s.getsockname()[1]}"
            text = example.read_text().replace("tcp/127.0.0.1:7447", endpoint).replace("realtime = 1.0 ", "realtime = 4.0 ")
            text += 'nodes = ["camera", "posture", "perception", "robot"]\n'
            cell = Path(tmp) / f"cell-{k}.toml"
            cell.write_text(text)
            print(f"distributed: S1 through six processes, run {k + 1} of {runs} ...", file=sys.stderr, flush=True)

            def node(kind, *extra, cell=cell):
                return subprocess.Popen([sys.executable, "-m", "nvp_hri.cli", "node", kind, "--config", str(cell),
                                         *extra], stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)

            procs = {"router": node("router")}
            try:
                time.sleep(0.5)
                for kind in ("camera", "posture", "perception", "robot"):
                    procs[kind] = node(kind)
                planner = node("planner")
                out, _ = planner.communicate(timeout=180)
                summaries = {"planner": json.loads(out)}
                for kind in ("camera", "posture", "perception", "robot"):
                    procs[kind].send_signal(signal.SIGTERM)
                    summaries[kind] = json.loads(procs[kind].communicate(timeout=30)[0])
            finally:
                for p in procs.values():
                    if p.poll() is None:
                        p.kill()
                        p.communicate()
            ok += bool(summaries["planner"].get("report", {}).get("ok"))
            first += summaries["planner"].get("finish_to_first_command_ms", [])
            for kind, sm in summaries.items():
                cpu.setdefault(kind, []).append(sm["cpu_percent"])
    return {"runs": runs, "succeeded": ok, "finish_to_first_command_ms": summary(first),
            "cpu_percent": {k: summary(v) for k, v in cpu.items()}, "goal_ms": 250.0}


def _loop_markdown(loop) -> str:
    if not loop or not loop.get("runs"):
        return ""
    f = loop["finish_to_first_command_ms"]
    cpu = ", ".join(f"{k} {v['median']:.0f} %" for k, v in loop["cpu_percent"].items() if v.get("n"))
    fig = f"{f['median']:.0f} ms (p10–p90 {f['p10']:.0f}–{f['p90']:.0f}, n {f['n']})" if f.get("n") else "–"
    return (f"\nS1 through the nodes as six processes, {loop['runs']} runs ({loop['succeeded']} succeeded): finish word → "
            f"the robot node's first command, cold, {fig} (goal ≤ {loop['goal_ms']:.0f} ms); CPU per node over a run "
            f"(median, % of one core): {cpu}.\n")


def markdown(figures: dict) -> str:
    from .report import table

    if "skipped" in figures:
        return f"Distributed: skipped ({figures['skipped']}).\n"
    rows = []
    for r in figures["runs"]:
        h, p = r["hop_ms"], r["publish_ms"]
        rows.append([r["size"] + f" {r.get('depth', '16UC1')}" + (" SHM" if r["shared_memory"] else ""),
                     f"{r['megabytes_per_s']}",
                     f"{h['median']:.2f}" if h.get("n") else "–",
                     f"{h['p10']:.2f}–{h['p90']:.2f}" if h.get("n") else "–",
                     f"{p['median']:.2f}" if p.get("n") else "–", f"{r['lost']} / {r['published']}",
                     f"{r.get('superseded', '–')} (+{r.get('superseded_at_start', 0)} at start)",
                     f"{r['cpu_camera_percent']}", f"{r['cpu_receiver_percent']}"])
    return ("Camera node → receiving node (two processes, Zenoh on 127.0.0.1, 30 FPS):\n\n" +
            table(["frame", "MB/s", "hop median ms", "p10–p90 ms", "publish ms", "lost", "superseded", "CPU camera %",
                   "CPU receiver %"], rows) + _loop_markdown(figures.get("loop")))
