"""Robot interface: every arm has the same life (connect, execute a *checked* plan, stop, disconnect)."""

from __future__ import annotations

import threading
import time
from abc import ABC, abstractmethod
from dataclasses import dataclass, field

from ..actions import Grasp, Home, Move, Plan, Pour, Release, RobotState
from ..errors import DeviceNotConnected, EnvelopeViolation, ExecutionError
from ..registry import build_backend
from ..safety.crosscheck import CheckedPlan
from ..safety.envelope import Envelope, EnvelopeVerdict
from ..safety.motion import ToolPose, turn_deg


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

    stopped: bool = False  # halted on request (stop word, Ctrl-C, lost operator)
    stop_requested_wall: float | None = None  # perf_counter() when stop() was called
    standstill_wall: float | None = None  # perf_counter() when the arm was at rest after it

    def to_dict(self) -> dict:
        d = {"ok": self.ok, "steps_done": self.steps_done, "failure": self.failure,
             "duration_s": round(self.duration_s, 3), "events": self.events}
        if self.stopped:
            d["stopped"] = True
            if self.stop_requested_wall is not None and self.standstill_wall is not None:
                d["stop_to_standstill_ms"] = round((self.standstill_wall - self.stop_requested_wall) * 1000, 3)
        return d


def phase_of(plan: Plan, i: int) -> str:
    """What step ``i`` of ``plan`` is for the person watching: approach, grasp, transport, pour,
    release or home (a move with something held is transport; without, an approach)."""
    held = plan.carried is not None
    for k, step in enumerate(plan.steps):
        if k == i:
            break
        if isinstance(step, Grasp):
            held = True
        elif isinstance(step, Release):
            held = False
    step = plan.steps[i]
    if isinstance(step, Move):
        return "transport" if held else "approach"
    return {Grasp: "grasp", Release: "release", Pour: "pour", Home: "home"}[type(step)]


class Execution:
    """A checked plan running on a worker thread, so the caller can watch for stop events and call
    ``robot.stop()`` meanwhile. ``wait()`` returns the :class:`ExecutionResult`."""

    def __init__(self, robot: Robot, checked: CheckedPlan):
        self.robot = robot
        self._result: ExecutionResult | None = None
        self._error: BaseException | None = None
        self._done = threading.Event()
        self._thread = threading.Thread(target=self._run, args=(checked,), name=f"{robot.name}-execute", daemon=True)
        self._thread.start()

    def _run(self, checked: CheckedPlan) -> None:
        try:
            self._result = self.robot._execute(checked)
        except BaseException as exc:  # handed to the caller by wait()
            self._error = exc
        finally:
            self._done.set()

    @property
    def done(self) -> bool:
        return self._done.is_set()

    def wait(self, timeout: float | None = None) -> ExecutionResult | None:
        """The result, or None if still running after ``timeout`` seconds; re-raises the worker's error."""
        if not self._done.wait(timeout):
            return None
        if self._error is not None:
            raise self._error
        return self._result


class Robot(ABC):
    """Every backend: connect/disconnect (or a context manager), ``execute`` of a sealed
    :class:`CheckedPlan` inside the safety ``envelope``, ``stop``/``resume``.

    ``stop()`` may be called from any thread at any time; motion halts and stays refused until
    ``resume()``. A stop requested while idle refuses the next plan too (a stop heard while the
    plan was being made counts)."""

    name = "robot"
    #: TCP position (m, base frame) that the action language's ``home`` goes to.
    home_tcp: tuple[float, float, float] = (0.22, 0.0, 0.48)

    def __init__(self, envelope: Envelope | None = None) -> None:
        self._connected = False
        self.envelope = envelope if envelope is not None else Envelope()
        self._stop_event = threading.Event()
        self.stop_requested_wall: float | None = None
        self.last_envelope: EnvelopeVerdict | None = None

    @property
    def is_connected(self) -> bool:
        return self._connected

    @classmethod
    def from_cell(cls, cell_file, context=None) -> Robot:
        """The robot a cell file names, in the loop's envelope (``context.envelope``), from its
        ``[robot.options]``."""
        from ..registry import build_from_options

        return build_from_options(cls, cell_file, "robot", envelope=getattr(context, "envelope", None))

    def connect(self) -> None:
        self._connected = True

    def disconnect(self) -> None:
        self._connected = False

    def self_filter_boxes(self) -> list:
        """Boxes (base frame, m) around the arm's links as they are now, for perception to leave
        out; a robot without a link model gives none."""
        return []

    def __enter__(self) -> Robot:
        self.connect()
        return self

    def __exit__(self, *exc) -> None:
        self.disconnect()

    def _require(self) -> None:
        if not self._connected:
            raise DeviceNotConnected(f"{self.name}: call connect() (or use it as a context manager) first")

    #: How far (deg) the tool's orientation may be from the one the plan was checked from.
    start_turn_tolerance_deg: float = 2.0

    @property
    def start_tolerance(self) -> float:
        """How far (m) the TCP may be from where the checked plan starts."""
        return self.envelope.config.start_tolerance

    def execute(self, checked: CheckedPlan) -> ExecutionResult:
        """Run a plan that passed the cross-check, from the state it was checked from, inside the
        envelope. Anything else is refused (ExecutionError / EnvelopeViolation) before a joint moves."""
        self._admit(checked)
        return self._execute(checked)

    def start(self, checked: CheckedPlan) -> Execution:
        """Like :meth:`execute`, but the motion runs on a worker thread: refusals are raised here,
        before it starts; ``stop()`` halts it from the calling thread."""
        self._admit(checked)
        return Execution(self, checked)

    def _admit(self, checked: CheckedPlan) -> None:
        self._require()
        if not isinstance(checked, CheckedPlan) or not checked.is_authentic():
            raise ExecutionError("refusing to execute: the plan did not pass the cross-check "
                                 "(pass the CheckedPlan that safety.approve returned)")
        state = self.state()
        gap = sum((a - b) ** 2 for a, b in zip(state.tcp, checked.start_tcp)) ** 0.5
        if not gap <= self.start_tolerance:
            raise ExecutionError(f"refusing to execute: the plan was checked from a TCP {gap * 1000:.0f} mm "
                                 "away from where the arm is; plan and check again from here")
        turn = turn_deg(pose_of(state), checked.start)
        if not turn <= self.start_turn_tolerance_deg:
            raise ExecutionError(f"refusing to execute: the plan was checked from a tool orientation {turn:.1f}° "
                                 f"away from the arm's (yaw {state.yaw_deg:.0f}°, tilt {state.tilt_deg:.0f}°); "
                                 "plan and check again from here")
        # Whether the gripper holds something is the robot's to say; which Γ index it has is the
        # perception's (indices are given anew with every scene), so only the first is compared.
        if (state.held is None) != (checked.start_held is None):
            raise ExecutionError(f"refusing to execute: the plan was checked holding "
                                 f"{_what(checked.start_held)}, the arm holds {_what(state.held)}")
        verdict = self.check_envelope(checked.plan, checked.start_tcp, body_reach(checked.verdict))
        if not verdict.ok:
            raise EnvelopeViolation("refusing to execute, outside the safety envelope: " + "; ".join(verdict.reasons[:4]),
                                    verdict.reasons)

    def check_envelope(self, plan: Plan, start_tcp=None, body_reach: float = 0.0) -> EnvelopeVerdict:
        """The envelope's verdict on ``plan`` from ``start_tcp`` (default: where the arm is now),
        including this robot's own reachability check of every waypoint. ``body_reach``: how far (m)
        what the gripper holds reaches from the TCP (:func:`body_reach` of the plan's verdict); the
        envelope never takes less than its ``tool_radius``."""
        here = self.state().tcp
        verdict = self.envelope.check(plan, here if start_tcp is None else start_tcp, here, self.home_tcp,
                                      reach=self.check_reachable, body_reach=body_reach)
        self.last_envelope = verdict
        return verdict

    @property
    def stop_requested(self) -> bool:
        return self._stop_event.is_set()

    @abstractmethod
    def _execute(self, checked: CheckedPlan) -> ExecutionResult:
        """Carry out an admitted plan; check ``self._stop_event`` between control steps."""

    def check_reachable(self, plan, scene=None) -> list[tuple[int, str]]:
        """The robot's own kinematic check of a plan before it runs: (step, reason) for every step it
        cannot reach (or, given the scene, where its links would touch an object). Robots without a
        kinematic model return [] and rely on their controller."""
        return []

    @abstractmethod
    def state(self) -> RobotState:
        """TCP position (metres, base frame), gripper yaw (degrees) and held object now."""

    def stop(self) -> None:
        """Halt motion now (the stop word, Ctrl-C, a lost operator) and refuse motion until resume().
        Safe from any thread; the executing thread sees the event at its next control step."""
        if not self._stop_event.is_set():
            self.stop_requested_wall = time.perf_counter()
        self._stop_event.set()

    def resume(self) -> None:
        """Accept motion again after a stop (a new, finished command). Never clears a fault the
        robot itself raised (a protective stop is cleared on the robot, by a person)."""
        self._stop_event.clear()
        self.stop_requested_wall = None


def body_reach(verdict) -> float:
    """How far (m) the held object reaches from the TCP over a checked plan's motions, from what
    the cross-check swept (0 when nothing is held or the verdict has no segments)."""
    return max((seg.held_reach for seg in getattr(verdict, "segments", ())), default=0.0)


def _what(held: int | None) -> str:
    return "nothing" if held is None else "an object"


def pose_of(state: RobotState) -> ToolPose:
    """The TCP pose of a robot state (its exact orientation when the robot reports one)."""
    return ToolPose(tuple(state.tcp), state.yaw_deg, state.tilt_deg, state.quat)


ROBOTS: dict[str, str] = {"sim": "nvp_hri.robots.sim:SimRobot", "ur": "nvp_hri.robots.ur:URRobot",
                          "ros": "nvp_hri.robots.ros:RosRobot",
                          "dry-run": "nvp_hri.robots.dryrun:DryRunRobot"}


def build_robot(name: str, **kwargs) -> Robot:
    return build_backend(ROBOTS, "robot", name, **kwargs)
