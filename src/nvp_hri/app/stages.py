"""The stage backends of one interaction loop, and how a cell file builds them.

Each stage has one small interface (the :class:`typing.Protocol`\\ s below); every registered backend
has a ``from_cell(cell_file, context)`` that builds it as the loop uses it, from the cell file and
the :class:`~nvp_hri.config.StageContext` (the loop's clock, the envelope, the simulated world):

========  =====================================================  ==========================================
stage     interface                                              registry
========  =====================================================  ==========================================
camera    ``open``, ``read``, ``read_watch``, ``close``          ``nvp_hri.perception.cameras.CAMERAS``
pose      ``operator(frame) -> PersonChoice``, ``close``         ``nvp_hri.posture.pose.POSE_ESTIMATORS``
asr       ``more``, ``listen``, ``poll``, ``exhausted``,         ``nvp_hri.speech.RECOGNIZERS``
          ``close`` (a listener)
tts       ``say(text)``, ``close``                               ``nvp_hri.feedback.tts.SPEAKERS``
robot     :class:`~nvp_hri.robots.base.Robot`                    ``nvp_hri.robots.base.ROBOTS``
========  =====================================================  ==========================================

The segmenter and the planner are built by their own builders from ``[segmenter.options]`` and
``[planner.options]``.
"""

from __future__ import annotations

import sys
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Protocol

from ..errors import NvpHriError


class FrameSource(Protocol):
    def open(self): ...

    def read(self): ...

    def read_watch(self): ...

    def close(self) -> None: ...


class OperatorPose(Protocol):
    def operator(self, frame): ...

    def close(self) -> None: ...


class Listener(Protocol):
    #: Why nothing more will be heard, once :meth:`more` is False.
    ended: str

    def more(self) -> bool: ...

    def listen(self, now: float) -> None: ...

    def poll(self, now: float) -> list: ...

    def exhausted(self, now: float) -> bool: ...

    def close(self) -> None: ...


class Speaker(Protocol):
    def say(self, text: str) -> None: ...

    def close(self) -> None: ...


@dataclass
class Stages:
    """The backends one loop runs on. ``self_filter``: boxes (base frame) of the arm's links as
    they are now, for perception to leave out (the robot's own, or the simulated cell's arm when
    another robot backend drives nothing in view). ``fallback``: a planner that takes over when
    ``planner``'s attempts are spent. ``world``: the simulated world the backends share, closed
    with them."""

    camera: FrameSource
    pose: OperatorPose
    speech: Listener
    speaker: Speaker
    segmenter: object
    planner: object
    robot: object
    fallback: object = None
    self_filter: Callable[[], list] = field(default=list)
    world: object = None

    def close(self) -> None:
        """Close every backend (each once; a device error on the way out is not raised)."""
        for close in (self.camera.close, self.pose.close, self.speech.close, self.speaker.close):
            try:
                close()
            except NvpHriError:
                pass
        world_arm = getattr(self.world, "arm", None)
        if self.robot is not world_arm:
            try:
                self.robot.disconnect()
            except NvpHriError:
                pass
        if self.world is not None:
            self.world.close()


def stages_from_cell(cell_file, clock, log=None, world=None):
    """(stages, envelope) for the backends ``cell_file`` names; ``clock``: the loop's ``now``.
    With ``camera = "sim"`` the simulated world comes from the cell's ``[sim]`` table unless
    ``world`` is given."""
    from ..config import StageContext, build_stage
    from ..perception.segmentation import SEGMENTERS, SegmenterConfig
    from ..planning import PLANNERS, PlannerConfig
    from ..registry import build_with_options, resolve_backend
    from ..safety.crosscheck import CrossCheckConfig
    from ..safety.envelope import Envelope

    b = cell_file.backends
    if world is None and b.camera == "sim":
        from ..sim.world import SimWorld

        world = SimWorld.from_cell(cell_file)
    envelope = Envelope(cell_file.envelope)
    context = StageContext(clock=clock, envelope=envelope, world=world, log=log or sys.stderr)
    built: dict = {}
    try:
        for stage in ("camera", "pose", "asr", "tts", "robot"):
            built[stage] = build_stage(stage, cell_file, context)
        built["segmenter"] = build_with_options(resolve_backend(SEGMENTERS, "segmenter", b.segmenter),
                                                cell_file.options.get("segmenter", {}),
                                                f"{cell_file.source}: segmenter.options", SegmenterConfig)
        check = CrossCheckConfig(home_tcp=cell_file.home_tcp, workspace_min=cell_file.envelope.workspace_min,
                                 workspace_max=cell_file.envelope.workspace_max)
        built["planner"] = build_with_options(resolve_backend(PLANNERS, "planner", b.planner),
                                              cell_file.options.get("planner", {}),
                                              f"{cell_file.source}: planner.options", PlannerConfig, check=check)
    except BaseException:
        for stage in ("camera", "pose", "asr", "tts"):
            if stage in built:
                built[stage].close()
        if world is not None:
            world.close()
        raise
    stride = cell_file.live.stride_for(b.pose)
    if cell_file.live.thread_for(b.pose):
        from ..posture.prediction import ThreadedPose

        built["pose"] = ThreadedPose(built["pose"], stride, cell_file.live.pose_prediction)
    elif stride > 1:
        from ..posture.prediction import StridedPose

        built["pose"] = StridedPose(built["pose"], stride, cell_file.live.pose_prediction)
    robot = built["robot"]
    in_view = world.arm if world is not None else robot
    return Stages(built["camera"], built["pose"], built["asr"], built["tts"], built["segmenter"], built["planner"],
                  robot, self_filter=in_view.self_filter_boxes, world=world), envelope
