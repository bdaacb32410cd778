"""One error hierarchy for the whole pipeline.

Every message says what was wrong and, where it can, how to fix the call.
"""

from __future__ import annotations


class NvpHriError(Exception):
    """Base class of every error this package raises on purpose."""


class ConfigError(NvpHriError, ValueError):
    """A configuration value is out of range or inconsistent; the message names the field."""


class InputFileError(NvpHriError, ValueError):
    """A JSON/TOML input file is malformed; the message names the file and the field."""


class DependencyMissing(NvpHriError, ImportError):
    """An optional backend's package is not installed; the message gives the install line."""


class DeviceNotConnected(NvpHriError, RuntimeError):
    """A camera/robot was used before ``connect()`` or after ``disconnect()``."""


class PerceptionError(NvpHriError, RuntimeError):
    """The scene could not be built from the frame (no table plane, empty depth, ...)."""


class CameraError(NvpHriError, RuntimeError):
    """A camera could not be opened or gave no usable frame; the message names the camera."""


class FrameTimeout(CameraError):
    """No new frame arrived within the camera's timeout."""


class StaleFrame(CameraError):
    """The camera returned a frame it had already delivered (same number or timestamp)."""


class EndOfStream(CameraError):
    """A recording or playback file has no more frames."""


class StageUnavailable(NvpHriError, RuntimeError):
    """A stage that runs in another process (``nvp-hri node ...``) is gone or does not answer; the
    loop waits for it and says so, and nothing moves meanwhile."""


class NoPersonInView(PerceptionError):
    """No usable skeleton: the operator's upper body is not visible."""


class NotPointing(PerceptionError):
    """A person is in view, but no arm is raised and extended: nobody is pointing."""


class NoTargetFound(NvpHriError, RuntimeError):
    """The pointing ray passes near no candidate object."""


class PlanningError(NvpHriError, RuntimeError):
    """The planner could not produce a plan for the intent."""


class PlanValidationError(PlanningError, ValueError):
    """A plan breaks the action language (unknown action, bad type, NaN, out of workspace...)."""


class ReplyRejected(PlanValidationError):
    """A model's reply was refused (malformed JSON, outside the schema or the action language, a
    target that does not exist, no reply in time...). Unlike other planning errors, asking again with
    the reason may help, so the plan → check loop feeds it back and tries again within its budget."""


class PlanRejected(PlanningError):
    """Every planning attempt failed the cross-check; ``verdicts`` holds the reasons per attempt and
    ``attempts`` every attempt (plan, verdict, error, seconds)."""

    def __init__(self, message: str, verdicts: list | None = None, attempts: list | None = None):
        super().__init__(message)
        self.verdicts = list(verdicts or [])
        self.attempts = list(attempts or [])


class ExecutionError(NvpHriError, RuntimeError):
    """The robot could not carry out a step (IK failure, lost connection, contact, ...)."""



class EnvelopeViolation(ExecutionError, ValueError):
    """A plan leaves the cell's safety envelope; refused before anything moved. ``reasons`` lists why."""

    def __init__(self, message: str, reasons: tuple = ()):
        super().__init__(message)
        self.reasons = tuple(reasons)


class RobotFault(ExecutionError):
    """The arm stopped on its own (protective or emergency stop, lost connection, stalled control
    loop); the message carries the robot's safety status. Nothing is retried."""


class AdaptationFailed(NvpHriError, RuntimeError):
    """Speaker adaptation failed: a SphinxTrain program failed on the enrolment (the message has the
    end of its log), or too few recordings could be aligned to their transcripts."""
