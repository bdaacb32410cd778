"""The simulated cell's RGB-D camera (PyBullet TinyRenderer) behind the :class:`Camera` interface."""

from __future__ import annotations

from ...errors import ConfigError
from ..frame import RGBDFrame
from .base import Camera


class SimCamera(Camera):
    """Renders the camera of a :class:`~nvp_hri.sim.cell.SimCell`.

    cell: an existing cell (not closed by this camera), or None to build one from ``seed`` and
        ``config`` on open (closed with the camera).
    period: simulated seconds between frames (the frame timestamp advances by this per read).
    Each read renders anew (fresh depth noise), so no frame repeats.
    """

    name = "sim"

    def __init__(self, cell=None, seed: int = 0, config=None, period: float = 1 / 30):
        super().__init__()
        if not period > 0:
            raise ConfigError(f"SimCamera.period must be positive seconds, got {period!r}")
        self._given = cell
        self._seed = seed
        self._config = config
        self._period = float(period)
        self.cell = cell
        self._count = 0
        #: The ground-truth body id image of the last read (scoring only; never an input).
        self.last_body_ids = None

    def _open_impl(self) -> None:
        if self._given is None:
            from ...sim.cell import SimCell

            self.cell = SimCell(self._config, self._seed)
        self._count = 0

    def _close_impl(self) -> None:
        if self._given is None and self.cell is not None:
            self.cell.close()
            self.cell = None

    def _read_impl(self) -> tuple[RGBDFrame, object]:
        cfg = self.cell.config
        rgb, depth, self.last_body_ids = self.cell.render()
        frame = RGBDFrame(rgb, depth, cfg.intrinsics, cfg.T_base_cam, self._count * self._period)
        self._count += 1
        return frame, self._count
