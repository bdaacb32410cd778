"""A ChArUco board in the simulated cell: a textured plane whose pose is set at will (hand-eye tests).

The board body's frame is OpenCV's board frame: origin at the printed board's top-left corner,
x along its width (image columns), y along its height (image rows), z into the board, so the
printed face looks along -z.
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np


def _write_quad_obj(path: Path, width: float, height: float) -> None:
    # Both windings, so the face renders whichever way the renderer culls. OBJ's v runs bottom-up.
    path.write_text(
        f"v 0 0 0\nv {width} 0 0\nv {width} {height} 0\nv 0 {height} 0\n"
        "vt 0 1\nvt 1 1\nvt 1 0\nvt 0 0\n"
        "vn 0 0 -1\n"
        "f 1/1/1 2/2/1 3/3/1\nf 1/1/1 3/3/1 4/4/1\n"
        "f 1/1/1 3/3/1 2/2/1\nf 1/1/1 4/4/1 3/3/1\n")


class SimBoard:
    """Adds the board of ``spec`` (a :class:`~nvp_hri.perception.calibration.BoardSpec`) to ``cell``."""

    def __init__(self, cell, spec, px_per_square: int = 120):
        from PIL import Image

        self.cell, self.spec = cell, spec
        p = cell.p
        self._dir = tempfile.TemporaryDirectory(prefix="nvp-board-")
        folder = Path(self._dir.name)
        w, h = spec.size
        _write_quad_obj(folder / "board.obj", w, h)
        Image.fromarray(np.stack([spec.image(px_per_square)] * 3, axis=-1)).save(folder / "board.png")
        vis = p.createVisualShape(p.GEOM_MESH, fileName=str(folder / "board.obj"), rgbaColor=[1, 1, 1, 1])
        self.body = p.createMultiBody(baseMass=0, baseVisualShapeIndex=vis, basePosition=[0, 0, -5])
        tex = p.loadTexture(str(folder / "board.png"))
        p.changeVisualShape(self.body, -1, textureUniqueId=tex, rgbaColor=[1, 1, 1, 1])

    def set_pose(self, T_base_board: np.ndarray) -> None:
        """Place the board (4x4, board frame -> base frame)."""
        from scipy.spatial.transform import Rotation

        quat = Rotation.from_matrix(T_base_board[:3, :3]).as_quat()  # x, y, z, w as PyBullet wants
        self.cell.p.resetBasePositionAndOrientation(self.body, T_base_board[:3, 3].tolist(), quat.tolist())

    def remove(self) -> None:
        self.cell.p.removeBody(self.body)
        self._dir.cleanup()


def simulated_views(cell, spec, T_tcp_board: np.ndarray, n: int, rng: np.random.Generator,
                    centre=(0.55, -0.05, 0.30), spread: float = 0.08, tilt_deg: float = 25.0):
    """Poses of a robot holding the board, and what the cell's camera sees of it.

    For view i the board faces the camera from near ``centre`` (+- ``spread`` m, tilted up to
    ``tilt_deg`` about random axes); the robot's TCP is where it must be to hold it there:
    ``T_base_tcp = T_base_board · T_tcp_board^-1``. Returns a list of (T_base_tcp, rgb).
    The arm itself is not moved: only the board is placed (the views test the estimation).
    """
    from scipy.spatial.transform import Rotation

    from ..geometry import invert_transform, look_at

    board = SimBoard(cell, spec)
    w, h = spec.size
    out = []
    try:
        for _ in range(n):
            c = np.asarray(centre) + rng.uniform(-spread, spread, 3)
            T = look_at(cell.config.camera_eye, c)
            T[:3, :3] = T[:3, :3] @ Rotation.from_rotvec(
                np.radians(tilt_deg) * rng.uniform(-1, 1) * _unit(rng.normal(size=3))).as_matrix()
            T[:3, 3] = c - T[:3, :3] @ np.array([w / 2, h / 2, 0.0])
            board.set_pose(T)
            rgb, _, _ = cell.render()
            out.append((T @ invert_transform(T_tcp_board), rgb))
    finally:
        board.remove()
    return out


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v)
