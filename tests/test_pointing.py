import numpy as np
import pytest

from nvp_hri.errors import ConfigError, NoPersonInView, NotPointing
from nvp_hri.geometry import look_at
from nvp_hri.intent import IntentFuser
from nvp_hri.language.grammar import Utterance
from nvp_hri.posture.pointing import (
    AmbiguousTarget,
    TargetTracker,
    TrackerConfig,
    active_arm,
    pointing_ray,
    resolve_choice,
    select_target,
)
from nvp_hri.posture.skeleton import Skeleton
from nvp_hri.scene import Scene, SceneObject
from nvp_hri.sim.operator import OperatorConfig, SimulatedOperator


def obj(i, centre, size=(0.07, 0.07, 0.09), graspable=True):
    c = np.asarray(centre, float)
    return SceneObject(i, c, np.asarray(size, float), graspable, c)


SCENE = Scene((obj(0, [0.45, -0.20, 0.045]), obj(1, [0.45, 0.10, 0.045]),
               obj(2, [0.60, 0.10, 0.03], (0.2, 0.2, 0.06), graspable=False),
               obj(3, [1.30, 0.10, 0.05])), 0.085)  # object 3 is behind the operator's hand


def arm_towards(point, elbow=(1.0, 0.15, 0.30), t=0.0):
    elbow = np.asarray(elbow, float)
    d = np.asarray(point, float) - elbow
    return Skeleton({"right_elbow": elbow, "right_wrist": elbow + 0.26 * d / np.linalg.norm(d)}, "base", t)


def test_nearest_object_to_the_ray_in_front_of_the_hand():
    est = select_target(pointing_ray(arm_towards([0.45, -0.20, 0.045])), SCENE)
    assert est.target == 0
    assert 3 not in est.distances  # behind the wrist: never a candidate
    assert est.distances[0] < 0.01 < est.distances[1]


def test_picking_skips_obstacles():
    ray = pointing_ray(arm_towards([0.60, 0.10, 0.03]))
    assert select_target(ray, SCENE).target == 2
    assert select_target(ray, SCENE, "pick").target == 1


def test_missing_arm_is_no_person():
    with pytest.raises(NoPersonInView):
        pointing_ray(Skeleton({"nose": np.zeros(3)}, "base"))


def test_tracker_locks_what_was_pointed_when_the_word_was_said():
    tracker = TargetTracker(SCENE, TrackerConfig.paper())
    for k in range(60):
        t = k / 30.0
        aim = [0.45, -0.20, 0.045] if t < 1.0 else [0.45, 0.10, 0.045]
        tracker.update(arm_towards(aim, t=t))
    assert tracker.target_at(0.8, "pick") == 0
    assert tracker.target_at(1.8, "pick") == 1
    assert tracker.target_at(5.0, "pick") is None  # no frames then


def test_simulated_operator_points_within_its_error():
    """The aim error sits on the line the operator aims with: eye → fingertip by default (the
    forearm is then offset from it), the forearm in the paper's model."""
    T = look_at([1.2, -0.62, 0.72], [0.5, 0.0, 0.0])
    target = np.array([0.5, 0.0, 0.04])
    for aim_line, ray_kind in (("eye_index", "eye_index"), ("forearm", "forearm")):
        op = SimulatedOperator(T, np.random.default_rng(0), OperatorConfig(
            sigma_deg=5.0, joint_noise_m=0.0, tremor_deg=0.0, aim_line=aim_line))
        errors = []
        for g in range(200):
            skel = op.skeleton(float(g), target, new_gesture=True).to_base(T)
            ray = pointing_ray(skel, ray_kind)
            to_target = target - ray.p1  # the direction error, seen from the proximal joint
            errors.append(np.degrees(np.arccos(ray.direction @ to_target / np.linalg.norm(to_target))))
        assert 3.0 < np.sqrt(np.mean(np.square(errors))) < 7.5  # ~ sigma; a broken model lands far from it
    assert set(skel.joints) >= {"nose", "right_eye", "left_eye", "right_shoulder", "right_elbow", "right_wrist",
                                "right_index", "left_wrist"}


def full_body(point, side="right", t=0.0, straight=True):
    """A base-frame upper body at the operator's seat with one arm towards ``point``."""
    if side not in ("right", "left"):
        raise ValueError(f"side must be 'right' or 'left', got {side!r}")
    j = {"right_shoulder": np.array([1.08, 0.37, 0.32]), "left_shoulder": np.array([1.08, -0.01, 0.32]),
         "right_eye": np.array([1.0, 0.21, 0.58]), "left_eye": np.array([1.0, 0.15, 0.58]),
         "nose": np.array([0.98, 0.18, 0.54])}
    for k, other in (("right", 1.0), ("left", -1.0)):  # both resting, forearms on the table edge
        sh = j[f"{k}_shoulder"]
        j[f"{k}_elbow"], j[f"{k}_wrist"] = sh + [0.06, 0, -0.27], sh + [-0.16, -other * 0.14, -0.27]
    sh, eye = j[f"{side}_shoulder"], j["right_eye"]
    d = np.asarray(point, float) - eye
    d /= np.linalg.norm(d)
    b = d @ (eye - sh)  # the fingertip on the line of sight, 0.70 m from the shoulder
    tip = eye + (-b + np.sqrt(b * b - (eye - sh) @ (eye - sh) + 0.70 ** 2)) * d
    u = (tip - sh) / np.linalg.norm(tip - sh)
    elbow = sh + 0.29 * u + (0 if straight else np.array([0, 0, -0.12]))
    j[f"{side}_elbow"], j[f"{side}_wrist"], j[f"{side}_index"] = elbow, tip - 0.17 * u, tip
    return Skeleton(j, "base", t)


def test_the_test_body_points_where_it_is_told():
    """The helper the tests below stand on: the fingertip on the line of sight from the eye to the
    point, 0.70 m from the shoulder, the other arm resting; an unknown side is refused."""
    point = np.array([0.45, -0.20, 0.045])
    for side, other in (("right", "left"), ("left", "right")):
        skel = full_body(point, side)
        sh, eye, tip = (skel.joints[n] for n in (f"{side}_shoulder", "right_eye", f"{side}_index"))
        assert np.linalg.norm(tip - sh) == pytest.approx(0.70)
        to_point, to_tip = point - eye, tip - eye
        assert np.linalg.norm(np.cross(to_point, to_tip)) < 1e-9 and to_point @ to_tip > 0  # on the ray, ahead
        assert np.allclose(skel.joints[f"{other}_wrist"][2], skel.joints[f"{other}_shoulder"][2] - 0.27)
        assert f"{other}_index" not in skel.joints
    with pytest.raises(ValueError, match="side"):
        full_body(point, "both")


def test_auto_arm_takes_the_extended_one_and_rays_start_at_the_hand():
    for side in ("right", "left"):
        skel = full_body([0.45, -0.20, 0.045], side)
        assert active_arm(skel) == side
        for kind in ("forearm", "eye_index", "shoulder_wrist"):
            ray = pointing_ray(skel, kind, "auto")
            assert ray.arm == side and np.allclose(ray.origin, ray.p2)
        assert select_target(pointing_ray(skel, "eye_index", "auto"), SCENE, metric="angle").target == 0
    resting = full_body([0.45, -0.2, 0.045])
    resting.joints["right_elbow"], resting.joints["right_wrist"] = (resting.joints["right_shoulder"] + [0.06, 0, -0.27],
                                                                    resting.joints["right_shoulder"] + [-0.16, -0.14, -0.27])
    with pytest.raises(NotPointing, match="no arm is pointing"):
        pointing_ray(resting, "forearm", "auto")


def test_bad_skeletons_give_no_target_and_a_status_not_a_crash():
    nan = full_body([0.45, -0.20, 0.045])
    nan.joints["right_index"] = np.array([np.nan, 0.0, 0.0])  # e.g. a depth hole at the hand
    one_ray = TargetTracker(SCENE, ray="eye_index")
    est = one_ray.update(nan)
    assert est.target is None and "right_index" in est.status
    assert TargetTracker(SCENE).update(nan).target == 0  # the mixture: the arm's own rays point without it
    tracker = one_ray
    gone = full_body([0.45, -0.20, 0.045], t=0.1)
    for n in ("right_elbow", "right_wrist", "right_index", "left_elbow", "left_wrist"):
        del gone.joints[n]  # both arms out of the frame
    assert tracker.update(gone).target is None and "out of the frame" in tracker.status
    assert tracker.update(None, 0.2).target is None and tracker.status == "nobody in view"
    assert tracker.target_at(0.1, "pick") is None
    with pytest.raises(ConfigError, match="known: forearm, eye_index, shoulder_wrist, mixture"):
        TrackerConfig(ray="nose")


def test_highlight_does_not_flicker_between_two_close_objects():
    tracker = TargetTracker(SCENE, TrackerConfig(dwell_frames=5, ambiguity_margin=None))
    shown = []
    for k in range(40):  # alternating frames towards 0 and 1 (a shaky hand between them)
        aim = [0.45, -0.20, 0.045] if (k // 2) % 2 else [0.45, 0.10, 0.045]
        shown.append(tracker.update(full_body(aim, t=k / 30)).target)
    assert len(set(shown)) == 1  # the first winner stays: no challenger held 5 frames in a row
    for k in range(40, 50):
        shown.append(tracker.update(full_body([0.45, -0.20, 0.045], t=k / 30)).target)
    assert shown[-1] == 0


def test_two_objects_too_close_to_call_are_asked_about_not_guessed():
    pair = Scene((obj(0, [0.45, -0.05, 0.045]), obj(1, [0.45, 0.02, 0.045])), 0.085)
    between = [0.45, -0.015, 0.045]
    tracker = TargetTracker(pair, TrackerConfig(ambiguity_margin=2.0))
    for k in range(30):
        tracker.update(full_body(between, t=k / 30))
    got = tracker.target_at(0.8, "pick")
    assert isinstance(got, AmbiguousTarget) and set(got.candidates) == {0, 1}
    assert "the left one or the right one" in got.question
    fuser = IntentFuser(tracker.target_at)
    fuser.feed_utterance(Utterance("pick this", 0.2, 0.5))
    (update,) = fuser.feed_utterance(Utterance("confirm", 0.8, 1.0))
    assert update.ambiguous and "left one or the right one" in update.prompt
    assert update.state == "awaiting_target"  # nothing bound: the user points again
    # Pointing clearly at one of them resolves it.
    for k in range(30, 60):
        tracker.update(full_body([0.45, 0.02, 0.045], t=k / 30))
    (update,) = fuser.feed_utterance(Utterance("confirm", 1.8, 2.0))
    assert not update.ambiguous and fuser.current().steps[0].target == 1
    # Without ambiguity handling the same frames give a guess.
    assert isinstance(TargetTracker(pair, TrackerConfig(ambiguity_margin=None)).select(
        pointing_ray(full_body(between), "eye_index"), "pick").target, int)


@pytest.mark.parametrize("answer, expected", [
    ("the left one", 0), ("the right one", 1), ("the red one", 1), ("the blue one", 0), ("number one", 1),
    ("number zero", 0)])
def test_which_one_answered_by_voice_binds_the_step_at_the_approvals_time(answer, expected):
    """The operator (at +x, facing the robot) has object 0 on their left (-y) and object 1 on their right."""
    pair = Scene((obj(0, [0.45, -0.05, 0.045]), obj(1, [0.45, 0.02, 0.045])), 0.085)
    tracker = TargetTracker(pair, TrackerConfig(ambiguity_margin=2.0))
    for k in range(30):
        tracker.update(full_body([0.45, -0.015, 0.045], t=k / 30))
    fuser = IntentFuser(tracker.target_at)
    fuser.choose = lambda question, choice, action: resolve_choice(question, pair, choice, action,
                                                                 {0: "blue", 1: "red"})
    fuser.feed_utterance(Utterance("pick this", 0.2, 0.5))
    (asked,) = fuser.feed_utterance(Utterance("confirm", 0.8, 1.0))
    assert asked.ambiguous and "Say which" in asked.prompt
    (update,) = fuser.feed_utterance(Utterance(answer, 2.0, 2.4))
    assert update.state == "awaiting_finish" and update.prompt is None
    step = fuser.current().steps[0]
    assert (step.target, step.approved_at) == (expected, 0.8)


def test_an_answer_that_picks_out_nothing_asks_again_and_pointing_still_works():
    pair = Scene((obj(0, [0.45, -0.05, 0.045]), obj(1, [0.45, 0.02, 0.045]), obj(2, [0.6, 0.3, 0.05], graspable=False)),
                 0.085)
    tracker = TargetTracker(pair, TrackerConfig(ambiguity_margin=2.0))
    for k in range(30):
        tracker.update(full_body([0.45, -0.015, 0.045], t=k / 30))
    question = tracker.target_at(0.8, "pick")
    colours = {0: "red", 1: "red", 2: "green"}
    assert resolve_choice(question, pair, "red", "pick", colours) is None  # both are red
    assert resolve_choice(question, pair, "green", "pick", colours) is None  # neither is green
    assert resolve_choice(question, pair, ("number", 2), "pick") is None  # too wide to pick
    assert resolve_choice(question, pair, ("number", 2), "place") == 2  # a place to put it, though
    assert resolve_choice(question, pair, ("number", 9), "place") is None
    assert resolve_choice(question, pair, "nearer", "pick") in (0, 1)
    fuser = IntentFuser(tracker.target_at)
    fuser.choose = lambda q, c, a: resolve_choice(q, pair, c, a, colours)
    assert fuser.feed_utterance(Utterance("the red one", 0.1, 0.3))[0].prompt is None  # nothing asked: ignored
    fuser.feed_utterance(Utterance("pick this", 0.2, 0.5))
    fuser.feed_utterance(Utterance("confirm", 0.8, 1.0))
    (again,) = fuser.feed_utterance(Utterance("the red one", 1.5, 1.8))
    assert again.state == "awaiting_target" and "could not tell which one from 'red one'" in again.prompt
    for k in range(30, 60):
        tracker.update(full_body([0.45, 0.02, 0.045], t=k / 30))
    fuser.feed_utterance(Utterance("confirm", 1.8, 2.0))
    assert fuser.current().steps[0].target == 1
    (late,) = fuser.feed_utterance(Utterance("the left one", 2.5, 2.8))  # the question was answered by pointing
    assert late.prompt is None and fuser.current().steps[0].target == 1


def test_filtered_lock_weights_the_frames_around_the_word():
    tracker = TargetTracker(SCENE, TrackerConfig(ambiguity_margin=None))
    for k in range(60):
        t = k / 30.0
        aim = [0.45, -0.20, 0.045] if t < 1.0 else [0.45, 0.10, 0.045]
        tracker.update(full_body(aim, t=t))
    assert tracker.target_at(0.8, "pick") == 0
    assert tracker.target_at(1.5, "pick") == 1
    assert tracker.target_at(5.0, "pick") is None


def _two_ray_scene(aim_line):
    """A scene where the operator's own ray (σ = 0) points at object 0 and the other style's ray at
    object 1: (tracker-ready scene, skeletons of one 1 s gesture, camera pose)."""
    from nvp_hri.posture.pointing import RAYS

    T = look_at([1.2, -0.62, 0.72], [0.5, 0.0, 0.0])
    meant = np.array([0.30, 0.0, 0.045])  # far from the operator, where the two rays have parted most
    op = SimulatedOperator(T, np.random.default_rng(0), OperatorConfig(
        sigma_deg=0.0, joint_noise_m=0.0, tremor_deg=0.0, aim_line=aim_line))
    skels = [op.skeleton(k / 30.0, meant, new_gesture=k == 0).to_base(T) for k in range(30)]
    other = "forearm" if aim_line == "eye_index" else "eye_index"
    assert other in RAYS
    ray = pointing_ray(skels[-1], other, "auto")
    beside = ray.origin + ((meant - ray.origin) @ ray.direction) * ray.direction  # on the other ray, as far out
    assert 0.04 < np.linalg.norm(beside - meant) < 0.25, beside  # the two rays part by a few centimetres there
    small = (0.03, 0.03, 0.04)
    return Scene((obj(0, meant, small), obj(1, beside, small)), 0.085), skels


@pytest.mark.parametrize("aim_line", ["forearm", "eye_index"])
def test_the_mixture_asks_a_new_operator_then_learns_how_they_aim(aim_line):
    """No aiming style assumed: where the eye and the forearm rays point at two different objects, a
    new operator is asked ("which one?"); each confirmed target moves weight to the ray this person
    aims with, until the object meant is answered without asking — for either style."""
    from nvp_hri.posture.pointing import AimProfile, TargetTracker, TrackerConfig

    scene, skels = _two_ray_scene(aim_line)
    profile = AimProfile()

    def gesture():
        tr = TargetTracker(scene, TrackerConfig(ray="mixture"), profile=profile)
        for sk in skels:
            tr.update(sk)
        return tr, tr.estimate_at(0.8, "pick")

    tr, first = gesture()
    assert first.ambiguous and {first.target, first.runner_up} == {0, 1}  # asked, not guessed
    for _ in range(6):
        tr.confirm(0.8, 0)  # the person answered "this one" and the arm picked it
        tr, est = gesture()
    assert max(profile.weights(), key=profile.weights().get) == aim_line
    assert est.target == 0 and not est.ambiguous
    # A single-style tracker of the other style gets this person wrong every time.
    other = "forearm" if aim_line == "eye_index" else "eye_index"
    single = TargetTracker(scene, TrackerConfig(ray=other))
    for sk in skels:
        single.update(sk)
    assert single.estimate_at(0.8, "pick").target == 1
    # The profile is the operator's to keep: it round-trips, and a damaged one is one clear error.
    assert AimProfile.from_dict(profile.to_dict()).weights() == pytest.approx(profile.weights(), abs=1e-3)
    with pytest.raises(ConfigError, match="counts"):
        AimProfile.from_dict({"counts": {"eye_index": -1}})
    with pytest.raises(ConfigError, match="confirmed"):
        AimProfile.from_dict({"counts": {"eye_index": 1.0}, "confirmed": "many"})


@pytest.mark.parametrize("aim_line", ["eye_index", "forearm"])
def test_the_profile_learns_a_persons_systematic_offset_and_corrects_their_ray(aim_line):
    """A person who aims consistently 4° to one side and 3° low points at their neighbour, not the
    object meant; each confirmed target teaches the profile that person's offset, until their ray,
    turned by it, lands on what they mean. A tracker that learns only the weights stays wrong."""
    from dataclasses import replace

    from nvp_hri.posture.pointing import AimProfile, TargetTracker, TrackerConfig, pointing_ray

    T = look_at([1.2, -0.62, 0.72], [0.5, 0.0, 0.0])
    meant = np.array([0.40, 0.05, 0.045])
    bias = (4.0, -3.0)
    op = SimulatedOperator(T, np.random.default_rng(0), OperatorConfig(
        sigma_deg=0.0, joint_noise_m=0.0, tremor_deg=0.0, aim_line=aim_line, aim_bias_deg=bias))
    skels = [op.skeleton(k / 30.0, meant, new_gesture=k == 0).to_base(T) for k in range(30)]
    ray = pointing_ray(skels[-1], aim_line, "auto")
    hit = ray.p1 + np.linalg.norm(meant - ray.p1) * ray.direction  # where the biased ray is as far out
    assert 0.03 < np.linalg.norm(hit - meant) < 0.10
    small = (0.03, 0.03, 0.04)
    scene = Scene((obj(0, meant, small), obj(1, hit, small)), 0.085)

    def session(cfg, n):
        profile = AimProfile({aim_line: 1.0})  # which ray is known; the offset is not
        got = []
        for _ in range(n):
            tr = TargetTracker(scene, cfg, profile=profile)
            for sk in skels:
                tr.update(sk)
            est = tr.estimate_at(0.8, "pick")
            got.append(None if est.ambiguous else est.target)
            tr.confirm(0.8, 0)  # the person says which one they meant; the arm acts on it
        return got, profile

    # The neighbour stands 3.3° from the meant object for the eye ray: the adapted margin (3°) would
    # ask about it, which is another test's; this one keeps the new operator's margin.
    cfg = TrackerConfig(ray="mixture", adapted_ambiguity_margin=None)
    got, profile = session(cfg, 12)
    assert got[0] == 1  # the offset misleads a tracker that has not met this person
    assert got[-3:] == [0, 0, 0]
    az, el = profile.offset(aim_line)
    assert az == pytest.approx(-bias[0], abs=1.5) and el == pytest.approx(-bias[1], abs=1.5)  # turns it back
    assert profile.offset_sums[aim_line][2] == 12
    weights_only, _ = session(replace(cfg, learn_offsets=False), 12)
    assert 0 not in weights_only
    # The offset is kept with the profile; one saved before offsets were learned still loads.
    again = AimProfile.from_dict(profile.to_dict())
    assert again.offset(aim_line) == pytest.approx(profile.offset(aim_line), abs=1e-3)
    assert AimProfile.from_dict({"counts": {"eye_index": 1.0}}).offset("eye_index") == (0.0, 0.0)
    with pytest.raises(ConfigError, match="offset_sums"):
        AimProfile.from_dict({"counts": {"eye_index": 1.0}, "offset_sums": {"eye_index": [1.0, "x", 2]}})


def test_an_adapted_operator_is_asked_about_neighbours_a_new_operator_is_not():
    """The margin widens once the profile holds ``adapted_after`` confirmed targets: two objects
    ~2.3° apart on the ray are answered for a new operator (margin 1.5°) and asked about for one the
    tracker knows (3°); a config without the adapted margin keeps 1.5°, a single ray ignores the
    profile, and a tracker that never asks still never asks."""
    from dataclasses import replace

    from nvp_hri.posture.pointing import AimProfile

    pair = Scene((obj(0, [0.45, -0.05, 0.045], (0.03, 0.03, 0.04)), obj(1, [0.45, -0.005, 0.045], (0.03, 0.03, 0.04))),
                 0.085)

    def lock(cfg, confirmed):
        tr = TargetTracker(pair, cfg, profile=AimProfile(confirmed=confirmed))
        for k in range(30):
            tr.update(full_body([0.45, -0.05, 0.045], t=k / 30))
        return tr, tr.estimate_at(0.8, "pick")

    cfg = TrackerConfig()
    assert (cfg.ambiguity_margin, cfg.adapted_ambiguity_margin, cfg.adapted_after) == (1.5, 3.0, 4)
    tr, new = lock(cfg, 3)
    assert 1.5 < new.margin < 3.0 and new.target == 0 and not new.ambiguous and tr.margin == 1.5
    tr, adapted = lock(cfg, 4)
    assert adapted.ambiguous and tr.margin == 3.0 and adapted.margin == pytest.approx(new.margin)
    assert isinstance(tr.target_at(0.8, "pick"), AmbiguousTarget)
    assert not lock(replace(cfg, adapted_ambiguity_margin=None), 40)[1].ambiguous
    assert lock(replace(cfg, ray="eye_index", metric="angle"), 40)[0].margin == 1.5
    assert lock(replace(cfg, ambiguity_margin=None), 40)[0].margin is None
    assert TargetTracker(pair, TrackerConfig.paper()).margin is None
    with pytest.raises(ConfigError, match="adapted_ambiguity_margin"):
        TrackerConfig(adapted_ambiguity_margin=-1.0)
    with pytest.raises(ConfigError, match="adapted_after"):
        TrackerConfig(adapted_after=-1)


def test_the_aim_summary_says_how_the_tracker_reads_the_operator():
    from nvp_hri.posture.pointing import AimProfile, aim_summary

    new = aim_summary(TrackerConfig(), AimProfile())
    assert new["leading"] in ("eye_index", "forearm") and new["confirmed"] == 0 and new["margin_deg"] == 1.5
    assert new["text"] == "a new operator: eye → fingertip 45 %, forearm 45 %, shoulder → wrist 10 %; asks within 1.5°"
    known = AimProfile({"eye_index": 0.45, "forearm": 4.0, "shoulder_wrist": 0.1}, confirmed=5,
                       offset_sums={"forearm": [-10.0, 4.0, 5]})
    s = aim_summary(TrackerConfig(), known)
    assert s["leading"] == "forearm" and s["margin_deg"] == 3.0 and s["offset_deg"] == [-1.25, 0.5]
    assert s["text"] == "aims along forearm (88 %), 5 targets confirmed, turned -1.2° / +0.5°; asks within 3°"
    assert aim_summary(TrackerConfig.paper(), known)["text"] == "reads the forearm ray; never asks"


def test_a_residual_too_large_for_an_aiming_offset_teaches_no_offset():
    """A target confirmed 20° off the ray (a glance away, another style) is no offset of this person."""
    from nvp_hri.posture.pointing import AimProfile

    profile = AimProfile()
    assert not profile.observe_offset("forearm", 20.0, 0.0)
    assert profile.observe_offset("forearm", 3.0, -1.0)
    assert profile.offset("forearm") == pytest.approx((3.0 / 4.0, -1.0 / 4.0))  # shrunk: 1 target + 3 of none
