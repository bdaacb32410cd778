"""Simulated participants: the paper's study design run through the simulated cell.

Each participant belongs to an age group (Y, M, O) and has a method order (the position of NVP-HRI
among the four methods they tried, 1–4, balanced within each age group). They run each scenario
(S1–S3 by default) ``repeats`` times through :class:`~nvp_hri.app.demo.DemoSession`, and every
run is written to the interaction record, exactly as a live session would be.

How age is modelled (assumptions of this simulation, not the paper's measurements): older
operators point with a larger aim error and tremor, react and re-aim more slowly, and speak more
slowly (every cue's time and length is divided by the speaking rate). Each participant draws their
own values around their group's (log-normal spread), so participants differ within a group too.
The simulation has no order effect by construction, so the ANOVA should find none.

How each participant aims is drawn too: through the eye (the fingertip on the line of sight) or
along the forearm, half and half (``AIM_SHARE``), from a stream of its own, so that the other draws
stay as they were. People do both (see :mod:`nvp_hri.sim.operator`); a study of one aiming style
would measure the tracker on the operator it was tuned for. Each participant also has a systematic
aiming offset of their own (``aim_bias_deg``: azimuth and elevation, each N(0, ``AIM_BIAS_SD_DEG``)),
the same in every gesture, from a third stream.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from ..errors import ConfigError, NvpHriError
from ..study.records import AGE_GROUPS, InteractionRecorder, Participant


@dataclass(frozen=True)
class AgeProfile:
    """Group means of the operator's parameters (see :class:`~nvp_hri.sim.operator.OperatorConfig`)."""

    sigma_deg: float  # aim error per gesture (1-sigma, degrees)
    tremor_deg: float  # per frame (degrees)
    reaction_s: float  # from the arm's arrival to judging the highlight
    reaim_s: float  # delay a correction adds
    speech_rate: float  # 1 = the scenario file's timing; 0.8 = everything said 25 % slower


AGE_PROFILES = {
    "Y": AgeProfile(sigma_deg=4.5, tremor_deg=0.6, reaction_s=0.25, reaim_s=0.45, speech_rate=1.05),
    "M": AgeProfile(sigma_deg=5.0, tremor_deg=0.7, reaction_s=0.28, reaim_s=0.50, speech_rate=1.00),
    "O": AgeProfile(sigma_deg=5.5, tremor_deg=0.9, reaction_s=0.35, reaim_s=0.60, speech_rate=0.88),
}
SPREAD = 0.08  # log-normal sd of a participant's own values around the group's
#: Share of participants who aim through the eye; the others aim along the forearm.
AIM_SHARE = 0.5
#: Spread of a participant's own systematic aiming offset, per axis (degrees; as the pointing bench's
#: adaptation study draws it).
AIM_BIAS_SD_DEG = 3.0
METHOD_ORDERS = 4  # NVP-HRI, gesture, NLP, VLM in the paper


def participants(n: int, seed: int = 0) -> list[tuple[Participant, dict]]:
    """``n`` participants, age groups in turn (Y, M, O, Y, ...), method order balanced within each
    group; with each one's own operator parameters (aiming style included) and speaking rate."""
    if n < 1:
        raise ConfigError("participants: n must be >= 1")
    from ..sim.operator import AIM_LINES

    rng = np.random.default_rng([seed, 7])
    aim_rng = np.random.default_rng([seed, 11])
    bias_rng = np.random.default_rng([seed, 13])
    groups = list(AGE_GROUPS)
    out = []
    seen = dict.fromkeys(groups, 0)
    for i in range(n):
        g = groups[i % len(groups)]
        order = seen[g] % METHOD_ORDERS + 1
        seen[g] += 1
        prof = AGE_PROFILES[g]
        f = lambda v: float(v * math.exp(rng.normal(0.0, SPREAD)))  # noqa: E731
        params = {"sigma_deg": f(prof.sigma_deg), "tremor_deg": f(prof.tremor_deg),
                  "reaction_s": f(prof.reaction_s), "reaim_s": f(prof.reaim_s), "speech_rate": f(prof.speech_rate),
                  "aim_line": AIM_LINES[0] if aim_rng.uniform() < AIM_SHARE else AIM_LINES[1],
                  "aim_bias_deg": tuple(float(b) for b in bias_rng.normal(0.0, AIM_BIAS_SD_DEG, 2))}
        out.append((Participant(f"P{i + 1:02d}", g, "NVP-HRI", order), params))
    return out


def at_speaking_rate(scenario, rate: float):
    """The scenario with every cue's time and utterance length divided by ``rate``."""
    if not rate > 0:
        raise ConfigError("speaking rate must be > 0")
    segments = tuple(tuple(replace(c, at=c.at / rate, dur=c.dur / rate) for c in seg) for seg in scenario.segments)
    return replace(scenario, segments=segments)


def simulate_study(record_path, n_participants: int = 12, scenarios=("S1", "S2", "S3"), repeats: int = 1,
                   seed: int = 0, progress=None, base_config=None) -> int:
    """Run every participant through every scenario ``repeats`` times, appending to ``record_path``;
    each participant's aiming profile is kept over their runs, as over one sitting. Returns the
    number of runs."""
    from ..posture.pointing import AimProfile
    from ..sim.scenarios import load_scenarios
    from .demo import DemoConfig, DemoSession

    if repeats < 1:
        raise ConfigError("repeats must be >= 1")
    known = load_scenarios()
    missing = [s for s in scenarios if s not in known]
    if missing:
        raise ConfigError(f"unknown scenario(s) {missing}; known: {', '.join(known)}")
    base = base_config or DemoConfig()
    runs = 0
    total = n_participants * len(scenarios) * repeats
    for k, (person, params) in enumerate(participants(n_participants, seed)):
        rate = params.pop("speech_rate")
        config = replace(base, operator=replace(base.operator, **params))
        recorder = InteractionRecorder(record_path, person)
        session = DemoSession(config, observers=[recorder], aim_profile=AimProfile())
        for s_i, name in enumerate(scenarios):
            scenario = at_speaking_rate(known[name], rate)
            for rep in range(repeats):
                run_seed = seed * 100_000 + k * 1000 + s_i * 100 + rep * 10
                for _ in range(10):  # a layout the cell cannot set up is re-laid, as the table would be
                    try:
                        rec = session.run(scenario, run_seed)
                        break
                    except NvpHriError as exc:
                        if progress:
                            progress(f"{person.id} {name}: {exc}; trying the next seed")
                        run_seed += 1
                else:
                    raise NvpHriError(f"{person.id} {name}: ten layouts in a row could not be set up")
                runs += 1
                if progress:
                    progress(f"[{runs:>3}/{total}] {person.id} ({person.age_group}, order {person.method_order}, "
                         f"aims {'through the eye' if params['aim_line'] == 'eye_index' else 'along the forearm'}) "
                             f"{name} seed {run_seed}: {'ok' if rec.success else 'FAIL'}, "
                             f"{rec.interaction_s:.2f} s, targets {'right' if rec.target_correct else 'WRONG'}")
    return runs
