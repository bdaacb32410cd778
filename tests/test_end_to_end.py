"""The whole chain in the simulated cell: rendered RGB-D → segmentation → Γ → pointing → intent →
plan → cross-check → simulated UR5 → success judged from the simulator's state."""

import json

import pytest

from nvp_hri.app.demo import DemoSession
from nvp_hri.cli import main
from nvp_hri.sim.scenarios import load_scenarios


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
    code = main(["demo", "--scenario", "S1", "home", "--seed", "2", "--out", str(tmp_path / "img"), "--json", str(out)])
    records = json.loads(out.read_text())
    assert code == 0, records
    assert {r["scenario"] for r in records} == {"S1", "home"}
    s1 = next(r for r in records if r["scenario"] == "S1")
    assert s1["images"] and (tmp_path / "img").exists()
    assert s1["latency_ms"]["finish_to_first_command"] < 1000


def test_multistep_task_keeps_track_of_what_the_arm_holds(session):
    """Three command sequences: pour cup A into the bowl, put A on the plate, pour cup C. Between
    them the scene is perceived again with the arm (and what it holds) filtered out."""
    rec = session.run(load_scenarios()["pour_muesli_and_add_milk"], 0)
    assert rec.success, rec.failure
    assert len(rec.executions) == 3 and rec.target_correct and len(rec.targets) == 5
    assert [c["ok"] for c in rec.criteria] == [True, True, True]


def test_stop_word_wins_and_nothing_is_picked(session):
    rec = session.run(load_scenarios()["stop"], 0)
    assert rec.success, rec.failure
    assert rec.stops == 1 and "Stopping." in rec.prompts
    assert not [e for ex in rec.executions for e in ex["events"] if e["type"] == "grasp"]


def test_operator_watching_the_feedback_fixes_a_wrong_highlight():
    """With the paper's ray (right forearm, point-to-line, majority) and an operator who aims the
    forearm, seed 7's first gesture highlights the wrong object. Watching the screen, the operator
    re-aims; without it, the wrong object is picked."""
    from dataclasses import replace

    from nvp_hri.app.demo import DemoConfig
    from nvp_hri.posture.pointing import TrackerConfig
    from nvp_hri.sim.operator import OperatorConfig

    s1 = load_scenarios()["S1"]
    config = DemoConfig(tracker=TrackerConfig.paper(), operator=OperatorConfig(aim_line="forearm"))
    watching = DemoSession(config).run(s1, 7)
    assert watching.corrections >= 1 and watching.target_correct and watching.success
    blind = DemoSession(replace(config, operator=replace(config.operator, uses_feedback=False))).run(s1, 7)
    assert blind.corrections == 0 and not blind.target_correct and not blind.success


@pytest.mark.parametrize("margin, answered", [(3.0, True), (4.0, False)])
def test_a_question_is_answered_by_pointing_again_and_the_sequence_goes_on(margin, answered):
    """Seed 1's cup stands in line with two other objects from the operator's seat: with a wide
    ambiguity margin the approval gets "which one?"; each question is answered by pointing again
    (away from the other candidate) and saying 'confirm' again, and nothing is locked in between.
    At 3° the second answer settles it and the run succeeds; at 4° no pointing settles it and the
    operator gives up after ``max_corrections`` questions, with nothing moved. (The eye → fingertip
    ray alone, the ray these margins were found on.)"""
    from nvp_hri.app.demo import DemoConfig
    from nvp_hri.posture.pointing import TrackerConfig

    events = []
    config = DemoConfig(tracker=TrackerConfig(ray="eye_index", ambiguity_margin=margin))
    rec = DemoSession(config, observers=[events.append]).run(load_scenarios()["S2"], 1)
    asked = [k for k, e in enumerate(events) if e.kind == "ambiguous"]
    assert asked and rec.corrections >= len(asked)
    assert len(asked) <= config.operator.max_corrections + 1
    for k in asked:  # after each question: no approval until the next 'confirm', which does come
        following = events[k + 1:]
        again = next(j for j, e in enumerate(following) if e.kind == "utterance" and e.data["text"] == "confirm")
        assert not any(e.kind == "approval" for e in following[:again])
    completed = any(e.kind == "intent" for e in events)
    if answered:
        assert completed and rec.success and rec.target_correct, rec.failure
    else:
        assert not completed and len(asked) == config.operator.max_corrections + 1
        assert not any(e.kind == "execution_start" for e in events)


def test_which_one_answered_by_voice_locks_the_named_object_through_the_loop():
    """The same question as above, answered with "number N" (the index the view shows) the moment it
    is asked: the answer locks object N with no second 'confirm', for either candidate; one of the
    two answers is what the operator meant, and only that run picks the right objects."""
    from nvp_hri.app.demo import DemoConfig
    from nvp_hri.posture.pointing import TrackerConfig

    def run(pick: int):
        events, holder = [], {}

        def answer(event):
            events.append(event)
            if event.kind == "ambiguous" and not any(e.kind == "ambiguous" for e in events[:-1]):
                holder["session"].command(f"number {event.data['candidates'][pick]}")

        holder["session"] = DemoSession(DemoConfig(tracker=TrackerConfig(ambiguity_margin=3.0)), observers=[answer])
        return holder["session"].run(load_scenarios()["S2"], 1), events

    outcomes = []
    for pick in (0, 1):
        rec, events = run(pick)
        k = next(i for i, e in enumerate(events) if e.kind == "ambiguous")
        named = events[k].data["candidates"][pick]
        following = events[k + 1:]
        heard = next(j for j, e in enumerate(following) if e.kind == "utterance" and e.data["text"].startswith("number"))
        assert following[heard].data["source"] == "button"
        approval = next(e for e in following[heard:] if e.kind == "approval")
        assert approval.data["target"] == named
        assert not any(e.kind == "utterance" and e.data["text"] == "confirm" for e in following[:heard])
        outcomes.append(rec.target_correct)
    assert sorted(outcomes) == [False, True]
