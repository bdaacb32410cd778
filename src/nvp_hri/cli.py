"""Command line: ``nvp-hri demo | run | listen | record | calibrate | study | bench | parse | target |
plan | check``.

Examples::

    nvp-hri demo                                   # every paper scenario, seed 0, images in ./out
    nvp-hri demo --seeds 20 --scenario S2 S3 --json runs.json
    nvp-hri parse "pick this up" "confirm" "done"
    nvp-hri target --scene scene.json --skeleton skeleton.json
    nvp-hri plan --scene scene.json --intent intent.json
    nvp-hri check --scene scene.json --plan plan.json
    nvp-hri bench --repeat 20 --json bench.json
    nvp-hri run --config examples/cell-sim.toml    # the live loop on the backends a cell file names
    nvp-hri listen --mic                           # speech → commands, as JSON lines
    nvp-hri record rec/ --frames 3                 # an RGB-D recording folder (camera.json + frames)
    nvp-hri study simulate --participants 12 --record study.jsonl --analyze study/

JSON goes to stdout; messages and errors to stderr; exit code 0 on success, 1 on a failed run,
2 on bad input.
"""

from __future__ import annotations

import argparse
import importlib
import json
import sys

from .argtypes import int_in
from .errors import NvpHriError

# Commands that live beside their stage. Each module defines ``register(subparsers)`` and imports
# nothing heavy at module level (the parser is built on every call).
COMMAND_MODULES: tuple[str, ...] = (
    "nvp_hri.app.run",
    "nvp_hri.study.cli",
    "nvp_hri.perception.commands",
    "nvp_hri.speech.cli",
    "nvp_hri.speech.adapt_cli",
    "nvp_hri.sim.ros_cli",
    "nvp_hri.distributed.cli",
)


def _print(obj) -> None:
    print(json.dumps(obj, indent=2))


def cmd_parse(args) -> int:
    from .intent import IntentFuser
    from .language.grammar import Utterance

    fuser = IntentFuser(None)
    prompts, intent = [], None
    for i, text in enumerate(args.utterances):
        for update in fuser.feed_utterance(Utterance(text, float(i), float(i) + 0.5)):
            if update.prompt and (not prompts or prompts[-1] != update.prompt):
                prompts.append(update.prompt)
            if update.stop:
                _print({"stop": True, "intent": None, "prompts": prompts})
                return 0
            if update.intent is not None:
                intent = update.intent
    result = (intent or fuser.current()).to_dict()
    result["prompts"] = prompts
    _print(result)
    return 0


def cmd_target(args) -> int:
    from .geometry import rigid_transform_from_json
    from .posture.pointing import pointing_ray, select_target
    from .posture.skeleton import Skeleton
    from .scene import Scene
    from .sim.cell import CellConfig

    scene = Scene.load(args.scene)
    skel = Skeleton.load(args.skeleton)
    if skel.frame == "camera":
        T = rigid_transform_from_json(args.T_base_cam) if args.T_base_cam else CellConfig().T_base_cam
        skel = skel.to_base(T)
    ray = pointing_ray(skel, args.ray, args.arm, args.eye)
    est = select_target(ray, scene, args.action, metric=args.metric, ambiguity_margin=args.margin)
    out = est.to_dict()
    out["ray"] = {"origin": [round(float(v), 4) for v in ray.origin], "direction": [round(float(v), 4) for v in ray.direction],
                  "kind": ray.kind, "arm": ray.arm}
    _print(out)
    return 0


def cmd_plan(args) -> int:
    from .intent import Intent
    from .planning import PlanRequest, RobotState, plan_and_check
    from .planning.options import planner_from_args
    from .safety.crosscheck import CrossCheckConfig
    from .scene import Scene, read_json

    scene = Scene.load(args.scene)
    intent = Intent.from_dict(read_json(args.intent))
    check = CrossCheckConfig()
    tcp = tuple(args.start) if args.start else check.home_tcp
    planner, fallback = planner_from_args(args, check)
    outcome = plan_and_check(planner, PlanRequest(intent, scene, RobotState(tcp, 0.0, args.held)),
                             check, args.attempts, fallback=fallback)
    if outcome.note:
        print(f"nvp-hri plan: {outcome.note}", file=sys.stderr)
    out = outcome.checked.plan.to_dict()
    out["attempts"] = [a.to_dict()["verdict"] or {"ok": False, "rejected": a.error} for a in outcome.attempts]
    _print(out)
    return 0


def cmd_check(args) -> int:
    """One verdict, the robot's: the cross-check (gripper, held object and whole arm along the motions
    the controller makes) and the cell's safety envelope with the UR5's own reachability."""
    from .actions import Plan
    from .robots.base import body_reach
    from .robots.sim import arm_reachable
    from .safety.crosscheck import CrossCheckConfig, cross_check, shared_arm
    from .safety.envelope import EnvelopeConfig, check_envelope
    from .safety.motion import ToolPose
    from .scene import Scene, read_json

    scene = Scene.load(args.scene)
    plan = Plan.from_dict(read_json(args.plan))
    if args.config:
        from .config import load_cell

        cell = load_cell(args.config)
        check, envelope = CrossCheckConfig(home_tcp=tuple(cell.home_tcp)), cell.envelope
    else:
        check, envelope = CrossCheckConfig(), EnvelopeConfig(gripper_max_width=scene.gripper_max_opening)
    start = tuple(args.start) if args.start else tuple(check.home_tcp)
    verdict = cross_check(plan, scene, start, check, args.start_yaw, start_tilt_deg=args.start_tilt, held=args.held,
                          keep_out=envelope.keep_out)
    pose = ToolPose(start, args.start_yaw, args.start_tilt)
    out = verdict.to_dict()
    if verdict.start is not None:
        arm = shared_arm(scene.gripper_max_opening)
        q0 = arm.ik(pose.xyz, pose.rotation, arm.home_joints(check.home_tcp))
        reach = (lambda p: arm_reachable(arm, p, pose, check.home_tcp, args.held, q0)) if q0 is not None else None
        env = check_envelope(plan, start, start, envelope, check.home_tcp, reach=reach, body_reach=body_reach(verdict))
        out["envelope"] = env.to_dict()
        out["ok"] = verdict.ok and env.ok
    _print(out)
    return 0 if out["ok"] else 1


def cmd_demo(args) -> int:
    from .app.demo import run_demo

    return run_demo(args)


def cmd_bench(args) -> int:
    from .bench import run_bench

    return run_bench(args)


class _Parser(argparse.ArgumentParser):
    """argparse, with its error on one line: a value that holds a line break (a pasted file, a
    quoted newline) is shown escaped, so the last line on stderr is still the error."""

    def error(self, message: str):
        message = message.replace("\r", "\\r").replace("\n", "\\n")
        super().error(message)


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="nvp-hri", description=__doc__,
                     formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("demo", help="run the paper's scenarios in the simulated cell")
    p.add_argument("--scenario", nargs="+", default=None, help="scenario names (default: all)")
    p.add_argument("--seed", type=int_in(0, 2**31 - 1), default=0, help="first seed (layout, noise, operator)")
    p.add_argument("--seeds", type=int_in(1, 100_000), default=1, help="how many consecutive seeds per scenario")
    p.add_argument("--out", default="out", help="folder for the feedback images ('' for none)")
    p.add_argument("--json", default=None, help="write every run's record to this file")
    p.add_argument("--scenarios-file", default=None, help="a scenario TOML instead of the paper's")
    p.add_argument("--language", choices=["en", "ko"], default="en",
                   help="the paper's scenarios spoken in this language (ko: Korean; the prompts too)")
    p.add_argument("--sigma", type=_sigma, default=5.0, help="operator's pointing error, degrees (1-sigma, 0..45)")
    p.add_argument("--no-feedback", action="store_true",
                   help="the operator does not watch the highlighted target (no re-aiming)")
    from .feedback.options import add_feedback_arguments
    add_feedback_arguments(p, simulated=True)  # --record, --web, --rerun/--save, --speak, --realtime
    from .planning.options import add_planner_arguments
    add_planner_arguments(p)  # --planner grammar | openai | local, --llm-*
    p.add_argument("--pointing", choices=["default", "paper"], default="default",
                   help="paper: right forearm ray, point-to-line, majority, no questions, on an operator who "
                        "aims the forearm (default: eye→index of the extended arm, filtered, asks when ambiguous)")
    p.set_defaults(func=cmd_demo)

    p = sub.add_parser("bench", help="per-stage medians and accuracy over repeated runs (every section: tens of "
                                     "minutes on 2 cores; --only core: a few minutes)")
    from .bench import add_bench_arguments
    add_bench_arguments(p)
    p.set_defaults(func=cmd_bench)

    p = sub.add_parser("parse", help="utterances → intent (JSON)")
    p.add_argument("utterances", nargs="+")
    p.set_defaults(func=cmd_parse)

    p = sub.add_parser("target", help="scene + skeleton → the pointed object (JSON)")
    p.add_argument("--scene", required=True)
    p.add_argument("--skeleton", required=True)
    p.add_argument("--action", default=None, choices=sorted(_action_words()),
                   help="restrict to graspable objects for pick/give")
    p.add_argument("--ray", default="forearm", choices=["forearm", "eye_index", "shoulder_wrist"],
                   help="elbow→wrist (the paper's), eye→index fingertip, or shoulder→wrist")
    p.add_argument("--arm", default="right", choices=["right", "left", "auto"], help="auto: the extended arm")
    p.add_argument("--eye", default="right", choices=["right", "left", "mid"],
                   help="the sighting eye of the eye_index ray (mid: between the eyes; default right)")
    p.add_argument("--metric", default="line", choices=["line", "angle"],
                   help="point-to-line distance (m, the paper's) or angle at the proximal joint (degrees)")
    p.add_argument("--margin", type=_margin, default=None,
                   help="flag 'ambiguous' when the runner-up is within this much (metric's unit)")
    p.add_argument("--T-base-cam", dest="T_base_cam", default=None,
                   help="4x4 JSON matrix for a camera-frame skeleton (default: the simulated cell's)")
    p.set_defaults(func=cmd_target)

    p = sub.add_parser("plan", help="scene + intent → a plan that passed the cross-check (JSON)")
    p.add_argument("--scene", required=True)
    p.add_argument("--intent", required=True)
    from .planning.options import add_planner_arguments
    add_planner_arguments(p)
    p.add_argument("--attempts", type=int, default=4)
    p.add_argument("--start", type=float, nargs=3, default=None, help="start TCP x y z (m); default home")
    p.add_argument("--held", type=int, default=None, help="Γ index already in the gripper")
    p.set_defaults(func=cmd_plan)

    p = sub.add_parser("check", help="scene + plan → the robot's verdict: cross-check + envelope (JSON)")
    p.add_argument("--scene", required=True)
    p.add_argument("--plan", required=True)
    p.add_argument("--start", type=float, nargs=3, default=None, help="start TCP x y z (m); default home")
    p.add_argument("--start-yaw", type=float, default=0.0, help="start gripper yaw (deg about base z)")
    p.add_argument("--start-tilt", type=float, default=0.0, help="start gripper tilt (deg about base x)")
    p.add_argument("--held", type=int, default=None,
                   help="Γ index the gripper holds at the start (the plan's own 'carried' is not trusted)")
    p.add_argument("--config", default=None, help="cell file whose envelope and home to check against")
    p.set_defaults(func=cmd_check)

    for module in COMMAND_MODULES:
        importlib.import_module(module).register(sub)
    return parser


def _action_words() -> list[str]:
    """The intent actions a target can be chosen for (the vocabulary's)."""
    from .language.vocabulary import ACTIONS

    return list(ACTIONS)


def _margin(text: str) -> float:
    """--margin: a finite angle or distance >= 0."""
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number >= 0, got {text!r}") from None
    if not (v >= 0 and v < float("inf")):
        raise argparse.ArgumentTypeError(f"expected a finite number >= 0, got {text!r}")
    return v


def _sigma(text: str) -> float:
    """--sigma: the simulated operator's aim error, 0..45 degrees."""
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected degrees in 0..45, got {text!r}") from None
    if not 0.0 <= v <= 45.0:  # NaN fails too
        raise argparse.ArgumentTypeError(f"expected degrees in 0..45, got {text!r}")
    return abs(v)  # -0 is 0


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        code = args.func(args)
        sys.stdout.flush()  # inside the try: a reader that went away is seen here, not at exit
        return code
    except NvpHriError as exc:
        # One line, whatever the message quotes (a JSON key or a file name with a line break in it).
        message = str(exc).replace("\r", "\\r").replace("\n", "\\n")
        print(f"nvp-hri {args.command}: {type(exc).__name__}: {message}", file=sys.stderr)
        return 2 if isinstance(exc, ValueError) else 1
    except KeyboardInterrupt:
        print("nvp-hri: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        # The reader of our output went away (| head): end quietly, as command-line tools do.
        import os

        try:
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        except OSError:
            pass
        return 0


if __name__ == "__main__":
    sys.exit(main())
