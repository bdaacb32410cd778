"""The safety bench section: random plans checked then executed in the simulated cell, the cost of a
13-step check, and its scaling with obstacles — run small, through the section's own ``run``."""

from __future__ import annotations

import argparse
import json

import pytest

pytest.importorskip("pybullet")
pytest.importorskip("ur_analytic_ik")

from nvp_hri.bench import safety as bench  # noqa: E402


def _args(*argv: str) -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    bench.add_arguments(parser)
    return parser.parse_args(list(argv))


def test_defaults_and_registration():
    from nvp_hri.bench import SECTIONS

    assert "safety" in SECTIONS
    a = _args()
    assert (a.safety_plans, a.safety_repeat, a.safety_obstacles) == (200, 20, [10, 100, 1000])
    assert "min" in bench.HELP  # says how long it takes


def test_safety_section_small(capsys):
    # Seed 6, 8 plans in one cell: some pass (and are executed), some are refused.
    out = bench.run(_args("--safety-plans", "8", "--safety-seed", "6", "--safety-plans-per-cell", "8",
                          "--safety-repeat", "2",
                          "--safety-rounds", "1", "--safety-obstacles", "10"))
    json.dumps(out)  # JSON-able for --json
    r = out["random_plans"]
    for key in ("plans", "skipped", "passed", "refused_collision", "refused_problem", "refused_unreachable",
                "contacts_among_passed", "false_alarms", "false_alarm_rate", "false_alarms_per_100_plans",
                "misses_inside_refused", "setup_contacts"):
        assert key in r
    assert r["plans"] == 8
    assert r["skipped"] + r["passed"] + r["refused_collision"] + r["refused_problem"] + r["refused_unreachable"] == 8
    assert r["passed"] >= 1
    assert r["refused_collision"] + r["refused_problem"] + r["refused_unreachable"] >= 1
    assert r["contacts_among_passed"] == 0, r["contacts"]
    assert r["setup_contacts"] == 0
    assert r["misses_inside_refused"] == 0, r["misses"]
    c = out["cost"]
    assert c["plan_steps"] == 13 and c["verdict_ok"]
    for key in ("warm_same_scene", "warm_new_scene", "boxes_only"):
        t = c[key]
        assert t["median_ms"] > 0 and t["p90_ms"] >= t["median_ms"] * 0.999
        assert set(t["split_median_ms"]) == {"boxes", "kinematics", "arm"}
        assert t["range_ms"][0] <= t["range_ms"][1]
    assert c["cold"]["arm_model_build_ms"] > 0 and c["cold"]["first_check_ms"] > 0
    row = c["scaling"]["10"]
    assert row["obstacles"] == 10 and row["whole_arm"]["median_ms"] > 0 and row["boxes_only"]["median_ms"] > 0
    printed = capsys.readouterr().out
    assert "contacts among passed" in printed and "false alarms" in printed


def test_replay_is_independent_of_the_plans_before():
    # The cell is re-staged before every plan: plan 3 alone gives what it gave inside the run.
    stage = bench._Stage(0)
    try:
        from nvp_hri.safety.crosscheck import CrossCheckConfig

        check = CrossCheckConfig()
        first = [bench.run_one(stage, 0, k, check) for k in range(4)][-1]
    finally:
        stage.close()
    again = bench.replay(0, 3, per_cell=8)
    assert again["outcome"] == first["outcome"]
    assert again.get("verdict") == first.get("verdict")


# -- holes the bench found: plans the check passes that end in a protective stop ----------------------
def _pick_plan(scene, index: int, yaw_offset: float = 0.0, place_below: float | None = None):
    """Pick object ``index`` of the ground-truth Γ (vertical descent, grasp, lift) and, with
    ``place_below``, put it down on the table at (0.25, -0.06) with its box that far (m) below the top."""
    from nvp_hri.actions import Grasp, Move, Plan, Release
    from nvp_hri.planning.grammar import grasp_yaw

    o = scene.get(index)
    lo, hi, c = o.box_min, o.box_max, o.box_center
    yaw, axis = grasp_yaw(o, False, scene.gripper_max_opening)
    yaw += yaw_offset
    gz = max(hi[2] - min(0.03, 0.5 * (hi[2] - lo[2])), 0.034)
    steps = [Move((c[0], c[1], hi[2] + 0.1), yaw, 0.0), Move((c[0], c[1], gz), yaw, 0.0),
             Grasp(index, min(float(o.size[axis]) + 0.01, scene.gripper_max_opening)), Move((c[0], c[1], 0.25), yaw, 0.0)]
    if place_below is not None:
        z = gz - lo[2] - place_below
        steps += [Move((0.25, -0.06, 0.25), yaw, 0.0), Move((0.25, -0.06, z), yaw, 0.0), Release(),
                  Move((0.25, -0.06, 0.25), yaw, 0.0)]
    return Plan(tuple(steps), 0.25)


def _passes_and_runs_clean(plan, stage) -> tuple[bool, list]:
    from nvp_hri.safety.crosscheck import CrossCheckConfig, approve, cross_check

    stage.restore()
    s = stage.robot.state()
    v = cross_check(plan, stage.scene, s.tcp, CrossCheckConfig(), s.yaw_deg, start_tilt_deg=s.tilt_deg,
                    start_quat=s.quat, held=s.held, start_joints=s.joints)
    if not v.ok:
        return False, []
    result = stage.robot.execute(approve(plan, v, stage.scene))
    return True, [e for e in result.events if e["type"] == "contact"]


@pytest.fixture(scope="module")
def cell0():
    stage = bench._Stage(0)  # blue cup = Γ 4 (graspable), the table free around (0.25, -0.06)
    yield stage
    stage.close()


def test_placing_exactly_on_the_table_passes_and_runs_clean(cell0):
    passed, contacts = _passes_and_runs_clean(_pick_plan(cell0.scene, 4, place_below=0.0), cell0)
    assert passed and not contacts


def test_held_object_pressed_into_the_table_is_refused(cell0):
    passed, contacts = _passes_and_runs_clean(_pick_plan(cell0.scene, 4, place_below=0.003), cell0)
    assert not passed  # the check refuses it (run anyway, it would touch: see the bench)


def test_grasp_across_a_diagonal_is_refused(cell0):
    passed, contacts = _passes_and_runs_clean(_pick_plan(cell0.scene, 4, yaw_offset=45.0), cell0)
    assert not passed  # the check refuses it (run anyway, it would touch: see the bench)
