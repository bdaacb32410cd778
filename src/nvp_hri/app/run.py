"""``nvp-hri run --config cell.toml``: the interaction loop (:mod:`nvp_hri.app.loop`) on the wall
clock, on the backends a cell file names (:func:`nvp_hri.app.stages.stages_from_cell`).

For the simulated cell (``camera = "sim"``) the cell's ``[sim]`` table sets the scenario the
simulated operator plays, the seed of the layout and the arm's pace; a real camera, pose model,
microphone and UR arm plug in by their registry names. The run ends when the listener has nothing
more to say (the script, the timed text), the camera's recording ends, ``live.max_commands``, or
Ctrl-C; its report is printed as JSON.
"""

from __future__ import annotations

import json
import sys
from dataclasses import replace

DESCRIPTION = "run the live loop on the backends a cell file names"


def build_loop(cell_file, log=None, observers=()):
    """The interaction loop for ``cell_file`` on the wall clock (its backends built and opened on
    :meth:`~nvp_hri.app.loop.InteractionLoop.run`)."""
    from .loop import InteractionLoop, LoopConfig, WallClock
    from .stages import stages_from_cell

    clock = WallClock()
    log = log or sys.stderr
    stages, envelope = stages_from_cell(cell_file, clock.now, log)
    run_info = {"scenario": cell_file.sim.scenario, "seed": cell_file.sim.seed} if stages.world else {}
    return InteractionLoop(stages, LoopConfig.from_cell(cell_file), clock, envelope, observers, log, run_info)


# -- command line -----------------------------------------------------------------------------------
def register(subparsers) -> None:
    p = subparsers.add_parser("run", help=DESCRIPTION, description=__doc__.split("\n\n")[0])
    p.add_argument("--config", required=True, help="the cell file (TOML), e.g. examples/cell-sim.toml")
    p.add_argument("--robot-host", default=None, help="the UR's address (overrides robot.host)")
    p.add_argument("--robot", default=None, help="robot backend (overrides backends.robot): sim, ur, ros, dry-run")
    p.add_argument("--json", default=None, help="also write the run's report to this file")
    p.add_argument("--aim-profile", default=None, metavar="FILE",
                   help="how this operator aims ([pointing] ray = \"mixture\"): read from FILE if it exists, "
                        "sharpened by the session, written back at the end (JSON)")
    p.add_argument("--start-roscore", action="store_true",
                   help="ROS backends: start a roscore of this run's own (on ROS_MASTER_URI's port) and stop it after")
    from ..feedback.options import add_feedback_arguments

    add_feedback_arguments(p, speak_default=True)
    p.add_argument("--quiet", dest="speak", action="store_false", help="no spoken feedback (as tts = \"none\")")
    p.set_defaults(func=cmd_run)


def _choose_speech_output(args, cell):
    """Which speaker ``nvp-hri run`` uses; sets ``args.speak``/``args.speaker`` for the feedback
    options and returns the cell with the loop's own speaker (``print`` or ``none``)."""
    # Spoken feedback: the cell's tts (espeak: the events spoken, as in the demo; print: the prompts on
    # stderr), espeak when the file names none; --quiet or tts = "none": silent. Without espeak-ng,
    # espeak falls back to print.
    import shutil

    from ..files import read_toml

    named = "tts" in (read_toml(args.config).get("backends") or {})
    tts = cell.backends.tts if named else "espeak"  # by default the loop speaks, where espeak-ng is
    tts = tts if args.speak else "none"
    if tts == "espeak" and not shutil.which("espeak-ng"):
        if named:
            print("nvp-hri: espeak-ng is not installed (apt-get install espeak-ng); printing what would be said",
                  file=sys.stderr)
        tts = "print"
    args.speak, args.speaker = tts not in ("print", "none"), tts
    return replace(cell, backends=replace(cell.backends, tts=tts if tts in ("print", "none") else "none"))


def _read_aim_profile(path):
    """The operator's AimProfile from ``path``, or a fresh one when the file does not exist yet."""
    from pathlib import Path

    from ..posture.pointing import AimProfile
    from ..scene import read_json

    return AimProfile.from_dict(read_json(path), str(path)) if Path(path).exists() else AimProfile()


def _write_aim_profile(path, profile) -> None:
    import os
    import tempfile
    from pathlib import Path

    folder = Path(path).resolve().parent
    fd, tmp = tempfile.mkstemp(prefix=".aim-", dir=folder)
    with os.fdopen(fd, "w") as fh:
        json.dump(profile.to_dict(), fh, indent=2)
    os.replace(tmp, path)  # whole or not at all


def uses_ros(cell) -> bool:
    """Whether any stage of ``cell`` runs on ROS (then the loop also publishes for RViz)."""
    b = cell.backends
    return "ros" in (b.camera, b.pose, b.asr, b.robot) or b.camera == "rosbag"


def _start_roscore():
    from urllib.parse import urlparse

    from ..ros.runtime import Roscore, master_uri

    return Roscore(urlparse(master_uri()).port or 11311).start()


def cmd_run(args) -> int:
    from ..config import load_cell, parse_cell
    from ..files import check_output_file, read_toml

    if args.json:  # before anything moves, so the run's report is never lost to a bad path
        check_output_file(args.json, "--json")
    if args.aim_profile:
        check_output_file(args.aim_profile, "--aim-profile")
        _read_aim_profile(args.aim_profile)  # a damaged profile is one line now, not after the session
    cell = load_cell(args.config)
    if args.robot or args.robot_host:
        data = read_toml(args.config)
        if args.robot:
            data.setdefault("backends", {})["robot"] = args.robot
        if args.robot_host:
            data.setdefault("robot", {})["host"] = args.robot_host
        cell = parse_cell(data, args.config)
    from ..feedback.options import open_feedback

    cell = _choose_speech_output(args, cell)
    args.language = getattr(cell, "language", "en")  # the spoken feedback's language is the cell's
    core = _start_roscore() if getattr(args, "start_roscore", False) else None
    feedback = open_feedback(args)
    ros_view = None
    try:
        observers = list(feedback.observers)
        if uses_ros(cell):  # what the paper showed in RViz: markers, the picture, events, TF
            from ..feedback.ros_markers import RosFeedback

            ros_view = RosFeedback()
            observers.append(ros_view)
        loop = build_loop(cell, observers=observers)
        if args.aim_profile:
            loop.aim_profile = _read_aim_profile(args.aim_profile)
        feedback.connect(loop.command)
        try:
            report = loop.run()
        finally:
            if args.aim_profile:
                _write_aim_profile(args.aim_profile, loop.aim_profile)
    finally:
        feedback.close()
        if ros_view is not None:
            ros_view.close()
        if core is not None:
            core.stop()
    out = report.to_dict()
    print(json.dumps(out, indent=2))
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(out, fh, indent=2)
    return 0 if report.ok else 1
