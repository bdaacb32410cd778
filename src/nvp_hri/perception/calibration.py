"""Eye-to-hand calibration: ``T_base_cam`` from views of a ChArUco board held by the robot.

The board is fixed to the tool (``T_tcp_board``, unknown); for each view the robot reports
``T_base_tcp`` and OpenCV finds ``T_cam_board`` in the image. Both unknowns satisfy
``T_base_tcp_i · T_tcp_board = T_base_cam · T_cam_board_i`` for every view i, which is OpenCV's
hand-eye problem with the robot poses inverted (``cv2.calibrateHandEye`` on ``T_tcp_base``, whose
"camera to gripper" answer is then ``T_base_cam``). The residual is the spread of the per-view
estimates of ``T_tcp_board`` given the solution: millimetres and degrees.

OpenCV comes from ``opencv-contrib-python`` (aruco + calibrateHandEye): ``pip install 'nvp-hri[calibration]'``.
"""

from __future__ import annotations

import os
import tempfile
import tomllib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import ConfigError, DependencyMissing, InputFileError, PerceptionError
from ..geometry import CameraIntrinsics, invert_transform, make_transform


def _cv2():
    try:
        import cv2
    except ImportError:
        raise DependencyMissing("calibration needs OpenCV with aruco: pip install 'nvp-hri[calibration]' "
                                "(opencv-contrib-python)") from None
    if not hasattr(cv2, "aruco"):
        raise DependencyMissing("this OpenCV has no aruco module: install opencv-contrib-python, not opencv-python")
    return cv2


@dataclass(frozen=True)
class BoardSpec:
    """A ChArUco board: squares_x x squares_y chessboard squares of ``square`` metres, ArUco markers of
    ``marker`` metres from OpenCV's predefined ``dictionary``."""

    squares_x: int = 5
    squares_y: int = 4
    square: float = 0.05
    marker: float = 0.0375
    dictionary: str = "DICT_4X4_50"

    def __post_init__(self) -> None:
        if self.squares_x < 3 or self.squares_y < 3:
            raise ConfigError("BoardSpec: at least 3 x 3 squares")
        if not 0 < self.marker < self.square < 1:
            raise ConfigError("BoardSpec: need 0 < marker < square < 1 m")

    @property
    def size(self) -> tuple[float, float]:
        """(width, height) of the board in metres."""
        return self.squares_x * self.square, self.squares_y * self.square

    def board(self):
        cv2 = _cv2()
        code = getattr(cv2.aruco, self.dictionary, None) if self.dictionary.startswith("DICT_") else None
        if not isinstance(code, int):
            raise ConfigError(f"BoardSpec.dictionary: {self.dictionary!r} is not an OpenCV ArUco dictionary "
                              "(e.g. DICT_4X4_50, DICT_5X5_100)")
        dictionary = cv2.aruco.getPredefinedDictionary(code)
        return cv2.aruco.CharucoBoard((self.squares_x, self.squares_y), self.square, self.marker, dictionary)

    def image(self, px_per_square: int = 100) -> np.ndarray:
        """The printable board, (H, W) uint8, with no margin (the board frame's origin is its corner)."""
        w, h = self.squares_x * px_per_square, self.squares_y * px_per_square
        return self.board().generateImage((w, h), marginSize=0, borderBits=1)


def board_pose(rgb: np.ndarray, intrinsics: CameraIntrinsics, distortion, spec: BoardSpec,
               min_corners: int = 6) -> np.ndarray | None:
    """``T_cam_board`` (4x4) from one image, or None when fewer than ``min_corners`` corners are seen.

    The board frame: origin at the board's top-left outer corner as printed, x along the squares_x
    side, y along the squares_y side, z into the board (OpenCV's convention).
    """
    cv2 = _cv2()
    board = spec.board()
    detector = cv2.aruco.CharucoDetector(board)
    gray = cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY) if rgb.ndim == 3 else rgb
    corners, ids, _, _ = detector.detectBoard(gray)
    if ids is None or len(ids) < min_corners:
        return None
    obj, img = board.matchImagePoints(corners, ids)
    dist = np.zeros(5) if distortion is None else np.asarray(distortion, dtype=float)
    ok, rvec, tvec = cv2.solvePnP(obj, img, intrinsics.K, dist, flags=cv2.SOLVEPNP_IPPE)
    if not ok:
        return None
    rvec, tvec = cv2.solvePnPRefineLM(obj, img, intrinsics.K, dist, rvec, tvec)
    return make_transform(cv2.Rodrigues(rvec)[0], tvec.ravel())


@dataclass(frozen=True)
class HandEyeResult:
    """The calibration: T_base_cam (4x4, camera optical frame -> base), the board's pose on the tool,
    and the residual: RMS over views of the translation (mm) and rotation (deg) disagreement of
    the per-view T_tcp_board estimates with their mean."""

    T_base_cam: np.ndarray
    T_tcp_board: np.ndarray
    residual_mm: float
    residual_deg: float
    views: int
    method: str

    def to_dict(self) -> dict:
        return {"T_base_cam": np.round(self.T_base_cam, 6).tolist(), "T_tcp_board": np.round(self.T_tcp_board, 6).tolist(),
                "residual_mm": round(self.residual_mm, 3), "residual_deg": round(self.residual_deg, 4),
                "views": self.views, "method": self.method}


def _angle_deg(R: np.ndarray) -> float:
    return float(np.degrees(np.arccos(np.clip((np.trace(R) - 1) / 2, -1.0, 1.0))))


def calibrate_eye_to_hand(T_base_tcp: list[np.ndarray], T_cam_board: list[np.ndarray],
                          method: str = "park") -> HandEyeResult:
    """Solve for T_base_cam from paired robot and board poses (at least 3 views, varied rotations).

    method: OpenCV's hand-eye method: "tsai", "park", "horaud", "andreff" or "daniilidis".
    PerceptionError when there are too few views or the solution is degenerate.
    """
    cv2 = _cv2()
    methods = {"tsai": cv2.CALIB_HAND_EYE_TSAI, "park": cv2.CALIB_HAND_EYE_PARK, "horaud": cv2.CALIB_HAND_EYE_HORAUD,
               "andreff": cv2.CALIB_HAND_EYE_ANDREFF, "daniilidis": cv2.CALIB_HAND_EYE_DANIILIDIS}
    if method not in methods:
        raise ConfigError(f"calibrate_eye_to_hand: unknown method {method!r}; known: {', '.join(methods)}")
    if len(T_base_tcp) != len(T_cam_board):
        raise ConfigError("calibrate_eye_to_hand: one robot pose per board pose")
    if len(T_base_tcp) < 3:
        raise PerceptionError(f"calibrate_eye_to_hand: {len(T_base_tcp)} usable views; need at least 3 "
                              "(better 10+, with the tool rotated about different axes)")
    T_tcp_base = [invert_transform(np.asarray(T, dtype=float)) for T in T_base_tcp]
    R, t = cv2.calibrateHandEye([T[:3, :3] for T in T_tcp_base], [T[:3, 3] for T in T_tcp_base],
                                [np.asarray(T)[:3, :3] for T in T_cam_board], [np.asarray(T)[:3, 3] for T in T_cam_board],
                                method=methods[method])
    T_base_cam = make_transform(R, np.ravel(t))
    if not np.all(np.isfinite(T_base_cam)):
        raise PerceptionError("calibrate_eye_to_hand: degenerate views (rotate the tool about more axes)")
    per_view = [T_tcp_base_i @ T_base_cam @ np.asarray(Tc) for T_tcp_base_i, Tc in zip(T_tcp_base, T_cam_board)]
    t_mean = np.mean([T[:3, 3] for T in per_view], axis=0)
    U, _, Vt = np.linalg.svd(np.sum([T[:3, :3] for T in per_view], axis=0))
    R_mean = U @ np.diag([1, 1, np.linalg.det(U @ Vt)]) @ Vt
    res_t = np.sqrt(np.mean([np.sum((T[:3, 3] - t_mean) ** 2) for T in per_view]))
    res_r = np.sqrt(np.mean([_angle_deg(R_mean.T @ T[:3, :3]) ** 2 for T in per_view]))
    return HandEyeResult(T_base_cam, make_transform(R_mean, t_mean), float(res_t * 1000), float(res_r),
                         len(per_view), method)


# -- the cell config's [camera] table -------------------------------------------------------------
def _toml_value(value, where: str) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (int, float)):
        if not np.isfinite(value):
            raise ConfigError(f"{where}: cannot write a non-finite number")
        return repr(value)
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_toml_value(v, where) for v in value) + "]"
    raise ConfigError(f"{where}: cannot write a {type(value).__name__} into the [camera] table")


def write_camera_config(path: str | os.PathLike, T_base_cam: np.ndarray, extra: dict | None = None) -> Path:
    """Set ``[camera].T_base_cam`` (and the ``extra`` keys) in the TOML cell config at ``path``.

    The rest of the file is kept as it was, text included; other keys of an existing ``[camera]``
    table are kept (plain values only). The new file is validated (parsed back) and atomically
    replaces the old one, so a crash leaves either the old or the new file. InputFileError when the
    existing file is not valid TOML.
    """
    path = Path(path)
    T = np.asarray(T_base_cam, dtype=float)
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        raise ConfigError("write_camera_config: T_base_cam must be a finite 4x4 matrix")
    text = path.read_text() if path.exists() else ""
    try:
        old = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise InputFileError(f"{path}: not valid TOML ({exc}); nothing written") from None
    camera = dict(old.get("camera", {})) if isinstance(old.get("camera", {}), dict) else {}
    camera.update(extra or {})
    camera["T_base_cam"] = [[round(float(v), 9) for v in row] for row in T]
    # Drop the old [camera] table's lines (its header to the next table header), keep everything else.
    kept, skipping = [], False
    for line in text.splitlines():
        stripped = line.split("#")[0].strip()
        if stripped.startswith("["):  # a table header ends the previous table
            if stripped.startswith("[[camera]"):
                raise InputFileError(f"{path}: an array of [[camera]] tables cannot hold T_base_cam; nothing written")
            skipping = stripped.replace(" ", "") == "[camera]"
        if not skipping:
            kept.append(line)
    body = ["[camera]"]
    for key, value in camera.items():
        if isinstance(value, dict):
            continue  # a [camera.x] sub-table: its own header and lines were kept above
        body.append(f"{key} = {_toml_value(value, f'[camera].{key}')}")
    new_text = "\n".join(kept).rstrip() + ("\n\n" if kept and "".join(kept).strip() else "") + "\n".join(body) + "\n"
    parsed = tomllib.loads(new_text)
    if not np.allclose(parsed["camera"]["T_base_cam"], T, atol=1e-8):
        raise PerceptionError(f"{path}: the written T_base_cam does not read back; nothing written")
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    try:
        with os.fdopen(fd, "w") as fh:
            fh.write(new_text)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path
