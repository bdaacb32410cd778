"""Command-line options for feedback and records, shared by ``nvp-hri demo`` and ``nvp-hri run``.

::

    p = subparsers.add_parser("run")
    add_feedback_arguments(p, speak_default=True)         # spoken feedback on unless --no-speak
    ...
    feedback = open_feedback(args)                        # builds only what was asked for
    loop = MyLoop(observers=feedback.observers)
    feedback.connect(loop.command)                        # the view's buttons → the loop's words
    ...
    feedback.close()                                      # also runs at exit
"""

from __future__ import annotations

import argparse
import atexit
import sys

from ..errors import ConfigError


def add_feedback_arguments(parser: argparse.ArgumentParser, speak_default: bool = False,
                           simulated: bool = False) -> None:
    g = parser.add_argument_group("records and feedback (all off unless asked, except speech in 'run')")
    g.add_argument("--record", metavar="FILE", default=None,
                   help="append every session's interaction record (JSON lines) to FILE")
    g.add_argument("--participant", default=None, help="participant id written into the record")
    g.add_argument("--age-group", choices=["Y", "M", "O"], default=None,
                   help="participant's age group: Y 18-35, M 36-50, O 51-65")
    g.add_argument("--method-order", type=int, default=None,
                   help="position of this method among those the participant tries (1 = first)")
    g.add_argument("--method", default="NVP-HRI", help="interaction method being tested (for the study tables)")
    g.add_argument("--record-media", nargs="+", choices=["images", "audio"], default=[],
                   help="also keep camera images / audio beside the record (off: text and numbers only)")
    g.add_argument("--retention-days", type=float, default=None,
                   help="after the runs, delete sessions older than this many days from the record file")
    g.add_argument("--web", action="store_true", help="serve the operator view (prints its link)")
    g.add_argument("--host", default="127.0.0.1", help="operator view address (other than 127.0.0.1: warned)")
    g.add_argument("--port", type=int, default=8765, help="operator view port (0: any free port)")
    g.add_argument("--rerun", action="store_true", help="open the Rerun viewer and log the 3D scene live")
    g.add_argument("--save", metavar="FILE.rrd", default=None, help="save the 3D log to a Rerun file")
    g.add_argument("--speak", dest="speak", action="store_true", default=speak_default,
                   help="spoken confirmations" + (" (default)" if speak_default else ""))
    g.add_argument("--no-speak", dest="speak", action="store_false", help="no spoken feedback")
    g.add_argument("--speaker", default="espeak", help="speech engine: espeak (espeak-ng) or none")
    g.add_argument("--speech-rate", type=int, default=150, help="words per minute (slower for older users)")
    if simulated:
        g.add_argument("--realtime", type=_realtime, default=0.0, metavar="FACTOR",
                       help="pace the simulated operator and arm to the clock (1 = real time; 0 = as fast as "
                            "possible), e.g. to follow a run in the operator view")


#: The paces --realtime takes besides 0 (as fast as possible): a hundredth to a hundred times real time.
REALTIME = (0.01, 100.0)


def _realtime(text: str) -> float:
    """--realtime: 0, or a factor within REALTIME (1e-279 overflowed the pacing clock)."""
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not (v == 0 or REALTIME[0] <= v <= REALTIME[1]):
        raise argparse.ArgumentTypeError(f"expected 0 (as fast as possible) or {REALTIME[0]:g} to {REALTIME[1]:g}, "
                                         f"got {text!r}")
    return abs(v)


class Feedback:
    """The observers built from the options, and their shutdown."""

    def __init__(self):
        self.observers: list = []
        self.view = None
        self._closers: list = []
        self._on_command = None
        self.record_path = None
        self.retention_days = None
        self._closed = False

    def connect(self, on_command) -> None:
        """Where the operator view's buttons go: ``on_command(word)``."""
        self._on_command = on_command
        if self.view is not None:
            self.view.on_command = on_command

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        for close in reversed(self._closers):
            try:
                close()
            except Exception as exc:
                print(f"nvp-hri: closing feedback: {exc}", file=sys.stderr)
        if self.record_path and self.retention_days is not None:
            from ..study.records import prune_records

            n = prune_records(self.record_path, self.retention_days)
            print(f"nvp-hri: {n} session(s) older than {self.retention_days:g} days deleted from "
                  f"{self.record_path}", file=sys.stderr)


def open_feedback(args) -> Feedback:
    """Build what ``args`` asks for (see :func:`add_feedback_arguments`); nothing else is built."""
    fb = Feedback()
    try:
        if args.record:
            from ..study.records import InteractionRecorder, Participant

            participant = None
            if args.participant:
                participant = Participant(args.participant, args.age_group, args.method, args.method_order)
            elif args.age_group or args.method_order:
                raise ConfigError("--age-group/--method-order need --participant ID")
            fb.observers.append(InteractionRecorder(args.record, participant, tuple(args.record_media)))
            if args.retention_days is not None:  # checked now: the prune runs after the runs
                from ..study.records import check_retention_days

                check_retention_days(args.retention_days)
            fb.record_path, fb.retention_days = args.record, args.retention_days
        elif args.retention_days is not None or args.participant or args.age_group or args.method_order:
            raise ConfigError("--participant/--age-group/--method-order/--retention-days apply to a record: "
                              "add --record FILE")
        if args.speak:
            from ..language.packs import language_pack
            from .tts import SpokenFeedback, build_speaker

            language = getattr(args, "language", None) or "en"
            kwargs = {"rate": args.speech_rate, "voice": language_pack(language).espeak_voice} \
                if args.speaker == "espeak" else {}
            spoken = SpokenFeedback(build_speaker(args.speaker, **kwargs), language=language)
            fb.observers.append(spoken)
            fb._closers.append(spoken.close)
        if args.rerun or args.save:
            from .rerun_log import RerunLog

            log = RerunLog(save=args.save, spawn=args.rerun)
            fb.observers.append(log)
            fb._closers.append(log.close)
        if args.web:
            from .web.server import OperatorView

            fb.view = OperatorView(host=args.host, port=args.port).start()
            fb.observers.append(fb.view)
            fb._closers.append(fb.view.close)
            print(f"nvp-hri: operator view at {fb.view.url}", file=sys.stderr, flush=True)
    except BaseException:
        fb.retention_days = None  # a failed start deletes nothing
        fb.close()
        raise
    atexit.register(fb.close)
    return fb
