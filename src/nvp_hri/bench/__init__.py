"""``nvp-hri bench``: per-stage medians and accuracy over repeated runs, on top of everything else.

The bench sits above :mod:`nvp_hri.app` and uses only the stages' and the app's public APIs; no stage
imports it. One module per section, named as the section (``--only core pointing ...``):

========== =====================================================================================
section    what it measures
========== =====================================================================================
core       the chain stage by stage, and finish word → first robot command through the
           interaction loop, cold (the first command of a fresh robot) and warm
robot      stop → standstill per phase of a plan; the envelope check; one control sub-step
feedback   what each observer costs the loop, per camera frame and on the finish → command path
perception every segmenter's time per frame; mask IoU, box errors, missed/split/merged objects
pointing   the pointing loop on a real photo; the pointing accuracy study over random layouts
speech     each recogniser on a synthetic corpus, real recordings, noise and babble
planner    the paper's planning experiment on synthetic Γ layouts
safety     the cross-check judged by the simulated arm; its cost; scaling with obstacles
ros        camera topic → frame, markers per frame, finish → first trajectory and stop → standstill
distributed  a 320×240 … 1280×720 RGB-D frame from the camera node to another process over Zenoh, lost frames, CPU
           on ROS 1 with ``nvp-hri sim-node`` (skipped without ROS)
========== =====================================================================================

Each module defines ``SECTION``, optionally ``add_arguments(parser)`` and ``markdown(figures)``,
and ``run(args) -> dict`` which prints its own table and returns JSON-able figures. Modules import
nothing heavy at module level. ``--json FILE`` writes every section's figures, stamped with the
commit and the machine (:func:`stamp`); ``--markdown FILE`` writes them as tables (also from an
earlier run's JSON: ``--from-json``), which is how ``docs/benchmarks.md``'s generated part is made.
"""

from __future__ import annotations

import importlib
import json
import sys

from ..errors import InputFileError
from ..files import check_output_file
from .report import markdown, stamp

SECTIONS: tuple[str, ...] = ("core", "robot", "feedback", "perception", "pointing", "speech", "planner", "safety",
                             "ros", "distributed", "live")


def section_module(name: str):
    """The bench module of section ``name``."""
    return importlib.import_module(f"{__name__}.{name}")


def add_bench_arguments(parser) -> None:
    parser.add_argument("--repeat", type=int, default=10,
                        help="core section: simulated scenes for the per-stage figures, and seeds of the loop's "
                             "runs (default 10)")
    parser.add_argument("--only", nargs="+", choices=SECTIONS, default=None, metavar="SECTION",
                        help=f"run only these sections (of: {', '.join(SECTIONS)})")
    parser.add_argument("--json", default=None, help="also write the figures, stamped with commit and machine, here")
    parser.add_argument("--markdown", default=None, help="also write the figures as Markdown tables here")
    parser.add_argument("--from-json", default=None, metavar="FILE",
                        help="run nothing: turn an earlier --json FILE into --markdown tables")
    for name in SECTIONS:
        module = section_module(name)
        if hasattr(module, "add_arguments"):
            module.add_arguments(parser)


def run_bench(args) -> int:
    for option in ("json", "markdown"):  # before hours of work, not after
        if getattr(args, option, None):
            check_output_file(getattr(args, option), f"--{option}")
    if getattr(args, "from_json", None):
        if not args.markdown:
            raise InputFileError("--from-json FILE needs --markdown OUT (the tables to write)")
        from ..scene import read_json

        out = read_json(args.from_json)
        if not isinstance(out, dict) or not isinstance(out.get("stamp"), dict):
            raise InputFileError(f"{args.from_json}: not the JSON of nvp-hri bench --json (no 'stamp')")
        _write_markdown(out, args.markdown)
        return 0
    if args.repeat < 1:
        raise InputFileError(f"--repeat {args.repeat}: must be at least 1")
    only = args.only
    out: dict = {"stamp": stamp(), "repeat": args.repeat}
    for name in SECTIONS:
        if only is None or name in only:
            print(f"\n== {name} ==", flush=True)
            out[name] = section_module(name).run(args)
    if args.json:
        with open(args.json, "w", encoding="utf-8") as fh:
            json.dump(out, fh, indent=2)
        print(f"wrote {args.json}", file=sys.stderr)
    if args.markdown:
        _write_markdown(out, args.markdown)
    return 0


def _write_markdown(figures: dict, path: str) -> None:
    renderers = {name: getattr(section_module(name), "markdown", None) for name in SECTIONS}
    with open(path, "w", encoding="utf-8") as fh:
        fh.write(markdown(figures, renderers))
    print(f"wrote {path}", file=sys.stderr)
