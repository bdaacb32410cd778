"""``nvp-hri bench --only live``: the whole live loop at camera rate.

``nvp-hri run``'s loop, in this process, on a 640×480 recording of a real photo
(:mod:`nvp_hri.bench.photo_cell`: the astronaut behind a table with two boxes) paced at 30 FPS.
It runs with MediaPipe pose, the geometric segmenter, timed text for speech and the dry-run robot,
with spoken feedback off and the interaction record off unless ``--live-records`` is given. Per pose
stride (the model on every frame, on every 2nd with the joints predicted between) it gives:

* frames handled per second while the loop listens, from the times the frames reach it;
* the interval between those times (median, p95);
* how many frames a real camera would have dropped per second: a camera delivers one every 1/30 s
  whatever the loop does and keeps only the newest, so of the frames delivered between two asks
  all but one are lost (the recording, paced, hands them over late instead);
* the pointing path's time per frame (pose stage + tracker, from the loop's own ``frame`` events).

``--live-view`` adds the operator view (a web server, drawing its pictures on a thread of its own);
``--live-speech`` decodes speech with PocketSphinx beside the loop (commands spoken by espeak-ng
into a WAV the loop plays on its clock) instead of timed text.

Bare MediaPipe Pose on the same frames, in the same run, is the peer the figures are compared with.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

SECTION = "live"
FPS = 30.0
#: The variant with the pose model on its own thread ([live] pose_thread), beside the strides.
THREAD = "thread"


def add_arguments(parser) -> None:
    from ..argtypes import float_in, int_in

    g = parser.add_argument_group("live section")
    g.add_argument("--live-seconds", type=float_in(1.0, 600.0), default=10.0,
                   help="seconds of recording per run (default 10)")
    g.add_argument("--live-strides", type=int_in(1, 8), nargs="+", default=[1, 2], help="pose strides to compare")
    g.add_argument("--live-thread", action=argparse.BooleanOptionalAction, default=True,
                   help="also run the pose model on a thread of its own ([live] pose_thread; default on)")
    g.add_argument("--live-rounds", type=int_in(1, 20), default=2, help="runs per stride, interleaved (default 2)")
    g.add_argument("--live-records", action="store_true", help="also write an interaction record (records on)")
    g.add_argument("--live-view", action="store_true", help="also serve the operator view (it draws on its own thread)")
    g.add_argument("--live-speech", action="store_true",
                   help="decode speech with PocketSphinx beside the loop (commands spoken by espeak-ng into a "
                        "WAV the loop plays on its clock) instead of timed text")


def run(args) -> dict:
    try:
        import skimage.data

        from ..posture.mediapipe_pose import MediaPipePose
    except ImportError as exc:
        print(f"live loop: skipped ({exc})")
        return {"skipped": str(exc)}
    seconds = float(getattr(args, "live_seconds", 10.0))
    strides: list = [int(s) for s in getattr(args, "live_strides", [1, 2])]
    if getattr(args, "live_thread", True):
        strides.append(THREAD)
    records = bool(getattr(args, "live_records", False))
    view = bool(getattr(args, "live_view", False))
    speech = bool(getattr(args, "live_speech", False))
    from .photo_cell import write_recording

    out: dict = {"fps_asked": FPS, "seconds": seconds, "records": records, "view": view, "speech": speech, "runs": {}}
    with tempfile.TemporaryDirectory(prefix="nvp-hri-live-") as tmp:
        folder = Path(tmp) / "astronaut"
        n = int(seconds * FPS)
        print(f"writing a {n}-frame 640x480 recording ...", file=sys.stderr, flush=True)
        write_recording(folder, skimage.data.astronaut(), frames=n, dt=1.0 / FPS, distinct=10)
        wav = _speech_wav(Path(tmp), seconds) if speech else None
        out["bare_pose_ms"] = _bare_pose(folder, MediaPipePose)
        rounds = int(getattr(args, "live_rounds", 2))
        per: dict = {str(s): [] for s in strides}
        for r in range(rounds):  # interleaved, so that the machine's load falls on every stride alike
            for stride in strides:
                print(f"live loop, round {r + 1}/{rounds}, the model {_variant(stride)}: {seconds:g} s at 30 FPS ...",
                      file=sys.stderr, flush=True)
                per[str(stride)].append(_one_run(Path(tmp), folder, stride, records, view, wav,
                                                     out["bare_pose_ms"].get("mean")))
        for stride, runs in per.items():  # the median run by frames handled, and every run's FPS
            ranked = sorted(runs, key=lambda x: x["fps"])
            out["runs"][stride] = dict(ranked[len(ranked) // 2], fps_each_run=[x["fps"] for x in runs])
    bare = out["bare_pose_ms"]
    print(f"live loop on a 640x480 recording paced at 30 FPS (bare MediaPipe Pose on the same frames: median "
          f"{bare['median']:.1f} ms, mean {bare['mean']:.1f}):")
    for stride, r in out["runs"].items():
        print(f"  the model {_variant(stride)}: {r['fps']:.1f} FPS handled (runs: {r['fps_each_run']}), frame interval median "
              f"{r['interval_ms']['median']:.1f} ms (p95 {r['interval_ms']['p95']:.1f}), {r['dropped_per_s']:.2f} "
              f"frames/s a camera would drop; pointing path {r['pointing_ms']['median']:.1f} ms median, "
              f"{r['pointing_ms']['mean']:.1f} mean (x{r['pointing_to_bare_pose']:.2f} bare Pose)")
    return out


def _variant(stride) -> str:
    return "on its own thread" if str(stride) == THREAD else f"on every {stride}"


def _stats(values) -> dict:
    a = np.asarray(values, float)
    if not a.size:
        return {"n": 0}
    return {"n": int(a.size), "median": round(float(np.median(a)), 2), "mean": round(float(a.mean()), 2),
            "p95": round(float(np.percentile(a, 95)), 2)}


def _bare_pose(folder: Path, MediaPipePose) -> dict:
    from ..perception.cameras.recording import RecordingCamera

    times = []
    pose = MediaPipePose()
    with RecordingCamera(folder) as cam:
        for k in range(min(len(cam), 150)):
            frame = cam.read()
            t0 = time.perf_counter()
            pose.detect(frame.rgb)
            if k >= 10:
                times.append((time.perf_counter() - t0) * 1000.0)
    pose.close()
    return _stats(times)


def _speech_wav(tmp: Path, seconds: float) -> Path:
    """Commands said while the recording plays (espeak-ng, 16 kHz), padded with the noise floor."""
    from ..speech.audio import write_wav
    from ..speech.base import SAMPLE_RATE
    from ..speech.corpus import make_stream

    texts = ["pick this", "confirm", "done", "put it there", "go home", "stop"]
    samples, _ = make_stream(texts, np.random.default_rng(0), gap_s=0.6)
    n = int(seconds * SAMPLE_RATE)
    samples = np.concatenate([samples, np.zeros(max(0, n - len(samples)), np.int16)])[:n]
    path = tmp / "commands.wav"
    write_wav(path, samples)
    return path


def _one_run(tmp: Path, folder: Path, stride: int, records: bool, view: bool, wav: Path | None,
             bare_mean_ms: float | None) -> dict:
    from ..app.run import build_loop
    from ..config import parse_cell

    if wav is None:
        speech = tmp / f"speech-{stride}.txt"
        speech.write_text("3600.0 3600.5 go home\n")  # nothing said while the recording plays
        asr, asr_options = "text", {"file": str(speech)}
    else:
        asr, asr_options = "pocketsphinx", {"wav": str(wav)}
    cell = parse_cell({"backends": {"camera": "recording", "pose": "mediapipe", "asr": asr, "segmenter": "geometric",
                                    "robot": "dry-run", "tts": "none"},
                       "camera": {"options": {"folder": str(folder), "realtime": 1.0}},
                       "asr": {"options": asr_options},
                       "live": {"pose_thread": True, "pose_stride": 2} if stride == THREAD else {"pose_stride": stride}},
                      str(tmp / "bench-cell.toml"))
    pointing: list[float] = []

    def watch(event) -> None:
        if event.kind == "frame" and event.data.get("target_ms") is not None:
            pointing.append(event.data["target_ms"])

    observers = [watch]
    closers = []
    if records:
        from ..study.records import InteractionRecorder

        observers.append(InteractionRecorder(str(tmp / f"record-{stride}.jsonl"), None, ()))
    if view:
        from ..feedback.web.server import OperatorView

        shown = OperatorView(port=0).start()
        observers.append(shown)
        closers.append(shown.close)
    log = open(tmp / f"log-{stride}.txt", "w")  # noqa: SIM115 - closed after the run
    loop = build_loop(cell, log=log, observers=observers)
    pose_ms: list[float] = []
    asked: list[tuple[float, float]] = []  # (when each frame reached the loop, its recorded time), s
    inner, camera = loop.stages.pose, loop.stages.camera

    class TimedPose:  # the pose stage as the loop calls it, timed
        def operator(self, frame):
            t0 = time.perf_counter()
            try:
                return inner.operator(frame)
            finally:
                pose_ms.append((time.perf_counter() - t0) * 1000.0)

        def close(self):
            inner.close()

    class TimedCamera:  # the camera as the loop calls it: when each frame reached the loop
        def read(self):
            frame = camera.read()
            asked.append((time.perf_counter(), frame.timestamp))
            return frame

        def __getattr__(self, name):
            return getattr(camera, name)

    loop.stages.pose, loop.stages.camera = TimedPose(), TimedCamera()
    try:
        loop.run()
    finally:
        for close in closers:
            close()
        log.close()
    # The listening part (after the scene is built); the first frames open the model.
    got = np.array(asked[-len(pose_ms):][10:] if len(pose_ms) > 20 else asked, float).reshape(-1, 2)
    gaps = np.diff(got[:, 0]) * 1000.0 if len(got) > 1 else np.array([])
    span = float(got[-1, 0] - got[0, 0]) if len(got) > 1 else 0.0
    fps = (len(got) - 1) / span if span > 0 else 0.0
    # A camera delivers frame k at its time whatever the loop does and keeps only the newest, so a
    # read later than frame k+1's time would have skipped frame k. The paced recording hands frame
    # k over at its time or later, never before: the earliest reads give the camera's schedule,
    # and each read's lateness against it says how many frames a camera would have delivered.
    lost = 0
    if len(got) > 1:
        late = got[:, 0] - got[:, 1]
        newest = np.arange(len(got)) + np.floor((late - late.min()) * FPS)  # the newest frame at each read
        lost = int(np.sum(np.maximum(np.diff(newest) - 1, 0)))
    if len(pose_ms) == len(pointing):  # a person in every frame: one pose call and one tracker update each
        stats = _stats(np.add(pose_ms, pointing))
    else:  # frames without a person: the pose stage's figures, its mean plus the tracker's
        stats = _stats(pose_ms)
        if pointing and stats["n"]:
            stats["mean"] = round(stats["mean"] + float(np.mean(pointing)), 2)
    return {"frames": len(got), "fps": round(fps, 2), "interval_ms": _stats(gaps),
            "dropped": lost, "dropped_per_s": round(lost / span, 2) if span > 0 else None, "pointing_ms": stats,
            "pose_stage_ms": _stats(pose_ms), "model_runs": getattr(inner, "runs", None),
            "predicted": getattr(inner, "predicted", None), "pointing_to_bare_pose": round(stats.get("mean", 0.0) / bare_mean_ms, 2)
            if bare_mean_ms else None}


def markdown(figures: dict) -> str:
    from .report import table

    if "skipped" in figures:
        return f"Live loop: skipped ({figures['skipped']}).\n"
    rows = []
    for stride, r in figures["runs"].items():
        rows.append(["own thread" if stride == THREAD else f"every {stride}", f"{r['fps']:.1f}",
                     f"{r['interval_ms']['median']:.1f} / {r['interval_ms']['p95']:.1f}",
                     f"{r['dropped_per_s']:.2f}", f"{r['pointing_ms']['median']:.1f} / {r['pointing_ms']['mean']:.1f}"])
    bare = figures["bare_pose_ms"]
    return (f"The live loop on a 640×480 recording paced at 30 FPS ({figures['seconds']:g} s; bare MediaPipe Pose on "
            f"the same frames: median {bare['median']:.1f} ms, mean {bare['mean']:.1f} ms):\n\n" +
            table(["pose model on", "FPS handled", "frame interval median / p95 ms", "frames dropped / s",
                   "pointing path median / mean ms"], rows))
