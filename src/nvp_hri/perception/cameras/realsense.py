"""Intel RealSense D4xx (live, or a recording played back) through ``pyrealsense2``.

Depth is aligned to the colour stream by librealsense (``rs.align``), so the frame's intrinsics and
distortion are the colour camera's; ``T_base_cam`` (colour optical frame -> base) comes from the
cell's hand-eye calibration (``nvp-hri calibrate``). Needs ``pip install 'nvp-hri[realsense]'``.

Recordings: what the SDK's recorder writes (``.db3``, rosbag2, from librealsense 2.56 on; ``.bag``,
ROS 1, from older versions and ``realsense-viewer``). :func:`write_recording` makes one from
:class:`~nvp_hri.perception.frame.RGBDFrame` s through the SDK's own software device and recorder.
The SDK's depth post-processing filters (``spatial``, ``temporal``, ``hole_filling``) run on request,
on the depth stream before it is aligned to colour, as Intel recommends.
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


#: The SDK's depth post-processing filters, by the names a cell file uses, in the order they run.
FILTERS = ("spatial", "temporal", "hole_filling")


def recording_streams(path: str | os.PathLike) -> dict[str, tuple[int, int, int]]:
    """The video streams a RealSense recording holds: {"depth" | "color" | ...: (width, height, fps)}.
    CameraError when the SDK cannot read the file."""
    rs = _rs()
    try:
        device = rs.context().load_device(str(path))
    except RuntimeError as exc:
        raise CameraError(f"realsense: cannot read the recording {path} ({exc})") from None
    out = {}
    for sensor in device.query_sensors():
        for profile in sensor.get_stream_profiles():
            if profile.is_video_stream_profile():
                v = profile.as_video_stream_profile()
                out.setdefault(str(profile.stream_type()).split(".")[-1], (v.width(), v.height(), profile.fps()))
    return out


def _intrinsics(rs, K, distortion):
    i = rs.intrinsics()
    i.width, i.height, i.fx, i.fy, i.ppx, i.ppy = K.width, K.height, K.fx, K.fy, K.cx, K.cy
    if distortion is None:
        i.model, i.coeffs = rs.distortion.none, [0.0] * 5
    else:
        i.model, i.coeffs = rs.distortion.brown_conrady, [float(c) for c in distortion]
    return i


def write_recording(path: str | os.PathLike, frames, depth_scale: float = 0.001, fps: int = 30) -> Path:
    """Record ``frames`` (:class:`RGBDFrame` s of one size, depth already aligned to colour) with the
    SDK's recorder, through a software device that has a depth and a colour sensor with the frames'
    intrinsics and distortion, as a RealSense D4xx would: depth as z16 in ``depth_scale`` metres per
    unit (0.001: 1 mm), colour as rgb8, one frame every 1/fps s (the writer keeps that pace, so the
    recording plays back at its real rate). ``path`` must end in ``.db3`` (librealsense >= 2.56
    writes rosbag2). Returns the path. The writer holds no camera: tests and users without one can
    make recordings that the ``realsense`` camera then plays through the SDK."""
    import time

    rs = _rs()
    path = Path(path)
    if path.suffix != ".db3":
        raise ConfigError(f"write_recording: {path}: the SDK records to .db3 (rosbag2) files")
    if not 0 < depth_scale < 1 or not 0 < fps <= 300:
        raise ConfigError(f"write_recording: depth_scale in (0, 1) m and fps in (0, 300], got {depth_scale}, {fps}")
    frames = list(frames)
    if not frames:
        raise ConfigError("write_recording: no frames")
    K, dist = frames[0].intrinsics, frames[0].distortion
    device = rs.software_device()
    sensors, profiles = {}, {}
    for uid, (name, stream, fmt, bpp) in enumerate((("Depth", rs.stream.depth, rs.format.z16, 2),
                                                     ("Color", rs.stream.color, rs.format.rgb8, 3))):
        vs = rs.video_stream()
        vs.type, vs.index, vs.uid, vs.width, vs.height = stream, 0, uid, K.width, K.height
        vs.fps, vs.bpp, vs.fmt, vs.intrinsics = fps, bpp, fmt, _intrinsics(rs, K, dist)
        sensors[name] = device.add_sensor(name)
        profiles[name] = sensors[name].add_video_stream(vs, True)
    sensors["Depth"].add_read_only_option(rs.option.depth_units, float(depth_scale))
    identity = rs.extrinsics()
    identity.rotation, identity.translation = [1.0, 0, 0, 0, 1.0, 0, 0, 0, 1.0], [0.0, 0.0, 0.0]
    profiles["Depth"].register_extrinsics_to(profiles["Color"], identity)  # depth is aligned already
    recorder = rs.recorder(str(path), device)
    alive = []  # the SDK reads the pixels after on_video_frame returns: keep them until the end
    for name in sensors:
        sensors[name].open(profiles[name])
        sensors[name].start(lambda f: None)
    try:
        t0 = time.monotonic()
        for n, frame in enumerate(frames):
            if frame.shape != (K.height, K.width) or frame.intrinsics != K:
                raise ConfigError(f"write_recording: frame {n} is {frame.intrinsics}, frame 0 {K}: one size only")
            z = np.nan_to_num(frame.depth, nan=0.0) / depth_scale
            depth = np.ascontiguousarray(np.clip(np.round(z), 0, 65535).astype(np.uint16))
            rgb = np.ascontiguousarray(frame.rgb, dtype=np.uint8)
            alive += [depth, rgb]
            for name, data, bpp in (("Depth", depth, 2), ("Color", rgb, 3)):
                f = rs.software_video_frame()
                f.pixels, f.bpp, f.stride = data, bpp, K.width * bpp
                f.timestamp, f.domain, f.frame_number = n * 1000.0 / fps, rs.timestamp_domain.hardware_clock, n
                f.profile = profiles[name].as_video_stream_profile()
                if name == "Depth":
                    f.depth_units = float(depth_scale)
                sensors[name].on_video_frame(f)
            time.sleep(max(0.0, t0 + (n + 1) / fps - time.monotonic()))
    finally:
        for sensor in sensors.values():
            sensor.stop()
            sensor.close()
        del recorder  # the recorder writes the file out when it goes
    return path


class RealSenseCamera(Camera):
    """A D4xx camera, or a recording played back (``bag=PATH``, ``.bag`` or ``.db3``).

    T_base_cam: (4, 4) colour optical frame -> base frame (required: frames are put in the base frame).
    serial: pick one camera when several are plugged in. width, height, fps: the stream profile
        (colour and depth alike); for a recording, None takes the recording's, and a size that
        differs from it is a ConfigError. timeout_s: a read waiting longer is a FrameTimeout.
    realtime: a recording is played at its recorded rate (frames dropped if reading is slower, as
        from a camera) when True, every frame as fast as read when False (the default).
    filters: SDK depth filters to run, any of :data:`FILTERS` (they run in that order).
    A frame number that does not advance is a StaleFrame; the end of a recording is EndOfStream.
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
                 width: int | None = None, height: int | None = None, fps: int | None = None, timeout_s: float = 1.0,
                 realtime: bool = False, filters=()):
        super().__init__()
        T = np.asarray(T_base_cam, dtype=float)
        if T.shape != (4, 4) or not np.all(np.isfinite(T)):
            raise ConfigError("RealSenseCamera.T_base_cam: expected a finite 4x4 matrix (run nvp-hri calibrate)")
        if isinstance(timeout_s, bool) or not isinstance(timeout_s, (int, float)) or not 0 < timeout_s < 3600:
            raise ConfigError(f"RealSenseCamera.timeout_s: expected positive seconds, got {timeout_s!r}")
        self.T_base_cam = T
        self.serial = serial
        self.bag = None if bag is None else Path(bag)
        if self.bag is not None and not self.bag.is_file():
            raise ConfigError(f"RealSenseCamera.bag: {self.bag} not found")
        for name, value in (("width", width), ("height", height), ("fps", fps)):
            if value is not None and (isinstance(value, bool) or not isinstance(value, int) or not 0 < value <= 10000):
                raise ConfigError(f"RealSenseCamera.{name}: expected a positive integer, got {value!r}")
        self.requested = (width, height, fps)
        self.size = (width or 640, height or 480, fps or 30)
        if not isinstance(realtime, bool):
            raise ConfigError(f"RealSenseCamera.realtime: expected true or false, got {realtime!r}")
        self.realtime = realtime
        if not isinstance(filters, (list, tuple)) or not all(isinstance(f, str) for f in filters):
            raise ConfigError(f"RealSenseCamera.filters: expected a list of names from {list(FILTERS)}, got {filters!r}")
        unknown = [f for f in filters if f not in FILTERS]
        if unknown:
            raise ConfigError(f"RealSenseCamera.filters: unknown {unknown}; known: {', '.join(FILTERS)}")
        self.filters = tuple(f for f in FILTERS if f in filters)
        self.timeout_ms = int(timeout_s * 1000)
        self._pipeline = None

    def _check_recording(self) -> None:
        """ConfigError / CameraError before the SDK's own 'could not resolve requests'."""
        streams = recording_streams(self.bag)
        missing = [s for s in ("depth", "color") if s not in streams]
        if missing:
            raise CameraError(f"realsense: the recording {self.bag} has no {' and no '.join(missing)} stream "
                              f"(it holds: {', '.join(sorted(streams)) or 'no video'}); record depth and colour")
        size = streams["color"]
        for name, want, have in zip(("width", "height", "fps"), self.requested, size):
            if want is not None and want != have:
                raise ConfigError(f"realsense: {name} = {want}, but the recording {self.bag} has colour at "
                                  f"{size[0]}x{size[1]}, {size[2]} fps; leave {name} out to take the recording's")
        self.size = size

    def _open_impl(self) -> None:
        rs = _rs()
        if self.bag is not None:
            self._check_recording()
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
        if self.bag is not None and not self.realtime:
            # The pipeline starts playing in real time: rewind to the first frame once every frame
            # waits for its reader, or the first frames are gone before the first read.
            import datetime

            playback = device.as_playback()
            playback.pause()
            playback.set_real_time(False)
            playback.seek(datetime.timedelta(0))
            playback.resume()
        self._depth_scale = float(device.first_depth_sensor().get_depth_scale())
        self._align = rs.align(rs.stream.color)
        self._filters = [{"spatial": rs.spatial_filter, "temporal": rs.temporal_filter,
                          "hole_filling": rs.hole_filling_filter}[name]() for name in self.filters]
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
        for f in self._filters:  # a depth filter given a frameset replaces the depth frame in it
            frames = f.process(frames).as_frameset()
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
