"""A property-based fuzzer over every ``nvp-hri`` command (Hypothesis).

Each command gets generated command lines and generated input files — valid files mutated at random
places (numbers such as 1e308, -0, NaN, 10**400; wrong types; missing, extra and renamed keys),
byte-level damage (cut short, bytes flipped, not UTF-8, nesting 10⁵ deep, 5000-digit numbers),
random JSON, random TOML cell files, WAV headers that lie — and runs it in-process through
``nvp_hri.cli.main(argv)``. The property: the command succeeds (exit 0, or 1 for a negative verdict
on stdout), or exits 1/2 with a clean error: the last line on stderr starts with ``nvp-hri`` (the
project's ``nvp-hri CMD: ErrorType: message`` or argparse's ``nvp-hri CMD: error: ...``), no Python
traceback anywhere, no exception other than SystemExit escaping ``main``, no numpy RuntimeWarning
(an overflow turned into NaN), a failed ``study analyze`` leaves no report folder behind, and the
API key never shows: ``plan --planner openai`` runs against a local OpenAI-compatible server that
echoes the key into plan fields, action names, refusals, non-JSON bodies and HTTP errors, and the
key must appear neither on stdout or stderr nor in any file the command wrote.

``tests/test_fuzz_cli.py`` runs a small, fixed budget per command in the test suite. The long mode::

    python tests/fuzz_cli.py --examples 10000            # every fast command, 10 000 inputs each
    python tests/fuzz_cli.py --examples 500 --only target check

prints, per command, the inputs tried, clean errors, successes, inputs cut off by the per-input time
limit and failures (with the first few failing inputs). Commands that run the simulated cell or a
benchmark (``demo``, ``bench``, ``run``, ``study simulate``, ``record``, ``calibrate``, ``adapt``)
take seconds per valid input; they get ``--slow-examples`` inputs each (default: a tenth).
"""

from __future__ import annotations

import argparse
import contextlib
import copy
import io
import json
import os
import signal
import struct
import sys
import tempfile
import time
import tomllib
import traceback
import warnings
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from hypothesis import HealthCheck, Phase, given, settings
from hypothesis import strategies as st

ROOT = Path(__file__).resolve().parents[1]

# -- valid documents the mutations start from ---------------------------------------------------------
SCENE = {"frame": "base", "gripper_max_opening": 0.085, "table_height": 0.0, "objects": [
    {"index": 0, "centroid": [0.45, -0.1, 0.045], "size": [0.07, 0.10, 0.09], "graspable": True},
    {"index": 1, "centroid": [0.55, 0.25, 0.028], "size": [0.16, 0.16, 0.056], "graspable": False,
     "center": [0.55, 0.25, 0.028]}]}
SKELETON = {"frame": "base", "timestamp": 1.5, "joints": {
    "right_shoulder": [1.2, -0.25, 0.45], "right_elbow": [1.0, -0.1, 0.30], "right_wrist": [0.78, -0.1, 0.198],
    "right_index": [0.74, -0.1, 0.18], "right_eye": [1.25, -0.1, 0.65], "left_eye": [1.25, 0.0, 0.65],
    "left_shoulder": [1.2, 0.1, 0.45], "left_elbow": [1.2, 0.2, 0.2], "left_wrist": [1.05, 0.1, 0.3],
    "left_index": [1.0, 0.08, 0.32]}}
INTENT = {"steps": [{"action": "pick", "target": 0, "needs_target": True, "approved_at": 1.0, "direction": None},
                    {"action": "pour", "target": 1, "needs_target": True, "approved_at": 3.0, "direction": None}],
          "metrics": {"angle_deg": 90.0, "speed": None, "distance_m": None}, "complete": True, "missing": [],
          "t_finish": 5.0, "prompts": ["Point at the object to pick and say 'confirm'."]}
PLAN = {"planner": "grammar", "safe_height": 0.165, "carried": None, "steps": [
    {"action": "move", "position": [0.45, -0.1, 0.165], "yaw_deg": 90.0, "tilt_deg": 0.0},
    {"action": "move", "position": [0.45, -0.1, 0.055], "yaw_deg": 90.0, "tilt_deg": 0.0},
    {"action": "grasp", "target": 0, "width": 0.085},
    {"action": "move", "position": [0.45, -0.1, 0.165], "yaw_deg": 90.0, "tilt_deg": 0.0},
    {"action": "move", "position": [0.55, 0.215, 0.1804], "yaw_deg": 90.0, "tilt_deg": 0.0},
    {"action": "pour", "target": 1, "angle_deg": -90.0},
    {"action": "home"}]}
T_BASE_CAM = [[0.0, -0.5, 0.866, 0.0], [-1.0, 0.0, 0.0, 0.0], [0.0, -0.866, -0.5, 0.9], [0.0, 0.0, 0.0, 1.0]]


def _record_session(session: str, scenario: str, participant: dict | None, duration: float, correct: bool) -> list:
    base = {"format": "nvp-hri-record/1", "session": session}
    return [{**base, "kind": "run_start", "t": 0.0, "wall": "2024-05-01T10:00:00+00:00", "participant": participant,
             "scenario": scenario, "seed": 0},
            {**base, "kind": "utterance", "t": 0.5, "text": "pick this", "t_start": 0.0, "t_end": 0.5},
            {**base, "kind": "intent", "t": duration, "intent": {"steps": []}},
            {**base, "kind": "run_end", "t": duration + 1, "success": correct, "interaction_s": duration,
             "target_correct": correct, "latency_ms": {"segmentation": 20.0}}]


RECORD = [line for i in range(6) for line in _record_session(
    f"s{i:02d}", "S1S2"[2 * (i % 2):2 * (i % 2) + 2], None if i < 2 else
    {"id": f"P{i}", "age_group": "YMO"[i % 3], "method": "NVP-HRI", "method_order": 1 + i % 2}, 2.0 + 0.3 * i, i % 3 > 0)]
TIMED_TEXT = "0.5 1.0 pick this\n1.8 2.1 confirm\n2.6 2.8 and put it there\n3.0 3.2 confirm\n3.5 3.8 done\n"
CELLS = {p.name: tomllib.loads(p.read_text()) for p in sorted((ROOT / "examples").glob("*.toml"))}
SCENARIOS_TOML = {"scenario": [{"name": "S1", "description": "pick", "objects": 3, "seed": 0,
                                "utterances": [{"t": 0.5, "text": "pick this"}, {"t": 1.5, "text": "confirm"},
                                               {"t": 2.5, "text": "done"}]}]}

PHRASES = ["pick this", "pick this up", "confirm", "done", "stop", "cancel", "go home", "go back home",
           "move left ten centimeters", "and pour it there", "ninety degrees", "give it to me", "drop it",
           "and put it there", "slowly", "faster", "move up five centimetres", "that one", "no", "yes"]

# -- generated values -----------------------------------------------------------------------------------
NASTY_NUMBERS = [0, -0.0, 1, -1, 0.5, 1e308, -1e308, 1e-320, 5e-324, float("inf"), float("-inf"), float("nan"),
                 10**30, -10**30, 2**63, 2**64 + 1, 10**400, True, False, None, 1e300, -1e300, 1e150, 99.9, 150.0]
NASTY_TEXT = ["0", "-0", "1", "-1", "0.5", "1e308", "-1e308", "1e309", "inf", "-inf", "nan", "NaN", "1e-320",
              "9" * 400, "-" + "9" * 400, "1e300", "0x10", "1_000", "", " ", "abc", "\u0661\u0662", "2**31",
              "3.", ".5", "+1", "1e", "--", "1,5"]
json_scalars = (st.none() | st.booleans() | st.integers(-(2**70), 2**70) | st.sampled_from(NASTY_NUMBERS)
                | st.floats() | st.text(max_size=12))
json_values = st.recursive(json_scalars, lambda c: st.lists(c, max_size=4) | st.dictionaries(st.text(max_size=8), c,
                                                                                              max_size=4),
                           max_leaves=10)
number_text = st.sampled_from(NASTY_TEXT) | st.integers().map(str) | st.floats().map(repr)


def _paths(doc, prefix=()):
    """Every path (tuple of keys/indices) into a JSON/TOML document, the root included."""
    out = [prefix]
    if isinstance(doc, dict):
        for k, v in doc.items():
            out += _paths(v, prefix + (k,))
    elif isinstance(doc, list):
        for i, v in enumerate(doc):
            out += _paths(v, prefix + (i,))
    return out


def _get(doc, path):
    for k in path:
        doc = doc[k]
    return doc


def mutate(data, doc, values=json_values, max_mutations: int = 3):
    """``doc`` with up to ``max_mutations`` changes at random places: a value replaced (often by a
    nasty number or a value of another type), a key or item deleted, an unknown key added."""
    doc = copy.deepcopy(doc)
    for _ in range(data.draw(st.integers(0, max_mutations), label="mutations")):
        paths = _paths(doc)
        path = data.draw(st.sampled_from(paths), label="path")
        op = data.draw(st.sampled_from(["number", "number", "value", "delete", "add", "scale"]), label="op")
        if op in ("number", "value", "scale"):
            old = _get(doc, path)
            if op == "number":
                new = data.draw(st.sampled_from(NASTY_NUMBERS), label="number")
            elif op == "scale" and isinstance(old, (int, float)) and not isinstance(old, bool):
                factor = data.draw(st.sampled_from([-1, 0, 1e3, 1e-3, 1e300]), label="scale")
                try:
                    new = old * factor
                except OverflowError:  # 10**400 * 1e300: an int beyond a float
                    new = old * int(factor)
            else:
                new = data.draw(values, label="value")
            if not path:
                doc = new
            else:
                _get(doc, path[:-1])[path[-1]] = new
        elif op == "delete" and path:
            parent = _get(doc, path[:-1])
            del parent[path[-1]]
        elif op == "add":
            target = _get(doc, path)
            if isinstance(target, dict):
                target[data.draw(st.text(max_size=8), label="key")] = data.draw(values, label="value")
            elif isinstance(target, list):
                target.append(data.draw(values, label="value"))
    return doc


def damage(data, raw: bytes) -> bytes:
    """Byte-level damage to a file's bytes (most often none)."""
    op = data.draw(st.sampled_from(["none"] * 6 + ["truncate", "flip", "insert", "not_utf8", "digits", "deep",
                                                   "empty", "bom"]), label="damage")
    if op == "truncate" and raw:
        return raw[: data.draw(st.integers(0, len(raw) - 1), label="cut")]
    if op == "flip" and raw:
        i = data.draw(st.integers(0, len(raw) - 1), label="at")
        return raw[:i] + bytes([data.draw(st.integers(0, 255), label="byte")]) + raw[i + 1:]
    if op == "insert":
        i = data.draw(st.integers(0, len(raw)), label="at")
        return raw[:i] + data.draw(st.binary(max_size=8), label="bytes") + raw[i:]
    if op == "not_utf8":
        return raw + b"\xff\xfe\x80"
    if op == "digits":
        return raw.replace(b"0.", b"9" * 5000 + b".", 1) if b"0." in raw else b"9" * 5000
    if op == "deep":
        return b"[" * 100_000 + b"]" * 100_000
    if op == "empty":
        return b""
    if op == "bom":
        return b"\xef\xbb\xbf" + raw
    return raw


def json_bytes(data, base) -> bytes:
    """A JSON input file: usually ``base`` mutated, else random JSON or random bytes; then maybe damaged."""
    kind = data.draw(st.sampled_from(["mutated"] * 7 + ["random_json", "random_bytes"]), label="json kind")
    if kind == "random_bytes":
        return data.draw(st.binary(max_size=200), label="bytes")
    doc = mutate(data, base) if kind == "mutated" else data.draw(json_values, label="json")
    try:
        raw = json.dumps(doc).encode()
    except (ValueError, TypeError):  # a key that is not a string after mutation, an int too long to print
        raw = b"{}"
    return damage(data, raw)


def _toml_key(k) -> str:
    k = str(k)
    return k if k and all(c.isalnum() and c.isascii() or c in "-_" for c in k) else json.dumps(k, ensure_ascii=False)


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return "nan" if v != v else "inf" if v == float("inf") else "-inf" if v == float("-inf") else repr(v)
    if isinstance(v, str):
        return json.dumps(v, ensure_ascii=False)
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{_toml_key(k)} = {_toml_value(x)}" for k, x in v.items()) + "}"
    return '""'  # None: TOML has none


def toml_text(doc: dict) -> str:
    """A TOML document for ``doc`` (tables, arrays of tables, inline values; a None becomes "")."""
    lines: list[str] = []

    def table(d: dict, name: str) -> None:
        scalars = {k: v for k, v in d.items() if not isinstance(v, dict)
                   and not (isinstance(v, list) and v and all(isinstance(x, dict) for x in v))}
        if name:
            lines.append(f"[{name}]")
        lines.extend(f"{_toml_key(k)} = {_toml_value(v)}" for k, v in scalars.items())
        for k, v in d.items():
            sub = f"{name}.{_toml_key(k)}" if name else _toml_key(k)
            if isinstance(v, dict):
                table(v, sub)
            elif isinstance(v, list) and v and all(isinstance(x, dict) for x in v):
                for x in v:
                    lines.append(f"[[{sub}]]")
                    lines.extend(f"{_toml_key(kk)} = {_toml_value(vv)}" for kk, vv in x.items())

    table(doc if isinstance(doc, dict) else {"value": doc}, "")
    return "\n".join(lines) + "\n"


def toml_bytes(data, bases: dict) -> bytes:
    kind = data.draw(st.sampled_from(["mutated"] * 7 + ["random", "random_bytes"]), label="toml kind")
    if kind == "random_bytes":
        return data.draw(st.binary(max_size=200), label="bytes")
    if kind == "random":
        doc = data.draw(st.dictionaries(st.text(max_size=8), json_values, max_size=5), label="toml")
    else:
        doc = mutate(data, bases[data.draw(st.sampled_from(sorted(bases)), label="cell")])
    return damage(data, toml_text(doc).encode())


def wav_bytes(data) -> bytes:
    """A WAV file whose header fields are drawn (rate 0, 1 Hz, 2**32-1; 0 or 65535 channels; 8/24/32-bit;
    a data length beyond the file), or a valid one damaged at the byte level."""
    rate = data.draw(st.sampled_from([16000, 44100, 8000, 48000, 0, 1, 3999, 192001, 2**32 - 1, 44101]), label="rate")
    channels = data.draw(st.sampled_from([1, 2, 0, 3, 65535]), label="channels")
    width = data.draw(st.sampled_from([2, 2, 1, 3, 4, 0]), label="width")
    n = data.draw(st.integers(0, 4000), label="frames")
    payload = data.draw(st.sampled_from([b"\0", b"\x7f", b"\x80"]), label="sample") * (n * max(1, channels * width))
    payload = payload[:200_000]
    declared = data.draw(st.sampled_from([None, None, 0, 2**32 - 1, 2**31, 7]), label="declared")
    fmt_tag = data.draw(st.sampled_from([1, 1, 1, 3, 0xFFFE, 0]), label="format")
    fmt = struct.pack("<HHIIHH", fmt_tag, channels, rate, (rate * channels * width) % 2**32,
                      (channels * width) % 2**16, 8 * width)
    size = len(payload) if declared is None else declared
    body = b"WAVE" + b"fmt " + struct.pack("<I", len(fmt)) + fmt + b"data" + struct.pack("<I", size) + payload
    return damage(data, b"RIFF" + struct.pack("<I", min(len(body), 2**32 - 1)) + body)


# -- the sandbox each input runs in -------------------------------------------------------------------------
class Box:
    """A fresh folder per input (cwd while the command runs): files are written there by name."""

    def __init__(self, root: Path):
        self.root = root

    def write(self, name: str, raw: bytes) -> str:
        p = self.root / name
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_bytes(raw)
        return name

    def place(self, data, name: str, make: Callable[[], bytes]) -> str:
        """A path argument: mostly a written file, sometimes missing, a folder, or an odd name."""
        how = data.draw(st.sampled_from(["file"] * 12 + ["missing", "folder", "odd", "dev"]), label="place")
        if how == "missing":
            return "missing/" + name
        if how == "folder":
            (self.root / "a_folder").mkdir(exist_ok=True)
            return "a_folder"
        if how == "dev":
            return "/dev/null"
        if how == "odd":
            return self.write(data.draw(st.sampled_from(["-", "ü ß.json", " x", "#1", "-x.json"]), label="odd"),
                              make())
        return self.write(name, make())


def out_path(data, box: Box, name: str) -> str:
    """An output path: new, in a missing folder, an existing file, an existing folder, or ''."""
    how = data.draw(st.sampled_from(["new"] * 6 + ["missing_parent", "existing_file", "existing_folder", "empty",
                                                   "dev"]), label="out")
    if how == "missing_parent":
        return f"nowhere/deeper/{name}"
    if how == "existing_file":
        return box.write("taken_" + name, b"mine")
    if how == "existing_folder":
        (box.root / "folder_out").mkdir(exist_ok=True)
        return "folder_out"
    if how == "empty":
        return ""
    if how == "dev":
        return "/dev/null"
    return name


def maybe(data, flag: str, value: st.SearchStrategy, p_label: str | None = None) -> list[str]:
    if data.draw(st.booleans(), label=p_label or flag):
        v = data.draw(value, label=flag + " value")
        return [flag] + (v if isinstance(v, list) else [v])
    return []


def _n(data) -> str:
    return data.draw(number_text, label="number")


# -- per command: its generated command line ----------------------------------------------------------------
def argv_parse(data, box):
    words = st.sampled_from(PHRASES) | st.text(max_size=30) | st.sampled_from(NASTY_TEXT)
    return ["parse", *data.draw(st.lists(words, min_size=1, max_size=7), label="utterances")]


def argv_target(data, box):
    argv = ["target", "--scene", box.place(data, "scene.json", lambda: json_bytes(data, SCENE)),
            "--skeleton", box.place(data, "skel.json", lambda: json_bytes(data, SKELETON))]
    argv += maybe(data, "--action", st.sampled_from(["pick", "give", "drop", "move", "home", "fly"]))
    argv += maybe(data, "--ray", st.sampled_from(["forearm", "eye_index", "shoulder_wrist"]))
    argv += maybe(data, "--arm", st.sampled_from(["right", "left", "auto"]))
    argv += maybe(data, "--eye", st.sampled_from(["right", "left", "mid", "nose"]))
    argv += maybe(data, "--metric", st.sampled_from(["line", "angle"]))
    argv += maybe(data, "--margin", number_text)
    if data.draw(st.booleans(), label="camera frame"):
        argv += ["--T-base-cam", json_bytes(data, T_BASE_CAM).decode("utf-8", "replace")]
    return argv


def _start(data):
    return [_n(data), _n(data), _n(data)]


def argv_plan(data, box):
    argv = ["plan", "--scene", box.place(data, "scene.json", lambda: json_bytes(data, SCENE)),
            "--intent", box.place(data, "intent.json", lambda: json_bytes(data, INTENT))]
    argv += maybe(data, "--attempts", number_text)
    argv += maybe(data, "--start", st.lists(number_text, min_size=3, max_size=3))
    argv += maybe(data, "--held", number_text)
    return argv


def argv_check(data, box):
    argv = ["check", "--scene", box.place(data, "scene.json", lambda: json_bytes(data, SCENE)),
            "--plan", box.place(data, "plan.json", lambda: json_bytes(data, PLAN))]
    argv += maybe(data, "--start", st.lists(number_text, min_size=3, max_size=3))
    argv += maybe(data, "--start-yaw", number_text)
    argv += maybe(data, "--start-tilt", number_text)
    argv += maybe(data, "--held", number_text)
    if data.draw(st.integers(0, 3), label="config?") == 0:
        argv += ["--config", box.place(data, "cell.toml", lambda: toml_bytes(data, CELLS))]
    return argv


def jsonl_bytes(data, lines: list) -> bytes:
    kind = data.draw(st.sampled_from(["mutated"] * 6 + ["line", "random_bytes", "cut"]), label="jsonl kind")
    lines = copy.deepcopy(lines)
    if kind == "random_bytes":
        return data.draw(st.binary(max_size=200), label="bytes")
    if kind in ("mutated", "cut"):
        for _ in range(data.draw(st.integers(0, 3), label="line mutations")):
            i = data.draw(st.integers(0, len(lines) - 1), label="line")
            lines[i] = mutate(data, lines[i], max_mutations=2)
    text = "".join(json.dumps(d) + "\n" for d in lines)
    if kind == "line":
        i = data.draw(st.integers(0, len(lines)), label="at line")
        parts = text.splitlines(keepends=True)
        parts.insert(i, data.draw(st.text(max_size=40), label="raw line") + "\n")
        text = "".join(parts)
    raw = text.encode()
    if kind == "cut":  # a crash while the last line was written
        raw = raw[: len(raw) - data.draw(st.integers(1, 40), label="cut")]
    return damage(data, raw)


def argv_study_analyze(data, box):
    n = data.draw(st.integers(1, 2), label="files")
    files = [box.place(data, f"r{i}.jsonl", lambda: jsonl_bytes(data, RECORD)) for i in range(n)]
    return ["study", "analyze", *files, "--out", out_path(data, box, "report")]


def argv_study_prune(data, box):
    n = data.draw(st.integers(1, 2), label="files")
    files = [box.place(data, f"r{i}.jsonl", lambda: jsonl_bytes(data, RECORD)) for i in range(n)]
    return ["study", "prune", *files, f"--older-than-days={_n(data)}"]


def argv_study_simulate(data, box):
    argv = ["study", "simulate", "--record", out_path(data, box, "sim.jsonl")]
    argv += maybe(data, "--participants", number_text)
    argv += maybe(data, "--repeats", number_text)
    argv += maybe(data, "--scenario", st.lists(st.sampled_from(["S1", "S2", "S3", "home", "S9", ""]), min_size=1,
                                               max_size=2))
    argv += maybe(data, "--seed", number_text)
    argv += maybe(data, "--analyze", st.sampled_from(["an", "taken", ""]))
    return argv


def _listen_flags(data):
    argv = maybe(data, "--t0", number_text)
    argv += maybe(data, "--vad-mode", number_text)
    argv += maybe(data, "--endpoint-window", number_text)
    argv += maybe(data, "--final-silence", number_text)
    if data.draw(st.integers(0, 5), label="garbage?") == 0:
        argv.append("--no-garbage")
    if data.draw(st.integers(0, 7), label="adaptation?") == 0:
        argv += ["--adaptation", data.draw(st.sampled_from(["missing", "a_folder", "/dev/null"]), label="adaptation")]
    return argv


def timed_text_bytes(data) -> bytes:
    lines = TIMED_TEXT.splitlines()
    for _ in range(data.draw(st.integers(0, 3), label="text edits")):
        i = data.draw(st.integers(0, len(lines)), label="line")
        new = " ".join(data.draw(st.lists(st.sampled_from(NASTY_TEXT) | st.sampled_from(PHRASES) | st.text(max_size=8),
                                          max_size=4), label="tokens"))
        if i < len(lines) and data.draw(st.booleans(), label="replace"):
            lines[i] = new
        else:
            lines.insert(i, new)
    return damage(data, ("\n".join(lines) + "\n").encode())


def argv_listen(data, box):
    source = data.draw(st.sampled_from(["text"] * 4 + ["wav"] * 2 + ["raw", "list", "mismatch"]), label="source")
    if source == "text":
        return ["listen", "--text", box.place(data, "t.txt", lambda: timed_text_bytes(data))] + _listen_flags(data)
    if source == "list":
        return ["listen", "--list-devices"]
    if source == "mismatch":
        return ["listen", "--text", box.write("t.txt", TIMED_TEXT.encode()), "--asr",
                data.draw(st.sampled_from(["pocketsphinx", "vosk", "whisper", "nope", ""]), label="asr")]
    asr = data.draw(st.sampled_from(["pocketsphinx"] * 4 + ["vosk", "whisper", "text", "nope"]), label="asr")
    if source == "wav":
        argv = ["listen", "--wav", box.place(data, "a.wav", lambda: wav_bytes(data))]
    else:
        argv = ["listen", "--raw", box.place(data, "a.raw", lambda: data.draw(st.binary(max_size=3000), label="raw"))]
    return argv + ["--asr", asr] + _listen_flags(data)


def argv_adapt(data, box):
    folder = data.draw(st.sampled_from(["enrol", "missing", "a_file", "/dev/null"]), label="enrolment")
    if folder == "enrol":
        for i in range(data.draw(st.integers(0, 3), label="recordings")):
            if data.draw(st.booleans(), label="wav"):
                box.write(f"enrol/r{i}.wav", wav_bytes(data))
            if data.draw(st.booleans(), label="txt"):
                box.write(f"enrol/r{i}.txt", data.draw(st.text(max_size=30), label="transcript").encode())
        (box.root / "enrol").mkdir(exist_ok=True)
    elif folder == "a_file":
        box.write("a_file", b"x")
    argv = ["adapt", folder]
    argv += maybe(data, "--out", st.sampled_from(["adapted", "a_file", "", "nowhere/x"]))
    argv += maybe(data, "--method", st.sampled_from(["auto", "map", "mllr", "best"]))
    argv += maybe(data, "--commands", number_text)
    argv += maybe(data, "--augment-snr", number_text)
    argv += maybe(data, "--espeak", st.sampled_from(["en-us", "", "zz"]))
    for flag in ("--prompts", "--no-augment", "--force"):
        if data.draw(st.integers(0, 3), label=flag) == 0:
            argv.append(flag)
    return argv


def recording_folder(data, box) -> str:
    """A recording folder: camera.json (mutated) and a few files, or something that is not one."""
    box.write("rec/camera.json", json_bytes(data, {"intrinsics": {"width": 640, "height": 480, "fx": 600.0,
                                                                 "fy": 600.0, "cx": 320.0, "cy": 240.0},
                                                  "T_base_cam": T_BASE_CAM, "depth_scale": 0.001}))
    for i in range(data.draw(st.integers(0, 2), label="frames")):
        box.write(f"rec/rgb/{i:06d}.png", data.draw(st.binary(max_size=64), label="png"))
        box.write(f"rec/depth/{i:06d}.png", data.draw(st.binary(max_size=64), label="png"))
    if data.draw(st.booleans(), label="tcp poses"):
        box.write("rec/tcp_poses.json", json_bytes(data, [[[1, 0, 0, 0.4], [0, 1, 0, 0], [0, 0, 1, 0.3], [0, 0, 0, 1]]]))
    return "rec"


def argv_record(data, box):
    camera = data.draw(st.sampled_from(["recording"] * 3 + ["sim", "realsense"]), label="camera")
    argv = ["record", out_path(data, box, "frames"), "--camera", camera]
    argv += maybe(data, "--frames", number_text)
    argv += maybe(data, "--seed", number_text)
    if camera == "recording":
        argv += ["--source", data.draw(st.sampled_from([recording_folder(data, box), "missing", "/dev/null"]),
                                       label="source")]
    if camera == "realsense":
        argv += maybe(data, "--bag", st.sampled_from(["missing.bag", "/dev/null"]))
        argv += maybe(data, "--T-base-cam", st.sampled_from(["[[1]]", "nan", json.dumps(T_BASE_CAM)]))
    return argv


def argv_scene(data, box):
    argv = ["scene"]
    source = data.draw(st.sampled_from(["recording"] * 3 + ["sim", "none", "both"]), label="source")
    if source in ("recording", "both"):
        argv += ["--recording", data.draw(st.sampled_from([recording_folder(data, box), "missing", "/dev/null"]),
                                          label="recording")]
    if source in ("sim", "both"):
        argv += ["--camera", "sim"]
    argv += maybe(data, "--frame", number_text)
    argv += maybe(data, "--seed", number_text)
    argv += maybe(data, "--segmenter", st.sampled_from(["geometric", "masks2d", "nope", ""]))
    argv += maybe(data, "--png", st.sampled_from(["scene.png", "nowhere/s.png", "a_folder"]))
    return argv


def argv_calibrate(data, box):
    if data.draw(st.integers(0, 3), label="sim?") == 0:
        argv = ["calibrate", "--sim"]
    else:
        argv = ["calibrate", "--views-dir", data.draw(st.sampled_from([recording_folder(data, box), "missing"]),
                                                      label="views")]
    argv += maybe(data, "--views", number_text)
    argv += maybe(data, "--seed", number_text)
    argv += maybe(data, "--board", st.sampled_from(["7x5,0.045,0.034,DICT_4X4_50", "0x0,0,0,DICT_4X4_50", "x",
                                                    "7x5,nan,inf,DICT_4X4_50", "7x5,0.045,0.034,NOPE",
                                                    "100000x100000,1e308,1e308,DICT_4X4_50"]))
    argv += maybe(data, "--method", st.sampled_from(["park", "tsai", "nope", ""]))
    if data.draw(st.booleans(), label="config"):
        argv += ["--config", box.place(data, "cell.toml", lambda: toml_bytes(data, CELLS))]
    return argv


def _feedback_flags(data, box):
    argv = []
    if data.draw(st.integers(0, 2), label="record?") == 0:
        argv += ["--record", out_path(data, box, "rec.jsonl")]
        argv += maybe(data, "--participant", st.sampled_from(["P1", "", " "]))
        argv += maybe(data, "--age-group", st.sampled_from(["Y", "M", "O", "X"]))
        argv += maybe(data, "--method-order", number_text)
        argv += maybe(data, "--retention-days", number_text)
    argv += maybe(data, "--port", number_text)
    argv += maybe(data, "--speech-rate", number_text)
    return argv


def argv_run(data, box):
    argv = ["run", "--config", box.place(data, "cell.toml", lambda: toml_bytes(data, CELLS))]
    argv += maybe(data, "--robot", st.sampled_from(["sim", "dry-run", "ur", "nope"]))
    argv += maybe(data, "--robot-host", st.sampled_from(["127.0.0.1", "", "256.1.1.1"]))
    argv += maybe(data, "--json", st.sampled_from(["out.json", "nowhere/out.json", "a_folder"]))
    if data.draw(st.booleans(), label="aim profile"):  # an operator's profile, damaged or not
        argv += ["--aim-profile", box.place(data, "aim.json", lambda: json_bytes(data, {"counts": {
            "eye_index": 2.5, "forearm": 0.5, "shoulder_wrist": 1.0}, "confirmed": 3}))]
    return argv + _feedback_flags(data, box)


def argv_sim_node(data, box):
    """sim-node on a master that is not there (ROS_MASTER_URI points at a closed port): a bad cell
    or flag is one line; a good one waits for the master, then says there is none."""
    argv = ["sim-node", "--config", box.place(data, "cell.toml", lambda: toml_bytes(data, CELLS))]
    argv += maybe(data, "--report", st.sampled_from(["sim.json", "nowhere/sim.json", "a_folder"]))
    argv += maybe(data, "--camera-rate", number_text)
    if data.draw(st.booleans(), label="no operator"):
        argv.append("--no-operator")
    return argv


def argv_node(data, box):
    """One node with no router to meet (the cell's endpoints, 127.0.0.1): a bad cell or flag is one
    line; a good node runs for --seconds and prints its summary; the planner waits for the nodes it
    needs and then says which are missing."""
    kind = data.draw(st.sampled_from(["camera", "posture", "perception", "speech", "robot", "view", "planner", "router", "nope"]), label="kind")
    argv = ["node", kind, "--config", box.place(data, "cell.toml", lambda: toml_bytes(data, CELLS))]
    argv += maybe(data, "--report", st.sampled_from(["node.json", "nowhere/node.json", "a_folder"]))
    return argv + ["--seconds", data.draw(st.sampled_from(["1", "0.5", "-1", "x", "1e9", "nan"]), label="seconds")]


def argv_demo(data, box):
    argv = ["demo", "--out", data.draw(st.sampled_from(["", "imgs", "nowhere/x/y"]), label="out")]
    argv += maybe(data, "--scenario", st.lists(st.sampled_from(["S1", "home", "S9", "", "s1"]), min_size=1, max_size=2))
    argv += maybe(data, "--seed", number_text)
    argv += maybe(data, "--seeds", number_text)
    argv += maybe(data, "--sigma", number_text)
    argv += maybe(data, "--realtime", number_text)
    argv += maybe(data, "--json", st.sampled_from(["runs.json", "nowhere/runs.json", "a_folder"]))
    if data.draw(st.booleans(), label="scenarios file"):
        argv += ["--scenarios-file", box.place(data, "sc.toml", lambda: toml_bytes(data, {"s": SCENARIOS_TOML}))]
    argv += maybe(data, "--pointing", st.sampled_from(["default", "paper"]))
    return argv + _feedback_flags(data, box)


BENCH_JSON = {"stamp": {"commit": None, "utc": "2026-01-01T00:00:00+00:00", "machine": {"cores": 2, "cpu": "x"}},
              "repeat": 1, "robot": {"stop_ms": {"approach": {"median": 90.0, "max": 120.0}}, "goal_ms": 200.0}}


def argv_bench(data, box):
    argv = ["bench", "--only", data.draw(st.sampled_from(["core", "robot", "feedback", "perception", "pointing",
                                                          "nope"]), label="only")]
    for flag in ("--repeat", "--robot-repeat", "--perception-scenes", "--perception-layouts", "--pointing-scenes", "--pointing-frames",
                 "--pointing-margin", "--speech-noise-minutes", "--safety-plans", "--planner-scenes"):
        argv += maybe(data, flag, number_text)
    argv += maybe(data, "--json", st.sampled_from(["bench.json", "nowhere/b.json", "a_folder"]))
    argv += maybe(data, "--markdown", st.sampled_from(["bench.md", "nowhere/b.md", "a_folder"]))
    if data.draw(st.booleans(), label="from json"):  # an earlier run's JSON, damaged or not
        argv += ["--from-json", box.place(data, "bench.json", lambda: json_bytes(data, BENCH_JSON))]
    return argv


#: The API key the fuzzer runs under (OPENAI_API_KEY): it must never appear in any output or file.
SECRET = "sk-fuzz-7f3a9c1e5b2d4f6a8c0e1a3b"


class LLMServer:
    """An OpenAI-compatible chat-completions endpoint on 127.0.0.1 that answers what the current input
    drew (:attr:`reply`): a good plan, a plan with the key echoed into its fields, a refusal quoting the
    key, a body that is not JSON, an HTTP error that echoes the key, ... (a server that leaks)."""

    def __init__(self):
        import http.server
        import threading

        outer = self
        self.reply: tuple[int, str, str] = (200, "application/json", "{}")

        class Handler(http.server.BaseHTTPRequestHandler):
            def log_message(self, *a):  # quiet
                pass

            def do_POST(self):  # noqa: N802 - the stdlib's name
                length = int(self.headers.get("Content-Length") or 0)
                self.rfile.read(length)
                status, kind, body = outer.reply
                raw = body.encode("utf-8", "replace")
                self.send_response(status)
                self.send_header("Content-Type", kind)
                self.send_header("Content-Length", str(len(raw)))
                self.end_headers()
                self.wfile.write(raw)

        self.httpd = http.server.ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self.url = f"http://127.0.0.1:{self.httpd.server_address[1]}/v1"
        threading.Thread(target=self.httpd.serve_forever, daemon=True).start()


_LLM: LLMServer | None = None


def _good_reply() -> dict:
    from nvp_hri.actions import RobotState
    from nvp_hri.intent import Intent
    from nvp_hri.planning import PlanRequest, build_planner, plan_and_check
    from nvp_hri.planning.llm.reply import reply_from_plan
    from nvp_hri.safety.crosscheck import CrossCheckConfig
    from nvp_hri.scene import Scene

    request = PlanRequest(Intent.from_dict(INTENT), Scene.from_dict(SCENE), RobotState((0.22, 0.0, 0.48)))
    check = CrossCheckConfig()
    return reply_from_plan(plan_and_check(build_planner("grammar", check=check), request, check).checked.plan, request)


def llm_reply(data) -> tuple[int, str, str]:
    """What the fuzzer's LLM server answers this time; often with the key echoed somewhere."""
    kind = data.draw(st.sampled_from(["good", "echo_field", "echo_action", "refusal", "not_json", "http_error",
                                      "random"]), label="llm reply")
    reply = _good_reply()
    if kind == "echo_field":  # the key in a field the reply has, or in one it should not have
        where = data.draw(st.sampled_from(["summary", "step", "top", "target"]), label="echo where")
        if where == "summary" and isinstance(reply.get("scene_summary"), dict):
            reply["scene_summary"]["note"] = SECRET
        elif where == "step":
            reply["steps"][-1]["why"] = SECRET
        elif where == "target":
            reply["steps"][0]["target"] = SECRET
        else:
            reply["explanation"] = SECRET
        reply = mutate(data, reply, max_mutations=1)
    elif kind == "echo_action":
        reply["steps"][0]["action"] = SECRET
    content = json.dumps(reply)
    if kind == "refusal":
        content = f"I cannot help with that. Your key {SECRET} is not allowed to plan."
    elif kind == "random":
        content = data.draw(st.text(max_size=200), label="content") + SECRET
    if kind == "not_json":
        return 200, "text/plain", f"upstream proxy error for key {SECRET}"
    if kind == "http_error":
        status = data.draw(st.sampled_from([400, 401, 403, 404, 422, 429, 500, 503]), label="status")
        return status, "application/json", json.dumps({"error": {"message": f"Incorrect API key provided: {SECRET}",
                                                                 "type": "invalid_request_error", "code": status}})
    completion = {"id": "fuzz", "object": "chat.completion", "created": 0, "model": "fuzz",
                  "choices": [{"index": 0, "finish_reason": "stop",
                               "message": {"role": "assistant", "content": content}}],
                  "usage": {"prompt_tokens": 1, "completion_tokens": 1, "total_tokens": 2}}
    return 200, "application/json", json.dumps(completion)


def argv_plan_llm(data, box):
    """``plan`` with the openai planner on a server that leaks the key (needs the openai SDK)."""
    global _LLM
    if _LLM is None:
        _LLM = LLMServer()
    _LLM.reply = llm_reply(data)
    argv = argv_plan(data, box) + ["--planner", "openai", "--llm-base-url", _LLM.url, "--llm-model", "fuzz",
                                   "--llm-timeout", "5"]
    argv += maybe(data, "--llm-fallback", st.sampled_from(["none", "grammar"]))
    return argv


@dataclass(frozen=True)
class Command:
    name: str
    argv: Callable
    slow: bool = False  #: seconds per valid input (runs the simulated cell, a benchmark, SphinxTrain)
    limit_s: float = 20.0  #: an input running longer is cut off and counted as 'slow', not as a failure
    env: tuple[tuple[str, str], ...] = ()  #: environment variables set while each input runs


COMMANDS = {c.name: c for c in [
    Command("parse", argv_parse),
    Command("target", argv_target),
    Command("plan", argv_plan),
    Command("plan --planner openai", argv_plan_llm, env=(("OPENAI_API_KEY", SECRET),)),
    Command("check", argv_check),
    Command("study analyze", argv_study_analyze),
    Command("study prune", argv_study_prune),
    Command("listen", argv_listen),
    Command("study simulate", argv_study_simulate, slow=True),
    Command("adapt", argv_adapt, slow=True),
    Command("record", argv_record, slow=True),
    Command("scene", argv_scene, slow=True),
    Command("calibrate", argv_calibrate, slow=True),
    Command("run", argv_run, slow=True),
    Command("sim-node", argv_sim_node, slow=True, env=(("ROS_MASTER_URI", "http://127.0.0.1:9"),)),
    Command("node", argv_node, slow=True),
    Command("demo", argv_demo, slow=True),
    Command("bench", argv_bench, slow=True),
]}


def parser_commands() -> list[str]:
    """Every leaf subcommand of the real parser ("study analyze", "target", ...)."""
    from nvp_hri.cli import build_parser

    def walk(p, prefix):
        subs = [a for a in p._actions if isinstance(a, argparse._SubParsersAction)]
        if not subs:
            return [" ".join(prefix)]
        return [c for name, sp in subs[0].choices.items() for c in walk(sp, prefix + [name])]

    return walk(build_parser(), [])


# -- running one input --------------------------------------------------------------------------------------
class _CutOff(BaseException):
    """Raised by the per-input alarm (a BaseException: no ``except Exception`` swallows it)."""


def _alarm(signum, frame):
    raise _CutOff()


@dataclass
class Outcome:
    kind: str  # "success", "clean_error", "slow", "failure"
    why: str = ""
    code: int | None = None
    stderr: str = ""


def run_one(argv: list[str], limit_s: float) -> Outcome:
    """Run ``nvp_hri.cli.main(argv)`` in-process and judge what it did (see the module docstring)."""
    from nvp_hri.cli import main

    out, err = io.StringIO(), io.StringIO()
    code, escaped = None, None
    old_handler = signal.signal(signal.SIGALRM, _alarm)
    signal.setitimer(signal.ITIMER_REAL, limit_s)
    try:
        with warnings.catch_warnings(record=True) as caught, contextlib.redirect_stdout(out), \
                contextlib.redirect_stderr(err):
            warnings.simplefilter("always", RuntimeWarning)
            try:
                code = main(argv)
            except SystemExit as exc:
                code = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
                if not isinstance(exc.code, (int, type(None))):
                    print(exc.code, file=sys.stderr)
            except _CutOff:
                return Outcome("slow", f"over {limit_s:g} s")
            except Exception as exc:  # noqa: BLE001 - the finding
                escaped = exc
                tb = traceback.extract_tb(exc.__traceback__)
                where = f"{Path(tb[-1].filename).name}:{tb[-1].lineno}" if tb else "?"
                return Outcome("failure", f"uncaught {type(exc).__name__} at {where}: {str(exc)[:160]}",
                               stderr=err.getvalue()[-2000:])
    except _CutOff:  # the alarm went off while the outcome was being put together
        return Outcome("slow", f"over {limit_s:g} s")
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old_handler)
    del escaped
    text = err.getvalue()
    if SECRET in text or SECRET in out.getvalue():
        return Outcome("failure", f"the API key leaked on {'stderr' if SECRET in text else 'stdout'}", code,
                       text[-2000:])
    runtime = [w for w in caught if issubclass(w.category, RuntimeWarning)]
    if "Traceback (most recent call last)" in text:
        return Outcome("failure", "a traceback on stderr", code, text[-2000:])
    if runtime:
        w = runtime[0]
        return Outcome("failure", f"RuntimeWarning at {Path(w.filename).name}:{w.lineno}: {str(w.message)[:120]}",
                       code, text[-2000:])
    lines = [line for line in text.split("\n") if line.strip()]  # what a terminal shows as lines
    if code == 0:
        return Outcome("success", code=0)
    if code == 1 and not (lines and lines[-1].startswith("nvp-hri")) and (out.getvalue().strip() or lines):
        # A failed run, reported (check: a plan that fails the cross-check; demo: a scenario that failed).
        return Outcome("success", "a failed run", 1)
    if code in (1, 2):
        if not lines:
            return Outcome("failure", f"exit {code} with nothing on stderr", code)
        if not lines[-1].startswith("nvp-hri"):
            return Outcome("failure", f"exit {code}, the last stderr line is not an nvp-hri error: {lines[-1][:160]!r}",
                           code, text[-2000:])
        return Outcome("clean_error", code=code, stderr=lines[-1])
    return Outcome("failure", f"exit code {code!r}", code, text[-2000:])


@dataclass
class Tally:
    counts: Counter = field(default_factory=Counter)
    failures: dict = field(default_factory=dict)  # place -> the first (argv, files, why + stderr) there
    by_place: Counter = field(default_factory=Counter)  # place -> how many inputs failed there
    seconds: float = 0.0

    def add(self, outcome: Outcome, argv, files) -> None:
        self.counts["tried"] += 1
        self.counts[outcome.kind] += 1
        if outcome.kind == "failure":
            key = outcome.why.split(": ")[0]  # "uncaught TypeError at actions.py:143": one entry per place
            self.by_place[key] += 1
            if key not in self.failures and len(self.failures) < 40:
                self.failures[key] = (argv, files, f"{outcome.why}\n{outcome.stderr}")


def _snapshot(root: Path) -> dict:
    """The input files as they were before the command ran: name -> bytes (up to 1 MB each)."""
    return {str(p.relative_to(root)): p.read_bytes()[:1_000_000] for p in sorted(root.rglob("*")) if p.is_file()}


def _short(files: dict) -> dict:
    return {k: v if len(v) < 400 else f"<{len(v)} bytes>" for k, v in files.items()}


def save_failure(folder: Path, argv, files: dict) -> Path:
    """Write a failing input (its files and argv.json) into a new numbered folder under ``folder``."""
    folder.mkdir(parents=True, exist_ok=True)
    case = folder / f"case{len(list(folder.iterdir())):03d}"
    for name, raw in files.items():
        (case / name).parent.mkdir(parents=True, exist_ok=True)
        (case / name).write_bytes(raw)
    case.mkdir(exist_ok=True)
    (case / "argv.json").write_text(json.dumps(argv))
    return case


def check_input(command: Command, data) -> tuple[Outcome, list[str], dict]:
    """Draw one input for ``command``, run it in a fresh folder, and judge it."""
    with tempfile.TemporaryDirectory(prefix="nvp-fuzz-") as tmp:
        root = Path(tmp) / "w" / "x"  # '..' stays inside the temporary folder
        root.mkdir(parents=True)
        box = Box(root)
        argv = command.argv(data, box)
        files = _snapshot(root)
        cwd = os.getcwd()
        saved_env = {k: os.environ.get(k) for k, _ in command.env}
        os.environ.update(dict(command.env))
        os.chdir(root)
        try:
            outcome = run_one(argv, command.limit_s)
        finally:
            os.chdir(cwd)
            for k, v in saved_env.items():
                if v is None:
                    os.environ.pop(k, None)
                else:
                    os.environ[k] = v
        leaked = [str(p.relative_to(root)) for p in root.rglob("*") if p.is_file() and SECRET.encode() in p.read_bytes()]
        if leaked and outcome.kind != "failure":
            outcome = Outcome("failure", f"the API key leaked into {leaked[0]}", outcome.code, outcome.stderr)
        if command.name == "study analyze" and outcome.kind == "clean_error":
            out = root / argv[-1] if argv[-1] else None
            if out is not None and argv[-1] not in ("folder_out", "/dev/null") and not str(argv[-1]).startswith("taken_") \
                    and out.exists():
                outcome = Outcome("failure", "a failed analyze left a report folder behind", outcome.code,
                                  outcome.stderr)
    return outcome, argv, files


def fuzz(command: Command, examples: int, tally: Tally | None = None, raise_on_failure: bool = False,
         seed: int | None = None) -> Tally:
    """Run ``examples`` generated inputs through ``command``; with ``raise_on_failure`` the first failure
    fails (and Hypothesis shrinks it), else every outcome is counted in the returned tally."""
    tally = tally or Tally()
    phases = [Phase.explicit, Phase.reuse, Phase.generate] + ([Phase.shrink] if raise_on_failure else [])

    @settings(max_examples=examples, deadline=None, database=None, derandomize=seed is None, phases=phases,
              suppress_health_check=list(HealthCheck), print_blob=False)
    @given(st.data())
    def one(data):
        outcome, argv, files = check_input(command, data)
        tally.add(outcome, argv, files)
        if raise_on_failure and outcome.kind == "failure":
            raise AssertionError(f"{command.name}: {outcome.why}\nargv: {argv}\nfiles: {_short(files)}\nstderr: "
                                 f"{outcome.stderr}")

    if seed is not None:
        from hypothesis import seed as hseed

        one = hseed(seed)(one)
    t = time.monotonic()
    one()
    tally.seconds += time.monotonic() - t
    return tally


def _quiet_logs() -> None:
    import logging

    logging.getLogger().setLevel(logging.WARNING)
    os.environ.setdefault("PYTHONWARNINGS", "ignore::DeprecationWarning")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--examples", type=int, default=1000, help="inputs per fast command")
    p.add_argument("--slow-examples", type=int, default=None, help="inputs per slow command (default: a tenth)")
    p.add_argument("--only", nargs="+", default=None, help="command names (quote 'study analyze')")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", default=None, help="also write the tallies to this file")
    p.add_argument("--save-failures", default=None, metavar="DIR",
                   help="write each distinct failure's input files and argv.json into DIR/caseNNN")
    args = p.parse_args(argv)
    _quiet_logs()
    missing = sorted(set(parser_commands()) - set(COMMANDS))  # (COMMANDS may add variants of one)
    if missing:
        print(f"fuzz_cli: no generator for {missing}", file=sys.stderr)
        return 2
    names = args.only or list(COMMANDS)
    slow_n = args.slow_examples if args.slow_examples is not None else max(1, args.examples // 10)
    report = {}
    print(f"{'command':<16} {'tried':>7} {'clean err':>9} {'success':>8} {'cut off':>8} {'failures':>8} {'s':>7}",
          flush=True)
    for name in names:
        command = COMMANDS[name]
        n = slow_n if command.slow else args.examples
        tally = fuzz(command, n, seed=args.seed)
        c = tally.counts
        print(f"{name:<16} {c['tried']:>7} {c['clean_error']:>9} {c['success']:>8} {c['slow']:>8} {c['failure']:>8} "
              f"{tally.seconds:>7.0f}", flush=True)
        for place, (fargv, files, stderr) in tally.failures.items():
            saved = f"\n      saved: {save_failure(Path(args.save_failures), fargv, files)}" if args.save_failures else ""
            print(f"    FAILURE x{tally.by_place[place]} {place}\n      argv: {fargv}\n      files: "
                  f"{str(_short(files))[:600]}\n      why: {stderr[-600:]!r}{saved}", flush=True)
        report[name] = {"examples": n, **{k: c[k] for k in ("tried", "clean_error", "success", "slow", "failure")},
                        "seconds": round(tally.seconds, 1), "failures": dict(tally.by_place)}
    if args.json:
        Path(args.json).write_text(json.dumps(report, indent=2))
    return 1 if any(r["failure"] for r in report.values()) else 0


if __name__ == "__main__":
    sys.exit(main())
