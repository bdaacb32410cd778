"""``nvp-hri node planner``: the interaction loop (:class:`~nvp_hri.app.loop.InteractionLoop`) with
the camera, pose, speech, perception and robot stages of the other nodes
(:mod:`nvp_hri.distributed.remote`) and the cell's planner; it publishes the loop's events and
every scene it plans on (:mod:`nvp_hri.distributed.nodes` has the other nodes)."""

from __future__ import annotations

import dataclasses
import threading

from ..distributed import topics
from ..distributed.bus import NodeWatch
from ..distributed.nodes import Node, _context
from ..errors import NvpHriError


class PlannerNode(Node):
    """The interaction loop on the other nodes' stages (see the module docstring); its report is
    the loop's."""

    kind = "planner"

    def start(self) -> PlannerNode:
        from ..app.loop import InteractionLoop, LoopConfig, WallClock
        from ..app.stages import Stages
        from ..config import build_stage
        from ..distributed.remote import (
            EventPublisher,
            ZenohCamera,
            ZenohListener,
            ZenohRobot,
            ZenohSegmenter,
            ZenohSkeletons,
        )
        from ..perception.segmentation import SEGMENTERS, SegmenterConfig
        from ..planning import PLANNERS, PlannerConfig
        from ..registry import build_with_options, resolve_backend
        from ..safety.crosscheck import CrossCheckConfig
        from ..safety.envelope import Envelope

        cell = self.cell
        clock = WallClock()
        bus = self.open_bus()
        envelope = Envelope(cell.envelope)
        context = _context(cell, None, envelope, clock.now)
        nodes = cell.distributed.nodes
        watch = NodeWatch(bus, self._on_node)
        missing = watch.wait_for([topics.NODE_NAMES[n] for n in nodes], cell.distributed.node_timeout_s)
        if missing:
            raise NvpHriError(f"the planner node waited {cell.distributed.node_timeout_s:.0f} s for "
                              f"{', '.join(missing)}; start them first (nvp-hri node ... --config {cell.source})")
        speaker = build_stage("tts", cell, context)
        if "perception" in nodes:
            segmenter = ZenohSegmenter(bus, watch)
        else:
            segmenter = build_with_options(resolve_backend(SEGMENTERS, "segmenter", cell.backends.segmenter),
                                           cell.options.get("segmenter", {}), f"{cell.source}: segmenter.options",
                                           SegmenterConfig)
        # The simulated operator's voice comes from the posture node; otherwise from the speech node
        # or, without one, from the cell's recogniser in this process.
        speech = (ZenohListener(bus, clock.now) if "speech" in nodes or cell.backends.camera == "sim"
                  else build_stage("asr", cell, context))
        check = CrossCheckConfig(home_tcp=cell.home_tcp, workspace_min=cell.envelope.workspace_min,
                                 workspace_max=cell.envelope.workspace_max)
        planner = build_with_options(resolve_backend(PLANNERS, "planner", cell.backends.planner),
                                     cell.options.get("planner", {}), f"{cell.source}: planner.options",
                                     PlannerConfig, check=check)
        robot = ZenohRobot(bus, envelope, cell.home_tcp, cell.envelope.gripper_max_width)
        robot.watch = watch
        stages = Stages(ZenohCamera(bus, clock=clock.now, watch=watch), ZenohSkeletons(bus), speech, speaker,
                        segmenter, planner, robot, self_filter=robot.self_filter_boxes)
        self.events = EventPublisher(bus, robot, clock.now)
        self.first_command_ms: list[float] = []  # finish word → the robot node's first command, per command

        def timings(event):
            if event.kind == "execution" and event.data.get("finish_to_first_command_ms") is not None:
                self.first_command_ms.append(event.data["finish_to_first_command_ms"])

        self.loop = InteractionLoop(stages, LoopConfig.from_cell(cell), clock, envelope, [self.events, timings],
                                    self.log)
        if cell.backends.camera == "sim":  # a simulated operator's script ends the run; it is judged on the robot node
            self.loop.config = dataclasses.replace(self.loop.config, max_commands=len(_scenario(cell).segments))
        self.report = None
        return self

    def _on_node(self, name: str, alive: bool) -> None:
        if not alive and name in topics.NODE_NAMES.values():
            self.say(f"{name} is gone")

    def run(self, stop: threading.Event) -> None:
        def on_stop():  # Ctrl-C / SIGTERM: the arm stops, the loop ends at its next command sequence
            stop.wait()
            self.loop.command("stop")
            self.loop.stages.speech.close()

        threading.Thread(target=on_stop, daemon=True).start()
        self.report = self.loop.run()

    def summary(self) -> dict:
        out = super().summary()
        out["finish_to_first_command_ms"] = getattr(self, "first_command_ms", [])
        if getattr(self, "report", None) is not None:
            out["report"] = self.report.to_dict()
        return out


def _scenario(cell):
    from ..sim.scenarios import load_scenarios

    return load_scenarios(cell.sim.scenarios_file)[cell.sim.scenario]
