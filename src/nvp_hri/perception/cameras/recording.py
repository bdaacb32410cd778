"""A folder of recorded RGB-D frames, read back as a camera; and the atomic writer that makes one.

Layout (what ``nvp-hri record`` writes, and what any other tool can write)::

    FOLDER/
      camera.json
      rgb/000000.png      8-bit RGB (or RGBA, alpha ignored), W x H
      depth/000000.png    16-bit single channel; metres = value * depth_scale; 0 = no reading
      depth/000001.npy    (or) a 2D array of any numeric dtype; metres = value * depth_scale;
                          0 or NaN = no reading

``camera.json``::

    {
      "format": "nvp-hri-recording", "version": 1,
      "width": 640, "height": 480,
      "K": [[fx, 0, cx], [0, fy, cy], [0, 0, 1]],   // pixels, of the depth image (aligned to RGB)
      "distortion": [k1, k2, p1, p2, k3],           // OpenCV order; [] or omitted: none
      "depth_scale": 0.0001,                        // metres per depth unit
      "T_base_cam": [[...4 rows of 4...]],          // camera optical frame -> robot base frame
      "frames": [{"rgb": "rgb/000000.png", "depth": "depth/000000.png", "timestamp": 0.0}, ...]
    }

Without ``"frames"`` the frames are the files of ``rgb/`` paired by name stem with ``depth/``
(``.png`` or ``.npy``), in sorted order, at timestamps 0, 1, 2, ... s. Timestamps must increase.
"""

from __future__ import annotations

import json
import os
import queue
import shutil
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

from ...errors import CameraError, ConfigError, EndOfStream, InputFileError
from ...geometry import CameraIntrinsics
from ...scene import read_json
from ..frame import RGBDFrame, check_distortion
from .base import Camera

FORMAT = "nvp-hri-recording"
VERSION = 1
#: Depth units written by :class:`RecordingWriter`: 0.1 mm (16 bit: up to 6.55 m).
DEFAULT_DEPTH_SCALE = 1e-4


def _matrix(name: str, value, shape: tuple[int, int], where: str) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise InputFileError(f"{where}: {name}: expected a {shape[0]}x{shape[1]} array of numbers") from None
    if arr.shape != shape or not np.all(np.isfinite(arr)):
        raise InputFileError(f"{where}: {name}: expected a finite {shape[0]}x{shape[1]} array, got shape {arr.shape}")
    return arr


class RecordingInfo:
    """The parsed, validated ``camera.json`` of a recording folder."""

    def __init__(self, folder: str | os.PathLike):
        self.folder = Path(folder)
        where = str(self.folder / "camera.json")
        if not self.folder.is_dir():
            raise InputFileError(f"{self.folder}: recording folder not found")
        if not (self.folder / "camera.json").exists():
            raise InputFileError(f"{where}: missing (a recording folder needs camera.json with K, "
                                 "depth_scale and T_base_cam; see nvp_hri.perception.cameras.recording)")
        meta = read_json(self.folder / "camera.json")  # not UTF-8, not JSON, nested too deep: one line
        if not isinstance(meta, dict):
            raise InputFileError(f"{where}: expected a JSON object")
        if meta.get("format", FORMAT) != FORMAT or meta.get("version", VERSION) != VERSION:
            raise InputFileError(f"{where}: format/version: expected {FORMAT!r} version {VERSION}")
        for key in ("width", "height", "K", "depth_scale", "T_base_cam"):
            if key not in meta:
                raise InputFileError(f"{where}: {key}: missing")
        w, h = meta["width"], meta["height"]
        if not all(isinstance(v, int) and not isinstance(v, bool) and v > 0 for v in (w, h)):
            raise InputFileError(f"{where}: width/height: expected positive integers (pixels)")
        K = _matrix("K", meta["K"], (3, 3), where)
        if K[0, 1] != 0 or np.any(K[2] != [0, 0, 1]) or K[1, 0] != 0:
            raise InputFileError(f"{where}: K: expected [[fx, 0, cx], [0, fy, cy], [0, 0, 1]]")
        try:
            self.intrinsics = CameraIntrinsics(w, h, K[0, 0], K[1, 1], K[0, 2], K[1, 2])
        except ConfigError as exc:
            raise InputFileError(f"{where}: K: {exc}") from None
        scale = meta["depth_scale"]
        if isinstance(scale, bool) or not isinstance(scale, (int, float)) or not 0 < scale < 1:
            raise InputFileError(f"{where}: depth_scale: expected metres per depth unit in (0, 1), got {scale!r}")
        self.depth_scale = float(scale)
        try:
            self.distortion = check_distortion(meta.get("distortion") or None, "distortion")
        except Exception as exc:
            raise InputFileError(f"{where}: {exc}") from None
        self.T_base_cam = _matrix("T_base_cam", meta["T_base_cam"], (4, 4), where)
        self.frames = self._frames(meta.get("frames"), where)

    def _frames(self, frames, where: str) -> list[tuple[Path, Path, float]]:
        out = []
        if frames is None:
            rgb_dir, depth_dir = self.folder / "rgb", self.folder / "depth"
            for i, rgb in enumerate(sorted(rgb_dir.glob("*.png")) if rgb_dir.is_dir() else []):
                depth = next((p for p in (depth_dir / f"{rgb.stem}.png", depth_dir / f"{rgb.stem}.npy")
                              if p.is_file()), None)
                if depth is None:
                    raise InputFileError(f"{where}: frames: {rgb.name} has no depth/{rgb.stem}.png or .npy")
                out.append((rgb, depth, float(i)))
        else:
            if not isinstance(frames, list):
                raise InputFileError(f"{where}: frames: expected a list of {{rgb, depth, timestamp}}")
            for i, f in enumerate(frames):
                if not isinstance(f, dict) or not isinstance(f.get("rgb"), str) or not isinstance(f.get("depth"), str):
                    raise InputFileError(f"{where}: frames[{i}]: expected {{\"rgb\": path, \"depth\": path, "
                                         "\"timestamp\": seconds}")
                ts = f.get("timestamp", float(i))
                if isinstance(ts, bool) or not isinstance(ts, (int, float)) or not np.isfinite(ts):
                    raise InputFileError(f"{where}: frames[{i}].timestamp: expected seconds")
                out.append((self.folder / f["rgb"], self.folder / f["depth"], float(ts)))
        if not out:
            raise InputFileError(f"{where}: frames: the recording has no frames")
        times = [t for _, _, t in out]
        bad = next((i for i in range(1, len(times)) if times[i] <= times[i - 1]), None)
        if bad is not None:
            raise InputFileError(f"{where}: frames[{bad}].timestamp: timestamps must increase "
                                 f"({times[bad]} after {times[bad - 1]})")
        return out


def _load_rgb(path: Path, shape: tuple[int, int]) -> np.ndarray:
    from PIL import Image

    try:
        with Image.open(path) as img:
            rgb = np.asarray(img.convert("RGB"), dtype=np.uint8)
    except (OSError, ValueError) as exc:
        raise CameraError(f"{path}: cannot read the RGB image ({exc})") from None
    if rgb.shape[:2] != shape:
        raise CameraError(f"{path}: RGB is {rgb.shape[1]}x{rgb.shape[0]}, camera.json says {shape[1]}x{shape[0]}")
    return rgb


def _load_depth(path: Path, shape: tuple[int, int], scale: float) -> np.ndarray:
    try:
        if path.suffix == ".npy":
            raw = np.load(path, allow_pickle=False)
        else:
            from PIL import Image

            with Image.open(path) as img:
                if img.mode not in ("I;16", "I;16B", "I", "L"):
                    raise CameraError(f"{path}: depth PNG must be single-channel 16-bit, got mode {img.mode}")
                raw = np.asarray(img)
    except (OSError, ValueError) as exc:
        raise CameraError(f"{path}: cannot read the depth image ({exc})") from None
    if raw.ndim != 2 or raw.shape != shape or not np.issubdtype(raw.dtype, np.number):
        raise CameraError(f"{path}: depth must be a {shape[1]}x{shape[0]} numeric image, got {raw.dtype} {raw.shape}")
    depth = raw.astype(np.float32) * np.float32(scale)
    with np.errstate(invalid="ignore"):
        depth[~np.isfinite(depth) | (depth <= 0)] = 0.0
    return depth


class RecordingCamera(Camera):
    """Plays a recording folder back frame by frame; :class:`EndOfStream` after the last frame.

    folder: the recording. camera.json is validated on open (InputFileError naming the field);
    a frame that cannot be read is a CameraError naming the file.
    realtime: 0 hands frames out as fast as they are read; r > 0 paces them as recorded, r times
        faster (a read waits, like a real camera's, until the frame's time since the first read).
    T_base_cam: overrides camera.json's (a recording made before the cell's hand-eye calibration).
    prefetch: frames decoded ahead on a thread of the camera's own, as a camera driver hands over
        frames already decoded (the PNG decoding, ~10-18 ms a 640x480 frame here, then runs beside
        the loop instead of in it); 0: each frame is decoded in ``read``.
    """

    name = "recording"

    def __init__(self, folder: str | os.PathLike, realtime: float = 0.0, T_base_cam=None, prefetch: int = 2):
        super().__init__()
        if isinstance(prefetch, bool) or not isinstance(prefetch, int) or not 0 <= prefetch <= 64:
            raise ConfigError(f"RecordingCamera.prefetch: expected frames in 0..64, got {prefetch!r}")
        self.prefetch = prefetch
        self._ahead = None  # the decoding thread's queue: each frame in order, or the CameraError reading it gave
        self._stop_ahead = None
        self.folder = Path(folder)
        if isinstance(realtime, bool) or not isinstance(realtime, (int, float)) or not 0 <= realtime < 1e6:
            raise ConfigError(f"RecordingCamera.realtime: expected a pace >= 0 (0: as fast as read), got {realtime!r}")
        self.realtime = float(realtime)
        self.T_base_cam = None if T_base_cam is None else _matrix("T_base_cam", T_base_cam, (4, 4), "RecordingCamera")
        self.info: RecordingInfo | None = None
        self._next = 0
        self._started: float | None = None

    @classmethod
    def from_cell(cls, cell_file, context=None) -> RecordingCamera:
        """From a cell file's ``[camera.options]`` (``folder``, relative to the cell file; ``realtime``).
        The cell's ``camera.T_base_cam``, when given, replaces the recording's; its ``intrinsics``,
        when given, must be the recording's (checked on open)."""
        opts = dict(cell_file.options.get("camera", {}))
        if "folder" not in opts:
            raise ConfigError(f"{cell_file.source}: camera.options.folder: the recording folder is missing")
        folder = Path(opts.pop("folder"))
        if not folder.is_absolute():
            folder = Path(cell_file.source).parent / folder
        try:
            cam = cls(folder, T_base_cam=cell_file.T_base_cam, **opts)
        except TypeError as exc:
            raise ConfigError(f"{cell_file.source}: camera.options: {exc}") from None
        cam._cell_intrinsics = (cell_file.intrinsics, cell_file.source)
        return cam

    def __len__(self) -> int:
        return 0 if self.info is None else len(self.info.frames)

    def _open_impl(self) -> None:
        info = RecordingInfo(self.folder)
        want, source = getattr(self, "_cell_intrinsics", (None, ""))
        if want is not None and want != info.intrinsics:
            raise ConfigError(f"{source}: camera.intrinsics: {want} differs from {self.folder}/camera.json's "
                              f"K ({info.intrinsics}); leave it out to use the recording's")
        if self.T_base_cam is not None:
            info.T_base_cam = self.T_base_cam
        self.info, self._next, self._started = info, 0, None
        if self.prefetch:
            self._ahead, self._stop_ahead = queue.Queue(self.prefetch), threading.Event()
            threading.Thread(target=self._decode_ahead, args=(info, self._ahead, self._stop_ahead),
                             name="recording-decode", daemon=True).start()

    def _close_impl(self) -> None:
        if self._stop_ahead is not None:
            self._stop_ahead.set()
            while True:  # unblock the thread if it waits on a full queue
                try:
                    self._ahead.get_nowait()
                except queue.Empty:
                    break
        self._ahead = self._stop_ahead = None

    def _load(self, info: RecordingInfo, k: int) -> RGBDFrame:
        rgb_path, depth_path, ts = info.frames[k]
        shape = (info.intrinsics.height, info.intrinsics.width)
        rgb = _load_rgb(rgb_path, shape)
        depth = _load_depth(depth_path, shape, info.depth_scale)
        return RGBDFrame(rgb, depth, info.intrinsics, info.T_base_cam, ts, info.distortion)

    def _decode_ahead(self, info: RecordingInfo, ahead, stop) -> None:
        """Decode the frames in order into ``ahead`` (a frame, or the CameraError reading it gave)."""
        for k in range(len(info.frames)):
            try:
                item = self._load(info, k)
            except CameraError as exc:
                item = exc
            while not stop.is_set():
                try:
                    ahead.put(item, timeout=0.1)
                    break
                except queue.Full:  # the loop has not taken the frames before it yet
                    continue
            if stop.is_set() or isinstance(item, CameraError):
                return

    def _read_impl(self) -> tuple[RGBDFrame, object]:
        info = self.info
        if self._next >= len(info.frames):
            raise EndOfStream(f"recording {self.folder}: no frames after the {len(info.frames)} recorded")
        ts = info.frames[self._next][2]
        if self.realtime > 0:
            now = time.monotonic()
            if self._started is None:
                self._started = now
            due = self._started + (ts - info.frames[0][2]) / self.realtime
            if due > now:
                time.sleep(due - now)
        if self._ahead is not None:
            frame = self._ahead.get()
            if isinstance(frame, CameraError):
                self._next = len(info.frames)  # nothing is read after a frame that cannot be read
                raise frame
        else:
            frame = self._load(info, self._next)
        self._next += 1
        return frame, self._next


class RecordingWriter:
    """Writes frames into a new recording folder, atomically.

    Everything goes into a hidden sibling folder first; :meth:`commit` writes camera.json and
    renames the folder into place, so ``folder`` either does not exist or is complete. On an
    exception inside ``with RecordingWriter(...)`` (or :meth:`abort`) the partial folder is removed.

    folder: must not exist yet (``overwrite=True`` replaces an existing recording only at commit).
    depth_scale: metres per 16-bit depth unit of the PNGs written.
    """

    def __init__(self, folder: str | os.PathLike, depth_scale: float = DEFAULT_DEPTH_SCALE, overwrite: bool = False):
        self.folder = Path(folder)
        if self.folder.exists() and not overwrite:
            raise ConfigError(f"{self.folder}: already exists (choose a new folder or pass overwrite)")
        if not 0 < depth_scale < 1:
            raise ConfigError(f"RecordingWriter.depth_scale: expected metres per unit in (0, 1), got {depth_scale!r}")
        self.depth_scale = float(depth_scale)
        self.overwrite = overwrite
        self.folder.parent.mkdir(parents=True, exist_ok=True)
        self._tmp = Path(tempfile.mkdtemp(prefix=f".{self.folder.name}.partial-", dir=self.folder.parent))
        (self._tmp / "rgb").mkdir()
        (self._tmp / "depth").mkdir()
        self._frames: list[dict] = []
        self._camera: tuple | None = None

    def add(self, frame: RGBDFrame) -> None:
        """Append one frame; all frames must share intrinsics, distortion and T_base_cam."""
        from PIL import Image

        if self._tmp is None:
            raise CameraError(f"{self.folder}: the writer is already committed or aborted")
        camera = (frame.intrinsics, frame.distortion, frame.T_base_cam.tobytes())
        if self._camera is not None and camera != self._camera:
            raise ConfigError(f"{self.folder}: every frame of a recording must share K, distortion and T_base_cam")
        if self._frames and frame.timestamp <= self._frames[-1]["timestamp"]:
            raise ConfigError(f"{self.folder}: frame timestamps must increase ({frame.timestamp} after "
                              f"{self._frames[-1]['timestamp']})")
        self._camera = camera
        self._T = frame.T_base_cam
        self._K = frame.intrinsics
        self._dist = frame.distortion
        i = len(self._frames)
        depth = np.where(frame.valid_depth(), frame.depth, 0.0) / self.depth_scale
        if np.nanmax(depth, initial=0.0) > 65535:
            raise ConfigError(f"{self.folder}: depth beyond {65535 * self.depth_scale:.2f} m does not fit 16 bits at "
                              f"depth_scale {self.depth_scale}; use a larger depth_scale")
        Image.fromarray(frame.rgb).save(self._tmp / "rgb" / f"{i:06d}.png")
        Image.fromarray(np.round(depth).astype(np.uint16)).save(self._tmp / "depth" / f"{i:06d}.png")
        self._frames.append({"rgb": f"rgb/{i:06d}.png", "depth": f"depth/{i:06d}.png",
                             "timestamp": frame.timestamp})

    def commit(self) -> Path:
        """Write camera.json and move the folder into place; returns the folder."""
        if self._tmp is None:
            raise CameraError(f"{self.folder}: the writer is already committed or aborted")
        if not self._frames:
            self.abort()
            raise CameraError(f"{self.folder}: no frames recorded; nothing written")
        K = self._K
        meta = {"format": FORMAT, "version": VERSION, "width": K.width, "height": K.height,
                "K": K.K.tolist(), "distortion": list(self._dist or []), "depth_scale": self.depth_scale,
                "T_base_cam": self._T.tolist(), "frames": self._frames}
        (self._tmp / "camera.json").write_text(json.dumps(meta, indent=1))
        if self.folder.exists():
            old = Path(tempfile.mkdtemp(prefix=f".{self.folder.name}.old-", dir=self.folder.parent))
            os.replace(self.folder, old / "x")
            os.replace(self._tmp, self.folder)
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.replace(self._tmp, self.folder)
        self._tmp = None
        return self.folder

    def abort(self) -> None:
        """Remove everything written so far."""
        if self._tmp is not None:
            shutil.rmtree(self._tmp, ignore_errors=True)
            self._tmp = None

    def __enter__(self) -> RecordingWriter:
        return self

    def __exit__(self, exc_type, *exc) -> None:
        if exc_type is None:
            if self._tmp is not None:
                self.commit()
        else:
            self.abort()
