"""Score segmentation and Γ against the simulator's ground truth (evaluation only, never an input)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
from scipy.optimize import linear_sum_assignment

from ..scene import Scene


def score_segmentation(masks: Sequence[np.ndarray], gt_body_ids: np.ndarray, object_bodies: Mapping[int, str],
                       min_iou: float = 0.5, min_visible_px: int = 1) -> dict:
    """Match predicted masks to ground-truth object masks one-to-one by IoU (Hungarian).

    masks: (H, W) bool predicted masks. gt_body_ids: (H, W) int body id per pixel (-1 background),
    as ``SimCell.render()`` returns it. object_bodies: body id -> name of the objects to score
    (leave the table and the robot out: a mask on them counts as spurious).
    A pair counts as a match when its IoU >= ``min_iou``; an object is *visible* when it covers at
    least ``min_visible_px`` pixels.

    Returns a dict:
      ``objects``: body -> {"name", "gt_pixels", "iou" (with its Hungarian partner, 0 if none),
                   "mask" (index of the matched mask or None)}, for every body in object_bodies;
      ``mean_iou``: mean "iou" over the visible objects (nan when none is visible);
      ``misses``: visible bodies without a match; ``spurious``: indices of masks matching no object;
      ``mask_majority``: per mask, the GT body id covering most of it (-1 background).
    """
    gt = np.asarray(gt_body_ids)
    bodies = [int(b) for b in object_bodies]
    areas = np.array([int(np.count_nonzero(gt == b)) for b in bodies], dtype=np.int64)
    pred_areas = np.array([int(np.count_nonzero(m)) for m in masks], dtype=np.int64)
    inter = np.zeros((len(bodies), len(masks)), dtype=np.int64)
    majority = []
    column = {b: i for i, b in enumerate(bodies)}
    for j, m in enumerate(masks):
        if m.shape != gt.shape:
            raise ValueError(f"score_segmentation: masks[{j}] has shape {m.shape}, the ground truth {gt.shape}")
        ids, counts = np.unique(gt[m], return_counts=True)
        majority.append(int(ids[np.argmax(counts)]) if ids.size else -1)
        for body, n in zip(ids.tolist(), counts.tolist()):
            if body in column:
                inter[column[body], j] = n
    union = areas[:, None] + pred_areas[None, :] - inter
    iou = np.where(union > 0, inter / np.maximum(union, 1), 0.0)

    partner: dict[int, int] = {}
    if iou.size:
        rows, cols = linear_sum_assignment(-iou)
        partner = {int(r): int(c) for r, c in zip(rows, cols) if iou[r, c] > 0}
    objects, misses, matched_masks = {}, [], set()
    for i, body in enumerate(bodies):
        j = partner.get(i)
        value = float(iou[i, j]) if j is not None else 0.0
        accepted = j is not None and value >= min_iou
        if accepted:
            matched_masks.add(j)
        elif areas[i] >= min_visible_px:
            misses.append(body)
        objects[body] = {"name": object_bodies[body], "gt_pixels": int(areas[i]), "iou": value,
                         "mask": j if accepted else None}
    visible = [objects[b]["iou"] for b, a in zip(bodies, areas) if a >= min_visible_px]
    return {
        "objects": objects,
        "mean_iou": float(np.mean(visible)) if visible else float("nan"),
        "misses": misses,
        "spurious": [j for j in range(len(masks)) if j not in matched_masks],
        "mask_majority": majority,
    }


def centroid_errors(scene: Scene, cell, gt_body_ids: np.ndarray | None = None, min_iou: float = 0.5,
                    max_distance: float = 0.10) -> dict[int, dict]:
    """Distance between each ground-truth object's AABB centre and its matched object's box centre.

    scene: the perceived Γ. cell: the :class:`~nvp_hri.sim.cell.SimCell` it was seen in.
    With ``gt_body_ids`` (the render's id image) and masks on the scene objects, objects are matched
    through :func:`score_segmentation` (IoU >= ``min_iou``); otherwise one-to-one by nearest box
    centre (Hungarian), pairs further than ``max_distance`` apart left unmatched.

    Returns body -> {"name", "index" (scene object index), "error" (metres), "gt_center", "center"
    ((3,) base frame)} for every matched ground-truth object; unmatched ones are absent.
    """
    gt_centres = {o.body: (np.add(*cell.aabb(o.body)) / 2, o.name) for o in cell.objects}
    pairs: list[tuple[int, int]] = []  # (body, position in scene.objects)
    if gt_body_ids is not None and all(o.mask is not None for o in scene.objects):
        score = score_segmentation([o.mask for o in scene.objects], gt_body_ids,
                                   {b: name for b, (_, name) in gt_centres.items()}, min_iou=min_iou)
        pairs = [(b, r["mask"]) for b, r in score["objects"].items() if r["mask"] is not None]
    elif scene.objects and gt_centres:
        bodies = list(gt_centres)
        dist = np.array([[np.linalg.norm(gt_centres[b][0] - o.box_center) for o in scene.objects] for b in bodies])
        rows, cols = linear_sum_assignment(dist)
        pairs = [(bodies[r], int(c)) for r, c in zip(rows, cols) if dist[r, c] <= max_distance]
    out = {}
    for body, k in pairs:
        obj = scene.objects[k]
        gt_centre, name = gt_centres[body]
        out[body] = {"name": name, "index": obj.index, "error": float(np.linalg.norm(obj.box_center - gt_centre)),
                     "gt_center": gt_centre, "center": np.asarray(obj.box_center, dtype=float)}
    return out
