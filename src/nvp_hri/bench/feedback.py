"""``nvp-hri bench --only feedback``: what each observer costs the interaction loop.

One S2 run's events are captured, then replayed through each observer: per camera frame (30 Hz),
and on the path from the finish word to the first robot command (intent + plan + execution_start).
The operator view draws its image on its own thread; that drawing is timed separately.
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import numpy as np

SECTION = "feedback"
PATH_KINDS = ("intent", "plan", "execution_start")


def _observers(tmp: Path) -> dict:
    from ..feedback.tts import SpokenFeedback, build_speaker
    from ..feedback.web.server import OperatorView
    from ..study.records import InteractionRecorder, Participant

    obs = {"record": InteractionRecorder(tmp / "bench.jsonl", Participant("bench", "Y", method_order=1)),
           "operator view": OperatorView().start(), "speech (queue only)": SpokenFeedback(build_speaker("none"))}
    try:
        from ..feedback.rerun_log import RerunLog

        obs["rerun (.rrd)"] = RerunLog(save=str(tmp / "bench.rrd"))
    except ImportError:
        pass
    return obs


def run(args) -> dict:
    from ..app.demo import DemoSession
    from ..feedback.draw import draw_interaction
    from ..sim.scenarios import load_scenarios

    events = []
    DemoSession(observers=[events.append]).run(load_scenarios()["S2"], 0)
    out = {}
    with tempfile.TemporaryDirectory() as d:
        for name, obs in _observers(Path(d)).items():
            frame_ms, path_ms = [], 0.0
            for _ in range(max(1, min(args.repeat, 3))):
                for ev in events:
                    t0 = time.perf_counter()
                    obs(ev)
                    dt = (time.perf_counter() - t0) * 1000
                    if ev.kind == "frame":
                        frame_ms.append(dt)
                    elif ev.kind in PATH_KINDS:
                        path_ms += dt
            n = max(1, min(args.repeat, 3))
            out[name] = {"per_frame_ms": float(np.median(frame_ms)), "finish_to_command_ms": path_ms / n}
            if hasattr(obs, "close"):
                obs.close()
    scene = next(e for e in events if e.kind == "scene")
    plan = next(e for e in events if e.kind == "plan")
    times = []
    for _ in range(max(1, args.repeat)):
        t0 = time.perf_counter()
        img = draw_interaction(scene.objects["frame"], scene.objects["scene"], None, None, plan.objects["verdict"],
                               highlight=scene.objects["scene"].objects[0].index)
        import io

        img.save(io.BytesIO(), format="PNG", compress_level=1)
        times.append((time.perf_counter() - t0) * 1000)
    out["operator view image (own thread)"] = {"per_image_ms": float(np.median(times))}
    print(f"{'observer':<34} {'per frame ms':>12} {'finish→command ms':>18}")
    for name, v in out.items():
        if "per_frame_ms" in v:
            print(f"{name:<34} {v['per_frame_ms']:>12.3f} {v['finish_to_command_ms']:>18.3f}")
        else:
            print(f"{name:<34} draws + encodes a 640x480 image in {v['per_image_ms']:.1f} ms")
    return out
