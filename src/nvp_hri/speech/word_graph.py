"""The command grammar as a word graph: the finite-state form of :func:`~nvp_hri.speech.jsgf.build_jsgf`
that a decoder outside PocketSphinx can walk word by word.

PocketSphinx compiles the JSGF text into an FSG (its ``Jsgf.build_fsg``, the same compiler its own
decoder uses), so the graph accepts exactly the sentences PocketSphinx's grammar search does. States
are integers; arcs carry a word or nothing (a null arc). :meth:`WordGraph.closure` follows null arcs.
"""

from __future__ import annotations

import os
import tempfile
from dataclasses import dataclass, field
from functools import lru_cache

from ..errors import ConfigError
from .jsgf import GRAMMAR_NAME, build_jsgf


@dataclass
class WordGraph:
    """A finite-state grammar over words. ``words[s]``: the (word, next state) arcs out of state ``s``;
    ``nulls[s]``: the states reached from ``s`` without a word."""

    start: int
    final: int
    words: dict[int, list[tuple[str, int]]]
    nulls: dict[int, list[int]]
    _closures: dict = field(default_factory=dict, repr=False)

    @classmethod
    def from_fsg_text(cls, text: str) -> WordGraph:
        """Parse PocketSphinx's FSG text format (``FSG_BEGIN`` … ``TRANSITION from to prob [word]``)."""
        start = final = None
        words: dict[int, list[tuple[str, int]]] = {}
        nulls: dict[int, list[int]] = {}
        for line in text.splitlines():
            f = line.split()
            if not f:
                continue
            if f[0] == "START_STATE":
                start = int(f[1])
            elif f[0] == "FINAL_STATE":
                final = int(f[1])
            elif f[0] in ("TRANSITION", "T"):
                a, b = int(f[1]), int(f[2])
                if len(f) >= 5:
                    words.setdefault(a, []).append((f[4], b))
                else:
                    nulls.setdefault(a, []).append(b)
        if start is None or final is None:
            raise ConfigError("FSG text without START_STATE / FINAL_STATE")
        return cls(start, final, words, nulls)

    def closure(self, states) -> frozenset[int]:
        """``states`` and every state reached from them through null arcs."""
        key = frozenset(states)
        if key not in self._closures:
            out, todo = set(key), list(key)
            while todo:
                for b in self.nulls.get(todo.pop(), ()):
                    if b not in out:
                        out.add(b)
                        todo.append(b)
            self._closures[key] = frozenset(out)
        return self._closures[key]

    def initial(self) -> frozenset[int]:
        return self.closure([self.start])

    def arcs(self, states: frozenset[int]) -> list[tuple[str, int]]:
        """The (word, next state) arcs out of a closed set of states."""
        return [arc for s in states for arc in self.words.get(s, ())]

    def step(self, states: frozenset[int], word: str) -> frozenset[int]:
        """The closed set of states after ``word`` (empty: the grammar does not allow it here)."""
        return self.closure([b for w, b in self.arcs(states) if w == word])

    def accepts(self, sentence: str) -> bool:
        states = self.initial()
        for w in sentence.split():
            states = self.step(states, w)
            if not states:
                return False
        return self.final in states


@lru_cache(maxsize=4)
def command_graph(jsgf_text: str | None = None) -> WordGraph:
    """The word graph of ``jsgf_text`` (default: the command grammar, no out-of-grammar model)."""
    from pocketsphinx import Jsgf, LogMath

    text = build_jsgf() if jsgf_text is None else jsgf_text
    with tempfile.TemporaryDirectory(prefix="nvp-hri-fsg-") as tmp:
        gram, fsg = os.path.join(tmp, "commands.gram"), os.path.join(tmp, "commands.fsg")
        with open(gram, "w") as f:
            f.write(text)
        jsgf = Jsgf(gram)
        rule = jsgf.get_rule(f"{GRAMMAR_NAME}.utterance")
        if rule is None:
            raise ConfigError(f"grammar has no public rule <utterance> ({GRAMMAR_NAME})")
        jsgf.build_fsg(rule, LogMath(), 1.0).writefile(fsg)
        with open(fsg) as f:
            return WordGraph.from_fsg_text(f.read())


def language_graph(language: str | None = None) -> WordGraph:
    """The word graph of a language pack's spoken grammar (None: English)."""
    from ..language.packs import language_pack

    return command_graph(language_pack(language).jsgf())


def graph_words(graph: WordGraph) -> list[str]:
    """Every word on the graph's arcs, sorted (what a recogniser's vocabulary must hold)."""
    return sorted({w for arcs in graph.words.values() for w, _ in arcs})
