"""ROS messages <-> the pipeline's arrays, every field checked.

The readers take any object with the ROS 1 field names — a ``rospy`` message or a ``rosbags``
one (whose ``data`` is a numpy array rather than bytes) — so the live topics and a ``.bag`` on
disk go through the same checks. A message the pipeline cannot use (a depth encoding other than
``16UC1``/``32FC1``, a ``CameraInfo`` whose K is zero, images of different sizes, a buffer shorter
than ``step × height``) raises :class:`~nvp_hri.errors.CameraError` naming the topic and the field.

Units: ``16UC1`` depth is millimetres, ``32FC1`` metres (REP 118); the pipeline's depth is float32
metres with 0 for "no reading".
"""

from __future__ import annotations

import numpy as np

from ..errors import CameraError
from ..geometry import CameraIntrinsics

COLOUR_ENCODINGS = {"rgb8": (3, (0, 1, 2)), "bgr8": (3, (2, 1, 0)), "rgba8": (4, (0, 1, 2)), "bgra8": (4, (2, 1, 0))}
#: REP 118: 16UC1 is millimetres, 32FC1 metres.
DEPTH_ENCODINGS = {"16UC1": (np.uint16, 0.001), "32FC1": (np.float32, 1.0)}
#: Distortion models whose first coefficients are OpenCV's (k1, k2, p1, p2[, k3[, k4, k5, k6]]).
BROWN_CONRADY = ("plumb_bob", "rational_polynomial", "")


def _buffer(msg, topic: str, itemsize: int, channels: int) -> np.ndarray:
    h, w, step = int(msg.height), int(msg.width), int(msg.step)
    if h <= 0 or w <= 0:
        raise CameraError(f"{topic}: image of {w}x{h} pixels")
    if step < w * itemsize * channels:
        raise CameraError(f"{topic}: step {step} is shorter than a row of {w} pixels ({w * itemsize * channels} bytes)")
    data = msg.data
    raw = np.frombuffer(data, dtype=np.uint8) if isinstance(data, (bytes, bytearray, memoryview)) else \
        np.asarray(data, dtype=np.uint8).reshape(-1)
    if raw.size < step * h:
        raise CameraError(f"{topic}: {raw.size} bytes of data for {h} rows of {step} (truncated image)")
    return raw[: step * h].reshape(h, step)


def image_to_rgb(msg, topic: str = "colour image") -> np.ndarray:
    """(H, W, 3) uint8 RGB from a ``sensor_msgs/Image`` in rgb8, bgr8, rgba8 or bgra8."""
    enc = str(msg.encoding)
    if enc not in COLOUR_ENCODINGS:
        raise CameraError(f"{topic}: encoding {enc!r} is not a colour encoding the pipeline reads "
                          f"({', '.join(COLOUR_ENCODINGS)})")
    channels, order = COLOUR_ENCODINGS[enc]
    rows = _buffer(msg, topic, 1, channels)
    w = int(msg.width)
    pixels = rows[:, : w * channels].reshape(int(msg.height), w, channels)
    if enc == "rgb8":  # the common case: the message's own buffer, not copied (read-only)
        return pixels
    return np.ascontiguousarray(pixels[:, :, list(order)])


def image_to_depth(msg, topic: str = "depth image") -> np.ndarray:
    """(H, W) float32 metres (0: no reading) from a ``sensor_msgs/Image`` in 16UC1 (mm) or 32FC1 (m)."""
    enc = str(msg.encoding)
    if enc not in DEPTH_ENCODINGS:
        raise CameraError(f"{topic}: depth encoding {enc!r}; expected 16UC1 (millimetres) or 32FC1 (metres), "
                          "as REP 118 and realsense2_camera's aligned depth give")
    dtype, scale = DEPTH_ENCODINGS[enc]
    dt = np.dtype(dtype).newbyteorder(">" if int(msg.is_bigendian) else "<")
    rows = _buffer(msg, topic, dt.itemsize, 1)
    w = int(msg.width)
    raw = rows[:, : w * dt.itemsize]
    if not raw.flags.c_contiguous or raw.ctypes.data % dt.itemsize:
        raw = np.ascontiguousarray(raw)  # rows padded past the pixels, or an odd buffer address
    values = raw.view(dt).reshape(int(msg.height), w)
    if dtype is np.uint16:  # millimetres: finite and >= 0 by construction; one pass to float metres
        return np.multiply(values, np.float32(scale), dtype=np.float32)
    depth = values.astype(np.float32)
    depth[~np.isfinite(depth) | (depth < 0)] = 0.0
    return depth


def _field(msg, topic: str, *names):
    for n in names:
        if hasattr(msg, n):
            return getattr(msg, n)
    raise CameraError(f"{topic}: no field {names[0]!r}")


def camera_info_to_intrinsics(msg, topic: str = "camera info") -> tuple[CameraIntrinsics, tuple[float, ...] | None]:
    """(intrinsics, distortion or None) from a ``sensor_msgs/CameraInfo``: K's fx, fy, cx, cy and D
    for plumb_bob / rational_polynomial (OpenCV's order)."""
    K = np.asarray(_field(msg, topic, "K", "k"), dtype=float).reshape(-1)
    if K.size != 9 or not np.all(np.isfinite(K)) or K[0] <= 0 or K[4] <= 0:
        raise CameraError(f"{topic}: K = {K.tolist()} has no positive focal lengths (an uncalibrated camera "
                          "publishes zeros; calibrate it or name the intrinsics)")
    w, h = int(msg.width), int(msg.height)
    if w <= 0 or h <= 0:
        raise CameraError(f"{topic}: image size {w}x{h}")
    model = str(msg.distortion_model)
    D = tuple(float(v) for v in np.asarray(_field(msg, topic, "D", "d"), dtype=float).reshape(-1))
    if model not in BROWN_CONRADY:
        if any(D):
            raise CameraError(f"{topic}: distortion model {model!r} is not one the pipeline undistorts "
                              "(plumb_bob, rational_polynomial); publish rectified images")
        D = ()
    if not all(np.isfinite(D)):
        raise CameraError(f"{topic}: D = {list(D)} is not finite")
    try:
        intr = CameraIntrinsics(w, h, float(K[0]), float(K[4]), float(K[2]), float(K[5]))
    except ValueError as exc:
        raise CameraError(f"{topic}: {exc}") from None
    return intr, (D[:8] if any(D) else None)


def check_sizes(rgb: np.ndarray, depth: np.ndarray, intr: CameraIntrinsics, topics: tuple[str, str, str]) -> None:
    """Colour, depth and camera info of one frame must agree on the image size."""
    sizes = {topics[0]: rgb.shape[:2], topics[1]: depth.shape, topics[2]: (intr.height, intr.width)}
    if len(set(sizes.values())) != 1:
        said = ", ".join(f"{t} {s[1]}x{s[0]}" for t, s in sizes.items())
        raise CameraError(f"image sizes disagree ({said}): the depth must be aligned to the colour image "
                          "(realsense2_camera: align_depth:=true)")


# -- writing (the simulated cell's camera, tests, bags) ---------------------------------------------
def rgb_message(rgb: np.ndarray, stamp, frame_id: str):
    from sensor_msgs.msg import Image

    msg = Image()
    msg.header.stamp, msg.header.frame_id = stamp, frame_id
    msg.height, msg.width = int(rgb.shape[0]), int(rgb.shape[1])
    msg.encoding, msg.is_bigendian, msg.step = "rgb8", 0, int(rgb.shape[1]) * 3
    msg.data = np.ascontiguousarray(rgb, dtype=np.uint8).tobytes()
    return msg


def depth_message(depth_m: np.ndarray, stamp, frame_id: str, encoding: str = "16UC1"):
    """Depth in metres as 16UC1 millimetres (what realsense2_camera publishes) or 32FC1 metres."""
    from sensor_msgs.msg import Image

    msg = Image()
    msg.header.stamp, msg.header.frame_id = stamp, frame_id
    msg.height, msg.width = int(depth_m.shape[0]), int(depth_m.shape[1])
    d = np.nan_to_num(np.asarray(depth_m, dtype=np.float32), nan=0.0, posinf=0.0, neginf=0.0)
    if encoding == "16UC1":
        arr = np.clip(np.round(d * 1000.0), 0, 65535).astype("<u2")
    elif encoding == "32FC1":
        arr = d.astype("<f4")
    else:
        raise ValueError(f"depth_message: encoding {encoding!r}")
    msg.encoding, msg.is_bigendian, msg.step = encoding, 0, int(depth_m.shape[1]) * arr.itemsize
    msg.data = arr.tobytes()
    return msg


def camera_info_message(intr: CameraIntrinsics, stamp, frame_id: str, distortion=None):
    from sensor_msgs.msg import CameraInfo

    msg = CameraInfo()
    msg.header.stamp, msg.header.frame_id = stamp, frame_id
    msg.width, msg.height = int(intr.width), int(intr.height)
    d = [float(v) for v in (distortion or ())][:8]
    n = 8 if len(d) > 5 else 5  # k4..k6 need the rational model's eight coefficients
    msg.distortion_model = "rational_polynomial" if n == 8 else "plumb_bob"
    msg.D = d + [0.0] * (n - len(d))
    msg.K = [intr.fx, 0.0, intr.cx, 0.0, intr.fy, intr.cy, 0.0, 0.0, 1.0]
    msg.R = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
    msg.P = [intr.fx, 0.0, intr.cx, 0.0, 0.0, intr.fy, intr.cy, 0.0, 0.0, 0.0, 1.0, 0.0]
    return msg


def transform_matrix(translation, rotation_xyzw) -> np.ndarray:
    """4x4 from a TF translation (m) and quaternion (x, y, z, w)."""
    from scipy.spatial.transform import Rotation

    T = np.eye(4)
    T[:3, :3] = Rotation.from_quat([float(v) for v in rotation_xyzw]).as_matrix()
    T[:3, 3] = [float(v) for v in translation]
    return T


def matrix_to_transform(T: np.ndarray):
    """(translation, quaternion x, y, z, w) of a 4x4 rigid transform."""
    from scipy.spatial.transform import Rotation

    return tuple(float(v) for v in T[:3, 3]), tuple(float(v) for v in Rotation.from_matrix(T[:3, :3]).as_quat())
