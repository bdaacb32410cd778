"""The paper's user-study statistics over interaction records.

Per participant, method and scenario the trials are averaged (duration, s) or counted (accuracy,
% of trials whose targets were the intended ones), as in the paper's Tables of interaction duration
and accuracy. Then, per scenario and method, over participants:

* two-way ANOVA ``value ~ C(age_group) + C(method_order)`` (main effects, type II sums of squares,
  statsmodels ``anova_lm``), the paper's *age group × interaction order* analysis: with its 24
  participants, 3 age groups and 4 orders this gives the paper's F(2, 18) and F(3, 18);
* Tukey HSD between age groups (statsmodels ``pairwise_tukeyhsd``, α = 0.05): M vs O, M vs Y,
  O vs Y, the adjusted p and whether equality is rejected.

A factor with a single level (e.g. no method order recorded) is left out of the model; a test that
cannot be computed (too few participants, no variance) is reported as such, never as a number.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from pathlib import Path

from ..errors import ConfigError, DependencyMissing, InputFileError
from .records import AGE_GROUPS, SessionSummary

ALPHA = 0.05
GROUP_ORDER = tuple(AGE_GROUPS)  # Y, M, O: the paper's column order
PAIRS = (("M", "O"), ("M", "Y"), ("O", "Y"))  # the paper's post-hoc columns (Tukey's sorted pairs)


def _require():
    try:
        import pandas  # noqa: F401
        import statsmodels  # noqa: F401
    except ImportError as exc:
        raise DependencyMissing(f"the study statistics need statsmodels ({exc.name} is missing): "
                                "pip install 'nvp-hri[study]'") from None


def trials_table(sessions: list[SessionSummary]):
    """One row per trial: session, participant, age_group, method, method_order, scenario, duration_s, correct."""
    _require()
    import pandas as pd

    columns = ["session", "participant", "age_group", "method", "method_order", "scenario", "duration_s", "correct"]
    rows = [{"session": s.session, "participant": s.participant, "age_group": s.age_group, "method": s.method,
             "method_order": s.method_order, "scenario": s.scenario or "(none)", "duration_s": s.duration_s,
             "correct": s.correct} for s in sessions]
    return pd.DataFrame(rows, columns=columns)


def participant_means(trials):
    """Per participant × method × scenario: mean duration (s), accuracy (% correct), trials.

    A trial recorded without a participant id (``--record`` without ``--participant``, the usual
    case outside a study) counts as a participant of its own, named after its session: nobody
    knows whose other trials it could be averaged with."""
    import pandas as pd

    t = trials.copy()
    anonymous = t["participant"].isna()
    t["participant"] = t["participant"].astype(object)
    t.loc[anonymous, "participant"] = "session " + t.loc[anonymous, "session"].astype(str)
    t["correct"] = t["correct"].map(lambda v: float("nan") if v is None or v != v else float(bool(v))).astype(float)
    t["duration_s"] = t["duration_s"].astype(float)
    keys = ["participant", "age_group", "method", "method_order", "scenario"]
    g = t.groupby(keys, dropna=False)
    out = pd.DataFrame({"duration_s": g["duration_s"].mean(), "accuracy_pct": g["correct"].mean() * 100.0,
                        "trials": g.size()}).reset_index()
    return out


@dataclass
class StudyTest:
    scenario: str
    method: str
    measure: str  # duration_s or accuracy_pct
    n: int
    age_F: float | None = None
    age_df: tuple | None = None
    age_p: float | None = None
    order_F: float | None = None
    order_df: tuple | None = None
    order_p: float | None = None
    posthoc: dict | None = None  # "M vs O" -> (p_adj, reject)
    note: str = ""


def two_way_anova(data, measure: str) -> dict:
    """Type II ANOVA of ``measure ~ C(age_group) + C(method_order)`` on participant means.

    Returns {"age_group": (F, df_num, df_den, p), "method_order": (...)} for the factors that vary;
    raises ValueError when no test is possible (a single level everywhere, or no residual df)."""
    import statsmodels.api as sm
    from statsmodels.formula.api import ols

    d = data[[measure, "age_group", "method_order"]].dropna(subset=[measure])
    factors = [f for f in ("age_group", "method_order") if d[f].notna().all() and d[f].nunique() > 1]
    if not factors:
        raise ValueError("no factor has two or more levels")
    dfree = len(d) - 1 - sum(d[f].nunique() - 1 for f in factors)
    if dfree < 1:
        raise ValueError(f"{len(d)} participants leave no residual degrees of freedom")
    if float(d[measure].var(ddof=0)) == 0.0:
        raise ValueError("every participant has the same value (no variance)")
    d = d.astype({f: str for f in factors})
    fit = ols(f"{measure} ~ " + " + ".join(f"C({f})" for f in factors), data=d).fit()
    table = sm.stats.anova_lm(fit, typ=2)
    out = {}
    for f in factors:
        row = table.loc[f"C({f})"]
        F, p = float(row["F"]), float(row["PR(>F)"])
        out[f] = (None if math.isnan(F) else F, int(row["df"]), int(fit.df_resid), None if math.isnan(p) else p)
    return out


def tukey_age(data, measure: str) -> dict:
    """Tukey HSD between age groups: {"M vs O": (p_adj, reject), ...} for the groups present."""
    from statsmodels.stats.multicomp import pairwise_tukeyhsd

    d = data[[measure, "age_group"]].dropna()
    groups = sorted(d["age_group"].unique())
    if len(groups) < 2 or any((d["age_group"] == g).sum() < 2 for g in groups):
        raise ValueError("Tukey HSD needs two or more age groups with two or more participants each")
    if float(d[measure].var(ddof=0)) == 0.0:
        raise ValueError("every participant has the same value (no variance)")
    res = pairwise_tukeyhsd(d[measure].to_numpy(float), d["age_group"].to_numpy(str), alpha=ALPHA)
    pairs = list(itertools.combinations(res.groupsunique, 2))
    return {f"{a} vs {b}": (float(p), bool(r)) for (a, b), p, r in zip(pairs, res.pvalues, res.reject)}


def analyze(sessions: list[SessionSummary]) -> dict:
    """Everything the paper reports, as pandas tables: descriptive (mean ± sd per method, age group,
    scenario), ANOVA + post-hoc for duration, ANOVA for accuracy."""
    _require()
    trials = trials_table(sessions)
    if trials.empty:
        raise InputFileError("no complete sessions in the records")
    means = participant_means(trials)
    tests = []
    for (scenario, method), d in means.groupby(["scenario", "method"]):
        for measure in ("duration_s", "accuracy_pct"):
            r = StudyTest(scenario, method, measure, int(d[measure].notna().sum()))
            notes = []
            try:
                a = two_way_anova(d, measure)
                if "age_group" in a:
                    r.age_F, df1, df2, r.age_p = a["age_group"]
                    r.age_df = (df1, df2)
                if "method_order" in a:
                    r.order_F, df1, df2, r.order_p = a["method_order"]
                    r.order_df = (df1, df2)
            except ValueError as exc:
                notes.append(f"ANOVA: {exc}")
            if measure == "duration_s":
                try:
                    r.posthoc = tukey_age(d, measure)
                except ValueError as exc:
                    notes.append(f"Tukey: {exc}")
            r.note = "; ".join(notes)
            tests.append(r)
    return {"trials": trials, "means": means, "tests": tests}


# -- tables -------------------------------------------------------------------------------------
def _f(v, digits=3) -> str:
    return "–" if v is None or (isinstance(v, float) and math.isnan(v)) else f"{v:.{digits}f}"


def _p(v) -> str:
    if v is None:
        return "–"
    return "0.000*" if v < 0.001 else f"{v:.3f}"


NO_GROUP = "(no age group)"


def _groups(means) -> list[str | None]:
    """The paper's age groups, then None when some participants have no age group recorded."""
    return list(GROUP_ORDER) + ([None] if means["age_group"].isna().any() else [])


def _in_group(d, g):
    return d["age_group"].isna() if g is None else d["age_group"] == g


def descriptive_rows(means, measure: str) -> tuple[list[str], list[list[str]]]:
    """The paper's Table of duration/accuracy: a row per method, columns age group × scenario,
    'mean ± sd' over participants (and a column per scenario for those without an age group)."""
    scenarios = sorted(means["scenario"].unique())
    groups = _groups(means)
    header = ["Method"] + [f"{NO_GROUP if g is None else g} {s}" for g in groups for s in scenarios]
    rows = []
    digits = 2 if measure == "duration_s" else 1
    for method, d in means.groupby("method"):
        row = [method]
        for g in groups:
            for s in scenarios:
                v = d[_in_group(d, g) & (d["scenario"] == s)][measure].dropna()
                row.append("–" if v.empty else f"{v.mean():.{digits}f} ± {v.std(ddof=1) if len(v) > 1 else 0.0:.{digits}f}")
        rows.append(row)
    return header, rows


def anova_rows(tests: list[StudyTest], measure: str) -> tuple[list[str], list[list[str]]]:
    """The paper's ANOVA (+ post-hoc for duration) table: a row per scenario × method."""
    tests = [t for t in tests if t.measure == measure]
    df_age = next((t.age_df for t in tests if t.age_df), None)
    df_order = next((t.order_df for t in tests if t.order_df), None)
    fa = f"F({df_age[0]}, {df_age[1]})" if df_age else "F"
    fo = f"F({df_order[0]}, {df_order[1]})" if df_order else "F"
    header = ["Scenario", "Method", f"Age group {fa}", "P", f"Interaction order {fo}", "P"]
    if measure == "duration_s":
        for a, b in PAIRS:
            header += [f"{a} vs {b} P_adj", "reject"]
    header.append("note")
    rows = []
    for t in tests:
        row = [t.scenario, t.method, _f(t.age_F), _p(t.age_p), _f(t.order_F), _p(t.order_p)]
        if measure == "duration_s":
            for a, b in PAIRS:
                ph = (t.posthoc or {}).get(f"{a} vs {b}")
                row += ["–", "–"] if ph is None else [_p(ph[0]), "true" if ph[1] else "false"]
        row.append(t.note)
        rows.append(row)
    return header, rows


def markdown(header, rows) -> str:
    esc = [[str(c).replace("|", "\\|") for c in r] for r in [header] + rows]
    lines = ["| " + " | ".join(esc[0]) + " |", "| " + " | ".join("---" for _ in header) + " |"]
    lines += ["| " + " | ".join(r) + " |" for r in esc[1:]]
    return "\n".join(lines)


TABLES = {
    "duration": ("Interaction duration (s) per age group and scenario, mean ± sd over participants",
                 lambda res: descriptive_rows(res["means"], "duration_s")),
    "duration_anova": ("Two-way ANOVA and Tukey HSD post-hoc for interaction duration",
                       lambda res: anova_rows(res["tests"], "duration_s")),
    "accuracy": ("Interaction accuracy (%) per age group and scenario, mean ± sd over participants",
                 lambda res: descriptive_rows(res["means"], "accuracy_pct")),
    "accuracy_anova": ("Two-way ANOVA of interaction accuracy",
                       lambda res: anova_rows(res["tests"], "accuracy_pct")),
}


#: Every file a report writes, in the order :func:`write_report` returns them.
REPORT_FILES = ("report.md", *(f"{name}.csv" for name in TABLES), "trials.csv", "duration.png", "accuracy.png")


def check_report_dir(out_dir: str | Path) -> Path:
    """The report folder, refused (ConfigError) before anything is read or written when it is a file,
    or one of the report's files in it is a folder."""
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise ConfigError(f"--out {out}: exists and is not a folder")
    for name in REPORT_FILES:
        if (out / name).is_dir():
            raise ConfigError(f"--out {out}: {name} there is a folder; the report would replace it")
    return out


def write_report(result: dict, out_dir: str | Path) -> list[Path]:
    """Markdown report + one CSV per table + PNG plots in ``out_dir``; returns the files written.

    Everything is rendered into a temporary folder first and moved into ``out_dir`` only when all of
    it is there: a failure leaves no half-written report."""
    import csv
    import os
    import shutil
    import tempfile

    out = check_report_dir(out_dir)
    base = out
    while not base.exists():  # the nearest existing folder: the same file system as the report
        base = base.parent
    try:
        tmp = Path(tempfile.mkdtemp(prefix=".nvp-hri-report-", dir=base))
    except OSError as exc:
        raise ConfigError(f"--out {out}: cannot write there ({exc.strerror or exc})") from None
    try:
        written = []
        md = ["# Interaction study", "",
              f"{result['trials']['participant'].nunique()} participants, {len(result['trials'])} trials."
              + _anonymous_note(result["trials"]) + " "
              "Y: 18–35, M: 36–50, O: 51–65 years. P < 0.05: the factor has a significant effect; "
              "0.000* means P < 0.001; reject = true: the two groups differ (Tukey HSD, α = 0.05).", ""]
        for name, (title, build) in TABLES.items():
            header, rows = build(result)
            md += [f"## {title}", "", markdown(header, rows), ""]
            p = tmp / f"{name}.csv"
            with open(p, "w", newline="", encoding="utf-8") as fh:
                w = csv.writer(fh)
                w.writerow(header)
                w.writerows(rows)
            written.append(p)
        p = tmp / "report.md"
        p.write_text("\n".join(md), encoding="utf-8")
        written.insert(0, p)
        p = tmp / "trials.csv"
        result["trials"].to_csv(p, index=False)
        written.append(p)
        written += plot(result, tmp)
        try:
            out.mkdir(parents=True, exist_ok=True)
            for f in written:
                os.replace(f, out / f.name)
        except OSError as exc:
            raise ConfigError(f"--out {out}: cannot write the report there ({exc.strerror or exc})") from None
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return [out / f.name for f in written]


def _anonymous_note(trials) -> str:
    n = int(trials["participant"].isna().sum())
    return f" {n} trials have no participant id: each counts as a participant of its own." if n else ""


def plot(result: dict, out_dir: Path) -> list[Path]:
    """Bar charts (mean ± sd over participants) of duration and accuracy per scenario and age group."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    means = result["means"]
    scenarios = sorted(means["scenario"].unique())
    groups = [g for g in _groups(means) if _in_group(means, g).any()]  # the bars of groups with data
    files = []
    for measure, label, name in (("duration_s", "interaction duration (s)", "duration.png"),
                                 ("accuracy_pct", "interaction accuracy (%)", "accuracy.png")):
        methods = sorted(means["method"].unique())
        fig, axes = plt.subplots(1, len(methods), figsize=(3.2 + 2.2 * len(scenarios) * len(methods), 3.6),
                                 squeeze=False)
        for ax, method in zip(axes[0], methods):
            d = means[means["method"] == method]
            width = 0.8 / len(groups)
            x = np.arange(len(scenarios))
            for k, g in enumerate(groups):
                vals = [d[_in_group(d, g) & (d["scenario"] == s)][measure].dropna() for s in scenarios]
                m = [v.mean() if len(v) else np.nan for v in vals]
                sd = [v.std(ddof=1) if len(v) > 1 else 0.0 for v in vals]
                ax.bar(x + (k - (len(groups) - 1) / 2) * width, m, width, yerr=sd, capsize=3,
                       label=NO_GROUP if g is None else f"{g} {AGE_GROUPS[g][0]}–{AGE_GROUPS[g][1]}")
            ax.set_xticks(x, scenarios)
            ax.set_ylabel(label)
            ax.set_title(method)
            if measure == "accuracy_pct":
                ax.set_ylim(0, 105)
        axes[0][-1].legend(title="age group", fontsize=8)
        fig.tight_layout()
        p = out_dir / name
        fig.savefig(p, dpi=110)
        plt.close(fig)
        files.append(p)
    return files
