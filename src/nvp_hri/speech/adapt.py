"""Adapting PocketSphinx's acoustic model to one speaker, from a few minutes of enrolment speech.

The bundled en-US model is speaker independent; a speaker (or an accent, or a synthetic voice) it
fits poorly is heard far better after adaptation on that speaker's own recordings of known prompts.
SphinxTrain does the statistics, as CMU Sphinx documents it: ``sphinx_fe`` computes features with the
model's own ``feat.params``, ``bw`` collects Baum-Welch counts along the transcripts, and then

- ``map``: ``map_adapt`` re-estimates means, variances, mixture weights and transitions
  (maximum a posteriori, the speaker-independent model as the prior) into a new model folder, which
  the recogniser loads with ``hmm=FOLDER``;
- ``mllr``: ``mllr_solve`` estimates one linear transform of all the means, a small file the
  recogniser applies with ``mllr=FOLDER/mllr_matrix`` (needs less speech, gains less);
- ``auto`` (default): whichever of the two fits held-out enrolment recordings better.

An enrolment folder holds ``NAME.wav`` (16-bit PCM, 16 kHz or more, mono or averaged) and
``NAME.txt`` (what was said, in words of the pronunciation dictionary) per utterance;
:func:`write_prompts` writes the ``.txt`` files to record, :func:`synthesize_enrolment` speaks them
with espeak-ng (for tests and benchmarks). :func:`adapt` writes the adaptation folder, with an
``adaptation.json`` saying how it was made and how much better the model fits the enrolment.

The pip model ships its mixture weights only as a quantised ``sendump``; ``bw`` needs them as a
SphinxTrain ``mixture_weights`` file, which :func:`read_sendump` and :func:`write_s3` provide.
"""

from __future__ import annotations

import json
import os
import random
import re
import shutil
import struct
import subprocess
import tempfile
import wave
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from ..errors import AdaptationFailed, ConfigError, DependencyMissing, InputFileError
from ..language.vocabulary import NUMBER_WORDS
from .base import SAMPLE_RATE

APT_LINE = "apt-get install sphinxtrain sphinxbase-utils pocketsphinx"
#: Where Debian (and SphinxTrain's own ``make install``) put the training programs: off the PATH.
SPHINXTRAIN_DIRS = ("/usr/lib/sphinxtrain", "/usr/local/lib/sphinxtrain", "/usr/libexec/sphinxtrain")
#: Program -> the Debian package that has it.
TOOLS = {"sphinx_fe": "sphinxbase-utils", "pocketsphinx_mdef_convert": "pocketsphinx", "bw": "sphinxtrain",
         "map_adapt": "sphinxtrain", "mk_s2sendump": "sphinxtrain", "mllr_solve": "sphinxtrain"}
METHODS = ("map", "mllr")
MIN_UTTERANCES = 5
MIN_SECONDS = 0.3  # shorter audio holds no word
ADAPTATION_FILE = "adaptation.json"
#: Model files an adapted model folder holds (the decoder reads these from ``hmm``).
MODEL_FILES = ("mdef", "means", "variances", "sendump", "transition_matrices", "feat.params", "noisedict")

#: General sentences read beside the commands, so that every phone of English is heard a few times.
GENERAL_PROMPTS = (
    "the quick brown fox jumps over the lazy dog",
    "a large yellow truck drove through the village at night",
    "we should check the oven before the guests arrive",
    "my father keeps his old watch in a leather box",
    "the children played with a red ball in the garden",
    "thick fog covered the harbor early this morning",
    "the judge measured each choice with great care",
    "they found a small wooden ship beneath the bridge",
    "voices echoed through the empty hall",
    "the pilot thanked the crew for a smooth journey",
    "a cold wind blew from the north all week",
    "he put the shoes under the chair by the door",
    "she answered every question with a quiet smile",
    "the engine made a strange noise on the highway",
    "our team won the game in the final minute",
    "the zoo keeper fed the zebras and the giraffes",
    "joyful singing rose from the crowded theatre",
    "thousands of birds gathered on the beach",
    "she usually measures the sugar with a spoon",
    "the boy threw the orange toy over the wall",
)


@dataclass(frozen=True)
class Utterance:
    """One enrolment recording: ``samples`` (N,) int16 at 16 kHz and the words said in it."""

    name: str
    words: tuple[str, ...]
    samples: np.ndarray = field(repr=False)

    @property
    def seconds(self) -> float:
        return len(self.samples) / SAMPLE_RATE


@dataclass(frozen=True)
class Adaptation:
    """An adaptation folder: ``hmm`` (a MAP model folder) or ``mllr`` (a transform file) for the
    recogniser, and how well the model fits the enrolment before and after (mean log-likelihood per
    10 ms frame under Baum-Welch alignment to the transcripts; higher is better)."""

    folder: Path
    method: str
    utterances: int
    seconds: float
    fit_before: float
    fit_after: float
    failed: tuple[str, ...] = ()

    @property
    def options(self) -> dict[str, str]:
        """The recogniser's keyword arguments (and ``[asr.options]`` keys) that load this adaptation."""
        if self.method == "map":
            return {"hmm": str(self.folder)}
        return {"mllr": str(self.folder / "mllr_matrix")}


# -- prompts and enrolment folders ----------------------------------------------------------------
#: The one-minute enrolment: this many command prompts and general sentences (about 35 s of speech,
#: a minute with the reading between them).
ONE_MINUTE = (10, 2)


def enrolment_prompts(n_commands: int = 40, seed: int = 0, n_sentences: int | None = None) -> list[str]:
    """Prompts to read for an enrolment: ``n_commands`` commands made from the vocabulary (each one
    chosen for the command words not said yet, so that they cover most of them), then the first
    ``n_sentences`` of :data:`GENERAL_PROMPTS` (default: all of them).

    None of them is a sentence of the speech benchmark's corpus (``corpus.command_texts()``), so a
    measurement after adaptation is not made on the very sentences the model was adapted to.
    """
    from ..language.vocabulary import ACTIONS, spoken_phrases
    from .corpus import command_texts

    rng = random.Random(seed)
    p = spoken_phrases()
    spoken = {f for fs in p.values() for f in fs}
    verbs = {a: sorted(f for f in forms if f in spoken) for a, forms in ACTIONS.items()}
    unseen = {w for k in ("action", "direction", "speed", "approval", "finish", "cancel", "stop", "unit", "turn",
                          "connector", "number") for f in p[k] for w in f.split()}

    def pick(forms: list[str]) -> str:
        # Prefer a form with a word not said yet, so the prompts cover the vocabulary.
        fresh = [f for f in forms if set(f.split()) & unseen]
        return rng.choice(fresh or forms)

    def clause(action: str) -> str:
        """A verb and what it acts on: "take this", "pick it up", "put that down"."""
        verb, _, particle = pick(verbs[action]).partition(" ")
        return " ".join(w for w in (verb, rng.choice(["this", "that", "it"]), particle) if w)

    digits = [NUMBER_WORDS[v][0] for v in range(1, 10)]
    tens = [NUMBER_WORDS[v][0] for v in range(20, 100, 10)]
    below_hundred = [f for f in p["number"] if f not in ("zero", "hundred")]

    def number() -> str:
        r = rng.random()
        if r < 0.15:
            return f"one hundred and {pick(below_hundred)}"
        if r < 0.4:
            return f"{rng.choice(tens)} {rng.choice(digits)}"
        return pick(below_hundred)

    lengths = [u for u in p["unit"] if not u.startswith("deg")]
    angles = [u for u in p["unit"] if u.startswith("deg")]
    place = ["here", "there"]
    templates = (
        lambda: clause(rng.choice(["pick", "drop", "give", "place"])),
        lambda: f"{clause(rng.choice(['place', 'give', 'pour', 'drop']))} {rng.choice(place)}",
        lambda: f"{rng.choice([v for v in verbs['move'] if v != 'go'])} it {pick(p['direction'])} {number()} "
                f"{pick(lengths)}",
        lambda: f"go {pick(p['direction'])} {number()} {pick(lengths)}",
        lambda: f"{clause(rng.choice(['pour', 'place', 'give']))} {pick(p['speed'])}",
        lambda: f"{number()} {pick(angles)}",
        lambda: pick(p["turn"]),
        lambda: f"{pick(p['connector'])} {clause(rng.choice(['pick', 'place', 'pour', 'give']))} {rng.choice(place)}",
        lambda: pick(p[rng.choice(["approval", "finish", "cancel", "stop"])] + verbs["home"]),
        lambda: f"{pick(p[rng.choice(['approval', 'finish', 'cancel', 'stop'])])} {rng.choice(['please', 'now'])}",
        lambda: f"{rng.choice(['now', 'please', 'again'])} {pick(verbs['pick'])} the "
                f"{rng.choice(['cup', 'bowl', 'plate', 'object'])}",
        lambda: f"{pick(verbs['pour'])} {rng.choice(['water', 'milk'])} {rng.choice(['into', 'onto', 'in', 'at'])} "
                f"the {rng.choice(['cup', 'bowl', 'plate'])} {pick(p['speed'])}",
    )
    taken = set(command_texts())
    out: list[str] = []
    for _ in range(50 * max(n_commands, 1)):
        if len(out) >= n_commands:
            break
        # Of a few candidates, the one with the largest share of words not said yet.
        candidates = [t for t in (rng.choice(templates)() for _ in range(24))
                      if t not in taken and t not in out and "ok" not in t.split()]
        if candidates:
            best = max(candidates, key=lambda t: (len(set(t.split()) & unseen) / len(t.split()), len(t)))
            out.append(best)
            unseen -= set(best.split())
    n_sentences = len(GENERAL_PROMPTS) if n_sentences is None else n_sentences
    if not 0 <= n_sentences <= len(GENERAL_PROMPTS) or n_commands < 0:
        raise ConfigError(f"enrolment prompts: n_commands={n_commands} must be >= 0 and n_sentences={n_sentences} "
                          f"0..{len(GENERAL_PROMPTS)}")
    return out + list(GENERAL_PROMPTS[:n_sentences])


def write_prompts(folder: str | Path, prompts: list[str] | None = None) -> list[Path]:
    """Write ``folder/eNNN.txt``, one prompt each (default :func:`enrolment_prompts`); returns them.

    Record each as ``eNNN.wav`` beside its ``.txt``. An existing prompt file is not overwritten.
    """
    folder = Path(folder)
    prompts = enrolment_prompts() if prompts is None else prompts
    paths = [folder / f"e{k:03d}.txt" for k in range(len(prompts))]
    if folder.exists() and not folder.is_dir():
        raise ConfigError(f"{folder}: exists and is not a folder")
    clash = [p.name for p in paths if p.exists()]
    if clash:
        raise ConfigError(f"{folder} already holds prompts ({', '.join(clash[:3])}...); use an empty folder")
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ConfigError(f"{folder}: cannot create the folder ({exc.strerror or exc})") from None
    for path, text in zip(paths, prompts):
        path.write_text(text + "\n")
    return paths


def synthesize_enrolment(folder: str | Path, voice: str = "en-us", prompts: list[str] | None = None,
                         rates: tuple[int, ...] = (150, 175), seed: int = 0) -> list[Path]:
    """Speak the prompts with espeak-ng into ``folder`` (``eNNN.txt`` + ``eNNN.wav``), at the speech
    corpus's levels with a microphone's noise floor, the rates taken in turn: a synthetic speaker's
    enrolment for tests and benchmarks. Returns the WAV paths."""
    from .audio import write_wav
    from .corpus import FLOOR_RMS, SPEECH_RMS, _level, synthesize

    txts = write_prompts(folder, prompts)
    rng = np.random.default_rng(seed)
    pad = np.zeros(int(0.3 * SAMPLE_RATE))
    wavs = []
    for k, path in enumerate(txts):
        x = _level(synthesize(path.read_text().strip(), voice, rates[k % len(rates)]), SPEECH_RMS)
        y = np.concatenate([pad, x, pad])
        y = y + FLOOR_RMS * rng.standard_normal(len(y))
        wav = path.with_suffix(".wav")
        write_wav(wav, np.clip(np.round(y * 32768.0), -32768, 32767).astype(np.int16))
        wavs.append(wav)
    return wavs


def _words(text: str) -> tuple[str, ...]:
    return tuple(w.strip(".,;:!?\"'()") for w in text.lower().split() if w.strip(".,;:!?\"'()"))


def read_enrolment(folder: str | Path) -> list[Utterance]:
    """The recordings of an enrolment folder (``NAME.wav`` + ``NAME.txt`` each), sorted by name.

    A recording without its transcript (or the reverse), an empty transcript, audio under 16 kHz or
    shorter than 0.3 s, or silent audio is an :class:`InputFileError` naming every such file.
    """
    from .audio import read_wav

    folder = Path(folder)
    if not folder.is_dir():
        raise InputFileError(f"{folder}: no such enrolment folder")
    wavs = {p.stem: p for p in folder.glob("*.wav")}
    txts = {p.stem: p for p in folder.glob("*.txt")}
    problems = [f"{n}.wav has no {n}.txt" for n in sorted(set(wavs) - set(txts))]
    problems += [f"{n}.txt has no recording {n}.wav" for n in sorted(set(txts) - set(wavs))]
    items = []
    for name in sorted(set(wavs) & set(txts)):
        words = _words(txts[name].read_text(errors="replace"))
        if not words:
            problems.append(f"{name}.txt is empty")
            continue
        try:
            with wave.open(str(wavs[name]), "rb") as w:
                rate = w.getframerate()
        except (OSError, EOFError, wave.Error) as exc:
            problems.append(f"{name}.wav is not a readable WAV file ({exc})")
            continue
        if rate < SAMPLE_RATE:
            problems.append(f"{name}.wav is sampled at {rate} Hz; the model needs {SAMPLE_RATE} Hz or more")
            continue
        try:
            samples = read_wav(wavs[name])
        except InputFileError as exc:  # e.g. 24-bit samples
            problems.append(str(exc).replace(str(wavs[name]), f"{name}.wav"))
            continue
        if len(samples) < MIN_SECONDS * SAMPLE_RATE:
            problems.append(f"{name}.wav holds {len(samples) / SAMPLE_RATE:.2f} s of audio (under {MIN_SECONDS} s)")
        elif np.abs(samples.astype(np.int32)).max() < 16:
            problems.append(f"{name}.wav is silent")
        else:
            items.append(Utterance(name, words, samples))
    if problems:
        raise InputFileError(f"enrolment {folder}: " + "; ".join(problems))
    if not items:
        raise InputFileError(f"enrolment {folder}: no NAME.wav + NAME.txt pairs "
                             "(write prompts with `nvp-hri adapt FOLDER --prompts`)")
    return items


def with_noise(items: list[Utterance], snr_db: float, kind: str = "pink", seed: int = 0) -> list[Utterance]:
    """Copies of ``items`` with ``kind`` noise (see ``corpus.noise``) added at ``snr_db`` below the
    speech: adapting on both makes the model hold up in a noisier room than the enrolment's (measured
    with pink noise here and white noise in the test). The speech level is the mean power of the
    10 ms frames within 30 dB of the loudest; copies are named ``NAME+noise``."""
    from .corpus import noise

    rng = np.random.default_rng(seed)
    out = []
    for u in items:
        x = u.samples.astype(np.float64)
        frames = x[: len(x) // 160 * 160].reshape(-1, 160)
        power = (frames**2).mean(axis=1)
        speech = power[power > power.max() * 1e-3].mean()
        y = x + noise(kind, len(x), rng) * np.sqrt(speech) / 10 ** (snr_db / 20)
        out.append(Utterance(f"{u.name}+noise", u.words, np.clip(np.round(y), -32768, 32767).astype(np.int16)))
    return out


# -- SphinxTrain files -----------------------------------------------------------------------------
def read_sendump(path: str | Path) -> np.ndarray:
    """PocketSphinx's quantised mixture weights as (senones, features, codewords) float64 probabilities.

    The file: length-prefixed header strings (ended by an empty one), the codeword and senone counts
    (int32), then per feature and codeword one byte per senone, ``-log_1.0001(p) >> mixw_shift``.
    Clustered (``cluster_count`` > 0) files are not read.
    """
    path = Path(path)
    data = path.read_bytes()
    pos = 0
    order = "<"

    def string() -> str | None:
        nonlocal pos, order
        (n,) = struct.unpack_from(order + "i", data, pos)
        if not 0 <= n < 65536 and order == "<":
            order = ">"
            (n,) = struct.unpack_from(order + "i", data, pos)
        pos += 4
        text = data[pos : pos + n - 1].decode("ascii", "replace") if n else None
        pos += n
        return text

    try:
        string()  # the title
        header: dict[str, int] = {}
        while (line := string()) is not None:
            parts = line.split()
            if len(parts) == 2 and re.fullmatch(r"-?\d+", parts[1]):
                header[parts[0]] = int(parts[1])
        n_codewords, n_senones = struct.unpack_from(order + "ii", data, pos)
        pos += 8
    except struct.error:
        raise InputFileError(f"{path}: not a sendump file") from None
    n_features = header.get("feature_count", 1)
    if header.get("cluster_count", 0):
        raise InputFileError(f"{path}: clustered mixture weights are not supported")
    size = n_features * n_codewords * n_senones
    if len(data) - pos != size:
        raise InputFileError(f"{path}: {len(data) - pos} bytes of weights, expected {size}")
    q = np.frombuffer(data, np.uint8, size, pos).reshape(n_features, n_codewords, n_senones)
    p = np.power(1.0001, -(q.astype(np.float64) * (1 << header.get("mixw_shift", 10))))
    return np.ascontiguousarray(p.transpose(2, 0, 1))


def write_s3(path: str | Path, array: np.ndarray) -> None:
    """A SphinxTrain binary parameter file (``mixture_weights`` and the like) holding ``array``
    (1-3 dimensions) as float32, little-endian, with no checksum."""
    head = b"s3\nversion 1.0\n"  # no "chksum0" line: its mere presence makes readers expect a checksum
    pad = b" " * ((-(len(head) + len(b"endhdr\n"))) % 4)  # the data starts on a 4-byte boundary
    dims = array.shape
    with open(path, "wb") as f:
        f.write(head + pad + b"endhdr\n" + struct.pack("<i", 0x11223344))
        f.write(struct.pack(f"<{len(dims) + 1}I", *dims, array.size))
        f.write(np.ascontiguousarray(array, "<f4").tobytes())


def read_feat_params(model: str | Path) -> dict[str, str]:
    """A model folder's ``feat.params`` as ``{"-nfilt": "25", ...}``."""
    path = Path(model) / "feat.params"
    out = {}
    for line in path.read_text().splitlines():
        parts = line.split()
        if len(parts) >= 2 and parts[0].startswith("-"):
            out[parts[0]] = parts[1]
    return out


# -- the SphinxTrain run ---------------------------------------------------------------------------
def find_tools() -> dict[str, str]:
    """Paths of the programs adaptation runs; a :class:`DependencyMissing` naming the apt line if any lacks."""
    found, missing = {}, []
    for tool, package in TOOLS.items():
        path = shutil.which(tool)
        for d in SPHINXTRAIN_DIRS if path is None else ():
            candidate = Path(d) / tool
            if candidate.is_file() and os.access(candidate, os.X_OK):
                path = str(candidate)
                break
        if path is None:
            missing.append(f"{tool} ({package})")
        else:
            found[tool] = path
    if missing:
        raise DependencyMissing(f"speaker adaptation needs SphinxTrain's programs, missing: {', '.join(missing)}; "
                                f"install them with `{APT_LINE}`")
    return found


def default_model() -> tuple[Path, Path]:
    """The pip PocketSphinx's en-US acoustic model folder and its pronunciation dictionary."""
    try:
        import pocketsphinx
    except ImportError:
        raise DependencyMissing("speaker adaptation needs `pip install 'pocketsphinx>=5,<6'`") from None
    root = Path(pocketsphinx.get_model_path()) / "en-us"
    return root / "en-us", root / "cmudict-en-us.dict"


def read_dictionary(path: str | Path) -> set[str]:
    """The words of a pronunciation dictionary (alternate pronunciations ``word(2)`` folded)."""
    with open(path, errors="replace") as f:
        return {line.split(None, 1)[0].split("(")[0] for line in f if line.strip()}


def _run(tool: str, args: list[str], log: Path) -> str:
    proc = subprocess.run([tool, *args], capture_output=True, text=True, errors="replace")
    text = proc.stdout + proc.stderr
    log.write_text(text)
    if proc.returncode != 0:
        lines = [ln for ln in text.splitlines() if not ln.startswith(("-", "INFO", "\t"))]
        raise AdaptationFailed(f"{Path(tool).name} failed (exit {proc.returncode}): " + " | ".join(lines[-6:]))
    return text


class _Workspace:
    """A temporary SphinxTrain working folder: features, control files and the base model's text forms."""

    def __init__(self, items: list[Utterance], model: Path, dictionary: Path, tools: dict[str, str], root: Path):
        from .audio import write_wav

        self.items, self.model, self.dictionary, self.tools, self.root = items, model, dictionary, tools, root
        self.params = read_feat_params(model)
        (root / "wav").mkdir()
        (root / "feat").mkdir()
        ids = [f"u{k:04d}" for k in range(len(items))]  # file names SphinxTrain cannot misread
        self.names = dict(zip(ids, (u.name for u in items)))
        for fid, u in zip(ids, items):
            write_wav(root / "wav" / f"{fid}.wav", u.samples)
        (root / "ids").write_text("\n".join(ids) + "\n")
        (root / "transcripts").write_text(
            "".join(f"<s> {' '.join(u.words)} </s> ({fid})\n" for fid, u in zip(ids, items)))
        fe = ["-argfile", str(model / "feat.params"), "-samprate", str(SAMPLE_RATE), "-c", str(root / "ids"),
              "-di", str(root / "wav"), "-do", str(root / "feat"), "-ei", "wav", "-eo", "mfc", "-mswav", "yes",
              "-remove_silence", "no"]  # the decoder keeps silence frames too
        _run(tools["sphinx_fe"], fe, root / "sphinx_fe.log")
        self.ts2cb = {"ptm": ".ptm.", "semi": ".semi."}.get(self.params.get("-model", ""), ".cont.")
        self.mdef = self.text_mdef(model)
        self.mixw = self.mixture_weights(model)

    def text_mdef(self, model: Path) -> Path:
        mdef = model / "mdef"
        if not mdef.read_bytes()[:4] == b"BMDF":
            return mdef  # already text
        out = self.root / f"mdef-{len(list(self.root.glob('mdef-*')))}.txt"
        _run(self.tools["pocketsphinx_mdef_convert"], ["-text", str(mdef), str(out)], self.root / "mdef.log")
        return out

    def mixture_weights(self, model: Path) -> Path:
        if (model / "mixture_weights").is_file():
            return model / "mixture_weights"
        if not (model / "sendump").is_file():
            raise InputFileError(f"{model}: neither mixture_weights nor sendump")
        mixw = read_sendump(model / "sendump")
        out = self.root / f"mixw-{len(list(self.root.glob('mixw-*')))}"
        write_s3(out, mixw / mixw.sum(axis=2, keepdims=True))  # quantisation leaves sums of 0.91-0.99
        return out

    def bw(self, accum: Path, means: Path, variances: Path, mixw: Path, tmat: Path, mdef: Path,
           mllr: Path | None = None) -> tuple[float, tuple[str, ...]]:
        """Baum-Welch counts into ``accum``; returns the mean log-likelihood per frame and the names of
        utterances that could not be aligned to their transcripts."""
        accum.mkdir()
        p = self.params
        args = ["-moddeffn", str(mdef), "-ts2cbfn", self.ts2cb, "-meanfn", str(means), "-varfn", str(variances),
                "-mixwfn", str(mixw), "-tmatfn", str(tmat), "-dictfn", str(self.dictionary),
                "-fdictfn", str(self.model / "noisedict"), "-ctlfn", str(self.root / "ids"),
                "-lsnfn", str(self.root / "transcripts"), "-cepdir", str(self.root / "feat"), "-cepext", "mfc",
                "-accumdir", str(accum), "-feat", p.get("-feat", "1s_c_d_dd"), "-cmn", p.get("-cmn", "batch"),
                "-agc", p.get("-agc", "none"), "-varnorm", p.get("-varnorm", "no"), "-timing", "no"]
        if "-svspec" in p:
            args += ["-svspec", p["-svspec"]]
        if mllr is not None:
            args += ["-mllrmat", str(mllr)]
        log = _run(self.tools["bw"], args, accum.with_suffix(".log"))
        frames, loglik, aligned = 0, 0.0, set()
        for line in log.splitlines():
            f = line.split()
            if len(f) >= 11 and f[0] == "utt>":
                try:
                    n, per_frame = int(f[3]), float(f[10])
                except ValueError:
                    continue
                frames += n
                loglik += n * per_frame
                aligned.add(f[2])
        failed = tuple(self.names[i] for i in self.names if i not in aligned)
        if not frames:
            raise AdaptationFailed("bw aligned none of the enrolment utterances to their transcripts "
                                   "(do the recordings say what the .txt files say?)")
        return loglik / frames, failed


def _check_words(items: list[Utterance], dictionary: Path) -> None:
    known = read_dictionary(dictionary)
    unknown: dict[str, list[str]] = {}
    for u in items:
        for w in u.words:
            if w not in known:
                unknown.setdefault(w, []).append(u.name)
    if unknown:
        listed = "; ".join(f"{w!r} in {', '.join(names[:3])}" for w, names in sorted(unknown.items()))
        raise InputFileError(f"words not in the pronunciation dictionary {dictionary.name}: {listed} "
                             "(spell numbers and symbols out in words)")


def acoustic_fit(items: list[Utterance], hmm: str | Path | None = None, mllr: str | Path | None = None) -> float:
    """How well a model fits recordings of known words: the mean log-likelihood per 10 ms frame of
    ``items`` aligned to their transcripts by Baum-Welch (higher is better), for the model folder
    ``hmm`` (default the bundled one), with an MLLR transform if given."""
    tools = find_tools()
    model, dictionary = default_model()
    model = Path(hmm) if hmm is not None else model
    _check_words(items, dictionary)
    with tempfile.TemporaryDirectory(prefix="nvp-hri-fit-") as tmp:
        ws = _Workspace(items, model, dictionary, tools, Path(tmp))
        fit, _ = ws.bw(Path(tmp) / "acc", model / "means", model / "variances", ws.mixw,
                       model / "transition_matrices", ws.mdef, Path(mllr) if mllr is not None else None)
    return fit


def _estimate(ws: _Workspace, method: str, acc: Path, dest: Path, scratch: Path) -> tuple[Path, ...]:
    """Adapted parameters from ``bw``'s counts in ``acc``: MAP means, variances and transition matrices
    into ``dest`` (mixture weights into ``scratch``), or ``dest/mllr_matrix``. Returns the arguments
    of :meth:`_Workspace.bw` that score with them."""
    model, tools = ws.model, ws.tools
    if method == "map":
        mixw = scratch / f"map_mixture_weights-{len(list(scratch.glob('map_mixture_weights-*')))}"
        _run(tools["map_adapt"], [
            "-moddeffn", str(ws.mdef), "-ts2cbfn", ws.ts2cb,
            "-meanfn", str(model / "means"), "-varfn", str(model / "variances"), "-mixwfn", str(ws.mixw),
            "-tmatfn", str(model / "transition_matrices"), "-accumdir", str(acc),
            "-mapmeanfn", str(dest / "means"), "-mapvarfn", str(dest / "variances"),
            "-mapmixwfn", str(mixw), "-maptmatfn", str(dest / "transition_matrices")], scratch / "map_adapt.log")
        return dest / "means", dest / "variances", mixw, dest / "transition_matrices", ws.mdef, None
    _run(tools["mllr_solve"], ["-meanfn", str(model / "means"), "-varfn", str(model / "variances"),
                               "-outmllrfn", str(dest / "mllr_matrix"), "-accumdir", str(acc)],
         scratch / "mllr_solve.log")
    return (model / "means", model / "variances", ws.mixw, model / "transition_matrices", ws.mdef,
            dest / "mllr_matrix")


#: The noise levels an augmentation may take (dB below the speech).
AUGMENT_SNR_DB = (-20.0, 80.0)


def check_augment_snr(augment_snr_db: float | None) -> None:
    """ConfigError unless ``augment_snr_db`` is None or within :data:`AUGMENT_SNR_DB`."""
    lo, hi = AUGMENT_SNR_DB
    if augment_snr_db is not None and not lo <= augment_snr_db <= hi:
        raise ConfigError(f"augment_snr_db: expected {lo:g} to {hi:g} dB below the speech, got {augment_snr_db}")


def _noisy(items: list[Utterance], augment_snr_db: float | None) -> list[Utterance]:
    return items + (with_noise(items, augment_snr_db) if augment_snr_db is not None else [])


def _choose_method(items: list[Utterance], augment_snr_db: float | None, model: Path, dictionary: Path,
                   tools: dict[str, str], scratch: Path) -> tuple[str, dict[str, float]]:
    """Adapt with each method on four fifths of the recordings and keep the one whose model fits the
    other fifth best (MAP re-estimates every Gaussian and needs more speech than MLLR's one transform;
    measured: on 4 real sentences of one reader MAP fitted a held-out fifth sentence worse than the
    unadapted model, MLLR better). Returns the method and the held-out fits."""
    chosen = set(range(4, len(items), 5)) or {len(items) - 1}
    held = [u for k, u in enumerate(items) if k in chosen]
    rest = [u for k, u in enumerate(items) if k not in chosen]
    (scratch / "train").mkdir()
    (scratch / "held").mkdir()
    ws = _Workspace(_noisy(rest, augment_snr_db), model, dictionary, tools, scratch / "train")
    base = (model / "means", model / "variances", ws.mixw, model / "transition_matrices", ws.mdef)
    ws.bw(scratch / "train" / "acc", *base)
    hw = _Workspace(held, model, dictionary, tools, scratch / "held")
    fits = {"unadapted": hw.bw(scratch / "held" / "acc-unadapted", *base)[0]}
    for method in METHODS:
        (scratch / method).mkdir()
        params = _estimate(ws, method, scratch / "train" / "acc", scratch / method, scratch)
        fits[method] = hw.bw(scratch / "held" / f"acc-{method}", *params[:5], mllr=params[5])[0]
    return max(METHODS, key=lambda m: fits[m]), {k: round(v, 3) for k, v in fits.items()}


def adapt(items: list[Utterance], out: str | Path, method: str = "auto", force: bool = False,
          augment_snr_db: float | None = 10.0) -> Adaptation:
    """Adapt the bundled en-US model to the speaker of ``items`` and write the adaptation folder ``out``.

    ``method``: "map" (a new model folder, for ``hmm``), "mllr" (``mllr_matrix``, for ``mllr``), or
    "auto" (default): the one that fits held-out recordings better (:func:`_choose_method`; its fits
    are in ``adaptation.json`` under ``validation``), then adapted on all of them.
    ``augment_snr_db``: also adapt on a copy of every recording with pink noise this far below the
    speech (:func:`with_noise`; None: the recordings alone). The fits are over all of them.
    Everything is made in a temporary folder beside ``out`` and moved into place at the end, so a
    failure leaves no half-written adaptation. An existing ``out`` is replaced only with ``force``.
    """
    if method not in METHODS + ("auto",):
        raise ConfigError(f"adaptation method {method!r}; known: auto, {', '.join(METHODS)}")
    check_augment_snr(augment_snr_db)
    out = Path(out).absolute()
    if out.exists() and not force:
        raise ConfigError(f"{out} exists; choose another folder or pass force=True (--force)")
    if len(items) < MIN_UTTERANCES:
        raise InputFileError(f"{len(items)} enrolment utterances; adaptation needs at least {MIN_UTTERANCES} "
                             f"(about {len(enrolment_prompts())} recommended)")
    tools = find_tools()
    model, dictionary = default_model()
    _check_words(items, dictionary)
    out.parent.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=out.parent))
    try:
        with tempfile.TemporaryDirectory(prefix="nvp-hri-adapt-") as tmp:
            scratch = Path(tmp)
            validation = None
            if method == "auto":
                (scratch / "validation").mkdir()
                method, validation = _choose_method(items, augment_snr_db, model, dictionary, tools,
                                                    scratch / "validation")
            (scratch / "all").mkdir()
            ws = _Workspace(_noisy(items, augment_snr_db), model, dictionary, tools, scratch / "all")
            base = (model / "means", model / "variances", ws.mixw, model / "transition_matrices", ws.mdef)
            before, failed = ws.bw(scratch / "acc", *base)
            failed = tuple(f for f in failed if f in {u.name for u in items})  # a noisy copy may not align
            if len(items) - len(failed) < MIN_UTTERANCES:
                raise AdaptationFailed(f"only {len(items) - len(failed)} utterances could be aligned to their "
                                       f"transcripts (failed: {', '.join(failed)})")
            params = _estimate(ws, method, scratch / "acc", staging, scratch)
            after, _ = ws.bw(scratch / "acc_after", *params[:5], mllr=params[5])
            if method == "map":
                _run(tools["mk_s2sendump"], ["-pocketsphinx", "yes", "-moddeffn", str(ws.mdef), "-mixwfn",
                                             str(params[2]), "-sendumpfn", str(staging / "sendump")],
                     scratch / "mk_s2sendump.log")
                for name in ("mdef", "feat.params", "noisedict"):
                    shutil.copy2(model / name, staging / name)
        result = Adaptation(out, method, len(items) - len(failed), round(sum(u.seconds for u in items), 2),
                            round(before, 3), round(after, 3), failed)
        record = {k: v for k, v in asdict(result).items() if k != "folder"}
        record.update(base_model=str(model), dictionary=str(dictionary), options=result.options,
                      augment_snr_db=augment_snr_db, validation=validation,
                      fit="mean log-likelihood per 10 ms frame of the enrolment, Baum-Welch aligned")
        (staging / ADAPTATION_FILE).write_text(json.dumps(record, indent=1) + "\n")
        if out.exists():
            old = Path(tempfile.mkdtemp(prefix=f".{out.name}.old.", dir=out.parent))
            out.rename(old / out.name)
            staging.rename(out)
            shutil.rmtree(old, ignore_errors=True)
        else:
            staging.rename(out)
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise
    return result


def load_adaptation(folder: str | Path) -> Adaptation:
    """An adaptation folder written by :func:`adapt` (its ``adaptation.json`` checked)."""
    folder = Path(folder).absolute()
    try:
        record = json.loads((folder / ADAPTATION_FILE).read_text())
        result = Adaptation(folder, record["method"], record["utterances"], record["seconds"],
                            record["fit_before"], record["fit_after"], tuple(record.get("failed", ())))
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise InputFileError(f"{folder}: not an adaptation folder ({exc})") from None
    needed = MODEL_FILES if result.method == "map" else ("mllr_matrix",)
    lacking = [n for n in needed if not (folder / n).is_file()]
    if lacking:
        raise InputFileError(f"{folder}: adaptation folder lacks {', '.join(lacking)}")
    return result
