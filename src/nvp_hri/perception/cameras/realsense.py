"""Intel RealSense D4xx (live, or a ``.bag`` recording played back) through ``pyrealsense2``.

Depth is aligned to the colour stream by librealsense (``rs.align``), so the frame's intrinsics and
distortion are the colour camera's; ``T_base_cam`` (colour optical frame -> base) comes from the
cell's hand-eye calibration (``nvp-hri calibrate``). Needs ``pip install 'nvp-hri[realsense]'``.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from ...errors import CameraError, ConfigError, DependencyMissing, EndOfStream, FrameTimeout
from ...geometry import CameraIntrinsics
from ..frame import RGBDFrame
from .base import Camera


def _rs():
    try:
        import pyrealsense2 as rs
    except ImportError:
        raise DependencyMissing("the realsense camera needs pyrealsense2: pip install 'nvp-hri[realsense]'") from None
    return rs


class RealSenseCamera(Camera):
    """A D4xx camera, or a ``.bag`` file played back (``bag=PATH``; not in real time, every frame read).

    T_base_cam: (4, 4) colour optical frame -> base frame (required: frames are put in the base frame).
    serial: pick one camera when several are plugged in. width, height, fps: the stream profile
        (colour and depth alike). timeout_s: a read waiting longer is a FrameTimeout.
    A frame number that does not advance is a StaleFrame; the end of a bag is EndOfStream.
    """

    name = "realsense"

    @classmethod
    def from_cell(cls, cell_file, context=None) -> RealSenseCamera:
        """``camera.T_base_cam`` of the cell file and its ``[camera.options]`` (serial, bag, width, ...)."""
        opts = dict(cell_file.options.get("camera", {}))
        try:
            return cls(cell_file.T_base_cam, **opts)
        except TypeError as exc:
            raise ConfigError(f"{cell_file.source}: camera.options: {exc}") from None

    def __init__(self, T_base_cam, serial: str | None = None, bag: str | os.PathLike | None = None,
                 width: int = 640, height: int = 480, fps: int = 30, timeout_s: float = 1.0):
        super().__init__()
        T = np.asarray(T_base_cam, dtype=float)
        if T.shape != (4, 4) or not np.all(np.isfinite(T)):
            raise ConfigError("RealSenseCamera.T_base_cam: expected a finite 4x4 matrix (run nvp-hri calibrate)")
        if not timeout_s > 0:
            raise ConfigError(f"RealSenseCamera.timeout_s: expected positive seconds, got {timeout_s!r}")
        self.T_base_cam = T
        self.serial = serial
        self.bag = None if bag is None else Path(bag)
        if self.bag is not None and not self.bag.is_file():
            raise ConfigError(f"RealSenseCamera.bag: {self.bag} not found")
        self.size = (int(width), int(height), int(fps))
        self.timeout_ms = int(timeout_s * 1000)
        self._pipeline = None

    def _open_impl(self) -> None:
        rs = _rs()
        w, h, fps = self.size
        config = rs.config()
        if self.bag is not None:
            config.enable_device_from_file(str(self.bag), repeat_playback=False)
        elif self.serial:
            config.enable_device(self.serial)
        if self.bag is None:
            config.enable_stream(rs.stream.depth, w, h, rs.format.z16, fps)
            config.enable_stream(rs.stream.color, w, h, rs.format.rgb8, fps)
        else:
            config.enable_stream(rs.stream.depth)
            config.enable_stream(rs.stream.color)
        pipeline = rs.pipeline()
        try:
            profile = pipeline.start(config)
        except RuntimeError as exc:
            raise CameraError(f"realsense: cannot start {'the bag ' + str(self.bag) if self.bag else 'the camera'} "
                              f"({exc})") from None
        device = profile.get_device()
        if self.bag is not None:
            device.as_playback().set_real_time(False)
        self._depth_scale = float(device.first_depth_sensor().get_depth_scale())
        self._align = rs.align(rs.stream.color)
        self._pipeline = pipeline

    def _close_impl(self) -> None:
        if self._pipeline is not None:
            try:
                self._pipeline.stop()
            finally:
                self._pipeline = None

    def _read_impl(self) -> tuple[RGBDFrame, object]:
        ok, frames = self._pipeline.try_wait_for_frames(self.timeout_ms)
        if not ok:
            if self.bag is not None:
                raise EndOfStream(f"realsense: no more frames in {self.bag}")
            raise FrameTimeout(f"realsense: no frame within {self.timeout_ms} ms")
        aligned = self._align.process(frames)
        depth_frame, color_frame = aligned.get_depth_frame(), aligned.get_color_frame()
        if not depth_frame or not color_frame:
            raise CameraError("realsense: a frameset without depth or colour")
        intr = color_frame.profile.as_video_stream_profile().intrinsics
        K = CameraIntrinsics(intr.width, intr.height, intr.fx, intr.fy, intr.ppx, intr.ppy)
        # librealsense reports Brown-Conrady coefficients in OpenCV's order (k1, k2, p1, p2, k3).
        coeffs = tuple(float(c) for c in intr.coeffs) if str(intr.model).endswith("brown_conrady") else None
        rgb = np.asanyarray(color_frame.get_data()).copy()
        depth = np.asanyarray(depth_frame.get_data()).astype(np.float32) * np.float32(self._depth_scale)
        frame = RGBDFrame(rgb, depth, K, self.T_base_cam, color_frame.get_timestamp() / 1000.0, coeffs)
        return frame, int(color_frame.get_frame_number())
