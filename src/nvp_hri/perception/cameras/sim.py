"""The simulated cell's RGB-D camera (PyBullet TinyRenderer) behind the :class:`Camera` interface."""

from __future__ import annotations

from dataclasses import replace

from ...errors import ConfigError
from ...registry import refuse_options
from ..frame import RGBDFrame
from .base import Camera


class SimCamera(Camera):
    """Renders the camera of a :class:`~nvp_hri.sim.cell.SimCell`.

    cell: an existing cell (not closed by this camera), or None to build one from ``seed`` and
        ``config`` on open (closed with the camera).
    period: simulated seconds between frames (the frame timestamp advances by this per read), unless
        ``clock`` (a callable giving seconds on the interaction loop's clock) stamps each frame.
    still: a frame of a cell in which nothing moved since the last render is that render again (a
        full render takes ~0.2 s on a 2-core CPU and would hold up the loop's 30 Hz watch of the
        operator, who is not rendered); False renders every read anew (fresh depth noise).
    No frame repeats its key, so none is a :class:`~nvp_hri.errors.StaleFrame`.
    """

    name = "sim"

    def __init__(self, cell=None, seed: int = 0, config=None, period: float = 1 / 30, clock=None,
                 still: bool = True):
        super().__init__()
        if not period > 0:
            raise ConfigError(f"SimCamera.period must be positive seconds, got {period!r}")
        self._given = cell
        self._seed = seed
        self._config = config
        self._period = float(period)
        self._clock = clock
        self._still = bool(still)
        self.cell = cell
        self._count = 0
        self._cached = None  # (state key, rgb, depth, body ids)
        #: The ground-truth body id image of the last read (scoring only; never an input).
        self.last_body_ids = None

    @classmethod
    def from_cell(cls, cell_file, context=None) -> SimCamera:
        """The camera of the loop's simulated world, stamped on the loop's clock."""
        from ...config import StageContext

        world = (context or StageContext()).require_world("camera 'sim'")
        refuse_options(cell_file, "camera", "the 'sim' camera (the simulated world's, set by [sim])")
        return cls(world.cell, clock=context.clock)

    def _open_impl(self) -> None:
        if self._given is None:
            from ...sim.cell import SimCell

            self.cell = SimCell(self._config, self._seed)
        self._count = 0
        self._cached = None

    def _close_impl(self) -> None:
        if self._given is None and self.cell is not None:
            self.cell.close()
            self.cell = None

    def _stamp(self) -> float:
        return float(self._clock()) if self._clock is not None else self._count * self._period

    def _read_impl(self) -> tuple[RGBDFrame, object]:
        cfg = self.cell.config
        key = self.cell.state_key() if self._still else None
        if key is None or self._cached is None or self._cached[0] != key:
            rendered = self.cell.render()
            for image in rendered:  # shared by every frame of a still cell: nobody may edit them
                image.setflags(write=False)
            self._cached = (key, *rendered)
        _, rgb, depth, self.last_body_ids = self._cached
        frame = RGBDFrame(rgb, depth, cfg.intrinsics, cfg.T_base_cam, self._stamp())
        self._count += 1
        return frame, self._count

    def read_watch(self) -> RGBDFrame:
        """A 160×120 frame for watching while the arm moves: PyBullet holds the interpreter while it
        renders, and a full frame would hold up the simulated arm's control loop."""
        cell = self.cell
        full = cell.config
        cell.config = replace(full, image_width=160, image_height=120)
        try:
            rgb, depth, _ = cell.render()
            return RGBDFrame(rgb, depth, cell.config.intrinsics, full.T_base_cam, self._stamp())
        finally:
            cell.config = full
