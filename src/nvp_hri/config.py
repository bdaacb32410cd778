"""The cell file: one TOML file describing a work cell — which backend runs each stage, the camera's
calibration, the robot's address and tool, and the safety envelope — validated at load, every
error naming the file and the field (``cell.toml: robot.gripper.max_width: ...``).

```toml
[backends]              # one name per stage, checked against the stage registries
camera = "sim"          # nvp_hri.perception.cameras.CAMERAS ("sim": the simulated cell)
pose = "skeleton"       # nvp_hri.posture.pose.POSE_ESTIMATORS ("skeleton": the simulated operator)
asr = "text"            # nvp_hri.speech.RECOGNIZERS ("text": the scenario's timed utterances; "auto": the best
                        # recogniser installed for the cell's language, nvp_hri.speech.default_recognizer)
segmenter = "geometric" # nvp_hri.perception.segmentation.SEGMENTERS
planner = "grammar"     # nvp_hri.planning.PLANNERS
robot = "sim"           # nvp_hri.robots.base.ROBOTS: sim, ur, ros, dry-run
tts = "print"           # nvp_hri.feedback.tts.SPEAKERS: espeak, print, none

[camera]                # for a real camera: its calibration (the simulated one and a recording know their own)
intrinsics = { width = 640, height = 480, fx = 615.0, fy = 615.0, cx = 320.0, cy = 240.0 }
T_base_cam = [[...4 rows of 4...]]   # camera optical frame -> robot base frame, metres
[camera.options]        # passed to the camera backend as keyword arguments
[robot]                 # host, home_tcp, speed, acceleration, tcp_offset, payload, base_yaw_deg, record
[robot.gripper]         # min_width, max_width (m), close_output, open_output, time_s
[envelope]              # workspace_min/max, max_tcp_speed, ..., [[envelope.keep_out]] boxes
[sim]                   # seed, scenario, realtime (simulated cell only)
[live]                  # camera_timeout_s, person_timeout_s, max_commands, tick_s, plan_attempts,
                        # pose_stride, pose_prediction, pose_thread, confirm_below
[pointing]              # preset = "default" | "paper", then any TrackerConfig field: ray, arm, eye,
                        # metric, ambiguity_margin (degrees, or false: never ask),
                        # adapted_ambiguity_margin, adapted_after, filtered, ...
language = "en"         # top level: the operator's language ("en", "ko"): words, grammar, prompts, voice
```
Units: metres, seconds, degrees (radians only inside ``robot.tcp_offset``'s rotation vector, as
the UR controller takes it); frames as in docs/perception.md (base: x forward, y left, z up).
"""

from __future__ import annotations

import importlib
import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from .errors import ConfigError
from .geometry import CameraIntrinsics

#: Where each stage's registry lives (module, attribute). A module not present in this install
#: contributes no names.
STAGE_REGISTRIES: dict[str, tuple[str, str]] = {
    "camera": ("nvp_hri.perception.cameras", "CAMERAS"),
    "pose": ("nvp_hri.posture.pose", "POSE_ESTIMATORS"),
    "asr": ("nvp_hri.speech", "RECOGNIZERS"),
    "segmenter": ("nvp_hri.perception.segmentation", "SEGMENTERS"),
    "planner": ("nvp_hri.planning", "PLANNERS"),
    "robot": ("nvp_hri.robots.base", "ROBOTS"),
    "tts": ("nvp_hri.feedback.tts", "SPEAKERS"),
}
STAGES = tuple(STAGE_REGISTRIES)


def stage_registry(stage: str) -> dict[str, str]:
    """The registry of ``stage`` in this install ({} when its package is not present)."""
    module, attr = STAGE_REGISTRIES[stage]
    try:
        return dict(getattr(importlib.import_module(module), attr))
    except ModuleNotFoundError as exc:
        if exc.name and module.startswith(exc.name):
            return {}
        raise
    except AttributeError:
        return {}


def known_backends(stage: str) -> list[str]:
    return sorted(stage_registry(stage))


@dataclass(frozen=True)
class StageContext:
    """What the interaction loop hands a backend's ``from_cell(cell_file, context)`` besides the
    cell file: the loop's clock, the safety envelope a robot runs in, the simulated world when
    ``camera = "sim"`` (:class:`nvp_hri.sim.world.SimWorld`; None otherwise) and the stream for
    printed output (the print speaker, the dry-run robot)."""

    clock: Any = None  # () -> seconds on the loop's clock
    envelope: Any = None  # nvp_hri.safety.envelope.Envelope
    world: Any = None
    log: Any = None

    def require_world(self, what: str):
        if self.world is None:
            raise ConfigError(f"{what} lives in the simulated cell: it needs camera = \"sim\"")
        return self.world


def build_stage(stage: str, cell_file: CellFile, context: StageContext):
    """The backend the cell file names for ``stage`` (camera, pose, asr, tts, robot), built by its
    class's ``from_cell(cell_file, context)``: the stage as the interaction loop uses it."""
    from .registry import resolve_backend

    cls = resolve_backend(stage_registry(stage), stage, getattr(cell_file.backends, stage))
    return cls.from_cell(cell_file, context)


@dataclass(frozen=True)
class Backends:
    camera: str = "sim"
    pose: str = "skeleton"
    asr: str = "text"
    segmenter: str = "geometric"
    planner: str = "grammar"
    robot: str = "sim"
    tts: str = "print"


@dataclass(frozen=True)
class SimSection:
    seed: int = 0
    scenario: str = "S1"
    scenarios_file: str | None = None
    realtime: float = 1.0  # the simulated arm's pace: 1 = real time, 4 = four times faster
    sigma_deg: float = 5.0


@dataclass(frozen=True)
class LiveSection:
    camera_timeout_s: float = 1.0  # no new frame for this long during motion: stop
    person_timeout_s: float = 1.0  # no operator skeleton for this long during motion: stop
    max_commands: int = 0  # 0: until the script ends (sim) or Ctrl-C
    tick_s: float = 1.0 / 30.0
    plan_attempts: int = 4  # plans per command (cross-check feedback in between) before giving up
    #: The pose model on every pose_stride-th frame, the operator's joints predicted between
    #: (nvp_hri.posture.prediction; "velocity" or "hold"). None: 2 for the mediapipe backend (a
    #: model run costs most of the pointing loop), 1 for skeletons that come ready (sim, mocap, ROS).
    pose_stride: int | None = None
    pose_prediction: str = "velocity"
    #: Recogniser confidence below which the loop asks "is that right?" before it applies the words.
    confirm_below: float = 0.6
    #: The pose model on a thread of its own, handed every pose_stride-th frame, the joints predicted
    #: at each frame's time (nvp_hri.posture.prediction.ThreadedPose). None: the default for the
    #: backend (:meth:`thread_for`).
    pose_thread: bool | None = None

    def thread_for(self, pose_backend: str) -> bool:
        """Whether the pose stage runs on its own thread for ``pose_backend``."""
        if self.pose_thread is not None:
            return self.pose_thread
        return False

    def stride_for(self, pose_backend: str) -> int:
        """The stride the pose stage runs with for ``pose_backend``."""
        if self.pose_stride is not None:
            return self.pose_stride
        return 2 if pose_backend == "mediapipe" else 1


@dataclass(frozen=True)
class CellFile:
    """A validated cell file. ``options``: per-stage keyword arguments for the backend (``[camera.options]``...)."""

    source: str
    backends: Backends = field(default_factory=Backends)
    intrinsics: CameraIntrinsics | None = None
    T_base_cam: np.ndarray | None = None
    robot: Any = None  # nvp_hri.robots.urscript.URConfig
    home_tcp: tuple[float, float, float] = (0.22, 0.0, 0.48)
    record: str | None = None  # dry-run: JSON-lines file of the commands
    envelope: Any = None  # nvp_hri.safety.envelope.EnvelopeConfig
    sim: SimSection = field(default_factory=SimSection)
    live: LiveSection = field(default_factory=LiveSection)
    options: dict = field(default_factory=dict)
    pointing: Any = None  # nvp_hri.posture.pointing.TrackerConfig
    distributed: Any = None  # nvp_hri.distributed.bus.DistributedConfig (the [distributed] table)
    language: str = "en"  # the language pack the operator speaks and the prompts are in (nvp_hri.language.packs)


def _named(source: str, exc: Exception) -> ConfigError:
    """``exc`` as a ConfigError that names the file once (a reader's errors already do)."""
    text = str(exc)
    return ConfigError(text if text.startswith(f"{source}: ") else f"{source}: {text}")


class _Reader:
    """Reads one table, naming ``source: path.key`` in every error and refusing unknown keys."""

    def __init__(self, source: str, path: str, data: Any):
        self.source, self.path = source, path
        if not isinstance(data, dict):
            raise self.error("", "expected a table")
        self.data = data
        self.used: set[str] = set()

    def where(self, key: str) -> str:
        return f"{self.path}.{key}" if self.path and key else (self.path or key)

    def error(self, key: str, msg: str) -> ConfigError:
        return ConfigError(f"{self.source}: {self.where(key)}: {msg}")

    def get(self, key: str, default: Any = None) -> Any:
        self.used.add(key)
        return self.data.get(key, default)

    def table(self, key: str) -> _Reader:
        return _Reader(self.source, self.where(key), self.get(key, {}))

    def number(self, key: str, default: float, lo: float = -math.inf, hi: float = math.inf,
               integer: bool = False) -> float:
        v = self.get(key, default)
        if isinstance(v, bool) or not isinstance(v, (int, float)) or (integer and not isinstance(v, int)):
            raise self.error(key, f"expected {'an integer' if integer else 'a number'}, got {v!r}")
        if not math.isfinite(v) or not lo <= v <= hi:
            raise self.error(key, f"{v} is outside {lo}..{hi}")
        return v

    def vec(self, key: str, default, n: int = 3) -> tuple[float, ...]:
        v = self.get(key, default)
        if (not isinstance(v, (list, tuple)) or len(v) != n
                or not all(isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) for x in v)):
            raise self.error(key, f"expected {n} finite numbers, got {v!r}")
        return tuple(float(x) for x in v)

    def text(self, key: str, default: str | None) -> str | None:
        v = self.get(key, default)
        if v is not None and not isinstance(v, str):
            raise self.error(key, f"expected a string, got {v!r}")
        return v

    def done(self, allowed_extra: tuple[str, ...] = ()) -> None:
        extra = set(self.data) - self.used - set(allowed_extra)
        if extra:
            raise self.error(sorted(extra)[0], f"unknown field; known: {', '.join(sorted(self.used | set(allowed_extra)))}")


def parse_cell(data: dict, source: str = "cell") -> CellFile:
    """Validate a parsed cell file (a dict as TOML gives it)."""
    from .robots.urscript import GripperConfig, URConfig
    from .safety.envelope import Box, EnvelopeConfig

    top = _Reader(source, "", data)

    b = top.table("backends")
    names = {}
    for stage in STAGES:
        name = b.get(stage, getattr(Backends(), stage))
        known = known_backends(stage) + (["auto"] if stage == "asr" else [])
        if name not in known:
            raise b.error(stage, f"unknown {stage} backend {name!r}; known: {', '.join(known)}")
        names[stage] = name
    b.done()
    backends = Backends(**names)

    cam = top.table("camera")
    intrinsics = T = None
    if cam.get("intrinsics") is not None:
        k = cam.table("intrinsics")
        values = (int(k.number("width", 0, 1, 10000, integer=True)), int(k.number("height", 0, 1, 10000, integer=True)),
                  k.number("fx", 0.0, 1e-6), k.number("fy", 0.0, 1e-6), k.number("cx", 0.0), k.number("cy", 0.0))
        k.done()
        try:
            intrinsics = CameraIntrinsics(*values)
        except ConfigError as exc:
            raise k.error("", str(exc)) from None
    if cam.get("T_base_cam") is not None:
        from .geometry import rigid_transform_problem

        problem = rigid_transform_problem(cam.get("T_base_cam"))
        if problem:
            raise cam.error("T_base_cam", problem)
        T = np.asarray(cam.get("T_base_cam"), dtype=float)
    # A recording carries its own calibration (camera.json); the cell's, when given, replaces its T_base_cam.
    # A ROS camera's intrinsics come with its CameraInfo, and T_base_cam from here or from TF.
    if backends.camera not in ("sim", "recording", "ros", "rosbag") and (intrinsics is None or T is None):
        raise cam.error("intrinsics" if intrinsics is None else "T_base_cam",
                        f"camera {backends.camera!r} needs its calibration: camera.intrinsics and camera.T_base_cam")
    options = {"camera": _options(cam)}
    # What ``nvp-hri calibrate`` writes beside T_base_cam: a record of how good it is, not read here.
    cam.done(allowed_extra=("calibration_residual_mm", "calibration_residual_deg", "calibration_views"))

    r = top.table("robot")
    g = r.table("gripper")
    min_w = g.number("min_width", 0.0, 0.0, 0.3)
    max_w = g.number("max_width", 0.085, 0.0, 0.3)
    if min_w >= max_w:
        raise g.error("max_width", f"must exceed min_width ({min_w} m)")
    try:
        gripper = GripperConfig(int(g.number("close_output", 0, 0, 1, integer=True)),
                                int(g.number("open_output", 1, -1, 1, integer=True)), g.number("time_s", 0.5, 0, 5))
    except ConfigError as exc:
        raise _named(source, exc) from None
    g.done()
    host = r.text("host", "") or ""
    if backends.robot == "ur" and not host:
        raise r.error("host", "the 'ur' robot needs the arm's address (or pass --robot-host)")
    try:
        ur = URConfig(host=host, speed=r.number("speed", 0.25, 1e-6, 3.0),
                      acceleration=r.number("acceleration", 1.2, 1e-6, 150.0),
                      tcp_offset=r.vec("tcp_offset", (0.0, 0.0, 0.15, 0.0, 0.0, 0.0), 6),
                      payload_kg=r.number("payload_kg", 1.0, 0.0, 20.0), payload_cog=r.vec("payload_cog", (0.0, 0.0, 0.05)),
                      base_yaw_deg=r.number("base_yaw_deg", 180.0, -360.0, 360.0), gripper=gripper)
    except ConfigError as exc:
        raise _named(source, exc) from None
    home = r.vec("home_tcp", (0.22, 0.0, 0.48))
    if home[2] < 0.10:
        raise r.error("home_tcp", f"z = {home[2]} m: home must be at least 0.10 m above the table (z = 0)")
    record = r.text("record", None)
    options["robot"] = _options(r)
    r.done()

    e = top.table("envelope")
    boxes = []
    keep = e.get("keep_out", [])
    if not isinstance(keep, list):
        raise e.error("keep_out", "expected an array of tables ([[envelope.keep_out]])")
    for i, raw in enumerate(keep):
        kb = _Reader(source, f"envelope.keep_out[{i}]", raw)
        name = kb.text("name", f"keep-out {i}")
        lo, hi = kb.vec("min", None), kb.vec("max", None)
        kb.done()
        try:
            boxes.append(Box(lo, hi, name))
        except ConfigError as exc:
            raise ConfigError(f"{source}: envelope.keep_out[{i}]: {exc}") from None
    defaults = EnvelopeConfig()
    kw = {"workspace_min": e.vec("workspace_min", defaults.workspace_min),
          "workspace_max": e.vec("workspace_max", defaults.workspace_max)}
    for key in ("max_tcp_speed", "max_tcp_acceleration", "start_tolerance", "tool_radius", "person_pad", "torso_depth",
                "person_motion_tolerance"):
        kw[key] = e.number(key, getattr(defaults, key))
    collaborative = e.get("collaborative", True)
    if not isinstance(collaborative, bool):
        raise e.error("collaborative", "expected true or false")
    kw["collaborative"] = collaborative
    e.done()
    try:
        envelope = EnvelopeConfig(keep_out=tuple(boxes), gripper_min_width=min_w, gripper_max_width=max_w, **kw)
    except ConfigError as exc:
        raise _named(source, exc) from None
    if ur.speed > envelope.max_tcp_speed:
        raise r.error("speed", f"{ur.speed} m/s exceeds envelope.max_tcp_speed ({envelope.max_tcp_speed} m/s)")

    s = top.table("sim")
    sim = SimSection(int(s.number("seed", 0, 0, 2**31 - 1, integer=True)), s.text("scenario", "S1"),
                     s.text("scenarios_file", None), s.number("realtime", 1.0, 0.0, 1000.0),
                     s.number("sigma_deg", 5.0, 0.0, 45.0))
    s.done()
    if "sim" in (backends.robot,) and backends.camera != "sim":
        raise b.error("robot", "the 'sim' robot lives in the simulated cell: it needs camera = \"sim\"")

    lv = top.table("live")
    live = LiveSection(lv.number("camera_timeout_s", 1.0, 0.05, 60.0), lv.number("person_timeout_s", 1.0, 0.05, 60.0),
                       int(lv.number("max_commands", 0, 0, 10000, integer=True)), lv.number("tick_s", 1 / 30, 0.005, 1.0),
                       int(lv.number("plan_attempts", 4, 1, 20, integer=True)),
                       None if "pose_stride" not in lv.data else int(lv.number("pose_stride", 1, 1, 8, integer=True)),
                       lv.text("pose_prediction", "velocity"), lv.number("confirm_below", 0.6, 0.0, 1.0))
    from .posture.prediction import PREDICTIONS

    if live.pose_prediction not in PREDICTIONS:
        raise lv.error("pose_prediction", f"expected one of {', '.join(PREDICTIONS)}, got {live.pose_prediction!r}")
    pose_thread = lv.get("pose_thread", None)
    if pose_thread is not None and not isinstance(pose_thread, bool):
        raise lv.error("pose_thread", f"expected true or false, got {pose_thread!r}")
    live = replace(live, pose_thread=pose_thread)
    lv.done()
    pointing = _pointing(top.table("pointing"))
    from .distributed.bus import DistributedConfig

    distributed = DistributedConfig.from_table(top.get("distributed"), f"{source}: [distributed]")
    for stage in ("pose", "asr", "tts", "segmenter", "planner"):
        if stage in data:
            t = top.table(stage)
            options[stage] = _options(t)
            t.done()
    from .language.packs import LANGUAGES

    language = top.text("language", "en")
    if language not in LANGUAGES:
        raise top.error("language", f"unknown language {language!r}; known: {', '.join(sorted(LANGUAGES))}")
    if backends.asr == "auto":  # the best recogniser installed for the language (nvp_hri.speech.default_recognizer)
        from .speech import default_recognizer

        backends = replace(backends, asr=default_recognizer(language))
    if language != "en" and backends.asr == "pocketsphinx":
        raise b.error("asr", f"pocketsphinx hears English only; with language = {language!r} use asr = \"whisper\" "
                             "or \"vosk\"")
    top.done(allowed_extra=("distributed",))
    return CellFile(source, backends, intrinsics, T, ur, home, record, envelope, sim, live, options, pointing,
                    distributed, language)


def _options(t: _Reader) -> dict:
    """A stage table's ``options`` sub-table (keyword arguments for its backend, checked when the
    backend is built)."""
    v = t.get("options", {})
    if not isinstance(v, dict):
        raise t.error("options", f"expected a table ([{t.path}.options]), got {v!r}")
    return dict(v)


def _pointing(t: _Reader):
    """The ``[pointing]`` table: a preset, then any TrackerConfig field over it."""
    import dataclasses

    from .posture.pointing import TrackerConfig

    preset = t.text("preset", "default")
    if preset not in ("default", "paper"):
        raise t.error("preset", f"unknown preset {preset!r}; known: default, paper")
    base = TrackerConfig.paper() if preset == "paper" else TrackerConfig()
    changes = {}
    for f in dataclasses.fields(TrackerConfig):
        if f.name not in t.data:
            continue
        current = getattr(base, f.name)
        if f.name in ("ambiguity_margin", "adapted_ambiguity_margin"):
            v = t.get(f.name)
            if v is False:
                changes[f.name] = None
                continue
            changes[f.name] = t.number(f.name, 0.0, 0.0, 45.0)
        elif isinstance(current, bool):
            v = t.get(f.name)
            if not isinstance(v, bool):
                raise t.error(f.name, f"expected true or false, got {v!r}")
            changes[f.name] = v
        elif isinstance(current, str):
            changes[f.name] = t.text(f.name, current)
        elif isinstance(current, int):
            changes[f.name] = int(t.number(f.name, current, 1, 1000, integer=True))
        else:
            changes[f.name] = t.number(f.name, float(current), 0.0, 1000.0)
    t.done()
    try:
        return dataclasses.replace(base, **changes)
    except ConfigError as exc:
        raise t.error("", str(exc).replace("TrackerConfig.", "")) from None


def load_cell(path: str | Path) -> CellFile:
    """Read and validate a cell TOML file; InputFileError for an unreadable file, ConfigError for a bad field."""
    from .files import read_toml

    path = Path(path)
    data = read_toml(path)
    return parse_cell(data, str(path))
