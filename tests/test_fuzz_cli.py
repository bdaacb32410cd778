"""The fuzzer over the whole command line (tests/fuzz_cli.py) on a budget that fits the suite: every
generated input either succeeds or ends in one clean ``nvp-hri ...`` error line, never a traceback,
and the API key (given to a planner whose server echoes it back) appears in no output and no file.

The long run: ``python tests/fuzz_cli.py --examples 10000`` (see its docstring)."""

from __future__ import annotations

import importlib.util

import pytest

pytest.importorskip("hypothesis")

import fuzz_cli  # noqa: E402  (tests/ is on the path, as for the other helpers here)

#: Inputs per command in the suite (a few seconds each on 2 cores). The commands that run the
#: simulated cell or a benchmark take seconds per valid input: they are fuzzed by the long run only.
BUDGET = {"parse": 40, "target": 40, "plan": 20, "check": 15, "study prune": 30, "study analyze": 6, "listen": 20,
          "plan --planner openai": 20}
#: Commands the fuzzer drives in more than one way (a variant with an LLM server that leaks the key).
VARIANTS = {"plan --planner openai"}
SLOW = {name for name, c in fuzz_cli.COMMANDS.items() if c.slow}


def test_every_command_of_the_parser_has_a_generator():
    assert set(fuzz_cli.parser_commands()) == set(fuzz_cli.COMMANDS) - VARIANTS
    assert set(BUDGET) | SLOW == set(fuzz_cli.COMMANDS) and not set(BUDGET) & SLOW


@pytest.mark.parametrize("name", sorted(BUDGET))
def test_generated_inputs_succeed_or_end_in_one_clean_error_line(name):
    if name == "plan --planner openai" and importlib.util.find_spec("openai") is None:
        pytest.skip("the openai planner is the llm extra: pip install 'nvp-hri[llm]'")
    tally = fuzz_cli.fuzz(fuzz_cli.COMMANDS[name], BUDGET[name], raise_on_failure=True, seed=0)
    counts = tally.counts
    assert counts["failure"] == 0 and counts["tried"] >= BUDGET[name] // 2
    assert counts["clean_error"] > 0  # the generator reaches the error paths


def _valid_files(box):
    return {"scene": box.write("scene.json", fuzz_cli.json.dumps(fuzz_cli.SCENE).encode()),
            "skel": box.write("skel.json", fuzz_cli.json.dumps(fuzz_cli.SKELETON).encode()),
            "intent": box.write("intent.json", fuzz_cli.json.dumps(fuzz_cli.INTENT).encode()),
            "plan": box.write("plan.json", fuzz_cli.json.dumps(fuzz_cli.PLAN).encode()),
            "record": box.write("r.jsonl", "".join(fuzz_cli.json.dumps(d) + "\n" for d in fuzz_cli.RECORD).encode()),
            "text": box.write("t.txt", fuzz_cli.TIMED_TEXT.encode()),
            "cell": box.write("cell.toml", fuzz_cli.toml_text(fuzz_cli.CELLS["cell-sim.toml"]).encode())}


def test_the_documents_the_mutations_start_from_are_valid(tmp_path, monkeypatch):
    """Unmutated, every base document succeeds: the fuzzer explores around valid inputs, not only junk."""
    monkeypatch.chdir(tmp_path)
    f = _valid_files(fuzz_cli.Box(tmp_path))
    runs = [["parse", *fuzz_cli.PHRASES[:5]],
            ["target", "--scene", f["scene"], "--skeleton", f["skel"], "--ray", "eye_index", "--arm", "auto"],
            ["plan", "--scene", f["scene"], "--intent", f["intent"]],
            ["check", "--scene", f["scene"], "--plan", f["plan"], "--config", f["cell"]],
            ["study", "prune", f["record"], "--older-than-days", "1e308"],
            ["listen", "--text", f["text"]]]
    if importlib.util.find_spec("pandas") and importlib.util.find_spec("statsmodels"):
        runs.append(["study", "analyze", f["record"], "--out", "report"])
    for argv in runs:
        outcome = fuzz_cli.run_one(argv, 60.0)
        assert outcome.kind == "success", (argv, outcome)


def test_the_judge_tells_a_clean_error_from_a_traceback(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert fuzz_cli.run_one(["target", "--scene", "missing.json", "--skeleton", "x"], 10).kind == "clean_error"
    assert fuzz_cli.run_one(["target", "--margin"], 10).kind == "clean_error"  # argparse's own error line

    import nvp_hri.cli as cli

    def broken(args):
        raise ZeroDivisionError("boom")

    real = cli.build_parser

    def parser_with_a_broken_parse():
        p = real()
        sub = next(a for a in p._actions if a.__class__.__name__ == "_SubParsersAction")
        sub.choices["parse"].set_defaults(func=broken)
        return p

    monkeypatch.setattr(cli, "build_parser", parser_with_a_broken_parse)
    outcome = fuzz_cli.run_one(["parse", "stop"], 10)
    assert outcome.kind == "failure" and "ZeroDivisionError" in outcome.why
