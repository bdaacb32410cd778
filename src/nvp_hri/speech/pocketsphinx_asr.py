"""The default recogniser: CMU PocketSphinx 5 with its bundled en-US model, restricted to the
command grammar generated from the vocabulary (:mod:`nvp_hri.speech.jsgf`).

Decoding runs while the person speaks, so at the endpoint only the final search remains. The
free n-gram language model is not used: it recognises next to none of the commands.
"""

from __future__ import annotations

from ..errors import ConfigError, DependencyMissing
from .base import AudioRecognizer
from .jsgf import build_jsgf, grammar_words

FRAME_S = 0.01  # PocketSphinx's feature frame period
#: The en-US model's phones; a loop over them is the grammar's garbage model for out-of-grammar speech.
PHONES = ("AA AE AH AO AW AY B CH D DH EH ER EY F G HH IH IY JH K L M N NG OW OY P R S SH T TH UH UW V W Y Z "
          "ZH").split()
GARBAGE_PREFIX = "oog_"
#: Frequent English words that are not commands: the garbage model's words (each spelled with its
#: dictionary pronunciation under GARBAGE_PREFIX, so it cannot be mistaken for a vocabulary word).
GARBAGE_WORDS = tuple("""about after all also an are as be been but by can could day did do even first for from
good had has have he her him his how i if is just know like long made make man many may might more most
much my not of only or other our out over people said see she so some such than their them these they
time two very was way we well were what when which who will with would year you your""".split())


def _decoder(**config):
    try:
        from pocketsphinx import Decoder
    except ImportError:
        raise DependencyMissing("the pocketsphinx recogniser needs `pip install 'pocketsphinx>=5,<6'`") from None
    # bestpath off: the lattice rescoring adds seconds per utterance and nothing for a grammar.
    return Decoder(lm=None, loglevel="ERROR", bestpath=False, **config)


def missing_words(decoder) -> list[str]:
    """Grammar words the decoder's pronunciation dictionary lacks (each would be unrecognisable)."""
    return [w for w in grammar_words() if decoder.lookup_word(w) is None]


class PocketSphinxRecognizer(AudioRecognizer):
    """``pocketsphinx``: grammar-restricted decoding of 16 kHz audio.

    ``partial_every_s``: how often a partial hypothesis is checked for a stop word while the person
    still speaks (0: never; 0.05 s reports a stop ~60 ms sooner than 0.15 s did, at no measurable
    cost: a grammar's partial hypothesis is cheap). ``garbage_weight``: 0 turns the out-of-grammar model off (frequent
    non-command words and a phone loop offered beside the commands; an utterance they win is dropped);
    ``garbage_phones`` False keeps only the words (more synthetic commands heard, a few real
    out-of-grammar sentences let through: see docs/benchmarks.md#speech). ``window``, ``ratio``,
    ``vad_mode``, ``final_silence_s``, ``frame_s``, ``preroll_s``: endpointing, see
    :class:`~nvp_hri.speech.base.AudioRecognizer` (a hypothesis is a whole command when the grammar's
    FSG accepts it). ``hmm`` / ``mllr``: a speaker adaptation (:mod:`nvp_hri.speech.adapt`).
    Other keywords go to the PocketSphinx ``Config`` (``beam``, ``wip``, ...).
    """

    name = "pocketsphinx"

    def __init__(self, window: float = 0.3, ratio: float = 0.9, vad_mode: int = 2, max_utterance_s: float = 10.0,
                 partial_every_s: float = 0.05, garbage_weight: float | None = 1.0, garbage_phones: bool = True,
                 final_silence_s: float | None = 0.06, frame_s: float = 0.01, preroll_s: float = 0.2,
                 **decoder_config):
        super().__init__(window, ratio, vad_mode, max_utterance_s, final_silence_s, frame_s, preroll_s)
        # A word insertion penalty a little stronger than the default 0.65: fewer inserted words on
        # the espeak corpus (measured: 50 vs 44 of 87 commands exact on clean speech).
        decoder_config.setdefault("wip", 0.05)
        self.decoder = _decoder(**decoder_config)
        lacking = missing_words(self.decoder)
        if lacking:
            raise ConfigError(f"pocketsphinx dictionary lacks grammar words: {', '.join(lacking)}")
        garbage: tuple[str, ...] = ()
        if garbage_weight:
            # Out-of-grammar speech: a loop of frequent non-command words and of phones beside the
            # commands. Speech that no command explains better comes out as garbage and is dropped.
            vocab = set(grammar_words())
            for w in GARBAGE_WORDS:
                pron = self.decoder.lookup_word(w)
                if pron and w not in vocab:
                    self.decoder.add_word(GARBAGE_PREFIX + w, pron, False)
                    garbage += (GARBAGE_PREFIX + w,)
            for ph in PHONES if garbage_phones else ():
                self.decoder.add_word(GARBAGE_PREFIX + ph.lower(), ph, False)
                garbage += (GARBAGE_PREFIX + ph.lower(),)
        grammar = build_jsgf(garbage, garbage_weight or 1.0)
        try:
            self.decoder.add_jsgf_string("commands", grammar)
        except ValueError as exc:
            raise ConfigError(f"pocketsphinx rejected the generated grammar: {exc}") from None
        self.decoder.activate_search("commands")
        self._fsg = self.decoder.get_fsg("commands")
        self._words = grammar_words()
        self._complete_cache: dict[str, str | None] = {}
        self._partial_every = int(round(partial_every_s * self.sample_rate))
        self._since_partial = 0

    def _begin(self) -> None:
        self.decoder.start_utt()
        self._since_partial = 0

    def _feed(self, pcm: bytes) -> str | None:
        self.decoder.process_raw(pcm, False, False)
        self._since_partial += len(pcm) // 2
        if self._partial_every and self._since_partial >= self._partial_every:
            self._since_partial = 0
            hyp = self.decoder.hyp()
            if hyp is None or GARBAGE_PREFIX in hyp.hypstr:
                return None
            return hyp.hypstr
        return None

    def _complete(self) -> str | None:
        hyp = self.decoder.hyp()
        if hyp is None or not hyp.hypstr or GARBAGE_PREFIX in hyp.hypstr:
            return None
        text = hyp.hypstr
        if text not in self._complete_cache:
            if not self._fsg.accept(text):
                verdict = None
            elif any(self._fsg.accept(f"{text} {w}") for w in self._words):
                verdict = "open"  # "go forward" may go on: "go forward ten metres"
            else:
                verdict = "final"  # "confirm", "stop", "go home": nothing can follow
            if len(self._complete_cache) > 4096:
                self._complete_cache.clear()
            self._complete_cache[text] = verdict
        return self._complete_cache[text]

    def _end(self) -> tuple[str, list[tuple[str, float, float]]]:
        self.decoder.end_utt()
        hyp = self.decoder.hyp()
        if hyp is None:
            return "", []
        words = []
        for seg in self.decoder.seg():
            word = seg.word
            if word.startswith(("<", "[", "(")):
                continue  # silence and fillers
            if word.startswith(GARBAGE_PREFIX):
                return "", []  # the garbage model won: out-of-grammar speech
            word = word.split("(")[0]  # alternate pronunciations: "and(2)"
            words.append((word, seg.start_frame * FRAME_S, (seg.end_frame + 1) * FRAME_S))
        return hyp.hypstr, words
