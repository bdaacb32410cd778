"""Interaction records and the study statistics."""

import json
from datetime import UTC, datetime, timedelta

import numpy as np
import pytest

from nvp_hri.app.events import Event
from nvp_hri.cli import main
from nvp_hri.errors import ConfigError, InputFileError
from nvp_hri.study.records import InteractionRecorder, Participant, prune_records, read_lines, read_sessions

pd = pytest.importorskip("pandas")
sm = pytest.importorskip("statsmodels.api")


def test_statsmodels_anova_matches_the_nist_certified_longley_results():
    # NIST Statistical Reference Datasets, "Longley" (linear regression, higher difficulty),
    # certified ANOVA table: regression SS 184172401.944494 (df 6), residual SS 836424.055505915
    # (df 9), F 330.285339234588, R² 0.995479004577296, B0 -3482258.63459582.
    # https://www.itl.nist.gov/div898/strd/lls/data/Longley.shtml — the data set statsmodels ships.
    data = sm.datasets.longley.load_pandas()
    fit = sm.OLS(data.endog, sm.add_constant(data.exog)).fit()
    assert (fit.df_model, fit.df_resid) == (6, 9)
    assert fit.ess == pytest.approx(184172401.944494, rel=1e-9)
    assert fit.ssr == pytest.approx(836424.055505915, rel=1e-9)
    assert fit.fvalue == pytest.approx(330.285339234588, rel=1e-9)
    assert fit.rsquared == pytest.approx(0.995479004577296, rel=1e-12)
    assert fit.params.iloc[0] == pytest.approx(-3482258.63459582, rel=1e-8)


def _design(age_effect, seed=0, n=24):
    """Participant means in the paper's design: 3 age groups × 4 method orders, n participants."""
    rng = np.random.default_rng(seed)
    rows = []
    for i in range(n):
        g = "YMO"[i % 3]
        order = (i // 3) % 4 + 1
        rows.append({"participant": f"P{i}", "age_group": g, "method_order": order, "method": "NVP-HRI",
                     "scenario": "S1", "duration_s": 2.0 + age_effect["YMO".index(g)] + rng.normal(0, 0.2)})
    return pd.DataFrame(rows)


def test_two_way_anova_is_the_type_ii_model_comparison_and_tukey_agrees_with_scipy():
    from scipy import stats

    from nvp_hri.study.analysis import tukey_age, two_way_anova

    d = _design([0.0, 0.1, 0.6])
    res = two_way_anova(d, "duration_s")
    # By hand: SS(age | order) = RSS(order only) - RSS(age + order), F = (SS / 2) / (RSS / 18).
    y = d["duration_s"].to_numpy()
    dummies = lambda col: pd.get_dummies(d[col].astype(str), drop_first=True).to_numpy(float)  # noqa: E731
    one = np.ones((len(d), 1))

    def rss(*blocks):
        X = np.hstack([one, *blocks])
        beta, *_ = np.linalg.lstsq(X, y, rcond=None)
        return float(np.sum((y - X @ beta) ** 2))

    full = rss(dummies("age_group"), dummies("method_order"))
    for factor, other, k in (("age_group", "method_order", 2), ("method_order", "age_group", 3)):
        F = ((rss(dummies(other)) - full) / k) / (full / 18)
        assert res[factor][:3] == (pytest.approx(F, rel=1e-9), k, 18)
        assert res[factor][3] == pytest.approx(stats.f.sf(F, k, 18), rel=1e-9)
    assert res["age_group"][3] < 0.001 and res["method_order"][3] > 0.05

    post = tukey_age(d, "duration_s")
    groups = {g: d[d["age_group"] == g]["duration_s"].to_numpy() for g in ("M", "O", "Y")}
    ref = stats.tukey_hsd(groups["M"], groups["O"], groups["Y"])
    assert list(post) == ["M vs O", "M vs Y", "O vs Y"]
    for (a, b), (i, j) in zip([("M", "O"), ("M", "Y"), ("O", "Y")], [(0, 1), (0, 2), (1, 2)]):
        assert post[f"{a} vs {b}"][0] == pytest.approx(ref.pvalue[i, j], abs=2e-3)
    assert post["M vs O"][1] and post["O vs Y"][1] and not post["M vs Y"][1]


def _write_session(rec, scenario, duration, correct, t0=0.0):
    rec(Event("run_start", 0.0, {"scenario": scenario, "seed": 0}))
    rec(Event("frame", 0.1, {"target": 3}, {"skeleton": object()}))  # per-frame: never written
    rec(Event("utterance", 0.5, {"text": "pick this", "t_start": t0, "t_end": 0.5}))
    rec(Event("intent", duration, {"intent": {"steps": []}}))
    rec(Event("run_end", duration + 1, {"success": correct, "interaction_s": duration, "target_correct": correct,
                                        "latency_ms": {"segmentation": 20.0}}))


def test_records_hold_what_happened_and_nothing_else_unless_asked(tmp_path):
    from nvp_hri.perception.frame import RGBDFrame
    from nvp_hri.sim.cell import CellConfig

    path = tmp_path / "r.jsonl"
    rec = InteractionRecorder(path, Participant("P7", "O", method_order=2))
    cfg = CellConfig()
    frame = RGBDFrame(np.zeros((cfg.intrinsics.height, cfg.intrinsics.width, 3), np.uint8),
                      np.ones((cfg.intrinsics.height, cfg.intrinsics.width), np.float32), cfg.intrinsics, cfg.T_base_cam)
    rec(Event("scene", 0.0, {"gamma": []}, {"frame": frame}))
    _write_session(rec, "S2", 3.5, True)
    lines = read_lines(path)
    assert [d["kind"] for d in lines] == ["scene", "run_start", "utterance", "intent", "run_end"]
    assert not (tmp_path / "r_media").exists() and all("image" not in d for d in lines)
    start = next(d for d in lines if d["kind"] == "run_start")
    assert start["participant"] == {"id": "P7", "age_group": "O", "method": "NVP-HRI", "method_order": 2}
    sessions, notes = read_sessions([path])
    assert len(sessions) == 1 and sessions[0].duration_s == 3.5 and sessions[0].correct is True
    assert len(notes) == 1 and "run_start" in notes[0]  # the scene line before run_start is its own session

    with_images = InteractionRecorder(tmp_path / "m.jsonl", media=("images",))
    with_images(Event("run_start", 0.0, {}))
    with_images(Event("scene", 0.0, {"gamma": []}, {"frame": frame}))
    scene_line = read_lines(tmp_path / "m.jsonl")[1]
    assert (tmp_path / "m_media" / scene_line["image"]).is_file()

    with pytest.raises(ConfigError, match="does not exist"):
        InteractionRecorder(tmp_path / "nowhere" / "r.jsonl")
    with pytest.raises(ConfigError, match="age_group"):
        Participant("P1", "old")
    bad = tmp_path / "bad.jsonl"
    bad.write_text(path.read_text() + "{not json\n")
    with pytest.raises(InputFileError, match=r"bad.jsonl:\d+: not a JSON line"):
        read_lines(bad)


def test_prune_drops_only_old_sessions_and_only_when_asked(tmp_path):
    path = tmp_path / "r.jsonl"
    rec = InteractionRecorder(path, Participant("P1", "Y", method_order=1))
    for _ in range(3):
        _write_session(rec, "S1", 2.0, True)
    lines = read_lines(path)
    first = lines[0]["session"]
    old = (datetime.now(UTC) - timedelta(days=40)).isoformat(timespec="seconds")
    path.write_text("".join(json.dumps({**d, "wall": old} if d["session"] == first and d["kind"] == "run_start"
                                       else d) + "\n" for d in lines))
    assert prune_records(path, 30) == 1
    left = read_lines(path)
    assert first not in {d["session"] for d in left} and len({d["session"] for d in left}) == 2
    assert prune_records(path, 30) == 0
    assert main(["study", "prune", str(path), "--older-than-days", "0"]) == 0
    assert read_lines(path) == []


def test_analyze_gives_the_papers_tables_and_plots(tmp_path, capsys):
    path = tmp_path / "study.jsonl"
    rng = np.random.default_rng(1)
    for i in range(24):
        g, order = "YMO"[i % 3], (i // 3) % 4 + 1
        rec = InteractionRecorder(path, Participant(f"P{i:02d}", g, method_order=order))
        for scenario, base in (("S1", 2.2), ("S2", 4.0)):
            for _ in range(2):
                _write_session(rec, scenario, base + (0.8 if g == "O" else 0.0) + rng.normal(0, 0.15),
                               bool(rng.random() < 0.9))
    out = tmp_path / "report"
    assert main(["study", "analyze", str(path), "--out", str(out)]) == 0
    md = (out / "report.md").read_text()
    assert "F(2, 18)" in md and "F(3, 18)" in md and "M vs O P_adj" in md
    for name in ("duration.csv", "duration_anova.csv", "accuracy.csv", "accuracy_anova.csv", "trials.csv"):
        assert (out / name).is_file()
    anova = pd.read_csv(out / "duration_anova.csv")
    assert list(anova["Scenario"]) == ["S1", "S2"]
    age_p = anova.iloc[:, 3].astype(str)
    assert all(p in ("0.000*",) or float(p) < 0.05 for p in age_p)  # O is slower: detected
    assert list(anova["reject.1"]) == [False, False]  # M vs Y: same profile, no difference
    desc = pd.read_csv(out / "duration.csv")
    assert desc.columns[1:].tolist() == ["Y S1", "Y S2", "M S1", "M S2", "O S1", "O S2"]
    for png in ("duration.png", "accuracy.png"):
        assert (out / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "Two-way ANOVA" in capsys.readouterr().out

    assert main(["study", "analyze", str(tmp_path / "missing.jsonl")]) == 2


def test_too_few_participants_are_reported_not_computed(tmp_path):
    from nvp_hri.study.analysis import analyze

    path = tmp_path / "r.jsonl"
    for i in range(3):
        _write_session(InteractionRecorder(path, Participant(f"P{i}", "YMO"[i], method_order=1)), "S1", 2.0 + i, True)
    sessions, _ = read_sessions([path])
    tests = analyze(sessions)["tests"]
    dur = next(t for t in tests if t.measure == "duration_s")
    assert dur.age_F is None and "Tukey" in dur.note


def test_simulated_participants_run_through_the_session_into_records(tmp_path):
    path = tmp_path / "sim.jsonl"
    assert main(["study", "simulate", "--participants", "3", "--scenario", "S1", "--record", str(path)]) == 0
    sessions, notes = read_sessions([path])
    assert not notes and len(sessions) == 3
    assert [s.age_group for s in sessions] == ["Y", "M", "O"]
    assert all(s.scenario == "S1" and s.duration_s > 1.0 and s.correct is not None for s in sessions)
    lines = read_lines(path)
    kinds = {d["kind"] for d in lines}
    assert {"run_start", "scene", "target", "utterance", "approval", "intent", "plan", "execution", "run_end"} <= kinds
    utt = [d for d in lines if d["kind"] == "utterance"]
    assert all(0 <= d["t_start"] <= d["t_end"] for d in utt)
    # Slower speakers: every utterance of the older participant lasts longer than the younger one's.
    by_session = {}
    for d in utt:
        by_session.setdefault(d["session"], []).append(d["t_end"] - d["t_start"])
    first, _, last = by_session.values()
    assert sum(last) > sum(first)
    end = [d for d in lines if d["kind"] == "run_end"]
    assert all({"segmentation", "plan_check_reach", "finish_to_first_command"} <= set(d["latency_ms"]) for d in end)
    plan = next(d for d in lines if d["kind"] == "plan")
    assert plan["ok"] and plan["attempts"][-1]["ok"]


def test_a_participants_aiming_profile_is_kept_over_their_runs(monkeypatch, tmp_path):
    """One participant is one person: the targets confirmed in their earlier runs are evidence of how
    they aim in the later ones (the adapted margin and offsets need them); a session without a
    profile meets a new operator every run."""
    from nvp_hri.app import demo as D
    from nvp_hri.app.participants import simulate_study
    from nvp_hri.posture.pointing import AimProfile
    from nvp_hri.sim.scenarios import load_scenarios

    s1 = load_scenarios()["S1"]
    profile = AimProfile()
    events = []
    session = D.DemoSession(aim_profile=profile, observers=[events.append])
    assert session.run(s1, 3).success and profile.confirmed == 1
    assert session.run(s1, 4).success and profile.confirmed == 2  # the same person, one more target
    # Each run tells the view and the records how the tracker reads this person, at its start and
    # after the command that confirmed a target.
    aims = [e.data for e in events if e.kind == "aim"]
    assert [a["confirmed"] for a in aims] == [0, 1, 1, 2]
    assert aims[0]["text"].startswith("a new operator") and aims[1]["text"].startswith("aims along eye → fingertip")
    assert all(a["margin_deg"] == 1.5 for a in aims)  # 3° only after 4 targets
    fresh = D.DemoSession()
    assert fresh.run(s1, 3).success and fresh.aim_profile is None
    kept = []
    real = D.DemoSession

    def spy(*args, **kwargs):
        kept.append(kwargs.get("aim_profile"))
        return real(*args, **kwargs)

    monkeypatch.setattr("nvp_hri.app.demo.DemoSession", spy)
    simulate_study(tmp_path / "study.jsonl", n_participants=2, scenarios=("home",))
    assert len(kept) == 2 and all(isinstance(p, AimProfile) for p in kept) and kept[0] is not kept[1]


def test_demo_writes_a_record_only_when_asked(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    path = tmp_path / "demo.jsonl"
    assert main(["demo", "--scenario", "home", "--out", "", "--record", str(path), "--participant", "P3",
                 "--age-group", "M", "--method-order", "2"]) == 0
    sessions, _ = read_sessions([path])
    assert [(s.scenario, s.participant, s.age_group, s.method_order) for s in sessions] == [("home", "P3", "M", 2)]
    assert list(tmp_path.iterdir()) == [path]  # nothing else written: no images, no media folder
    assert main(["demo", "--scenario", "home", "--out", "", "--age-group", "M"]) == 2


def test_prune_also_deletes_the_media_of_the_sessions_it_drops(tmp_path):
    from nvp_hri.perception.frame import RGBDFrame
    from nvp_hri.sim.cell import CellConfig

    cfg = CellConfig()
    h, w = cfg.intrinsics.height, cfg.intrinsics.width
    frame = RGBDFrame(np.zeros((h, w, 3), np.uint8), np.ones((h, w), np.float32), cfg.intrinsics, cfg.T_base_cam)
    path = tmp_path / "r.jsonl"
    rec = InteractionRecorder(path, media=("images",))
    rec(Event("run_start", 0.0, {"scenario": "S1"}))
    rec(Event("scene", 0.0, {"gamma": []}, {"frame": frame}))
    rec(Event("run_end", 1.0, {"interaction_s": 1.0}))
    image = tmp_path / "r_media" / read_lines(path)[1]["image"]
    assert image.is_file()
    assert prune_records(path, 1.0) == 0 and image.is_file()  # recent: kept
    assert prune_records(path, 0.0, now=datetime.now(UTC) + timedelta(seconds=5)) == 1
    assert not image.exists() and read_lines(path) == []
    with pytest.raises(ConfigError):
        prune_records(path, -1)


def _anonymous_records(path, durations=((2.0, 3.0), (4.0, 6.0))):
    """Records as `nvp-hri demo --record` writes them without --participant: no participant at all."""
    rec = InteractionRecorder(path)
    for scenario, values in zip(("S1", "S2"), durations):
        for k, duration in enumerate(values):
            _write_session(rec, scenario, duration, k == 0)


def _one_line_error(err: str, *needles: str) -> None:
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    for needle in needles:
        assert needle in lines[0], (needle, lines[0])


def test_analyze_records_without_participants_gives_the_whole_report(tmp_path, capsys):
    from nvp_hri.study.analysis import REPORT_FILES

    path = tmp_path / "demo.jsonl"
    _anonymous_records(path)
    out = tmp_path / "report"
    assert main(["study", "analyze", str(path), "--out", str(out)]) == 0
    assert sorted(p.name for p in out.iterdir()) == sorted(REPORT_FILES)  # nothing else, nothing missing
    desc = pd.read_csv(out / "duration.csv")
    # Each anonymous trial is its own participant: mean ± sd over the two trials of each scenario.
    assert desc["(no age group) S1"].tolist() == ["2.50 ± 0.71"] and desc["(no age group) S2"].tolist() == ["5.00 ± 1.41"]
    acc = pd.read_csv(out / "accuracy.csv")
    assert acc["(no age group) S1"].tolist() == ["50.0 ± 70.7"]
    trials = pd.read_csv(out / "trials.csv")
    assert len(trials) == 4 and trials["participant"].isna().all()
    assert "4 trials have no participant id" in (out / "report.md").read_text()
    capsys.readouterr()


def test_analyze_checks_out_and_every_record_before_writing_anything(tmp_path, capsys, monkeypatch):
    path = tmp_path / "r.jsonl"
    _anonymous_records(path)
    taken = tmp_path / "taken"
    taken.write_text("mine")
    assert main(["study", "analyze", str(path), "--out", str(taken)]) == 2
    _one_line_error(capsys.readouterr().err, "taken", "not a folder")
    assert taken.read_text() == "mine"

    lines = path.read_text().splitlines()
    n_end = next(i for i, raw in enumerate(lines, 1) if '"run_end"' in raw)
    for field, value in (("interaction_s", "fast"), ("interaction_s", -1.0), ("target_correct", 3),
                         ("success", [])):
        bad = tmp_path / "bad.jsonl"
        bad.write_text("\n".join(json.dumps({**json.loads(raw), field: value}) if i == n_end else raw
                                 for i, raw in enumerate(lines, 1)) + "\n")
        out = tmp_path / "never"
        assert main(["study", "analyze", str(bad), "--out", str(out)]) == 2
        _one_line_error(capsys.readouterr().err, f"bad.jsonl:{n_end}: run_end.{field}")
        assert not out.exists()

    # A failure while the plots are drawn leaves no half-written report (no CSVs without plots).
    import nvp_hri.study.analysis as analysis

    def broken(result, out_dir):
        raise RuntimeError("plotting failed")

    monkeypatch.setattr(analysis, "plot", broken)
    out = tmp_path / "half"
    with pytest.raises(RuntimeError, match="plotting failed"):
        main(["study", "analyze", str(path), "--out", str(out)])
    assert not out.exists() and [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []


def test_a_line_cut_short_by_a_crash_is_skipped_other_bad_lines_are_errors(tmp_path, capsys):
    path = tmp_path / "r.jsonl"
    _anonymous_records(path)
    whole = path.read_text()
    n = whole.count("\n")
    path.write_text(whole + '{"format":"nvp-hri-record/1","session":"ab')  # the recorder died mid-line
    out = tmp_path / "rep"
    assert main(["study", "analyze", str(path), "--out", str(out)]) == 0
    err = capsys.readouterr().err
    assert f"r.jsonl:{n + 1}: the last line is cut short" in err and "Traceback" not in err
    assert len(pd.read_csv(out / "trials.csv")) == 4

    assert main(["study", "prune", str(path), "--older-than-days", "0"]) == 0
    captured = capsys.readouterr()
    assert f"r.jsonl:{n + 1}: the last line is cut short" in captured.err
    assert json.loads(captured.out) == {"dropped_sessions": {str(path): 4}} and read_lines(path) == []

    lines = whole.splitlines()
    lines[2] = lines[2][:-5]  # a bad line that is not the last one: an error naming file:line
    path.write_text("\n".join(lines) + "\n")
    for argv in (["study", "analyze", str(path), "--out", str(tmp_path / "x")],
                 ["study", "prune", str(path), "--older-than-days", "0"]):
        assert main(argv) == 2
        _one_line_error(capsys.readouterr().err, "r.jsonl:3: not a JSON line")
    assert path.read_text() == "\n".join(lines) + "\n"  # prune left it alone
    # A whole last line without its newline is kept.
    path.write_text(whole.rstrip("\n"))
    assert len(read_lines(path)) == n


@pytest.mark.parametrize("days", ["1e308", "inf", "1e9"])
def test_prune_with_a_retention_beyond_the_calendar_drops_nothing(tmp_path, capsys, days):
    path = tmp_path / "r.jsonl"
    _anonymous_records(path)
    before = path.read_text()
    assert main(["study", "prune", str(path), "--older-than-days", days]) == 0
    assert json.loads(capsys.readouterr().out) == {"dropped_sessions": {str(path): 0}}
    assert path.read_text() == before


@pytest.mark.parametrize("days", ["nan", "-1", "-inf"])
def test_prune_refuses_a_retention_that_is_not_a_number_of_days(tmp_path, capsys, days):
    path = tmp_path / "r.jsonl"
    _anonymous_records(path)
    before = path.read_text()
    assert main(["study", "prune", str(path), f"--older-than-days={days}"]) == 2
    _one_line_error(capsys.readouterr().err, "older_than_days")
    assert path.read_text() == before


def test_prune_deletes_media_only_inside_the_media_folder_and_reads_bare_times_as_utc(tmp_path):
    path = tmp_path / "r.jsonl"
    victim = tmp_path / "victim.txt"
    victim.write_text("keep me")
    old = (datetime.now(UTC) - timedelta(days=3)).replace(tzinfo=None).isoformat(timespec="seconds")
    path.write_text(json.dumps({"format": "nvp-hri-record/1", "session": "s1", "kind": "run_start", "t": 0,
                                "wall": old, "image": "../victim.txt"}) + "\n")
    assert prune_records(path, 1) == 1
    assert victim.read_text() == "keep me" and read_lines(path) == []


@pytest.mark.parametrize("participant, field", [
    ({"id": "P1", "age_group": []}, "run_start.participant.age_group"),  # found by the CLI fuzzer
    ({"id": 7}, "run_start.participant.id"),
    ({"id": "P1", "method_order": 0}, "run_start.participant.method_order"),
    ("P1", "run_start.participant"),
])
def test_wrong_types_in_run_start_are_one_line_naming_file_and_line(tmp_path, capsys, participant, field):
    path = tmp_path / "r.jsonl"
    _anonymous_records(path)
    lines = path.read_text().splitlines()
    n = next(i for i, raw in enumerate(lines, 1) if '"run_start"' in raw)
    lines[n - 1] = json.dumps({**json.loads(lines[n - 1]), "participant": participant})
    path.write_text("\n".join(lines) + "\n")
    assert main(["study", "analyze", str(path), "--out", str(tmp_path / "never")]) == 2
    _one_line_error(capsys.readouterr().err, f"r.jsonl:{n}: {field}: expected")
    assert not (tmp_path / "never").exists()


def test_a_number_no_float_can_hold_is_one_line_naming_the_field(tmp_path, capsys):
    path = tmp_path / "demo.jsonl"
    _anonymous_records(path)
    lines = path.read_text().splitlines()
    k = next(i for i, line in enumerate(lines) if '"run_end"' in line)
    d = json.loads(lines[k])
    for bad in (10**400, 1e300):  # JSON holds the first, a float cannot; the second overflowed the plots
        d["interaction_s"] = bad
        lines[k] = json.dumps(d)
        path.write_text("\n".join(lines) + "\n")
        assert main(["study", "analyze", str(path), "--out", str(tmp_path / "report")]) == 2
        _one_line_error(capsys.readouterr().err, "run_end.interaction_s", "seconds in 0..")
        assert not (tmp_path / "report").exists()


def test_simulated_participants_aim_in_both_styles_drawn_apart_from_their_other_traits():
    from nvp_hri.app.participants import participants
    from nvp_hri.sim.operator import AIM_LINES

    people = participants(24, seed=3)
    styles = [p["aim_line"] for _, p in people]
    assert set(styles) == set(AIM_LINES) and 6 <= styles.count("forearm") <= 18
    assert [p["aim_line"] for _, p in participants(24, seed=3)] == styles  # reproducible
    # The aiming draw has its own stream: the other traits are those of the same seed without it.
    import numpy as np

    rng = np.random.default_rng([3, 7])
    first_sigma = people[0][1]["sigma_deg"]
    assert first_sigma == pytest.approx(4.5 * np.exp(rng.normal(0.0, 0.08)))


def test_simulated_participants_each_have_a_systematic_aiming_offset_of_their_own():
    import numpy as np

    from nvp_hri.app.participants import AIM_BIAS_SD_DEG, participants

    people = participants(60, seed=4)
    biases = np.array([p["aim_bias_deg"] for _, p in people])
    assert biases.shape == (60, 2) and len({tuple(b) for b in biases}) == 60
    assert 0.6 * AIM_BIAS_SD_DEG < biases.std() < 1.4 * AIM_BIAS_SD_DEG
    assert [p["aim_line"] for _, p in people] == [p["aim_line"] for _, p in participants(60, seed=4)]
    # drawn from a stream of its own: the aiming styles are those the same seed drew before
    aim_rng = np.random.default_rng([4, 11])
    assert [p["aim_line"] == "eye_index" for _, p in people] == [aim_rng.uniform() < 0.5 for _ in range(60)]
