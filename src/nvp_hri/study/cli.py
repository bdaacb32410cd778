"""``nvp-hri study analyze | simulate | prune``.

Examples::

    nvp-hri study simulate --participants 12 --record study.jsonl --analyze study/
    nvp-hri study analyze study.jsonl more.jsonl --out study/
    nvp-hri study prune study.jsonl --older-than-days 30
"""

from __future__ import annotations

import argparse
import json
import sys

from ..argtypes import int_in


def cmd_analyze(args) -> int:
    from .analysis import analyze, check_report_dir, write_report
    from .records import read_sessions

    check_report_dir(args.out)  # before anything is read: a wrong --out is one line, not a lost analysis
    sessions, notes = read_sessions(args.records)
    for n in notes:
        print(f"nvp-hri study: {n}", file=sys.stderr)
    result = analyze(sessions)
    files = write_report(result, args.out)
    print((files[0]).read_text(encoding="utf-8"))
    print(f"wrote {', '.join(str(f) for f in files)}", file=sys.stderr)
    return 0


def cmd_simulate(args) -> int:
    from ..app.participants import simulate_study

    runs = simulate_study(args.record, args.participants, tuple(args.scenario), args.repeats, args.seed,
                          progress=lambda line: print(line, file=sys.stderr, flush=True))
    print(f"{runs} runs appended to {args.record}", file=sys.stderr)
    if args.analyze:
        args.records, args.out = [args.record], args.analyze
        return cmd_analyze(args)
    return 0


def cmd_prune(args) -> int:
    from .records import check_retention_days, prune_records, read_lines

    days = check_retention_days(args.older_than_days)
    for path in args.records:  # every file checked before any is rewritten
        read_lines(path, [])
    notes: list[str] = []
    dropped = {path: prune_records(path, days, notes=notes) for path in args.records}
    for n in notes:
        print(f"nvp-hri study: {n}", file=sys.stderr)
    print(json.dumps({"dropped_sessions": dropped}))
    return 0


def register(sub) -> None:
    p = sub.add_parser("study", help="interaction records: the paper's statistics, simulated participants, retention",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ssub = p.add_subparsers(dest="study_command", required=True)

    a = ssub.add_parser("analyze", help="duration and accuracy per scenario and age group; two-way ANOVA, Tukey HSD")
    a.add_argument("records", nargs="+", help="JSONL interaction records (nvp-hri demo/run --record FILE)")
    a.add_argument("--out", default="study", help="folder for report.md, the CSV tables and the PNG plots")
    a.set_defaults(func=cmd_analyze)

    s = ssub.add_parser("simulate", help="run simulated participants of each age group through S1-S3")
    s.add_argument("--participants", type=int, default=12,
                   help="how many (age groups in turn; 12 = 4 per group, each method order once)")
    s.add_argument("--repeats", type=int, default=1, help="runs per scenario and participant (the paper: 5)")
    s.add_argument("--scenario", nargs="+", default=["S1", "S2", "S3"])
    s.add_argument("--seed", type=int_in(0, 2**31 - 1), default=0)
    s.add_argument("--record", default="study.jsonl", help="append the runs to this record file")
    s.add_argument("--analyze", default=None, metavar="DIR", help="then analyse the record into DIR")
    s.set_defaults(func=cmd_simulate)

    r = ssub.add_parser("prune", help="delete sessions older than N days (and their media) from record files")
    r.add_argument("records", nargs="+")
    r.add_argument("--older-than-days", type=float, required=True)
    r.set_defaults(func=cmd_prune)
