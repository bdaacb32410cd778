"""The whole chain in the simulated cell: rendered RGB-D → segmentation → Γ → pointing → intent →
plan → cross-check → simulated UR5 → success judged from the simulator's state."""

import json

import pytest

from nvp_hri.app.scenarios import load_scenarios
from nvp_hri.app.session import DemoSession
from nvp_hri.cli import main


@pytest.fixture(scope="module")
def session():
    return DemoSession()


@pytest.mark.parametrize("name, seed", [("S2", 1), ("S3", 2)])
def test_paper_scenarios_succeed(session, name, seed):
    rec = session.run(load_scenarios()[name], seed)
    assert rec.success, rec.failure
    assert rec.target_correct and len(rec.targets) == 2
    assert all(a[-1]["ok"] for a in rec.attempts)
    assert not [e for ex in rec.executions for e in ex["events"] if e["type"] == "contact"]
    assert rec.perception["mean_iou"] > 0.8


def test_demo_cli_writes_records_and_images(tmp_path):
    out = tmp_path / "runs.json"
    code = main(["demo", "--scenario", "S1", "home", "--seed", "1", "--out", str(tmp_path / "img"), "--json", str(out)])
    records = json.loads(out.read_text())
    assert code == 0, records
    assert {r["scenario"] for r in records} == {"S1", "home"}
    s1 = next(r for r in records if r["scenario"] == "S1")
    assert s1["images"] and (tmp_path / "img").exists()
    assert s1["latency_ms"]["finish_to_first_command"] < 1000
