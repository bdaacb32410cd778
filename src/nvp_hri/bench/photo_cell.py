"""A small RGB-D cell of a real photo: scikit-image's astronaut (Eileen Collins, NASA) seated
behind a table, seen by a camera behind the robot; the depth is ray-cast (the table top z = 0, two
boxes on it, the person and the wall behind at x = 1.5 m), so every depth and Γ is known. The live
loop's tests and its benchmark (``nvp-hri bench --only live``) play it back as a recording."""

from __future__ import annotations

import numpy as np

from ..geometry import CameraIntrinsics
from ..perception.frame import RGBDFrame

WALL_X = 1.5  # m, base frame: the person's (and the wall's) distance from the robot base
TABLE = ((0.15, 1.1), (-0.6, 0.6))  # x, y extent of the table top (z = 0)
#: (min, max, colour) of the boxes on the table, base frame, metres.
BOXES = (((0.50, 0.08, 0.0), (0.60, 0.16, 0.08), (200, 40, 40)),
         ((0.58, -0.24, 0.0), (0.66, -0.16, 0.12), (40, 60, 200)))


def camera_pose(tilt_deg: float = 35.0, position=(-0.1, 0.0, 0.9)) -> np.ndarray:
    """T_base_cam of a camera behind the base looking along +x, tilted down (optical frame)."""
    s, c = np.sin(np.radians(tilt_deg)), np.cos(np.radians(tilt_deg))
    T = np.eye(4)
    T[:3, 0] = (0.0, -1.0, 0.0)  # image right = the robot's right
    T[:3, 1] = (-s, 0.0, -c)  # image down
    T[:3, 2] = (c, 0.0, -s)  # optical axis
    T[:3, 3] = position
    return T


def render(photo: np.ndarray, K: CameraIntrinsics, T: np.ndarray, seed: int = 0):
    """(rgb, depth) of the cell with ``photo`` on the wall plane above the table's far edge."""
    from PIL import Image

    rng = np.random.default_rng(seed)
    v, u = np.mgrid[0:K.height, 0:K.width].astype(float)
    d_cam = np.stack([(u - K.cx) / K.fx, (v - K.cy) / K.fy, np.ones_like(u)], -1)
    d = d_cam @ T[:3, :3].T
    o = T[:3, 3]
    inf = np.full(u.shape, np.inf)
    rgb = np.zeros(u.shape + (3,), np.uint8)
    best = inf.copy()
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (WALL_X - o[0]) / d[..., 0]
        hit = t > 0
        best[hit] = t[hit]
        rgb[hit] = (205, 205, 215)
        t = -o[2] / d[..., 2]
        p = o + t[..., None] * d
        hit = (t > 0) & (t < best) & (p[..., 0] > TABLE[0][0]) & (p[..., 0] < TABLE[0][1]) \
            & (np.abs(p[..., 1]) < TABLE[1][1])
        best[hit] = t[hit]
        rgb[hit] = (150, 140, 128)
        for lo, hi, colour in BOXES:
            t0 = (np.asarray(lo) - o) / d
            t1 = (np.asarray(hi) - o) / d
            near = np.nanmax(np.minimum(t0, t1), -1)
            far = np.nanmin(np.maximum(t0, t1), -1)
            hit = (near <= far) & (near > 0) & (near < best)
            best[hit] = near[hit]
            rgb[hit] = colour
    # The photo on the wall, above the table's far edge (where the wall is what the camera sees).
    size = 300
    img = np.asarray(Image.fromarray(photo).resize((size, size)))
    top, left = 0, (K.width - size) // 2
    region = rgb[top:top + size, left:left + size]
    on_wall = np.isclose(best[top:top + size, left:left + size],
                         (WALL_X - o[0]) / d[top:top + size, left:left + size, 0])
    region[on_wall] = img[on_wall]
    depth = np.where(np.isfinite(best), best, 0.0).astype(np.float32)  # t along d_cam (z = 1): optical depth
    depth += rng.normal(0.0, 0.0015, depth.shape).astype(np.float32) * depth ** 2
    rgb = np.clip(rgb.astype(int) + rng.integers(-4, 5, rgb.shape), 0, 255).astype(np.uint8)
    return rgb, depth


def write_recording(folder, photo: np.ndarray, frames: int = 3, dt: float = 0.3, distinct: int | None = None):
    """A recording folder (camera.json, rgb/, depth/) of ``frames`` frames ``dt`` s apart (K, T);
    ``distinct``: render only this many (each with its own noise) and repeat them."""
    from ..perception.cameras.recording import RecordingWriter

    K = CameraIntrinsics(640, 480, 525.0, 525.0, 320.0, 240.0)
    T = camera_pose()
    renders: dict = {}
    with RecordingWriter(folder) as writer:
        for i in range(frames):
            key = i if distinct is None else i % distinct
            if key not in renders:
                renders[key] = render(photo, K, T, seed=key)
            rgb, depth = renders[key]
            writer.add(RGBDFrame(rgb, depth, K, T, i * dt))
    return K, T
