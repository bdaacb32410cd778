"""``nvp-hri adapt``: adapt the PocketSphinx recogniser to one speaker from enrolment recordings.

Examples::

    nvp-hri adapt enrol/ --prompts              # write enrol/eNNN.txt prompts (record each as eNNN.wav)
    nvp-hri adapt enrol/ --prompts --one-minute # 12 prompts: a minute of reading
    nvp-hri adapt enrol/ --out speaker/         # adapt on enrol/*.wav + *.txt → speaker/
    nvp-hri adapt enrol/ --out speaker-mllr/ --method mllr
    nvp-hri adapt enrol/ --espeak en-gb --out speaker/   # a synthetic speaker, for testing
    nvp-hri listen --wav command.wav --adaptation speaker/

The cell file then loads it with ``[asr.options]`` ``hmm = "/abs/path/speaker"`` (MAP) or
``mllr = "/abs/path/speaker/mllr_matrix"`` (MLLR), as the command prints (``asr_options``).
"""

from __future__ import annotations

import argparse
import json


def register(subparsers) -> None:
    p = subparsers.add_parser("adapt", help="adapt the speech recogniser to a speaker (enrolment → model)",
                              description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("enrolment", help="folder of NAME.wav + NAME.txt recordings (or where --prompts writes)")
    p.add_argument("--out", default=None, help="adaptation folder to write (required unless --prompts)")
    p.add_argument("--method", default="auto", choices=("auto", "map", "mllr"),
                   help="map: a new model folder (gains most, given enough speech); mllr: one transform of the "
                        "means; auto (default): the one that fits held-out recordings better")
    p.add_argument("--prompts", action="store_true", help="write the prompts to record as NAME.txt and exit")
    p.add_argument("--espeak", metavar="VOICE", default=None,
                   help="speak the prompts with espeak-ng into the enrolment folder first (testing)")
    p.add_argument("--commands", type=int, default=40, help="how many command prompts (default 40)")
    p.add_argument("--sentences", type=int, default=20, help="how many general sentences after them (0..20, default 20)")
    p.add_argument("--one-minute", action="store_true",
                   help="the one-minute enrolment: 10 commands and 2 sentences (about 35 s of speech)")
    p.add_argument("--augment-snr", type=float, default=10.0, metavar="DB",
                   help="also adapt on each recording with pink noise DB below the speech (default 10)")
    p.add_argument("--no-augment", action="store_true", help="adapt on the recordings alone")
    p.add_argument("--force", action="store_true", help="replace an existing adaptation folder")
    p.set_defaults(func=cmd_adapt)


def cmd_adapt(args) -> int:
    from ..errors import ConfigError
    from . import adapt as A

    commands, sentences = A.ONE_MINUTE if args.one_minute else (args.commands, args.sentences)
    prompts = A.enrolment_prompts(commands, n_sentences=sentences)
    if args.prompts:
        for path in A.write_prompts(args.enrolment, prompts):
            print(f"{path.with_suffix('.wav').name}\t{path.read_text().strip()}")
        return 0
    if args.out is None:
        raise ConfigError("--out FOLDER is required to adapt (or --prompts to write the prompts)")
    if not args.no_augment:
        try:
            A.check_augment_snr(args.augment_snr)
        except ConfigError as exc:
            raise ConfigError(f"--augment-snr: {str(exc).split(': ', 1)[1]}") from None
    A.find_tools()  # fail before any synthesis if SphinxTrain is missing
    if args.espeak:
        A.synthesize_enrolment(args.enrolment, args.espeak, prompts)
    result = A.adapt(A.read_enrolment(args.enrolment), args.out, args.method, force=args.force,
                     augment_snr_db=None if args.no_augment else args.augment_snr)
    print(json.dumps({"folder": str(result.folder), "method": result.method, "utterances": result.utterances,
                      "seconds": result.seconds, "fit_before": result.fit_before, "fit_after": result.fit_after,
                      "failed": list(result.failed), "asr_options": result.options,
                      "validation": json.loads((result.folder / A.ADAPTATION_FILE).read_text())["validation"]},
                     indent=1))
    return 0
