"""Robot interface: every arm has the same life (connect, execute a *checked* plan, stop, disconnect)."""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass, field

from ..errors import DeviceNotConnected, ExecutionError
from ..planning.base import RobotState
from ..registry import build_backend
from ..safety.crosscheck import CheckedPlan


@dataclass
class ExecutionResult:
    """What the robot actually did. ``events`` are dicts with a ``type`` (grasp, release, pour,
    contact, ...); ``duration_s`` is robot time (simulated time in simulation)."""

    ok: bool
    steps_done: int
    events: list[dict] = field(default_factory=list)
    failure: str | None = None
    duration_s: float = 0.0
    first_command_wall: float | None = None  # time.perf_counter() when the first motion was commanded

    def to_dict(self) -> dict:
        return {"ok": self.ok, "steps_done": self.steps_done, "failure": self.failure,
                "duration_s": round(self.duration_s, 3), "events": self.events}


class Robot(ABC):
    name = "robot"

    def __init__(self) -> None:
        self._connected = False

    @property
    def is_connected(self) -> bool:
        return self._connected

    def connect(self) -> None:
        self._connected = True

    def disconnect(self) -> None:
        self._connected = False

    def __enter__(self) -> Robot:
        self.connect()
        return self

    def __exit__(self, *exc) -> None:
        self.disconnect()

    def _require(self) -> None:
        if not self._connected:
            raise DeviceNotConnected(f"{self.name}: call connect() (or use it as a context manager) first")

    #: How far (m) the TCP may be from where the checked plan starts.
    start_tolerance = 0.01

    def execute(self, checked: CheckedPlan) -> ExecutionResult:
        """Run a plan that passed the cross-check, from the state it was checked from. Anything else
        is refused before a joint moves."""
        self._require()
        if not isinstance(checked, CheckedPlan) or not checked.is_authentic():
            raise ExecutionError("refusing to execute: the plan did not pass the cross-check "
                                 "(pass the CheckedPlan that safety.approve returned)")
        state = self.state()
        gap = sum((a - b) ** 2 for a, b in zip(state.tcp, checked.start_tcp)) ** 0.5
        if gap > self.start_tolerance:
            raise ExecutionError(f"refusing to execute: the plan was checked from a TCP {gap * 1000:.0f} mm "
                                 "away from where the arm is; plan and check again from here")
        return self._execute(checked)

    @abstractmethod
    def _execute(self, checked: CheckedPlan) -> ExecutionResult: ...

    def check_reachable(self, plan, scene=None) -> list[tuple[int, str]]:
        """The robot's own kinematic check of a plan before it runs: (step, reason) for every step it
        cannot reach (or, given the scene, where its links would touch an object). Robots without a
        kinematic model return [] and rely on their controller."""
        return []

    @abstractmethod
    def state(self) -> RobotState:
        """TCP position (metres, base frame), gripper yaw (degrees) and held object now."""

    @abstractmethod
    def stop(self) -> None:
        """Halt motion now (the stop word, Ctrl-C, a lost operator) and refuse motion until resume()."""

    def resume(self) -> None:
        """Accept motion again after a stop (a new, finished command)."""


ROBOTS: dict[str, str] = {"sim": "nvp_hri.robots.sim:SimRobot"}


def build_robot(name: str, **kwargs) -> Robot:
    return build_backend(ROBOTS, "robot", name, **kwargs)
