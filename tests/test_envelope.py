"""The safety envelope: every bad input refused before motion, with a reason naming it."""

import io
import json
import math

import numpy as np
import pytest

from nvp_hri.actions import Grasp, Home, Move, Plan, Pour, Release
from nvp_hri.errors import ConfigError, EnvelopeViolation
from nvp_hri.robots.base import build_robot
from nvp_hri.safety.crosscheck import CrossCheckConfig, approve, cross_check
from nvp_hri.safety.envelope import Box, Envelope, EnvelopeConfig, check_envelope, person_keep_out
from nvp_hri.scene import Scene, SceneObject

HOME = (0.22, 0.0, 0.48)
CUP = SceneObject(0, np.array([0.5, 0.1, 0.05]), np.array([0.06, 0.06, 0.10]), True, np.array([0.5, 0.1, 0.05]))
SCENE = Scene((CUP,), 0.085)
OPERATOR = {"left_shoulder": [1.08, -0.01, 0.32], "right_shoulder": [1.08, 0.37, 0.32], "nose": [1.05, 0.18, 0.45],
            "left_eye": [1.04, 0.15, 0.48], "right_eye": [1.04, 0.21, 0.48]}


def pick(width=0.08, speed=None, goal=(0.5, 0.1, 0.25)):
    """Pick the cup, lift it, put it back where it stood, retreat, go home."""
    return Plan((Move(goal, speed=speed), Move((0.5, 0.1, 0.07)), Grasp(0, width), Move((0.5, 0.1, 0.25)),
                 Move((0.5, 0.1, 0.075)), Release(), Move((0.5, 0.1, 0.25)), Home()), 0.2)


def verdict(plan, start=HOME, here=HOME, cfg=None, keep=(), reach=None):
    return check_envelope(plan, start, here, cfg or EnvelopeConfig(), HOME, keep, reach)


def test_a_good_plan_passes():
    v = verdict(pick())
    assert v.ok and not v.reasons


@pytest.mark.parametrize("plan, text", [
    (Plan((Move((0.5, math.nan, 0.25)),), 0.2), "not finite"),
    (Plan((Move((0.5, 0.1, 0.25), yaw_deg=math.inf),), 0.2), "not finite"),
    (pick(speed=0.3), "exceeds the cap 0.250"),
    (pick(width=0.12), "outside the gripper's range"),
    (pick(goal=(1.5, 0.1, 0.25)), "outside the workspace"),
    (Plan((Move((0.5, 0.1, 0.25)), Pour(0, math.nan)), 0.2), "pour angle nan"),
])
def test_bad_input_is_refused_with_a_reason(plan, text):
    v = verdict(plan)
    assert not v.ok and any(text in r for r in v.reasons), v.reasons


def test_plan_starting_far_from_the_arm_is_refused():
    v = verdict(pick(), here=(0.22, 0.05, 0.48))
    assert not v.ok and "50 mm from where the arm is" in v.reasons[0]


def test_keep_out_boxes_block_segments_not_only_waypoints():
    wall = Box((0.35, -0.5, 0.0), (0.40, 0.5, 0.6), "fixture")
    v = verdict(Plan((Move((0.5, 0.0, 0.3)),), 0.2), cfg=EnvelopeConfig(keep_out=(wall,)))
    assert not v.ok and "enters the fixture box" in v.reasons[0]


def test_the_operator_torso_and_head_are_kept_out():
    boxes = person_keep_out(OPERATOR, pad=0.15)
    assert [b.name for b in boxes] == ["operator torso", "operator head"]
    torso = boxes[0]
    assert torso.min[0] < 1.08 - 0.15 and torso.max[2] > 0.32 + 0.15 and torso.min[2] < 0.32 - 0.5
    reach_into_person = Plan((Move((0.9, 0.18, 0.35)),), 0.2)
    assert not verdict(reach_into_person, keep=boxes).ok
    handover = Plan((Move((0.72, 0.30, 0.30)),), 0.2)  # the planner's hand-over pose stays allowed
    assert verdict(handover, keep=boxes).ok


def test_the_head_box_is_the_head_behind_the_face_padded_by_person_pad():
    """The pad is the margin in front of the face (the nose), and the back of the head is covered."""
    import numpy as np

    pad = 0.15
    facing = {**OPERATOR, "nose": [1.01, 0.18, 0.45]}  # the nose 3 cm ahead of the eyes, towards the robot
    head = person_keep_out(facing, pad=pad)[1]
    nose, eyes = np.array(facing["nose"]), (np.array(facing["left_eye"]) + facing["right_eye"]) / 2
    forward = (nose - eyes) * [1, 1, 0]
    forward /= np.linalg.norm(forward)  # the operator faces -x, towards the robot
    assert forward[0] < -0.9
    front = head.min[0]
    assert nose[0] - pad - 0.005 <= front <= nose[0] - pad + 0.03  # pad ahead of the face, not pad + half a head
    assert head.max[0] >= eyes[0] + 0.08 + 0.10 + pad - 1e-9  # the back of the head, padded
    assert head.min[2] <= nose[2] - 0.10 - pad + 0.05 and head.max[2] >= eyes[2] + 0.10 + pad - 0.08
    # without a nose, or with one 1 cm behind the eyes (noise), the direction is unknown: grown on every side
    for unsure in ({k: v for k, v in facing.items() if k != "nose"}, OPERATOR):
        blind = person_keep_out(unsure, pad=pad)[1]
        assert blind.min[0] <= min(unsure["left_eye"][0], unsure.get("nose", [9])[0]) - 0.10 - pad + 1e-9
    # a face turned sideways (nose ahead of the eyes along the shoulder line): grown on every side
    turned = {**OPERATOR, "nose": [1.04, 0.24, 0.45]}
    side = person_keep_out(turned, pad=pad)[1]
    assert side.min[0] <= 1.04 - 0.10 - pad + 1e-9
    # turned 45° (within 60° of the torso's forward, as a person follows their arm): still the head ball,
    # its front the pad ahead of the nose, not the box grown on every side; at 70°, grown again
    for deg, ball in ((45.0, True), (70.0, False)):
        r = math.radians(deg)
        nose = [eyes[0] - 0.03 * math.cos(r), eyes[1] + 0.03 * math.sin(r), 0.45]
        box = person_keep_out({**OPERATOR, "nose": nose}, pad=pad)[1]
        grown = min(nose[0], OPERATOR["left_eye"][0]) - 0.10 - pad
        assert (box.min[0] > grown + 0.02) == ball, (deg, box.min[0], grown)


def test_reachability_runs_last_and_its_refusal_is_a_reason():
    calls = []

    def reach(plan):
        calls.append(plan)
        return [(1, "no IK solution at [0.5, 0.1, 0.07]")]

    assert not verdict(pick(speed=0.5), reach=reach).ok and not calls  # cheap checks first
    v = verdict(pick(), reach=reach)
    assert calls and not v.ok and v.reasons == ("step 1: unreachable: no IK solution at [0.5, 0.1, 0.07]",)


@pytest.mark.parametrize("kwargs, field", [({"max_tcp_speed": 0}, "max_tcp_speed"),
                                           ({"workspace_min": (0, 0, 1), "workspace_max": (1, 1, 0.5)}, "workspace_min"),
                                           ({"gripper_max_width": 0.5}, "gripper_max_width"),
                                           ({"start_tolerance": -1}, "start_tolerance")])
def test_bad_envelope_config_names_the_field(kwargs, field):
    with pytest.raises(ConfigError, match=field):
        EnvelopeConfig(**kwargs)


def test_every_backend_refuses_before_sending(tmp_path):
    """The dry-run robot (UR5 kinematics) refuses an unreachable target and a too-fast plan, and
    prints nothing for them; a good plan prints movel lines with timings."""
    out = io.StringIO()
    record = tmp_path / "commands.jsonl"
    with build_robot("dry-run", stream=out, record=record) as robot:
        far = Plan((Move((0.94, 0.5, 0.05)),), 0.2)  # inside the workspace box, beyond a UR5's reach
        assert "unreachable" in " ".join(cross_check(far, SCENE, robot.state().tcp).problems)  # the whole-arm check
        # ...and the robot refuses it on its own, given a verdict of the swept boxes alone.
        verdict = cross_check(far, SCENE, robot.state().tcp, CrossCheckConfig(whole_arm=False))
        with pytest.raises(EnvelopeViolation, match="unreachable"):
            robot.execute(approve(far, verdict, SCENE, robot.state().tcp))
        fast = pick(speed=0.5)
        with pytest.raises(EnvelopeViolation, match="exceeds the cap"):
            robot.execute(approve(fast, cross_check(fast, SCENE, HOME), SCENE, HOME))
        assert out.getvalue() == ""
        result = robot.execute(approve(pick(), cross_check(pick(), SCENE, HOME), SCENE, HOME))
        assert result.ok and result.steps_done == 8
        assert np.allclose(robot.state().tcp, HOME)
    lines = out.getvalue().splitlines()
    assert sum("movel(p[" in ln for ln in lines) == 6 and sum("set_tool_digital_out" in ln for ln in lines) == 4
    assert all("v=0.250" in ln for ln in lines if "movel" in ln)
    rows = [json.loads(ln) for ln in record.read_text().splitlines()]
    assert [r["kind"] for r in rows].count("movel") == 6 and rows[-1]["t"] > rows[0]["t"]
    assert rows[1]["duration_s"] == pytest.approx((0.18 / 0.25) + 0.25 / 1.2, abs=1e-3)


def test_envelope_person_update_is_used_by_the_robot():
    env = Envelope(EnvelopeConfig())
    env.set_person(OPERATOR)
    assert len(env.person_boxes) == 2
    v = env.check(Plan((Move((0.95, 0.18, 0.35)),), 0.2), HOME, HOME, HOME)
    assert not v.ok and "operator" in v.reasons[0]
    env.set_person(None)
    assert env.person_boxes == ()


def test_the_face_direction_is_averaged_over_frames_the_boxes_follow_the_newest_joints():
    """Per-joint noise of 1 cm is the size of the nose's lead over the eyes: one frame may not tell
    the face's direction, ten do; the head box still moves with the newest skeleton."""
    import numpy as np

    rng = np.random.default_rng(3)
    facing = {**OPERATOR, "nose": [1.01, 0.18, 0.45]}
    env = Envelope(EnvelopeConfig())
    fronts, single = [], []
    for _ in range(40):
        noisy = {k: list(np.asarray(v) + rng.normal(0, 0.01, 3)) for k, v in facing.items()}
        env.set_person(noisy)
        fronts.append(env.person_boxes[1].min[0])
        single.append(person_keep_out(noisy, pad=0.15)[1].min[0])
    assert np.all(np.array(fronts[10:]) > 1.01 - 0.15 - 0.04)  # pad ahead of the face, every frame
    assert min(single) < 1.01 - 0.15 - 0.08  # one frame alone falls back to the box grown on every side
    leaned = {k: list(np.asarray(v) + [-0.3, 0, 0]) for k, v in facing.items()}
    env.set_person(leaned)
    assert env.person_boxes[1].min[0] < 1.01 - 0.3 - 0.15 + 0.04  # the newest joints, at once
    env.set_person(None)
    assert env.person_boxes == ()


def test_a_two_centimetre_nose_lead_under_one_centimetre_joint_noise_keeps_the_head_ball():
    """A seated person's nose leads the eyes by about 2 cm; with 1 cm of noise on every joint per
    frame the averaged direction must hold: after two seconds, the head falls back to the box grown
    on every side in under 2 % of frames (each fallback moves the box's front ~7 cm towards the robot)."""
    import numpy as np

    rng = np.random.default_rng(11)
    lead = {**OPERATOR, "nose": [1.02, 0.18, 0.45]}  # eyes at x = 1.04: 2 cm towards the robot
    env = Envelope(EnvelopeConfig())
    grown = min(1.02, 1.04) - 0.10 - 0.15 + 0.02
    fallbacks = 0
    for k in range(600):
        env.set_person({n: list(np.asarray(v) + rng.normal(0, 0.01, 3)) for n, v in lead.items()})
        if k >= 60:
            fallbacks += env.person_boxes[1].min[0] < grown
    assert fallbacks / 540 < 0.02, fallbacks
