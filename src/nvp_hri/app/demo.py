"""``nvp-hri demo``: run scenarios over seeds and print a summary table (JSON records on request)."""

from __future__ import annotations

import json
import os
import sys
import time
from collections import defaultdict
from dataclasses import replace

import numpy as np

from ..errors import InputFileError
from ..feedback.options import open_feedback
from .scenarios import load_scenarios
from .session import DemoConfig, DemoSession


def run_demo(args) -> int:
    scenarios = load_scenarios(args.scenarios_file)
    names = args.scenario or list(scenarios)
    unknown = [n for n in names if n not in scenarios]
    if unknown:
        raise InputFileError(f"unknown scenario(s) {unknown}; known: {', '.join(scenarios)}")
    if args.json:  # checked before the runs, so their results are never lost to a bad path
        from pathlib import Path

        target = Path(args.json)
        if target.is_dir():
            raise InputFileError(f"--json {args.json}: is a folder; give a file name")
        if not target.parent.exists():
            raise InputFileError(f"--json {args.json}: the folder {target.parent} does not exist")
        if not os.access(target.parent, os.W_OK) or (target.exists() and not os.access(target, os.W_OK)):
            raise InputFileError(f"--json {args.json}: not writable")
    config = DemoConfig()
    config = replace(config, operator=replace(config.operator, sigma_deg=args.sigma,
                                              uses_feedback=not args.no_feedback),
                     realtime=getattr(args, "realtime", 0.0))
    if getattr(args, "pointing", "default") == "paper":  # the paper's ray, on an operator who aims the forearm
        from ..posture.pointing import TrackerConfig
        config = replace(config, tracker=TrackerConfig.paper(),
                         operator=replace(config.operator, aim_line="forearm"))
    planner = fallback = None
    if getattr(args, "planner", "grammar") != "grammar":  # an LLM plans; the cross-check still decides
        from ..planning.options import planner_from_args
        from ..safety.crosscheck import CrossCheckConfig
        planner, fallback = planner_from_args(args, CrossCheckConfig(home_tcp=config.cell.home_tcp))
        config = replace(config, planner=args.planner)
    feedback = open_feedback(args)  # records, operator view, 3D log, speech: only what was asked for
    session = DemoSession(config, out_dir=args.out or None, observers=feedback.observers,
                          planner=planner, fallback=fallback)
    feedback.connect(session.command)
    records = []
    total = len(names) * args.seeds
    t_start = time.perf_counter()
    for name in names:
        for seed in range(args.seed, args.seed + args.seeds):
            rec = session.run(scenarios[name], seed)
            records.append(rec)
            mark = "ok " if rec.success else "FAIL"
            print(f"[{len(records):>3}/{total}] {mark} {name:<26} seed {seed:<3} "
                  f"targets {'right' if rec.target_correct else 'WRONG'}"
                  + (f"  — {rec.failure}" if rec.failure else ""), file=sys.stderr, flush=True)
    feedback.close()
    print_summary(records, sys.stderr)
    print(f"{len(records)} runs in {time.perf_counter() - t_start:.1f} s"
          + (f"; images in {args.out}/" if args.out else ""), file=sys.stderr)
    if args.json:
        with open(args.json, "w") as fh:
            json.dump([r.to_dict() for r in records], fh, indent=1)
    return 0 if all(r.success for r in records) else 1


def print_summary(records, stream) -> None:
    by = defaultdict(list)
    for r in records:
        by[r.scenario].append(r)
    header = (f"{'scenario':<26} {'runs':>4} {'success':>8} {'target acc':>10} {'re-aims':>7} {'attempts':>8} "
              f"{'mIoU':>6} {'cent cm':>7} {'talk s':>6} {'fin→cmd ms':>10}")
    print("\n" + header, file=stream)
    print("-" * len(header), file=stream)
    for name, rs in by.items():
        succ = np.mean([r.success for r in rs]) * 100
        slots = [t["correct"] for r in rs for t in r.targets]
        acc = f"{np.mean(slots) * 100:.1f}%" if slots else "n/a"
        att = [len(a) for r in rs for a in r.attempts]
        ious = [r.perception.get("mean_iou") for r in rs if r.perception.get("mean_iou") is not None]
        lat = [r.latency_ms.get("finish_to_first_command") for r in rs if r.latency_ms.get("finish_to_first_command")]
        reaims = np.mean([r.corrections for r in rs])
        cerr = [r.perception.get("centroid_error_m") for r in rs if r.perception.get("centroid_error_m") is not None]
        talk = np.mean([r.interaction_s for r in rs])
        print(f"{name:<26} {len(rs):>4} {succ:>7.1f}% {acc:>10} {reaims:>7.2f} {np.mean(att) if att else 0:>8.2f} "
              f"{np.mean(ious) if ious else 0:>6.3f} {np.mean(cerr) * 100 if cerr else 0:>7.2f} {talk:>6.1f} {np.median(lat) if lat else 0:>10.1f}", file=stream)
    failures = [r for r in records if not r.success]
    if failures:
        print("\nfailures:", file=stream)
        for r in failures:
            print(f"  {r.scenario} seed {r.seed}: {r.failure}", file=stream)
