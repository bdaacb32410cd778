"""``nvp-hri listen``: recognise speech from a WAV/raw file, the microphone or timed text, and print
each utterance and the command it became as JSON lines.

Examples::

    nvp-hri listen --wav command.wav
    nvp-hri listen --raw /usr/share/pocketsphinx/test/data/goforward.raw
    nvp-hri listen --mic --device 2
    nvp-hri listen --text operator.txt --asr text
    nvp-hri listen --wav command.wav --asr vosk --vosk-model ~/models/vosk-model-small-en-us-0.15
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import sys

log = logging.getLogger(__name__)


def register(subparsers) -> None:
    p = subparsers.add_parser("listen", help="speech (file, microphone or timed text) → commands, as JSON lines",
                              description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--wav", help="a WAV file (any rate; resampled to 16 kHz mono)")
    src.add_argument("--raw", help="headerless 16 kHz mono 16-bit little-endian audio")
    src.add_argument("--mic", action="store_true", help="the microphone (16 kHz mono); Ctrl-C ends")
    src.add_argument("--text", help="timed text: lines 'T_START T_END words' (use with --asr text)")
    src.add_argument("--list-devices", action="store_true", help="list the audio input devices and exit")
    p.add_argument("--asr", default=None,
                   help="recogniser: whisper, pocketsphinx, vosk, text; default: the best installed (whisper with "
                        "the whisper extra, else pocketsphinx in English and vosk in Korean; --no-garbage: pocketsphinx)")
    p.add_argument("--language", default="en", choices=("en", "ko"),
                   help="the speaker's language (ko: Korean, with whisper or vosk)")
    p.add_argument("--device", default=None, help="microphone index or name (default: the system's)")
    p.add_argument("--t0", type=float, default=0.0, help="session time of a file's first sample (s)")
    p.add_argument("--vosk-model", default=None, help="folder of an unpacked Vosk model")
    p.add_argument("--whisper-model", default=None,
                   help="folder of a faster-whisper (CTranslate2) model (default: the whisper extra's Whisper base)")
    p.add_argument("--vad-mode", type=int, default=2, help="voice activity strictness 0 (loose) .. 3 (strict)")
    p.add_argument("--endpoint-window", type=float, default=0.3,
                   help="seconds of non-speech that end any utterance (window of the endpointer)")
    p.add_argument("--final-silence", type=float, default=0.06,
                   help="seconds of quiet after a whole command that end it early (pocketsphinx; "
                        "negative: off, wait for the window)")
    p.add_argument("--no-garbage", action="store_true",
                   help="pocketsphinx without its out-of-grammar model: more commands heard, more false ones")
    p.add_argument("--adaptation", default=None,
                   help="pocketsphinx adapted to a speaker: a folder from `nvp-hri adapt` (with whisper: the "
                        "PocketSphinx that ends utterances, hears stop and times the words)")
    p.set_defaults(func=cmd_listen)


def recognizer_from_args(args):
    from ..errors import ConfigError
    from . import build_recognizer, default_recognizer

    language = getattr(args, "language", "en")
    name = args.asr or ("text" if args.text else "pocketsphinx" if args.no_garbage and language == "en"
                        else default_recognizer(language))
    log.info("recogniser: %s%s", name, "" if args.asr else " (the best installed; --asr to choose)")
    if language != "en" and args.adaptation:
        raise ConfigError("--adaptation adapts the English PocketSphinx; it does not apply with --language "
                          f"{language}")
    if language != "en" and name not in ("whisper", "vosk", "text"):
        raise ConfigError(f"--asr {name} hears English only; with --language {language} use whisper or vosk")
    kwargs: dict = {"language": language} if language != "en" else {}
    if name != "text":
        kwargs.update(vad_mode=args.vad_mode, window=args.endpoint_window)
    if name == "vosk":
        kwargs["model_path"] = args.vosk_model
    elif name == "whisper":
        kwargs["model_path"] = args.whisper_model
    if name in ("pocketsphinx", "whisper"):
        kwargs["final_silence_s"] = args.final_silence if args.final_silence >= 0 else None
    if name == "pocketsphinx" and args.no_garbage:
        kwargs["garbage_weight"] = 0
    if name in ("pocketsphinx", "whisper") and args.adaptation:
        from .adapt import load_adaptation

        kwargs.update(load_adaptation(args.adaptation).options)
    return build_recognizer(name, **kwargs)


def cmd_listen(args) -> int:
    from ..errors import ConfigError
    from ..intent import IntentFuser

    if args.list_devices:
        from .audio import input_devices

        for d in input_devices():
            print(json.dumps(d))
        return 0
    for flag, value in (("--t0", args.t0), ("--endpoint-window", args.endpoint_window),
                        ("--final-silence", args.final_silence)):
        if not math.isfinite(value):
            raise ConfigError(f"{flag}: expected finite seconds, got {value}")
    recognizer = recognizer_from_args(args)
    if (recognizer.name == "text") != bool(args.text):
        raise ConfigError("--text goes with --asr text, and --asr text with --text")
    fuser = IntentFuser(None, language=getattr(args, "language", "en"))
    mic = None
    if args.text:
        from .text import read_text_stream

        items = read_text_stream(args.text)
    elif args.mic:
        from .audio import Microphone

        device = int(args.device) if args.device is not None and str(args.device).isdigit() else args.device
        mic = Microphone(device).open()
        print(f"listening on the microphone ({recognizer.name}); Ctrl-C ends", file=sys.stderr)
        items = iter(mic)
    else:
        from .audio import chunks, read_raw, wav_chunks

        # A WAV streams (memory bounded by a block, not by the file); its header is checked here.
        items = wav_chunks(args.wav, args.t0) if args.wav else chunks(read_raw(args.raw), args.t0)
    try:
        for rec in recognizer.recognize(items):
            out = rec.to_dict()
            if rec.utterance is not None:
                # A stop anywhere in the utterance wins (also a stop reported early, mid-utterance).
                updates = fuser.feed_utterance(rec.utterance)
                out["command"] = [{"prompt": u.prompt, "stop": u.stop, "state": u.state,
                                   "intent": u.intent.to_dict() if u.intent is not None else None} for u in updates]
            else:
                print(f"dropped ({rec.dropped}): {rec.text!r}", file=sys.stderr)
            print(json.dumps(out, ensure_ascii=False), flush=True)
    except KeyboardInterrupt:
        pass
    finally:
        if mic is not None:
            mic.close()
    return 0
