"""``nvp-hri bench --only pointing``: the pointing loop's speed and the pointing accuracy study.

**Speed** — per frame at 640×480: MediaPipe Pose (video mode, the bundled model), lifting the
landmarks with the aligned depth, the ray and the target; on a real photo
(``skimage.data.astronaut``, padded to 640×480) with a synthetic depth image (a plane 1.2 m away
with noise and 5 % holes), against a synthetic scene of nine objects.

**Accuracy** — over ``--pointing-scenes`` random layouts of the simulated cell (seeds from
``--pointing-seed0``, default 2000; the thresholds were set before any study, the margin sweep
was first looked at on seeds 1000–1199, so seeds 2000 and up are held apart). Each layout is rendered
and segmented once; then, for each scenario (S1: pick an unknown object, S2: put on the plate, S3: pour into a bowl), each σ and each operator aim model, the
simulated operator makes one gesture (1 s at 30 Hz, approval word at 0.8 s, no re-aiming) and every
ray type reads the same frames: single frame at the word with the paper's point-to-line distance,
the filtered lock (weighted mean ray, angular distance), and the filtered lock that asks when the
best two are within the ambiguity margin. A wrong answer is *catchable* when the object meant was
the runner-up.
"""

from __future__ import annotations

import sys
import time

import numpy as np

SECTION = "pointing"
SIGMAS = (3.0, 5.0, 8.0)
SCENARIOS = {"S1": ("unknown", "pick"), "S2": ("plate", "place"), "S3": ("bowl", "pour")}
CONDITIONS = ("single", "filtered", "filtered+ask")
RAY_KINDS = ("forearm", "eye_index", "shoulder_wrist", "mixture")
AIM_LINES = ("eye_index", "forearm")
PAPER = {"S1": 100.0, "S2": 95.0, "S3": 91.0}  # the paper's interaction accuracy, %, for comparison
MARGINS = (0.5, 1.0, 1.5, 2.0, 3.0, 4.0)
#: The mixture fed as the live loop feeds it with ``[live] pose_stride = 2``: the skeletons of every
#: other frame, predicted between (nvp_hri.posture.prediction).
#: "mixture@2+1/velocity": as ``[live] pose_thread`` feeds it — the model on every other frame, on
#: its own thread, each run's answer there one frame later, every frame predicted.
STRIDED_KINDS = {"mixture@2/velocity": (2, "velocity"), "mixture@2/hold": (2, "hold"),
                 "mixture@2+1/velocity": (2, "velocity", 1)}


def strided_skeletons(skeletons: list, stride: int, predict: str, delay: int = 0) -> list:
    """``skeletons`` (one per frame) as the pose stage hands them on with the model on every
    ``stride``-th frame: the model's on those frames, predicted from them on the frames between.
    ``delay``: frames before a run's answer is there (the pose thread); until then, predicted."""
    from ..posture.prediction import JointPredictor

    pred = JointPredictor(predict)
    out = []
    for k, sk in enumerate(skeletons):
        j = k - delay  # the run whose answer arrives at this frame
        if j >= 0 and j % stride == 0:
            pred.observe(skeletons[j])
        if delay == 0 and k % stride == 0:
            out.append(sk)
        else:
            p = pred.predict(sk.timestamp)
            out.append(p if p is not None or k >= delay else skeletons[0])  # the first frame waits for its run
    return out


def _count(text: str) -> int:
    """An integer >= 1 (0 scenes or frames gave means of nothing: NaN figures)."""
    import argparse

    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer >= 1, got {text!r}") from None
    if v < 1:
        raise argparse.ArgumentTypeError(f"expected an integer >= 1, got {text!r}")
    return v


def _degrees(text: str) -> float:
    import argparse

    try:
        v = float(text)
    except ValueError:
        v = float("nan")
    if not 0 <= v <= 90:
        raise argparse.ArgumentTypeError(f"expected degrees in 0..90, got {text!r}")
    return v


def _adapted_margin(text: str) -> float | None | str:
    """Degrees, "none" (None: the new operator's margin throughout) or "default" (the tracker's)."""
    import argparse

    word = text.strip().lower()
    if word in ("none", "default"):
        return None if word == "none" else "default"
    v = _degrees(text)
    if v > 45:
        raise argparse.ArgumentTypeError(f"expected degrees in 0..45 or 'none', got {text!r}")
    return v


def add_arguments(parser) -> None:
    g = parser.add_argument_group("pointing section")
    g.add_argument("--pointing-scenes", type=_count, default=200, help="random cell layouts for the accuracy study")
    g.add_argument("--pointing-seed0", type=int, default=2000, help="first layout seed (held apart from tuning)")
    g.add_argument("--pointing-frames", type=_count, default=150, help="frames timed for the pointing loop")
    g.add_argument("--pointing-margin", type=_degrees, default=None,
                   help="ambiguity margin in degrees for a new operator (default: the tracker's)")
    g.add_argument("--pointing-adapted-margin", type=_adapted_margin, default="default",
                   help="the margin in degrees once an operator is adapted, or 'none' to keep the new operator's "
                        "(default: the tracker's)")


def run(args) -> dict:
    out = {"loop": _bench_loop(getattr(args, "pointing_frames", 150))}
    out["accuracy"] = accuracy_study(getattr(args, "pointing_scenes", 200), getattr(args, "pointing_seed0", 2000),
                                     getattr(args, "pointing_margin", None))
    out["adaptation"] = adaptation_study(getattr(args, "pointing_scenes", 200), getattr(args, "pointing_seed0", 2000),
                                         getattr(args, "pointing_margin", None),
                                         adapted_margin=getattr(args, "pointing_adapted_margin", "default"))
    return out


# -- speed ----------------------------------------------------------------------------------------

def _bench_loop(n_frames: int) -> dict:
    from ..geometry import CameraIntrinsics
    from ..perception.frame import RGBDFrame
    from ..posture.pointing import TargetTracker
    from ..sim.cell import CellConfig

    try:
        import skimage.data

        from ..posture.pose import build_pose_estimator
        est = build_pose_estimator("mediapipe")
    except ImportError as exc:
        print(f"pointing loop: skipped ({exc})")
        return {"skipped": str(exc)}
    cfg = CellConfig()
    rgb = np.zeros((480, 640, 3), np.uint8)
    rgb[:, 64:576] = skimage.data.astronaut()[16:496]
    rng = np.random.default_rng(0)
    depth = (1.2 + rng.normal(0, 0.002, (480, 640))).astype(np.float32)
    depth[rng.random((480, 640)) < 0.05] = 0.0
    K = CameraIntrinsics.from_fov(640, 480, cfg.vertical_fov_deg)
    scene = _synthetic_scene()
    tracker = TargetTracker(scene)
    times: dict[str, list[float]] = {"pose": [], "lift": [], "ray_target": [], "total": [], "cpu_total": []}
    from ..posture.lifting import lift_landmarks
    from ..posture.mediapipe_pose import LANDMARKS
    names = list(LANDMARKS)
    idx = [LANDMARKS[n] for n in names]
    found = 0
    for k in range(n_frames + 10):
        frame = RGBDFrame(rgb, depth, K, cfg.T_base_cam, k / 30.0)
        c0 = time.process_time()  # CPU time of all this process's threads: less sensitive to other load
        t0 = time.perf_counter()
        marks = est.detect(frame.rgb)
        t1 = time.perf_counter()
        skel = None
        if marks is not None:
            from ..posture.skeleton import Skeleton
            pts = lift_landmarks(marks.pixels[idx], marks.visibility[idx], frame.depth, K, est.lift)
            skel = Skeleton({n: p for n, p in zip(names, pts) if np.all(np.isfinite(p))}, "camera", frame.timestamp)
        t2 = time.perf_counter()
        tracker.update(None if skel is None else skel.to_base(frame.T_base_cam), frame.timestamp)
        t3 = time.perf_counter()
        c3 = time.process_time()
        if k >= 10:  # the first frames run the person detector and warm the interpreter
            found += marks is not None
            for key, v in (("pose", t1 - t0), ("lift", t2 - t1), ("ray_target", t3 - t2), ("total", t3 - t0),
                           ("cpu_total", c3 - c0)):
                times[key].append(v * 1000)
    est.close()
    med = {k: round(float(np.median(v)), 3) for k, v in times.items()}
    fps = 1000.0 / med["total"]
    print(f"pointing loop at 640x480 over {n_frames} frames (median ms): pose {med['pose']}, lift {med['lift']}, "
          f"ray+target {med['ray_target']}, total {med['total']} -> {fps:.1f} FPS (goal 30); CPU time "
          f"{med['cpu_total']} ms/frame over all threads; person found in {found}/{n_frames} frames")
    strided = _bench_strides(rgb, depth, K, cfg.T_base_cam, scene, n_frames, float(np.mean(times["pose"])))
    fingertip = _bench_fingertip(rgb, n_frames)
    return {"median_ms": med, "fps": round(fps, 1), "goal_fps": 30, "frames": n_frames, "person_found": found,
            "pose_stride": strided, "fingertip": fingertip}


def _bench_fingertip(astronaut_rgb, n_frames: int) -> dict:
    """The pose stage (MediaPipe, video mode) with Pose's own index landmark and with the hand model's
    fingertip (``fingertip="hand"``), interleaved: ms per frame on the astronaut photo (no hand in
    view: the palm detector searches every frame) and, with the ``sam`` extra, on the photo of a
    pointing hand (the hand tracked), with the fingertip's distance from the hand-labelled tip."""
    from ..geometry import CameraIntrinsics
    from ..perception.frame import RGBDFrame
    from ..posture.mediapipe_pose import MediaPipePose
    from .hand_photo import TIP_PX, pointing_photo

    photos = {"astronaut, no hand in view": astronaut_rgb}
    pointing = pointing_photo()
    if pointing is not None:
        photos["a pointing hand (zidane.jpg)"] = pointing
    out: dict = {}
    print("  the index landmark from Pose or from the hand model on a crop (ms per frame, pose stage, video mode):")
    for name, rgb in photos.items():
        h, w = rgb.shape[:2]
        depth = np.full((h, w), 1.5, np.float32)
        K = CameraIntrinsics(w, h, 1000.0, 1000.0, w / 2, h / 2)

        def frame_of(k, rgb=rgb, depth=depth, K=K):
            return RGBDFrame(rgb, depth, K, np.eye(4), k / 30.0)

        times: dict = {"pose": [], "hand": []}
        errors, pose_errors = [], []
        for _ in range(2):
            for how in ("pose", "hand"):
                est = MediaPipePose(fingertip=how, min_detection_confidence=0.3)
                for k in range(n_frames // 2 + 10):
                    t0 = time.perf_counter()
                    est.estimate(frame_of(k))
                    if k >= 10:
                        times[how].append((time.perf_counter() - t0) * 1000.0)
                        if pointing is not None and rgb is pointing:
                            if how == "hand" and est.last_fingertip is not None:
                                errors.append(float(np.hypot(*(est.last_fingertip.pixel - TIP_PX))))
                            marks = est.last_landmarks
                            side = est.pointing_side(marks) if marks is not None else None
                            if how == "pose" and side is not None:
                                pose_errors.append(float(np.hypot(*(marks.of(f"{side}_index")[0] - TIP_PX))))
                est.close()
        row = {how: {"median_ms": round(float(np.median(v)), 2), "mean_ms": round(float(np.mean(v)), 2)}
               for how, v in times.items()}
        if errors or pose_errors:
            row["tip_error_px_median"] = {"hand": round(float(np.median(errors)), 1) if errors else None,
                                          "pose": round(float(np.median(pose_errors)), 1) if pose_errors else None,
                                          "hand_found_frames": len(errors), "frames": len(times["hand"])}
        out[name] = row
        extra = ""
        if "tip_error_px_median" in row:
            e = row["tip_error_px_median"]
            extra = (f"; fingertip {e['hand']} px from the labelled tip (median, found in {e['hand_found_frames']}/"
                     f"{e['frames']} frames) against Pose's index {e['pose']} px")
        print(f"    {name}: Pose's index {row['pose']['median_ms']} ms median ({row['pose']['mean_ms']} mean), "
              f"with the hand model {row['hand']['median_ms']} ({row['hand']['mean_ms']}){extra}")
    return out


def _bench_strides(rgb, depth, K, T_base_cam, scene, n_frames: int, bare_pose_mean_ms: float,
                   strides=(1, 2, 3)) -> dict:
    """The pointing loop as the live loop runs it (pose stage → tracker), the model on every
    stride-th frame and the joints predicted between (nvp_hri.posture.prediction): ms per frame,
    passes interleaved twice so that the machine's load falls on every stride alike."""
    from ..perception.frame import RGBDFrame
    from ..posture.pointing import TargetTracker
    from ..posture.pose import build_pose_estimator
    from ..posture.prediction import StridedPose

    per: dict = {k: [] for k in strides}
    for _ in range(2):
        for stride in strides:
            pose = StridedPose(build_pose_estimator("mediapipe"), stride)
            tracker = TargetTracker(scene)
            for k in range(n_frames // 2 + 10):
                frame = RGBDFrame(rgb, depth, K, T_base_cam, k / 30.0)
                t0 = time.perf_counter()
                choice = pose.operator(frame)
                tracker.update(choice.skeleton, frame.timestamp)
                if k >= 10:
                    per[stride].append((time.perf_counter() - t0) * 1000.0)
            pose.close()
    out = {}
    print("  the model on every n-th frame, joints predicted between (ms per frame, the pose stage and the "
          f"tracker; bare Pose {bare_pose_mean_ms:.1f} ms a frame on average in the same run):")
    for stride, v in per.items():
        a = np.asarray(v)
        row = {"mean_ms": round(float(a.mean()), 2), "median_ms": round(float(np.median(a)), 2),
               "p90_ms": round(float(np.percentile(a, 90)), 2), "frames": len(a),
               "mean_to_bare_pose": round(float(a.mean()) / bare_pose_mean_ms, 2)}
        out[str(stride)] = row
        print(f"    every {stride}: mean {row['mean_ms']} ms (x{row['mean_to_bare_pose']} bare Pose), median "
              f"{row['median_ms']}, p90 {row['p90_ms']} over {row['frames']} frames")
    return out


def _synthetic_scene():
    from ..scene import Scene, SceneObject
    objs = []
    for i, (x, y) in enumerate([(0.4, -0.3), (0.4, 0.0), (0.4, 0.3), (0.55, -0.15), (0.55, 0.15),
                                (0.7, -0.3), (0.7, 0.0), (0.7, 0.3), (0.6, 0.4)]):
        c = np.array([x, y, 0.04])
        objs.append(SceneObject(i, c, np.array([0.07, 0.07, 0.08]), True, c))
    return Scene(tuple(objs), 0.085)


# -- accuracy -------------------------------------------------------------------------------------

def _layouts(n: int, seed0: int):
    """(seed, scene, {scenario: (intended index, exclude)}) per layout; one render + segmentation each."""
    from ..perception.frame import RGBDFrame
    from ..perception.scene_builder import build_scene
    from ..perception.segmentation import build_segmenter
    from ..sim.cell import CellConfig, SimCell
    from ..sim.script import intended_index

    cfg = CellConfig()
    seg = build_segmenter("geometric")
    for seed in range(seed0, seed0 + n):
        try:
            with SimCell(cfg, seed) as cell:
                rgb, depth, _ = cell.render()
                frame = RGBDFrame(rgb, depth, cfg.intrinsics, cfg.T_base_cam)
                scene = build_scene(frame, seg.segment(frame), cfg.gripper_max_opening, seg.table_height)
                rng = np.random.default_rng(seed)
                cups = [intended_index(scene, cell, o) for o in cell.objects if o.kind == "cup"]
                cup = next((c for c in cups if c is not None), None)
                targets = {}
                for name, (kind, action) in SCENARIOS.items():
                    pool = [o for o in cell.objects if o.kind == kind]
                    if action == "pick":  # what Γ offers for picking (what a person is told they can pick)
                        offered = {o.body: intended_index(scene, cell, o) for o in pool}
                        pool = [o for o in pool if offered[o.body] is not None and scene.get(offered[o.body]).graspable]
                    if not pool:
                        continue
                    o = pool[int(rng.integers(len(pool)))]
                    idx = intended_index(scene, cell, o)
                    if idx is None:
                        continue
                    lo, hi = cell.aabb(o.body)
                    exclude = frozenset() if action == "pick" or cup is None else frozenset({cup})
                    targets[name] = (idx, (lo + hi) / 2, action, exclude)
        except Exception as exc:  # a layout the cell cannot stage is skipped, and counted
            print(f"seed {seed}: layout skipped ({type(exc).__name__}: {exc})", file=sys.stderr)
            continue
        yield seed, scene, targets


def accuracy_study(n_scenes: int, seed0: int = 1000, margin: float | None = None, verbose: bool = True) -> dict:
    from ..errors import PerceptionError
    from ..posture.pointing import TargetTracker, TrackerConfig
    from ..sim.cell import CellConfig
    from ..sim.operator import OperatorConfig, SimulatedOperator

    T = CellConfig().T_base_cam
    base = TrackerConfig() if margin is None else TrackerConfig(ambiguity_margin=margin)
    margin = base.ambiguity_margin
    # records[(aim_line, sigma, scenario, ray)] = list of trial tuples
    records: dict = {}
    flicker: dict = {}  # (aim_line, sigma, ray) -> [(raw per-frame changes, highlighted changes)]
    n_layouts = 0
    t_start = time.perf_counter()
    for seed, scene, targets in _layouts(n_scenes, seed0):
        n_layouts += 1
        trackers = {kind: TargetTracker(scene, TrackerConfig(ray=kind.split("@")[0], arm="auto", metric="angle",
                                                             ambiguity_margin=None))
                    for kind in (*RAY_KINDS, *STRIDED_KINDS)}
        # The mixture as a new operator meets it: even weights (adaptation is measured by adaptation_study).
        for aim_line in AIM_LINES:
            for sigma in SIGMAS:
                for name, (intended, point, action, exclude) in targets.items():
                    rng = np.random.default_rng([seed, int(sigma * 10), AIM_LINES.index(aim_line), int(name[1])])
                    op = SimulatedOperator(T, rng, OperatorConfig(sigma_deg=sigma, aim_line=aim_line))
                    skels = [op.skeleton(k / 30.0, point, new_gesture=k == 0).to_base(T) for k in range(30)]
                    feeds = {kind: strided_skeletons(skels, *how) for kind, how in STRIDED_KINDS.items()}
                    for kind, tr in trackers.items():
                        tr.reset()
                        shown = [tr.update(s, k / 30.0).target for k, s in enumerate(feeds.get(kind, skels))]
                        raw = [None if r is None else tr.select(r, None).target for _, r in tr.recent_rays]
                        flicker.setdefault((aim_line, sigma, kind), []).append((_switches(raw), _switches(shown)))
                        records.setdefault((aim_line, sigma, name, kind), []).append(
                            _trial(tr, intended, action, exclude, PerceptionError))
        if verbose and n_layouts % 25 == 0:
            print(f"  {n_layouts} layouts, {time.perf_counter() - t_start:.0f} s", file=sys.stderr)
    out = _report(records, n_layouts, n_scenes, seed0, margin)
    print("\nhighlight changes per 1 s gesture (mean), per-frame winner vs the highlight with "
          f"{base.dwell_frames}-frame dwell:")
    out["flicker"] = {}
    for (aim_line, sigma, kind), v in sorted(flicker.items()):
        raw, shown = np.mean(v, axis=0)
        out["flicker"][f"{aim_line}/{sigma:g}/{kind}"] = {"raw": round(float(raw), 3), "dwell": round(float(shown), 3)}
        if aim_line == "eye_index":
            print(f"  aim {aim_line}, σ={sigma:g}°, {kind:<15} raw {raw:.2f}, with dwell {shown:.2f}")
    return out


def _switches(seq: list) -> int:
    """How often the shown object changes after the first one is shown."""
    seen = [x for x in seq if x is not None]
    return sum(a != b for a, b in zip(seen, seen[1:]))


def _trial(tr, intended: int, action: str, exclude: frozenset, perception_error) -> tuple:
    """(single-frame target, filtered target, filtered runner-up, filtered margin) of one gesture."""
    from ..posture.pointing import select_target

    t_word = 0.8
    single = None
    near = [(abs(ft - t_word), r) for ft, r in tr.recent_rays if r is not None]
    if near:
        ray = min(near, key=lambda x: x[0])[1]
        single = select_target(ray, tr.scene, action, tr.config.max_distance, exclude=exclude, metric="line",
                               max_angle_deg=tr.config.max_angle_deg).target
    est = tr.estimate_at(t_word, action, exclude)
    if est is None:
        return intended, single, None, None, None
    return intended, single, est.target, est.runner_up, est.margin


def accuracy_rates(trials: list, condition: str, margin: float | None) -> dict:
    n = len(trials)
    answered = correct = catchable = flagged = 0
    for intended, single, filt, runner, m in trials:
        if condition == "single":
            got, asked = single, False
        else:
            got = filt
            asked = condition == "filtered+ask" and m is not None and margin is not None and m < margin
        wrong_catchable = got is not None and got != intended and runner == intended and condition != "single"
        catchable += wrong_catchable
        flagged += wrong_catchable and asked
        if got is None or asked:
            continue
        answered += 1
        correct += got == intended
    return {"trials": n, "correct_pct": 100.0 * correct / n if n else None,
            "answered_pct": 100.0 * answered / n if n else None,
            "correct_of_answered_pct": 100.0 * correct / answered if answered else None,
            "catchable_wrong": catchable, "catchable_flagged": flagged}


def _report(records: dict, n_layouts: int, n_scenes: int, seed0: int, margin: float | None) -> dict:
    out: dict = {"layouts": n_layouts, "requested": n_scenes, "seed0": seed0, "ambiguity_margin_deg": margin,
                 "sigmas_deg": list(SIGMAS), "tables": {}, "margin_sweep": {}}

    def fmt(v):
        return "   -  " if v is None else f"{v:6.1f}"

    for aim_line in AIM_LINES:
        print(f"\naccuracy, operator aiming along {aim_line!r}; {n_layouts} layouts (seeds {seed0}..), "
              f"1 gesture per layout and scenario; margin {margin}°")
        print(f"{'ray':<15} {'lock':<13} " + " ".join(
            f"{'σ=' + str(int(s)) + '° ' + sc:>11}" for s in SIGMAS for sc in SCENARIOS))
        for kind in RAY_KINDS:
            for cond in CONDITIONS:
                row = []
                for sigma in SIGMAS:
                    for sc in SCENARIOS:
                        r = accuracy_rates(records.get((aim_line, sigma, sc, kind), []), cond, margin)
                        out["tables"].setdefault(aim_line, {}).setdefault(kind, {}).setdefault(cond, {})[
                            f"{sigma:g}/{sc}"] = r
                        row.append(r)
                if cond == "filtered+ask":
                    cells = [f"{fmt(r['correct_of_answered_pct'])}/{fmt(r['answered_pct']).strip():>4}" for r in row]
                else:
                    cells = [f"{fmt(r['correct_pct']):>11}" for r in row]
                print(f"{kind:<15} {cond:<13} " + " ".join(f"{c:>11}" for c in cells))
        flag = {}
        for kind in RAY_KINDS:
            r = [accuracy_rates(records.get((aim_line, 5.0, sc, kind), []), "filtered+ask", margin) for sc in SCENARIOS]
            flag[kind] = (sum(x["catchable_flagged"] for x in r), sum(x["catchable_wrong"] for x in r))
        print("  (filtered+ask: correct among answered / answered %)   catchable wrong answers flagged at σ=5°: "
              + ", ".join(f"{k} {a}/{b}" for k, (a, b) in flag.items()))
    # How the margin trades answers for correctness (default operator, eye → index ray, σ = 5°).
    print("\nambiguity margin sweep (operator aiming along 'eye_index', ray eye_index, σ=5°, S1+S2+S3):")
    print(f"{'margin °':>9} {'answered %':>11} {'correct of answered %':>22} {'catchable flagged':>18}")
    trials = [t for sc in SCENARIOS for t in records.get(("eye_index", 5.0, sc, "eye_index"), [])]
    for m in MARGINS:
        r = accuracy_rates(trials, "filtered+ask", m)
        out["margin_sweep"][str(m)] = r
        print(f"{m:>9} {fmt(r['answered_pct']):>11} {fmt(r['correct_of_answered_pct']):>22} "
              f"{r['catchable_flagged']:>9}/{r['catchable_wrong']}")
    print("paper (interaction accuracy with users, visual feedback): " + ", ".join(f"{k} {v:g} %" for k, v in PAPER.items()))
    out["paper_pct"] = PAPER
    out["mixed"] = mixed_population(records, margin)
    return out


def mixed_population(records: dict, margin: float | None, sigma: float = 5.0) -> dict:
    """Half the operators aiming through the eye, half along the forearm (every layout and scenario
    once each), σ = ``sigma``: per ray, the filtered lock that asks — correct among answered,
    answered, and correct of all —, beside the paper's forearm rule (one frame at the word,
    point-to-line), which never asks."""
    out = {}
    print(f"\nmixed population (half eye, half forearm aimers), σ={sigma:g}°, S1+S2+S3, margin {margin}°:")
    print(f"{'ray':<18} {'answered %':>11} {'correct of answered %':>22} {'correct of all %':>17}")
    for kind in (*RAY_KINDS, *STRIDED_KINDS):
        trials = [t for a in AIM_LINES for sc in SCENARIOS for t in records.get((a, sigma, sc, kind), [])]
        r = accuracy_rates(trials, "filtered+ask", margin)
        out[kind] = r
        print(f"{kind:<18} {r['answered_pct']:>11.1f} {r['correct_of_answered_pct'] or 0:>22.1f} {r['correct_pct']:>17.1f}")
    paper = [t for a in AIM_LINES for sc in SCENARIOS for t in records.get((a, sigma, sc, "forearm"), [])]
    r = accuracy_rates(paper, "single", margin)
    out["paper_forearm_rule"] = r
    print(f"{'paper forearm':<18} {r['answered_pct']:>11.1f} {r['correct_of_answered_pct'] or 0:>22.1f} {r['correct_pct']:>17.1f}")
    return out


#: Per simulated person, each of the azimuth and elevation of their systematic aim offset is drawn
#: from N(0, this²) degrees (an assumption: "a few degrees", Mayer et al. CHI 2015/2018).
AIM_BIAS_SD_DEG = 3.0


def adaptation_study(n_scenes: int, seed0: int = 2000, margin: float | None = None, session: int = 12,
                     sigma: float = 5.0, bias_sds: tuple = (0.0, AIM_BIAS_SD_DEG),
                     adapted_margin: float | None | str = "default") -> dict:
    """Per-operator adaptation of the mixture: one simulated operator per session of ``session``
    gestures (each on another layout), their :class:`~nvp_hri.posture.pointing.AimProfile` learning
    from every confirmed target — an answer that was right, or the object meant after a question
    (the person answers it). Run once per population in ``bias_sds``: each person's systematic aim
    offset drawn from N(0, sd²) degrees per axis (0: none, the issue's population). The same frames
    go to the default tracker (``adapted_margin``: its margin once adapted, "default" the
    TrackerConfig's), to one that keeps the new operator's margin throughout, and to one that
    learns the rays' weights only; and to the paper's forearm rule (one frame, never asks).
    Accuracy by position in the session, per aiming style and for both styles."""
    from dataclasses import replace

    from ..posture.pointing import AimProfile, TargetTracker, TrackerConfig
    from ..sim.cell import CellConfig
    from ..sim.operator import OperatorConfig, SimulatedOperator

    T = CellConfig().T_base_cam
    cfg = TrackerConfig(ray="mixture", arm="auto", metric="angle",
                        **({} if margin is None else {"ambiguity_margin": margin}))
    if adapted_margin != "default":
        cfg = replace(cfg, adapted_ambiguity_margin=adapted_margin)
    variants = {"default": cfg, "fixed margin": replace(cfg, adapted_ambiguity_margin=None),
                "weights only": replace(cfg, learn_offsets=False, adapted_ambiguity_margin=None)}
    paper = TrackerConfig(ray="forearm", arm="auto", metric="angle", ambiguity_margin=None)
    gestures = [(seed, scene, name, tgt) for seed, scene, targets in _layouts(n_scenes, seed0)
                for name, tgt in sorted(targets.items())]
    out: dict = {"session": session, "sigma_deg": sigma, "ambiguity_margin_deg": cfg.ambiguity_margin,
                 "adapted_ambiguity_margin_deg": cfg.adapted_ambiguity_margin, "adapted_after": cfg.adapted_after,
                 "populations": {}}
    thirds = [(0, session // 3), (session // 3, 2 * session // 3), (2 * session // 3, session)]
    for bias_sd in bias_sds:
        pop = out["populations"][f"offset_sd_{bias_sd:g}"] = {"aim_bias_sd_deg": bias_sd}
        print(f"\nper-operator adaptation (ray mixture), σ={sigma:g}°, "
              + (f"a systematic offset per person (N(0, {bias_sd:g}°) per axis)" if bias_sd else "no offset per person")
              + f", sessions of {session} on {len(gestures)} gestures (S1+S2+S3 over the layouts); margin "
              f"{cfg.ambiguity_margin}°, {cfg.adapted_ambiguity_margin}° after {cfg.adapted_after} confirmed targets:")
        trials = {}  # (variant, aim_line) -> [(position, intended, got, asked)]
        for a_i, aim_line in enumerate(AIM_LINES):
            weights, offsets = [], []
            for start in range(0, len(gestures) - session + 1, session):
                op_rng = np.random.default_rng([start, a_i, 77])
                bias = tuple(float(b) for b in np.clip(op_rng.normal(0.0, bias_sd, 2), -3 * bias_sd, 3 * bias_sd))
                profiles = {v: AimProfile() for v in variants}
                for pos, (seed, scene, name, (intended, point, action, exclude)) in enumerate(
                        gestures[start:start + session]):
                    op = SimulatedOperator(T, np.random.default_rng([seed, int(name[1]), a_i,
                                                                     int(op_rng.integers(1 << 30))]),
                                           OperatorConfig(sigma_deg=sigma, aim_line=aim_line, aim_bias_deg=bias))
                    skels = [op.skeleton(k / 30.0, point, new_gesture=k == 0).to_base(T) for k in range(30)]
                    for v, vcfg in variants.items():
                        tr = TargetTracker(scene, vcfg, profile=profiles[v])
                        for sk in skels:
                            tr.update(sk)
                        est = tr.estimate_at(0.8, action, exclude)
                        got = None if est is None else est.target
                        asked = est is not None and est.ambiguous
                        trials.setdefault((v, aim_line), []).append((pos, intended, got, asked))
                        if (got == intended and not asked) or (asked and intended in (est.target, est.runner_up)):
                            tr.confirm(0.8, intended)
                    tr = TargetTracker(scene, paper)
                    for sk in skels:
                        tr.update(sk)
                    trials.setdefault(("paper forearm rule", aim_line), []).append(
                        (pos, *_trial(tr, intended, action, exclude, None)[:2], False))
                weights.append(profiles["default"].weights())
                learned = profiles["default"].offset("eye_index" if aim_line == "eye_index" else "forearm")
                offsets.append(float(np.hypot(learned[0] + bias[0], learned[1] + bias[1])))  # it turns the bias back
            mean_w = {k: round(float(np.mean([w[k] for w in weights])), 3) for k in weights[0]} if weights else {}
            pop[aim_line] = {"final_weights": mean_w, "sessions": len(weights),
                             "offset_error_deg_median": round(float(np.median(offsets)), 2) if offsets else None}
        segments = [*thirds, (thirds[1][0], session)]  # and all after the first third: an adapted operator
        shown = (f"{thirds[0][0] + 1}-{thirds[0][1]}", f"{thirds[1][0] + 1}-{session}")
        for who in (*AIM_LINES, "both"):
            for v in (*variants, "paper forearm rule"):
                mine = [t for a in (AIM_LINES if who == "both" else (who,)) for t in trials.get((v, a), [])]
                rows = {f"{lo + 1}-{hi}": _adaptation_rates([t for t in mine if lo <= t[0] < hi]) for lo, hi in segments}
                pop.setdefault(who, {}).setdefault("trackers", {})[v] = rows
                print(f"  {who:<9} {v:<18} " + "; ".join(
                    f"gestures {k}: {rows[k]['correct_of_answered_pct'] or 0:5.1f} % right of "
                    f"{rows[k]['answered_pct'] or 0:5.1f} % answered ({rows[k]['correct_pct'] or 0:4.1f} % of all)"
                    for k in shown))
        for aim_line in AIM_LINES:
            print(f"    {aim_line}: final weights {pop[aim_line]['final_weights']}; the aimed ray's learned correction "
                  f"misses the person's offset by {pop[aim_line]['offset_error_deg_median']}° (median"
                  + (f"; {bias_sd * np.sqrt(2 * np.log(2)):.1f}° with none learned)" if bias_sd else ")"))
    return out


def _adaptation_rates(trials: list) -> dict:
    """Answered, right of answered and right of all, %, of (position, intended, got, asked) tuples."""
    n = len(trials)
    answered = [t for t in trials if t[2] is not None and not t[3]]
    right = sum(t[2] == t[1] for t in answered)
    return {"trials": n, "answered_pct": 100.0 * len(answered) / n if n else None,
            "correct_of_answered_pct": 100.0 * right / len(answered) if answered else None,
            "correct_pct": 100.0 * right / n if n else None}
