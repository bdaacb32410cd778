"""The RGB-D camera interface: one lifecycle for every source of frames.

``open()`` / ``close()`` (or ``with camera:``), ``read() -> RGBDFrame``. Every backend raises the
same typed errors: :class:`~nvp_hri.errors.DeviceNotConnected` when read while closed,
:class:`~nvp_hri.errors.FrameTimeout` when no frame comes in time, :class:`~nvp_hri.errors.StaleFrame`
when the device hands back a frame it already gave (never silently reused),
:class:`~nvp_hri.errors.EndOfStream` at the end of a recording, and
:class:`~nvp_hri.errors.CameraError` for anything else.
"""

from __future__ import annotations

from abc import ABC, abstractmethod

from ...errors import DeviceNotConnected, StaleFrame
from ...registry import build_backend, build_from_options
from ..frame import RGBDFrame


class Camera(ABC):
    """An RGB-D source whose frames carry their own intrinsics, distortion and ``T_base_cam``."""

    #: The registry name of the backend.
    name: str = ""

    def __init__(self) -> None:
        self._open = False
        self._last_key: object = None

    @property
    def is_open(self) -> bool:
        return self._open

    def open(self) -> Camera:
        """Connect to the device / file. Idempotent. Returns self."""
        if not self._open:
            self._open_impl()
            self._open = True
            self._last_key = None
        return self

    def close(self) -> None:
        """Release the device. Idempotent; safe after a failed open."""
        if self._open:
            self._open = False
            self._close_impl()

    def read(self) -> RGBDFrame:
        """The next frame; see the module docstring for the errors."""
        if not self._open:
            raise DeviceNotConnected(f"camera {self.name!r}: read() before open() (use `with camera:`)")
        frame, key = self._read_impl()
        if key is not None and key == self._last_key:
            raise StaleFrame(f"camera {self.name!r}: frame {key!r} was already delivered")
        self._last_key = key
        return frame

    def read_watch(self) -> RGBDFrame:
        """A frame for watching the operator while the arm moves; a backend may make it cheaper
        than :meth:`read` (the simulated camera renders it small)."""
        return self.read()

    @classmethod
    def from_cell(cls, cell_file, context=None) -> Camera:
        """The camera a cell file names, from its ``[camera.options]``."""
        return build_from_options(cls, cell_file, "camera")

    def __enter__(self) -> Camera:
        return self.open()

    def __exit__(self, *exc) -> None:
        self.close()

    @abstractmethod
    def _open_impl(self) -> None: ...

    @abstractmethod
    def _close_impl(self) -> None: ...

    @abstractmethod
    def _read_impl(self) -> tuple[RGBDFrame, object]:
        """Return (frame, key): key identifies the frame (a frame number), None if it cannot repeat."""


#: Backend name -> "module:Class". Modules are imported only when built.
CAMERAS: dict[str, str] = {
    "sim": "nvp_hri.perception.cameras.sim:SimCamera",
    "recording": "nvp_hri.perception.cameras.recording:RecordingCamera",
    "realsense": "nvp_hri.perception.cameras.realsense:RealSenseCamera",
    "ros": "nvp_hri.perception.cameras.ros:RosCamera",
    "rosbag": "nvp_hri.perception.cameras.rosbag:RosbagCamera",
}


def build_camera(name: str, **kwargs) -> Camera:
    """Instantiate the camera registered as ``name`` (not yet opened); ConfigError lists the known names."""
    return build_backend(CAMERAS, "camera", name, **kwargs)
