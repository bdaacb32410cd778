"""A checked plan as the commands a UR controller receives: what the ``ur`` backend sends through
ur_rtde and what the ``dry-run`` backend prints (as URScript), with the same caps and timings.

* Every motion is one ``movel`` per motion of the shared motion model
  (:func:`nvp_hri.safety.motion.trajectory`): the controller moves the TCP along the straight line
  and turns the tool along the shortest rotation, which is exactly what the cross-check swept; turns
  over 30° are already cut into several motions there. ``movej`` is not used: a joint move's TCP
  path is not a line.
* Poses are ``p[x, y, z, rx, ry, rz]`` in the *controller's* base frame: metres and a rotation
  vector (radians). ``base_yaw_deg`` is the rotation about z from this project's base frame to the
  controller's (ur_description's ``base_link``, which the simulated arm uses, is turned 180° from
  the controller's Base feature; check with a jog on the real cell before the first run).
* Speeds and accelerations are capped by the envelope (default 0.25 m/s, ISO 10218 reduced speed).
  A motion that only turns the tool (a pour) is commanded with ``rotation_speed`` (rad/s) and
  ``rotation_acceleration`` (rad/s²), which the controller uses for a pure reorientation.
* The gripper is a tool digital output (see :class:`GripperConfig`); an action waits
  ``gripper_time_s`` for the fingers.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial.transform import Rotation

from ..actions import Plan
from ..errors import ConfigError
from ..safety.envelope import EnvelopeConfig, commanded_speed
from ..safety.motion import Motion, ToolPose, pose_from_rotation, tool_rotation, trajectory
from .base import phase_of


@dataclass(frozen=True)
class GripperConfig:
    """A gripper switched by the UR's tool digital outputs (``set_tool_digital_out``).

    ``close_output`` goes high to close; ``open_output`` (if >= 0) goes high to open, and the other
    output goes low each time (two-output grippers, e.g. a valve pair); with ``open_output = -1``
    closing is ``close_output`` high and opening is ``close_output`` low. The opening width cannot
    be commanded this way: the envelope still checks each grasp's width against the range.
    """

    close_output: int = 0
    open_output: int = 1
    gripper_time_s: float = 0.5

    def __post_init__(self) -> None:
        if self.close_output not in (0, 1):
            raise ConfigError("robot.gripper.close_output: the UR tool has digital outputs 0 and 1")
        if self.open_output not in (-1, 0, 1) or self.open_output == self.close_output:
            raise ConfigError("robot.gripper.open_output: expected the other tool output (0 or 1) or -1 for none")
        if not 0 <= self.gripper_time_s <= 5:
            raise ConfigError("robot.gripper.gripper_time_s: expected 0..5 seconds")

    def close(self) -> list[tuple[int, bool]]:
        return [(self.close_output, True)] + ([(self.open_output, False)] if self.open_output >= 0 else [])

    def open(self) -> list[tuple[int, bool]]:
        if self.open_output < 0:
            return [(self.close_output, False)]
        return [(self.close_output, False), (self.open_output, True)]


@dataclass(frozen=True)
class URConfig:
    """How plans are sent to a UR arm. Lengths m, speeds m/s (tool) or rad/s (rotation), kg."""

    host: str = ""
    speed: float = 0.25
    acceleration: float = 1.2
    rotation_speed: float = 1.0
    rotation_acceleration: float = 2.0
    stop_deceleration: float = 10.0  # stopL's tool deceleration, m/s²
    tcp_offset: tuple[float, ...] = (0.0, 0.0, 0.15, 0.0, 0.0, 0.0)  # flange -> TCP, p[x,y,z,rx,ry,rz]
    payload_kg: float = 1.0
    payload_cog: tuple[float, float, float] = (0.0, 0.0, 0.05)  # from the flange, m
    base_yaw_deg: float = 180.0
    gripper: GripperConfig = field(default_factory=GripperConfig)
    poll_s: float = 0.008  # 125 Hz, the RTDE rate
    stall_timeout_s: float = 0.5  # no new RTDE sample for this long: a stalled link
    arrive_tolerance: float = 0.002  # m: a finished movel must end this close to its target

    def __post_init__(self) -> None:
        if len(self.tcp_offset) != 6 or not all(math.isfinite(float(v)) for v in self.tcp_offset):
            raise ConfigError("robot.tcp_offset: expected 6 finite numbers [x, y, z, rx, ry, rz] (m, rad)")
        if len(self.payload_cog) != 3 or not all(math.isfinite(float(v)) for v in self.payload_cog):
            raise ConfigError("robot.payload_cog: expected 3 finite numbers (m)")
        if not 0 <= self.payload_kg <= 20:
            raise ConfigError("robot.payload_kg: expected 0..20 kg")
        for name, top in (("speed", 3.0), ("acceleration", 150.0), ("rotation_speed", 3.14),
                          ("rotation_acceleration", 40.0), ("stop_deceleration", 150.0),
                          ("poll_s", 1.0), ("stall_timeout_s", 10.0), ("arrive_tolerance", 0.05)):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and 0 < v <= top):
                raise ConfigError(f"robot.{name}: expected a number in (0, {top}], got {v!r}")


@dataclass(frozen=True)
class URCommand:
    """One controller command. ``pose``: controller base frame (m, rotation vector rad); ``tcp``:
    the same target in this project's base frame; ``duration_s``: its expected time (trapezoid)."""

    kind: str  # "movel" | "set_tool_digital_out" | "sleep"
    step: int
    phase: str
    pose: tuple[float, ...] | None = None
    tcp: tuple[float, float, float] | None = None
    speed: float | None = None
    acceleration: float | None = None
    output: int | None = None
    level: bool | None = None
    duration_s: float = 0.0

    def script(self) -> str:
        """The URScript line for this command."""
        if self.kind == "movel":
            p = ", ".join(f"{v:.5f}" for v in self.pose)
            return f"movel(p[{p}], a={self.acceleration:.3f}, v={self.speed:.3f})"
        if self.kind == "set_tool_digital_out":
            return f"set_tool_digital_out({self.output}, {self.level})"
        return f"sleep({self.duration_s:.3f})"

    def to_dict(self) -> dict:
        d = {"kind": self.kind, "step": self.step, "phase": self.phase, "script": self.script(),
             "duration_s": round(self.duration_s, 4)}
        if self.tcp is not None:
            d["tcp"] = [round(v, 5) for v in self.tcp]
        return d


def motion_time(distance: float, speed: float, acceleration: float) -> float:
    """Seconds for a rest-to-rest move of ``distance`` with a trapezoidal speed profile."""
    if distance <= 0:
        return 0.0
    if distance >= speed * speed / acceleration:
        return distance / speed + speed / acceleration
    return 2.0 * math.sqrt(distance / acceleration)


def _rz(deg: float) -> np.ndarray:
    c, s = math.cos(math.radians(deg)), math.sin(math.radians(deg))
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def to_controller_pose(tcp, yaw_deg: float, tilt_deg: float, base_yaw_deg: float, rotation=None) -> tuple[float, ...]:
    """TCP position (base frame) + gripper yaw/tilt (or the exact ``rotation``, base <- tool) → the
    controller's p[x, y, z, rx, ry, rz]."""
    Rz = _rz(base_yaw_deg)
    pos = Rz @ np.asarray(tcp, float)
    R = tool_rotation(yaw_deg, tilt_deg) if rotation is None else np.asarray(rotation, float)
    rotvec = Rotation.from_matrix(Rz @ R).as_rotvec()
    return tuple(float(v) for v in (*pos, *rotvec))


def controller_rotation(pose, base_yaw_deg: float) -> np.ndarray:
    """The tool's exact orientation (base <- tool, this project's base frame) of a controller pose."""
    return _rz(-base_yaw_deg) @ Rotation.from_rotvec(np.asarray(pose, float)[3:6]).as_matrix()


def from_controller_pose(pose, base_yaw_deg: float) -> tuple[np.ndarray, float, float]:
    """The controller's p[x, y, z, rx, ry, rz] → (TCP in the base frame, yaw deg, tilt deg)."""
    pose = np.asarray(pose, float)
    tool = pose_from_rotation(_rz(-base_yaw_deg) @ pose[:3], controller_rotation(pose, base_yaw_deg))
    return tool.xyz, tool.yaw_deg, tool.tilt_deg


def compile_plan(plan: Plan, start_tcp, start_yaw_deg: float, home_tcp, config: URConfig,
                 envelope: EnvelopeConfig, start_tilt_deg: float = 0.0, start_quat=None,
                 held: int | None = None) -> list[URCommand]:
    """The controller commands for ``plan`` from the TCP pose ``start_tcp`` (base frame, m),
    ``start_yaw_deg`` / ``start_tilt_deg`` (or the exact ``start_quat``): one ``movel`` per
    motion of the shared motion model, the gripper's outputs and waits."""
    a = min(config.acceleration, envelope.max_tcp_acceleration)
    start = ToolPose(tuple(float(x) for x in start_tcp), float(start_yaw_deg), float(start_tilt_deg),
                     None if start_quat is None else tuple(start_quat))
    out: list[URCommand] = []
    for item in trajectory(plan, start, home_tcp, held):
        i = item.step
        phase = phase_of(plan, i)
        if isinstance(item, Motion):
            dist = item.distance
            turn = math.radians(item.turn_deg)
            if dist < 1e-6 and turn > 0:
                sv, sa = config.rotation_speed, config.rotation_acceleration
                t = motion_time(turn, sv, sa)
            else:
                sv, sa = commanded_speed(item.speed, config.speed, envelope.max_tcp_speed), a
                t = max(motion_time(dist, sv, sa), motion_time(turn, config.rotation_speed, config.rotation_acceleration))
            end = item.end
            out.append(URCommand("movel", i, "pour" if item.kind.startswith("pour") else phase,
                                 to_controller_pose(end.position, end.yaw_deg, end.tilt_deg, config.base_yaw_deg,
                                                    end.rotation if end.quat is not None else None),
                                 tuple(float(x) for x in end.position), sv, sa, duration_s=t))
        elif item.kind in ("grasp", "release"):
            outputs = config.gripper.close() if item.kind == "grasp" else config.gripper.open()
            for o, level in outputs:
                out.append(URCommand("set_tool_digital_out", i, phase, output=o, level=level))
            out.append(URCommand("sleep", i, phase, duration_s=config.gripper.gripper_time_s))
        elif item.kind == "pour_hold":
            out.append(URCommand("sleep", i, "pour", duration_s=0.5))  # hold the pour
    return out
