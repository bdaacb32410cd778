"""``nvp-hri sim-node``: the command line of :mod:`nvp_hri.sim.ros_node` (imports nothing heavy
until it runs)."""

from __future__ import annotations

import json
import threading

# -- command line -----------------------------------------------------------------------------------
DESCRIPTION = "the simulated cell as ROS 1 nodes: joint states, trajectory controller, camera, operator"


def register(subparsers) -> None:
    p = subparsers.add_parser("sim-node", help=DESCRIPTION, description=DESCRIPTION)
    p.add_argument("--config", required=True, help="a cell file whose [sim] table names the scenario and seed "
                   "(e.g. examples/cell-ros.toml)")
    p.add_argument("--report", default=None, help="write the run's judgement (JSON) here on exit")
    p.add_argument("--start-roscore", action="store_true", help="start a roscore of its own (ROS_MASTER_URI's port)")
    p.add_argument("--no-operator", action="store_true", help="publish no skeleton or utterances (a person drives "
                   "nvp-hri from another node)")
    p.add_argument("--camera-rate", type=float, default=15.0,
                   help="camera frames per second while the arm stands still (default 15; 5 while it moves)")
    p.set_defaults(func=cmd_sim_node)


def cmd_sim_node(args) -> int:
    import signal
    import sys

    from ..config import load_cell
    from ..files import check_output_file
    from .ros_node import SimNode
    from .world import SimWorld

    if args.report:
        check_output_file(args.report, "--report")
    if not 0.1 <= args.camera_rate <= 60:
        raise SystemExit("nvp-hri sim-node: --camera-rate: expected 0.1 to 60 frames per second")
    cell = load_cell(args.config)
    core = None
    if args.start_roscore:
        from urllib.parse import urlparse

        from ..ros.runtime import Roscore, master_uri

        core = Roscore(urlparse(master_uri()).port or 11311).start()
    done = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: done.set())
    world = SimWorld.from_cell(cell)
    try:
        robot_opts = cell.options.get("robot", {})
        node = SimNode(world, command_topic=robot_opts.get("command_topic", "/scaled_pos_joint_traj_controller/command"),
                       gripper_topic=robot_opts.get("gripper_topic", "/gripper/command"), camera_rate_hz=args.camera_rate,
                       play_operator=not args.no_operator, log=sys.stderr).start()
        print(f"nvp-hri sim-node: {world.scenario.name} seed {world.seed} on {cell.source}; Ctrl-C ends it",
              file=sys.stderr, flush=True)
        while not done.wait(0.2):
            if node.error is not None:
                break
        report = node.close()
    finally:
        world.close()
        if core is not None:
            core.stop()
    text = json.dumps(report, indent=2)
    print(text)
    if args.report:
        with open(args.report, "w") as fh:
            fh.write(text)
    return 0 if report["error"] is None else 1
