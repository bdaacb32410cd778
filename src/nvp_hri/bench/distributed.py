"""``nvp-hri bench --only distributed``: what separate processes over Zenoh cost (127.0.0.1).

A router of the bench's own; this process is the camera node (:class:`~nvp_hri.distributed.nodes.CameraNode`'s
``publish``: colour rgb8, aligned depth 16UC1, camera info, ``/tf_static``, each serialised to CDR
with the rmw_zenoh attachment), a second process the receiving node
(:class:`~nvp_hri.distributed.remote.ZenohCamera`: the three topics paired, decoded and made an
``RGBDFrame``). For each frame size, frames go out at 30 FPS for ``--distributed-seconds``:

* **per hop**: from the frame's stamp (taken just before serialising) to the ``RGBDFrame`` in the
  other process — serialisation, Zenoh on loopback, deserialisation, pairing, our conversion.
  Goal at 640×480: median ≤ 5 ms.
* **lost**: frames published and never made into an ``RGBDFrame`` there (goal 0 at 30 FPS).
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
                             "issue's sustained figure is 60)")


RECEIVER = """
import json, sys, time
from nvp_hri.distributed.bus import Bus, DistributedConfig
from nvp_hri.distributed.remote import ZenohCamera, SOURCE_STAMPS
from nvp_hri.errors import FrameTimeout, StaleFrame
cfg = DistributedConfig(router=(sys.argv[1],), shared_memory=sys.argv[2] == "1", frame_max_age_s=5.0)
bus = Bus("nvp_hri_posture", cfg)
cam = ZenohCamera(bus, timeout_s=3.0).open()
print("ready", flush=True)
hops, cpu0, t0, stale = [], time.process_time(), time.monotonic(), 0
while True:
    try:
        f = cam.read()
    except FrameTimeout:
        break
    except StaleFrame:
        stale += 1
        continue
    hops.append((time.time() - SOURCE_STAMPS[f]) * 1000.0)
wall = time.monotonic() - t0 - 3.0
print(json.dumps({"hops_ms": hops, "stale": stale, "cpu_percent": 100 * (time.process_time() - cpu0) / max(wall, 1e-9)}))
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


def _one(endpoint: str, w: int, h: int, shm: bool, seconds: float) -> dict:
    from types import SimpleNamespace

    from ..distributed.bus import DistributedConfig
    from ..distributed.nodes import CameraNode

    child = subprocess.Popen([sys.executable, "-c", RECEIVER, endpoint, "1" if shm else "0"],
                             stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    try:
        assert child.stdout.readline().strip() == "ready"
        cell = SimpleNamespace(distributed=DistributedConfig(router=(endpoint,), shared_memory=shm))
        node = CameraNode(cell, log=None)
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
        return {"size": f"{w}x{h}", "shared_memory": shm, "published": n, "received": len(got["hops_ms"]),
                "lost": n - len(got["hops_ms"]), "hop_ms": got["hops_ms"], "publish_ms": node.publish_ms,
                "cpu_camera_percent": round(cpu, 1), "cpu_receiver_percent": round(got["cpu_percent"], 1),
                "megabytes_per_s": round(30 * w * h * 5 / 1e6, 1)}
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
        configs = [(w, h, False) for w, h in SIZES] + [(640, 480, True)]
        for w, h, shm in configs:
            print(f"distributed: {w}x{h} at 30 FPS for {args.distributed_seconds:.0f} s"
                  f"{' (shared memory)' if shm else ''} ...", file=sys.stderr, flush=True)
            r = _one(endpoint, w, h, shm, args.distributed_seconds)
            r["hop_ms"], r["publish_ms"] = summary(r["hop_ms"]), summary(r["publish_ms"])
            runs.append(r)
    finally:
        router.close()
    out = {"runs": runs, "goals": GOALS}
    print(markdown(out))
    return out


def markdown(figures: dict) -> str:
    from .report import table

    if "skipped" in figures:
        return f"Distributed: skipped ({figures['skipped']}).\n"
    rows = []
    for r in figures["runs"]:
        h, p = r["hop_ms"], r["publish_ms"]
        rows.append([r["size"] + (" SHM" if r["shared_memory"] else ""), f"{r['megabytes_per_s']}",
                     f"{h['median']:.2f}" if h.get("n") else "–",
                     f"{h['p10']:.2f}–{h['p90']:.2f}" if h.get("n") else "–",
                     f"{p['median']:.2f}" if p.get("n") else "–", f"{r['lost']} / {r['published']}",
                     f"{r['cpu_camera_percent']}", f"{r['cpu_receiver_percent']}"])
    return ("Camera node → receiving node (two processes, Zenoh on 127.0.0.1, 30 FPS):\n\n" +
            table(["frame", "MB/s", "hop median ms", "p10–p90 ms", "publish ms", "lost", "CPU camera %",
                   "CPU receiver %"], rows))
