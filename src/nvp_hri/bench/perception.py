"""``nvp-hri bench --only perception``: segmentation speed and accuracy against the simulator.

* time per frame of every available segmenter at 640x480 and 1024x768 (median, this CPU);
* over ``--perception-scenes`` random scenes (seeds 0..N-1, 640x480): mask IoU, box-centre error
  (mm), size error (mm), and objects missed / split / merged, per segmenter;
* the share of graspable objects found with a box-centre error <= 1 cm (goal: >= 95 %);
* over ``--perception-layouts`` varied layouts (:mod:`nvp_hri.sim.layouts`: the camera 0.8-1.6 m
  away, objects 4-20 cm), tuning and held-out seeds reported apart: graspable objects within 1 cm
  (all, and those in plain view), objects of 4 cm or more missed, graspable flags agreeing;
* the Middlebury motorcycle of ``skimage.data.stereo_motorcycle()`` (real RGB + ground-truth
  disparity, shipped inside scikit-image): clusters and time, and a picture with ``--perception-out``.
"""

from __future__ import annotations

import statistics
import sys
import time

import numpy as np

from ..argtypes import int_in

SECTION = "perception"

#: A mask covering at least this share of two objects' ground truth merged them.
MERGE_SHARE = 0.3


def add_arguments(parser) -> None:
    parser.add_argument("--perception-scenes", type=int, default=50, metavar="N",
                        help="random simulated scenes scored per segmenter (perception section; default 50)")
    parser.add_argument("--perception-layouts", type=int_in(0, 1000), default=30, metavar="N",
                        help="varied layouts (camera 0.8-1.6 m, objects 4-20 cm) scored per segmenter, N tuning "
                             "and N held-out (perception section; default 30; 0 skips them)")
    parser.add_argument("--perception-out", default=None, metavar="PNG",
                        help="write the motorcycle segmentation picture here (perception section)")
    parser.add_argument("--sam-checkpoint", default=None, metavar="PATH",
                        help="include the sam segmenter with these weights (perception section)")
    parser.add_argument("--sam-model", default="vit_b", help="SAM model type for --sam-checkpoint")
    parser.add_argument("--sam-timing", nargs="*", default=None, metavar="MODEL",
                        help="time SAM-family models with UNTRAINED weights (encoder, everything mode): "
                             "any of vit_b vit_l vit_h mobilesam (needs the [sam] extra)")
    parser.add_argument("--sam-points", type=int, default=8, help="prompt grid side for --sam-timing (default 8)")


def split_merge(masks, gt_ids: np.ndarray, bodies) -> dict:
    """Per-object failure counts: split (>= 2 masks mostly on one object), merged (one mask holding
    >= MERGE_SHARE of two objects' pixels, each such object counted)."""
    areas = {b: int(np.count_nonzero(gt_ids == b)) for b in bodies}
    owners: dict[int, int] = {}
    merged: set[int] = set()
    for m in masks:
        ids, counts = np.unique(gt_ids[m], return_counts=True)
        share = {int(i): c / areas[int(i)] for i, c in zip(ids, counts) if int(i) in areas and areas[int(i)]}
        if ids.size:
            major = int(ids[np.argmax(counts)])
            if major in areas:
                owners[major] = owners.get(major, 0) + 1
        big = [b for b, s in share.items() if s >= MERGE_SHARE]
        if len(big) >= 2:
            merged.update(big)
    return {"split": sum(1 for n in owners.values() if n >= 2), "merged": len(merged)}


def score_scene(cell, frame, gt_ids, segmenter) -> dict:
    """Segment one frame of ``cell`` and score Γ against the truth: each object's exact box
    (:meth:`~nvp_hri.sim.cell.SimCell.true_box`; PyBullet's AABB of a turned body is loose)."""
    from ..perception.scene_builder import build_scene
    from ..perception.scoring import score_segmentation
    from ..scene import fits_gripper

    t0 = time.perf_counter()
    masks = segmenter.segment(frame)
    seg_s = time.perf_counter() - t0
    scene = build_scene(frame, masks, cell.config.gripper_max_opening, segmenter.table_height)
    bodies = {o.body: o.name for o in cell.objects}
    score = score_segmentation([o.mask for o in scene.objects], gt_ids, bodies, min_visible_px=1)
    out = {"seg_ms": seg_s * 1000, "iou": [], "centre_mm": [], "size_mm": [], "graspable_ok": 0, "graspable": 0,
           "missed": len(score["misses"]), "objects": len(bodies)}
    out.update(split_merge([o.mask for o in scene.objects], gt_ids, bodies))
    for body, r in score["objects"].items():
        if r["gt_pixels"] == 0:
            continue
        lo, hi = cell.true_box(body)
        out["iou"].append(r["iou"])
        ok = False
        if r["mask"] is not None:
            obj = scene.objects[r["mask"]]
            err = float(np.linalg.norm(obj.box_center - (lo + hi) / 2))
            out["centre_mm"].append(err * 1000)
            out["size_mm"].extend((np.abs(obj.size - (hi - lo)) * 1000).tolist())
            ok = err <= 0.01
        if fits_gripper(hi - lo, cell.config.gripper_max_opening):
            out["graspable"] += 1
            out["graspable_ok"] += int(ok)
    return out


#: An object counts as in plain view when at least this share of it is seen (not hidden behind another).
PLAIN_VIEW = 0.8


def visible_fractions(cell, gt_ids: np.ndarray) -> dict[int, float]:
    """body -> the share of the object's pixels that the camera sees with every other object present
    (renders each object alone, :meth:`~nvp_hri.sim.cell.SimCell.alone`)."""
    out = {}
    for o in cell.objects:
        with cell.alone(o.body):
            _, _, alone = cell.render()
        n = int(np.count_nonzero(alone == o.body))
        out[o.body] = int(np.count_nonzero(gt_ids == o.body)) / n if n else 0.0
    return out


def score_varied_layout(layout, segmenter) -> dict:
    """Segment one :func:`~nvp_hri.sim.layouts.varied_layout` and score every object in it.

    Returns {"seg_ms", "objects": [{"size" (largest horizontal extent, m), "visible" (share seen),
    "in_view" (every pixel inside the image), "graspable" (truth), "flag" (Γ's graspable, None if
    unmatched), "centre_mm" (None if unmatched)}]}.
    """
    from ..perception.frame import RGBDFrame
    from ..perception.scene_builder import build_scene
    from ..perception.scoring import score_segmentation
    from ..scene import fits_gripper
    from ..sim.cell import SimCell

    cfg = layout.config
    with SimCell(cfg, layout.seed) as cell:
        rgb, depth, gt = cell.render()
        seen = visible_fractions(cell, gt)
        frame = RGBDFrame(rgb, depth, cfg.intrinsics, cfg.T_base_cam)
        t0 = time.perf_counter()
        masks = segmenter.segment(frame)
        seg_ms = (time.perf_counter() - t0) * 1000
        scene = build_scene(frame, masks, cfg.gripper_max_opening, segmenter.table_height)
        score = score_segmentation([o.mask for o in scene.objects], gt, {o.body: o.name for o in cell.objects})
        rows = []
        for body, r in score["objects"].items():
            lo, hi = cell.true_box(body)
            ids = gt == body
            edge = ids[0].any() or ids[-1].any() or ids[:, 0].any() or ids[:, -1].any()
            row = {"name": r["name"], "size": float(max(hi[0] - lo[0], hi[1] - lo[1])), "visible": seen[body],
                   "in_view": not edge, "pixels": r["gt_pixels"],
                   "graspable": fits_gripper(hi - lo, cfg.gripper_max_opening), "flag": None, "centre_mm": None}
            if r["mask"] is not None:
                obj = scene.objects[r["mask"]]
                row["flag"] = obj.graspable
                row["centre_mm"] = float(np.linalg.norm(obj.box_center - (lo + hi) / 2)) * 1000
            rows.append(row)
    return {"seg_ms": seg_ms, "objects": rows}


def summarise_varied(results: list[dict]) -> dict:
    """The issue's figures over scored layouts: graspable objects within 1 cm (all, and those in plain
    view), objects >= 4 cm missed, graspable flags agreeing, segmentation time."""
    rows = [r for res in results for r in res["objects"] if r["in_view"] and r["pixels"] > 0]
    grasp = [r for r in rows if r["graspable"]]
    plain = [r for r in grasp if r["visible"] >= PLAIN_VIEW]

    def within(rs):
        return round(sum(1 for r in rs if r["centre_mm"] is not None and r["centre_mm"] <= 10) / len(rs), 4) if rs else None

    matched = [r for r in rows if r["flag"] is not None]
    return {
        "layouts": len(results), "objects": len(rows), "graspable": len(grasp), "graspable_in_plain_view": len(plain),
        "graspable_within_1cm": within(grasp), "plain_view_graspable_within_1cm": within(plain),
        "missed_4cm_or_more": sum(1 for r in rows if r["flag"] is None and r["size"] >= 0.04),
        "missed_in_plain_view": sum(1 for r in rows if r["flag"] is None and r["visible"] >= PLAIN_VIEW),
        "flags_agree": round(sum(1 for r in matched if r["flag"] == r["graspable"]) / len(matched), 4) if matched else None,
        "seg_ms_median": round(statistics.median(res["seg_ms"] for res in results), 1) if results else None,
    }


def varied(segmenters: dict, tuning, held_out) -> dict:
    """Score every segmenter on the tuning and the held-out varied layouts, reported apart."""
    from ..sim.layouts import varied_layout

    out: dict = {}
    for part, seeds in (("tuning", tuning), ("held_out", held_out)):
        layouts = [varied_layout(seed) for seed in seeds]
        for name, seg in segmenters.items():
            results = []
            for layout in layouts:
                try:
                    results.append(score_varied_layout(layout, seg))
                except Exception as exc:  # a frame a backend cannot segment is a failure, counted
                    print(f"  varied layout {layout.seed} {name}: {exc}", file=sys.stderr)
            out.setdefault(name, {})[part] = summarise_varied(results) | {"failed_frames": len(layouts) - len(results)}
    return out


def _segmenters(args) -> dict:
    from ..perception.segmentation import SEGMENTERS, build_segmenter

    out = {}
    for name in SEGMENTERS:
        if name in ("sam", "mobilesam"):
            ckpt = getattr(args, "sam_checkpoint", None)
            if name == "sam" and ckpt:
                from ..perception.segmentation.sam import SamSegmenter

                out[name] = SamSegmenter(model_type=args.sam_model, checkpoint=ckpt)
            continue
        out[name] = build_segmenter(name)
    return out


def motorcycle(segmenter_name: str = "geometric", out_png: str | None = None) -> dict:
    """Segment skimage's Middlebury motorcycle: depth from its ground-truth disparity and calibration."""
    from skimage import data

    from ..geometry import CameraIntrinsics
    from ..perception.frame import RGBDFrame
    from ..perception.segmentation import SegmenterConfig, build_segmenter
    from ..perception.support import level_camera

    left, _, disp = data.stereo_motorcycle()
    # Calibration from the docstring (valid for the 4x down-sampled images shipped).
    f, cx, cy, doffs, baseline = 994.978, 311.193, 254.877, 31.086, 0.193001
    disp = np.asarray(disp, dtype=np.float64)
    if disp.ndim == 3:
        disp = disp[..., 0]
    with np.errstate(invalid="ignore", divide="ignore"):
        depth = np.where(np.isfinite(disp) & (disp > 0), baseline * f / (disp + doffs), 0.0)
    h, w = depth.shape
    K = CameraIntrinsics(w, h, f, f, cx, cy)
    rgb = np.ascontiguousarray(left[..., :3]).astype(np.uint8)
    # No robot here: put the floor at z = 0 with a frame levelled on the dominant plane below the camera.
    T, plane_info = level_camera(RGBDFrame(rgb, depth.astype(np.float32), K, np.eye(4)))
    frame = RGBDFrame(rgb, depth.astype(np.float32), K, T)
    span = plane_info["extent"]
    cfg = SegmenterConfig(roi_min=(span[0][0], span[1][0], -0.05), roi_max=(span[0][1], span[1][1], 2.0),
                          min_height_above_table=0.02, min_pixels=400, plane_inlier_threshold=0.015)
    seg = build_segmenter(segmenter_name, cfg)
    t0 = time.perf_counter()
    masks = seg.segment(frame)
    ms = (time.perf_counter() - t0) * 1000
    areas = sorted((int(m.sum()) for m in masks), reverse=True)
    result = {"image": [w, h], "valid_depth": round(float((depth > 0).mean()), 3), "clusters": len(masks),
              "largest_px": areas[:5], "seg_ms": round(ms, 1)}
    if out_png:
        _draw_masks(rgb, masks, out_png)
        result["picture"] = out_png
    return result


def _draw_masks(rgb: np.ndarray, masks, path: str) -> None:
    from PIL import Image
    from scipy import ndimage

    img = rgb.astype(np.float32).copy()
    rng = np.random.default_rng(3)
    for m in masks:
        colour = rng.uniform(60, 255, 3)
        img[m] = 0.45 * img[m] + 0.55 * colour
        edge = m & ~ndimage.binary_erosion(m, iterations=2)
        img[edge] = colour
    Image.fromarray(img.clip(0, 255).astype(np.uint8)).save(path, format="PNG")


def _time_backends(segmenters: dict, sizes, repeat: int) -> dict:
    from ..perception.frame import RGBDFrame
    from ..sim.cell import CellConfig, SimCell

    out: dict = {}
    for w, h in sizes:
        cfg = CellConfig(image_width=w, image_height=h)
        frames = []
        for seed in range(repeat):
            with SimCell(cfg, 1000 + seed) as cell:
                rgb, depth, _ = cell.render()
                frames.append(RGBDFrame(rgb, depth, cfg.intrinsics, cfg.T_base_cam))
        for name, seg in segmenters.items():
            times, cpu = [], []
            for frame in frames:
                t0, c0 = time.perf_counter(), time.process_time()
                seg.segment(frame)
                times.append((time.perf_counter() - t0) * 1000)
                cpu.append((time.process_time() - c0) * 1000)
            out.setdefault(name, {})[f"{w}x{h}"] = round(statistics.median(times), 1)
            # CPU time of this process: what the frame costs, less sensitive to a shared machine's load.
            out[name][f"{w}x{h}_cpu"] = round(statistics.median(cpu), 1)
    return out


def sam_timings(models, points_per_side: int = 8) -> dict:
    """Seconds per 640x480 frame of randomly initialised SAM-family models on this machine.

    encoder_s: the image encoder alone (``set_image``; SAM resizes every image to 1024 on the long
    side, so this does not depend on the camera's resolution); everything_s: the automatic mask
    generator with ``points_per_side``² prompts, encoder included (SAM's default grid is 32², i.e.
    16x the prompts of 8²). Untrained weights give meaningless masks and most are filtered out, so
    a trained model's mask post-processing (more masks kept) comes on top.
    """
    import torch

    from ..perception.segmentation.sam import MobileSamSegmenter, SamSegmenter

    img = np.random.default_rng(0).integers(0, 255, (480, 640, 3), dtype=np.uint8)
    out: dict = {}
    torch.manual_seed(0)
    for name in models:
        seg = (MobileSamSegmenter(random_init=True, points_per_side=points_per_side) if name == "mobilesam"
               else SamSegmenter(model_type=name, random_init=True, points_per_side=points_per_side))
        predictor = seg.generator.predictor
        with torch.inference_mode():
            predictor.set_image(img)  # warm-up
            t0 = time.perf_counter()
            predictor.set_image(img)
            enc = time.perf_counter() - t0
            t0 = time.perf_counter()
            n = len(seg.generator.generate(img))
            full = time.perf_counter() - t0
        out[name] = {"encoder_s": round(enc, 2), "everything_s": round(full, 2), "points_per_side": points_per_side,
                     "masks": n, "threads": torch.get_num_threads()}
        print(f"{name} (untrained): {out[name]}", flush=True)
        del seg, predictor
    return out


def run(args) -> dict:
    from ..perception.frame import RGBDFrame
    from ..sim.cell import CellConfig, SimCell

    n = max(1, getattr(args, "perception_scenes", 50))
    segmenters = _segmenters(args)
    print(f"perception: timing {', '.join(segmenters)} at 640x480 and 1024x768 ...", file=sys.stderr)
    timing = _time_backends(segmenters, [(640, 480), (1024, 768)], max(3, min(args.repeat, 10)))
    cfg = CellConfig()
    acc: dict[str, dict] = {name: {"seg_ms": [], "iou": [], "centre_mm": [], "size_mm": [], "graspable": 0,
                                   "graspable_ok": 0, "missed": 0, "split": 0, "merged": 0, "objects": 0,
                                   "failed_frames": 0} for name in segmenters}
    print(f"perception: scoring {n} scenes ...", file=sys.stderr)
    for seed in range(n):
        with SimCell(cfg, seed) as cell:
            rgb, depth, gt = cell.render()
            frame = RGBDFrame(rgb, depth, cfg.intrinsics, cfg.T_base_cam)
            for name, seg in segmenters.items():
                try:
                    r = score_scene(cell, frame, gt, seg)
                except Exception as exc:  # a frame a backend cannot segment is a failure, counted
                    acc[name]["failed_frames"] += 1
                    print(f"  seed {seed} {name}: {exc}", file=sys.stderr)
                    continue
                a = acc[name]
                for k in ("iou", "centre_mm", "size_mm"):
                    a[k].extend(r[k])
                a["seg_ms"].append(r["seg_ms"])
                for k in ("graspable", "graspable_ok", "missed", "split", "merged", "objects"):
                    a[k] += r[k]
    results = {}
    for name, t in timing.items():
        print(f"{name}: median wall / CPU ms per frame: " +
              ", ".join(f"{k} {t[k]} / {t[k + '_cpu']}" for k in t if not k.endswith("_cpu")))
    print(f"\n{'segmenter':<11} {'640x480':>8} {'1024x768':>9} {'mIoU':>6} {'centre mm':>10} {'p95':>6} "
          f"{'size mm':>8} {'grasp<=1cm':>10} {'missed':>7} {'split':>6} {'merged':>7}")
    for name, a in acc.items():
        r = {
            "time_ms": timing.get(name, {}),
            "scenes": n, "objects": a["objects"], "failed_frames": a["failed_frames"],
            "mean_iou": round(float(np.mean(a["iou"])), 4) if a["iou"] else None,
            "centre_error_mm_median": round(float(np.median(a["centre_mm"])), 2) if a["centre_mm"] else None,
            "centre_error_mm_p95": round(float(np.percentile(a["centre_mm"], 95)), 2) if a["centre_mm"] else None,
            "size_error_mm_median": round(float(np.median(a["size_mm"])), 2) if a["size_mm"] else None,
            "graspable_within_1cm": round(a["graspable_ok"] / a["graspable"], 4) if a["graspable"] else None,
            "graspable_objects": a["graspable"],
            "missed": a["missed"], "split": a["split"], "merged": a["merged"],
        }
        results[name] = r
        t = r["time_ms"]
        print(f"{name:<11} {t.get('640x480', float('nan')):>8} {t.get('1024x768', float('nan')):>9} "
              f"{r['mean_iou']:>6} {r['centre_error_mm_median']:>10} {r['centre_error_mm_p95']:>6} "
              f"{r['size_error_mm_median']:>8} {r['graspable_within_1cm']:>10} {r['missed']:>7} "
              f"{r['split']:>6} {r['merged']:>7}")
    try:
        moto = motorcycle(out_png=getattr(args, "perception_out", None))
    except Exception as exc:
        moto = {"error": f"{type(exc).__name__}: {exc}"}
    print(f"\nmotorcycle (skimage.data.stereo_motorcycle, geometric): {moto}")
    out = {"segmenters": results, "motorcycle": moto}
    n_layouts = max(0, getattr(args, "perception_layouts", 30))
    if n_layouts:
        from ..sim.layouts import HELD_OUT_SEEDS, TUNING_SEEDS

        print(f"perception: scoring {n_layouts} tuning + {n_layouts} held-out varied layouts ...", file=sys.stderr)
        out["varied_layouts"] = varied(segmenters, TUNING_SEEDS[:n_layouts], HELD_OUT_SEEDS[:n_layouts])
        print(f"\nvaried layouts (camera 0.8-1.6 m, 25-65 deg down; objects 4-20 cm):\n"
              f"{'segmenter':<11} {'part':<9} {'grasp<=1cm':>10} {'plain view':>10} {'missed>=4cm':>11} "
              f"{'flags agree':>11} {'ms':>6}")
        for name, parts in out["varied_layouts"].items():
            for part, r in parts.items():
                print(f"{name:<11} {part:<9} {r['graspable_within_1cm']!s:>10} {r['plain_view_graspable_within_1cm']!s:>10} "
                      f"{r['missed_4cm_or_more']:>11} {r['flags_agree']!s:>11} {r['seg_ms_median']!s:>6}")
    if getattr(args, "sam_timing", None) is not None:
        out["sam_untrained_timing"] = sam_timings(args.sam_timing or ["vit_b", "vit_l"], args.sam_points)
    return out
