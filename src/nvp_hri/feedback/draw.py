"""Pictures of an interaction: what the operator would see on the feedback screen.

Graspable objects are outlined in green, obstacles (too wide for the gripper) in orange, each with
its Γ index; the pointing ray is drawn through the two joints it is made of (eye → index fingertip of
the extended arm by default, the paper's elbow → wrist on request); locked targets get a thick
high-contrast box and their action as a label.
"""

from __future__ import annotations

import numpy as np
from PIL import Image, ImageDraw
from scipy import ndimage

from ..geometry import invert_transform, project, transform_points

GRASPABLE = (40, 220, 90)
OBSTACLE = (255, 150, 30)
TARGET = (255, 255, 0)
RAY = (255, 40, 200)


PATH = (0, 230, 255)


def _ray_of(skeleton, T_base_cam, kind: str):
    """The ``kind`` ray of the extended arm of a camera- or base-frame skeleton (base frame), or None."""
    from ..errors import NvpHriError
    from ..posture.pointing import pointing_ray

    base = skeleton if skeleton.frame == "base" else skeleton.to_base(T_base_cam)
    try:
        return pointing_ray(base, kind, "auto")
    except (NvpHriError, ValueError):
        return None


def mask_edge(mask: np.ndarray, width: int = 2):
    """The ``width``-pixel inner edge of a boolean image mask, as (the mask's bounding-box slices,
    the edge inside that box); None for an empty mask. Eroded on the box alone, not the frame: a
    picture of Γ costs ~1 ms of edges instead of ~20 (``nvp-hri bench --only feedback``)."""
    rows, cols = np.flatnonzero(mask.any(axis=1)), np.flatnonzero(mask.any(axis=0))
    if not rows.size:
        return None
    box = (slice(rows[0], rows[-1] + 1), slice(cols[0], cols[-1] + 1))
    crop = mask[box]
    # Pixels outside the image count as outside the mask, as they do for the whole-frame erosion.
    inner = ndimage.binary_erosion(np.pad(crop, width), iterations=width)[width:-width, width:-width]
    return box, crop & ~inner


def draw_interaction(frame, scene, skeleton=None, intent=None, verdict=None, highlight: int | None = None,
                     highlight_label: str = "say confirm", ray=None, ray_kind: str = "eye_index") -> Image.Image:
    """RGB frame + scene masks/indices + pointing ray + intent targets + planned path + highlight.

    The ray is ``ray`` (a base-frame :class:`~nvp_hri.posture.pointing.PointingRay`, the one the
    tracker used) or else the ``ray_kind`` ray of the extended arm of ``skeleton`` (a camera- or
    base-frame skeleton). Also: intent
    targets + the planned TCP path of a cross-check ``verdict`` (cyan, waypoints as dots,
    collisions red) + the currently ``highlight``-ed object (a thick yellow-on-black frame)."""
    img = frame.rgb.copy()
    for o in scene.objects:
        if o.mask is None:
            continue
        edge = mask_edge(o.mask)
        if edge is not None:
            img[edge[0]][edge[1]] = GRASPABLE if o.graspable else OBSTACLE
    pil = Image.fromarray(img)
    draw = ImageDraw.Draw(pil)
    K = frame.intrinsics
    T_cam_base = invert_transform(frame.T_base_cam)

    def to_px(points_base):
        return project(transform_points(T_cam_base, np.atleast_2d(points_base)), K)

    def pixel_box(o, pad: int) -> list:
        """The object's box in the image: its mask's bounds (or a square around its centre), padded."""
        if o.mask is not None and o.mask.any():
            rows, cols = np.nonzero(o.mask)
            return [cols.min() - pad, rows.min() - pad, cols.max() + pad, rows.max() + pad]
        (u, v), = to_px(o.box_center)
        return [u - 24 - pad, v - 24 - pad, u + 24 + pad, v + 24 + pad]

    for o in scene.objects:
        u, v = to_px(o.box_center)[0]
        if np.isfinite(u):
            draw.text((u - 4, v - 6), str(o.index), fill=(255, 255, 255), stroke_width=2, stroke_fill=(0, 0, 0))
    if intent is not None:
        for step in intent.steps:
            if step.target is None or step.target not in scene:
                continue
            o = scene.get(step.target)
            box = pixel_box(o, 6)
            draw.rectangle(box, outline=TARGET, width=4)
            draw.text((box[0], box[1] - 14), f"{step.action} #{o.index}", fill=TARGET, stroke_width=2,
                      stroke_fill=(0, 0, 0))
    if highlight is not None and highlight in scene:
        o = scene.get(highlight)
        box = pixel_box(o, 12)
        draw.rectangle(box, outline=(0, 0, 0), width=12)  # black under yellow: visible on any background
        draw.rectangle([box[0] + 3, box[1] + 3, box[2] - 3, box[3] - 3], outline=TARGET, width=6)
        font = _font(22)
        label = f"#{o.index} {highlight_label}"
        ty = box[1] - 30 if box[1] > 34 else box[3] + 4
        draw.text((box[0], ty), label, fill=TARGET, font=font, stroke_width=3, stroke_fill=(0, 0, 0))
    if ray is None and skeleton is not None:
        ray = _ray_of(skeleton, frame.T_base_cam, ray_kind)
    if ray is not None:
        # Drawn through the two joints it is made of (thick), then on past the hand (thin).
        px = to_px(np.array([ray.p1, ray.origin, ray.origin + 1.2 * ray.direction]))
        if np.all(np.isfinite(px)):
            draw.line([tuple(px[0]), tuple(px[1])], fill=RAY, width=5)
            draw.line([tuple(px[1]), tuple(px[2])], fill=RAY, width=2)
    if verdict is not None and verdict.segments:
        pts = [verdict.segments[0].start] + [seg.end for seg in verdict.segments]
        px = to_px(np.asarray(pts))
        ok = np.all(np.isfinite(px), axis=1)
        for (a, b), good in zip(zip(px[:-1], px[1:]), ok[:-1] & ok[1:]):
            if good:
                draw.line([tuple(a), tuple(b)], fill=PATH, width=2)
        for u, v in px[ok]:
            draw.ellipse([u - 3, v - 3, u + 3, v + 3], fill=PATH)
        for c in verdict.collisions:
            (u, v), = to_px(np.asarray(c.point))
            if np.isfinite(u):
                draw.ellipse([u - 6, v - 6, u + 6, v + 6], outline=(255, 0, 0), width=3)
    draw.rectangle([0, K.height - 22, K.width, K.height], fill=(0, 0, 0))
    n_g = sum(o.graspable for o in scene.objects)
    draw.text((6, K.height - 18), f"{len(scene.objects)} objects: {n_g} graspable (green), "
                                  f"{len(scene.objects) - n_g} obstacles (orange)", fill=(255, 255, 255))
    return pil


def _font(size: int):
    """A scalable font when one is installed (DejaVu on Debian), else PIL's default at that size."""
    from PIL import ImageFont

    for name in ("DejaVuSans-Bold.ttf", "/usr/share/fonts/truetype/dejavu/DejaVuSans-Bold.ttf"):
        try:
            return ImageFont.truetype(name, size)
        except OSError:
            continue
    return ImageFont.load_default(size)

