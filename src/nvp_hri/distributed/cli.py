"""``nvp-hri node KIND --config cell.toml``: one stage of the distributed system
(:mod:`nvp_hri.distributed.nodes`)."""

from __future__ import annotations

import json
import signal
import sys
import threading

from ..argtypes import float_in

NODES = ("router", "camera", "posture", "perception", "speech", "planner", "robot", "view")

DESCRIPTION = "run one stage as a node of the distributed system (Zenoh, in ROS 2's rmw_zenoh format)"


def register(subparsers) -> None:
    p = subparsers.add_parser("node", help=DESCRIPTION, description=__doc__.split("\n\n")[0])
    p.add_argument("kind", choices=NODES, help="which node")
    p.add_argument("--config", required=True, help="the cell file (TOML); its [distributed] table names the endpoints")
    p.add_argument("--report", default=None, metavar="FILE", help="also write the node's summary (JSON) to FILE")
    p.add_argument("--seconds", type=float_in(0.0, 1e6), default=0.0,
                   help="end after this many seconds (0: on Ctrl-C / SIGTERM)")
    p.set_defaults(func=cmd_node)


def cmd_node(args) -> int:
    from ..app.planner_node import PlannerNode
    from ..config import load_cell
    from ..files import check_output_file
    from .bus import Router
    from .nodes import NODE_CLASSES

    if args.report:
        check_output_file(args.report, "--report")
    cell = load_cell(args.config)
    stop = threading.Event()
    previous = {sig: signal.signal(sig, lambda *_: stop.set()) for sig in (signal.SIGINT, signal.SIGTERM)}
    timer = threading.Timer(args.seconds, stop.set) if args.seconds > 0 else None
    if timer is not None:
        timer.daemon = True
        timer.start()
    try:
        if args.kind == "router":
            endpoint = cell.distributed.router[0]
            router = Router(endpoint, cell.distributed)
            print(f"nvp-hri node router: up on {endpoint}", file=sys.stderr, flush=True)
            stop.wait()
            router.close()
            return 0
        node = {**NODE_CLASSES, "planner": PlannerNode}[args.kind](cell)
        try:
            node.start()
        except BaseException:
            node.close()  # what it had opened; the error is the node's one line
            raise
        try:
            node.say(f"up ({node.bus.zid})")
            node.run(stop)
        finally:
            summary = node.summary()
            node.close()
    finally:
        if timer is not None:
            timer.cancel()
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    text = json.dumps(summary, indent=2, default=str)
    print(text)
    if args.report:
        with open(args.report, "w") as fh:
            fh.write(text)
    if args.kind == "planner":
        return 0 if summary.get("report", {}).get("ok") else 1
    return 0
