import json

import pytest

from nvp_hri.errors import ConfigError, InputFileError
from nvp_hri.intent import Intent, IntentFuser, IntentStep, Metrics
from nvp_hri.language import Utterance, parse_text


class ScriptedPointing:
    """Object pointed at per time window: [(t_from, t_to, index or None)], seconds."""

    def __init__(self, windows):
        self.windows = windows
        self.calls = []

    def __call__(self, t, action):
        self.calls.append((t, action))
        for t0, t1, index in self.windows:
            if t0 <= t < t1:
                return index
        return None


def say(fuser, text, t0, t1=None):
    return fuser.feed_utterance(Utterance(text, t0, t0 if t1 is None else t1))


def test_s1_pick_locks_the_object_pointed_at_approval_time():
    # object 3 is under the finger while "pick this" is said, object 7 when "confirm" is said
    pointing = ScriptedPointing([(0.0, 2.0, 3), (2.0, 10.0, 7)])
    fuser = IntentFuser(pointing)
    updates = say(fuser, "pick this up", 0.5, 1.2)
    assert updates[-1].state == "awaiting_target"
    assert updates[-1].prompt == "Point at the object to pick and say 'confirm'."
    assert say(fuser, "confirm", 3.0)[-1].state == "awaiting_finish"
    (done,) = say(fuser, "done", 4.0)
    assert done.intent is not None and done.intent.complete
    assert done.intent.steps == (IntentStep("pick", 7, True, 3.0, None),)
    assert done.intent.t_finish == 4.0
    assert pointing.calls == [(3.0, "pick")]
    assert done.state == "idle" and fuser.current().steps == ()


def test_s2_pick_and_place_bind_in_order():
    pointing = ScriptedPointing([(0.0, 3.0, 1), (3.0, 6.0, 4)])
    fuser = IntentFuser(pointing)
    say(fuser, "pick this and put it there", 0.0, 2.0)
    assert [s.action for s in fuser.current().steps] == ["pick", "place"]
    say(fuser, "confirm", 2.5)
    assert fuser.current().steps[0].target == 1 and fuser.current().steps[1].target is None
    say(fuser, "yes", 4.0)
    (done,) = say(fuser, "done", 5.0)
    assert [(s.action, s.target, s.approved_at) for s in done.intent.steps] == [("pick", 1, 2.5), ("place", 4, 4.0)]


def test_what_is_picked_or_carried_is_in_hand_and_not_a_destination():
    fuser = IntentFuser(ScriptedPointing([(0.0, 3.0, 1), (3.0, 6.0, 4)]))
    assert fuser.in_hand() == frozenset() and fuser.in_hand(carried=5) == {5}
    say(fuser, "pick this and put it there", 0.0, 2.0)
    say(fuser, "confirm", 2.5)
    assert fuser.in_hand() == {1}  # the pick's target; the place's (not yet locked) is not
    say(fuser, "yes", 4.0)
    assert fuser.in_hand(carried=None) == {1}


def test_s3_pick_and_pour_with_angle():
    fuser = IntentFuser(ScriptedPointing([(0.0, 2.0, 0), (2.0, 9.0, 5)]))
    say(fuser, "pick this confirm", 0.0, 1.0)
    say(fuser, "and pour it ninety degrees", 1.5, 2.5)
    say(fuser, "confirm", 3.0)
    (done,) = say(fuser, "done", 4.0)
    assert [(s.action, s.target) for s in done.intent.steps] == [("pick", 0), ("pour", 5)]
    assert done.intent.metrics.angle_deg == 90.0


def test_pour_without_angle_records_the_default_and_bad_angle_is_refused():
    fuser = IntentFuser(lambda t, a: 2, holding=True, default_pour_angle_deg=60.0)
    refused = say(fuser, "pour there 270 degrees", 0.0, 1.0)[-1]
    assert "between 0 and 180" in refused.prompt
    say(fuser, "confirm", 2.0)
    assert fuser.current().metrics.angle_deg == 60.0
    (done,) = say(fuser, "done", 3.0)
    assert done.intent.metrics.angle_deg == 60.0
    assert done.intent.steps == (IntentStep("pour", 2, True, 2.0, None),)


def test_finish_before_approval_prompts_then_completes():
    fuser = IntentFuser(ScriptedPointing([(0.0, 10.0, 2)]))
    say(fuser, "grab this", 0.0)
    (early,) = say(fuser, "done", 1.0)
    assert early.intent is None
    assert "point at the object to pick" in early.prompt
    assert early.state == "awaiting_target"
    say(fuser, "ok", 2.0)
    (done,) = say(fuser, "finish", 3.0)
    assert done.intent.steps[0].target == 2


def test_approval_with_nothing_pointed_keeps_the_slot_open():
    fuser = IntentFuser(ScriptedPointing([(5.0, 10.0, 9)]))
    say(fuser, "pick that", 0.0)
    (miss,) = say(fuser, "confirm", 1.0)
    assert "don't see what you are pointing at" in miss.prompt
    assert miss.state == "awaiting_target"
    say(fuser, "confirm", 6.0)
    assert say(fuser, "done", 7.0)[0].intent.steps[0].target == 9


def test_approval_with_nothing_waiting_is_ignored():
    fuser = IntentFuser(lambda t, a: 1)
    say(fuser, "go home", 0.0)
    (update,) = say(fuser, "confirm", 1.0)
    assert update.prompt.startswith("Nothing is waiting")
    (done,) = say(fuser, "done", 2.0)
    assert done.intent.steps == (IntentStep("home", None, False, None, None),)


def test_cancel_clears_everything():
    fuser = IntentFuser(lambda t, a: 1)
    say(fuser, "pick this confirm", 0.0)
    (update,) = say(fuser, "never mind", 1.0)
    assert update.cancelled and not update.stop and update.state == "idle"
    assert fuser.current().steps == ()
    assert say(fuser, "done", 2.0)[0].intent is None


def test_stop_mid_sequence_wins_over_the_rest_of_the_utterance():
    fuser = IntentFuser(lambda t, a: 1)
    say(fuser, "pick this", 0.0)
    updates = say(fuser, "confirm stop done", 1.0, 2.0)
    assert len(updates) == 1
    assert updates[0].stop and updates[0].state == "stopped" and updates[0].intent is None
    assert fuser.current().steps == ()
    # a stop in any state, even idle, still tells the caller to halt
    assert IntentFuser().feed(parse_text("halt")[0]).stop


def test_place_needs_a_held_object_unless_holding():
    fuser = IntentFuser(lambda t, a: 4)
    say(fuser, "put it there confirm", 0.0)
    (update,) = say(fuser, "done", 1.0)
    assert update.intent is None and "pick something first" in update.prompt
    fuser.holding = True
    (done,) = say(fuser, "done", 2.0)
    assert done.intent.complete and done.intent.steps[0].target == 4


def test_give_needs_a_target_only_when_nothing_is_held():
    fuser = IntentFuser(lambda t, a: 6)
    say(fuser, "give it to me", 0.0)
    assert fuser.current().steps[0].needs_target
    say(fuser, "confirm", 1.0)
    assert say(fuser, "done", 2.0)[0].intent.steps[0].target == 6
    holding = IntentFuser(lambda t, a: 6, holding=True)
    say(holding, "hand it over", 0.0)
    (done,) = say(holding, "done", 1.0)
    assert done.intent.steps[0] == IntentStep("give", None, False, None, None)


def test_move_with_direction_and_distance():
    fuser = IntentFuser()
    say(fuser, "move up ten centimetres slowly", 0.0)
    (done,) = say(fuser, "done", 1.0)
    assert done.intent.steps[0].direction == (0.0, 0.0, 1.0)
    assert done.intent.metrics == Metrics(angle_deg=None, speed="slow", distance_m=pytest.approx(0.10))
    bare = IntentFuser(default_move_distance_m=0.05)
    say(bare, "move left", 0.0)
    assert say(bare, "done", 1.0)[0].intent.metrics.distance_m == 0.05
    nowhere = IntentFuser()
    say(nowhere, "move", 0.0)
    assert "which way to move" in say(nowhere, "done", 1.0)[0].prompt


def test_throw_it_is_a_drop_without_target():
    fuser = IntentFuser(lambda t, a: 3)
    done = say(fuser, "throw it done", 0.0)[-1]
    assert done.intent.steps == (IntentStep("drop", None, False, None, None),)
    assert fuser.current().steps == ()  # a completed intent resets the fuser


def test_too_many_steps_are_refused():
    fuser = IntentFuser(max_steps=2)
    updates = say(fuser, "pick this and put it there and go home", 0.0)
    assert "At most 2 steps" in updates[-1].prompt
    assert [s.action for s in fuser.current().steps] == ["pick", "place"]


def test_parse_mode_without_camera_binds_by_time():
    fuser = IntentFuser(None)
    say(fuser, "pick this and put it there", 0.0, 1.0)
    say(fuser, "confirm", 2.0)
    say(fuser, "confirm", 3.0)
    (done,) = say(fuser, "done", 4.0)
    assert [(s.target, s.approved_at) for s in done.intent.steps] == [(None, 2.0), (None, 3.0)]


def test_unknown_words_never_error():
    fuser = IntentFuser(lambda t, a: 1)
    assert say(fuser, "blah blah weather", 0.0) == []
    assert say(fuser, "confirm", 0.0)[0].intent is None


def test_bad_config_is_refused():
    with pytest.raises(ConfigError):
        IntentFuser(default_pour_angle_deg=0.0)
    with pytest.raises(ConfigError):
        IntentFuser(max_steps=0)


def test_intent_round_trips_through_json():
    fuser = IntentFuser(ScriptedPointing([(0.0, 9.0, 2)]))
    say(fuser, "pick this confirm and pour it there forty five degrees quickly", 0.0, 2.0)
    say(fuser, "confirm", 3.0)
    intent = say(fuser, "done", 4.0)[0].intent
    assert Intent.from_dict(json.loads(json.dumps(intent.to_dict()))) == intent
    moved = Intent((IntentStep("move", None, False, None, (0.0, -1.0, 0.0)),), Metrics(distance_m=0.2), True, (), 1.0)
    assert Intent.from_dict(json.loads(json.dumps(moved.to_dict()))) == moved


@pytest.mark.parametrize(
    "patch, message",
    [
        (lambda d: d["steps"][1].update(action="fly"), "intent.steps[1].action: unknown action 'fly'"),
        (lambda d: d["steps"][0].update(target=-1), "intent.steps[0].target"),
        (lambda d: d["steps"][0].update(tagret=1), "intent.steps[0].tagret: unknown field"),
        (lambda d: d["steps"][0].update(direction=[1, 1, 0]), "intent.steps[0].direction"),
        (lambda d: d["metrics"].update(angle_deg=200), "intent.metrics.angle_deg"),
        (lambda d: d["metrics"].update(speed="warp"), "intent.metrics.speed"),
        (lambda d: d.pop("complete"), "intent.complete: missing"),
        (lambda d: d.update(steps="pick"), "intent.steps"),
        (lambda d: d.update(t_finish="soon"), "intent.t_finish"),
    ],
)
def test_from_dict_names_the_bad_field(patch, message):
    good = Intent(
        (IntentStep("pick", 1, True, 0.5, None), IntentStep("pour", 2, True, 1.5, None)),
        Metrics(angle_deg=90.0),
        True,
        (),
        2.0,
    ).to_dict()
    patch(good)
    with pytest.raises(InputFileError) as err:
        Intent.from_dict(good)
    assert message in str(err.value)


# -- ask, don't drop: words heard with low confidence are asked about, not applied ------------------
def unsure(fuser, text, t0, t1=None, confidence=0.3):
    return fuser.feed_utterance(Utterance(text, t0, t0 if t1 is None else t1, confidence=confidence))


def test_a_low_confidence_command_is_asked_about_and_yes_applies_it_as_said():
    pointing = ScriptedPointing([(0.0, 2.0, 3), (2.0, 10.0, 7)])
    fuser = IntentFuser(pointing)
    (asked,) = unsure(fuser, "pick this up", 0.5, 1.2)
    assert asked.state == "idle" and asked.unsure == "pick this up"
    assert asked.prompt == "I heard 'pick this up' — is that right? Say yes, or no to drop it."
    assert fuser.unsure == "pick this up" and not fuser.current().steps
    updates = say(fuser, "yes", 2.5)
    assert updates[-1].state == "awaiting_target" and fuser.unsure is None
    assert pointing.calls == []  # the "yes" answered the question: it locked nothing
    say(fuser, "confirm", 3.0)
    assert fuser.current().steps[0].target == 7


def test_a_low_confidence_approval_never_locks_a_target_by_itself():
    pointing = ScriptedPointing([(0.0, 2.0, 3), (2.0, 10.0, 7)])
    fuser = IntentFuser(pointing)
    say(fuser, "pick this up", 0.2, 0.8)
    (asked,) = unsure(fuser, "confirm", 1.5)
    assert asked.unsure == "confirm" and pointing.calls == []
    assert fuser.current().steps[0].approved_at is None
    # a sure yes applies it at the time it was said: object 3, under the finger at 1.5 s
    say(fuser, "okay", 4.0)
    step = fuser.current().steps[0]
    assert step.target == 3 and step.approved_at == 1.5 and pointing.calls == [(1.5, "pick")]


def test_no_drops_the_held_words_alone_and_an_unsure_answer_asks_again():
    fuser = IntentFuser(ScriptedPointing([(0.0, 10.0, 3)]))
    say(fuser, "pick this up", 0.2, 0.8)
    say(fuser, "confirm", 1.0)
    unsure(fuser, "and put it there", 2.0, 2.8)
    (again,) = unsure(fuser, "yes", 3.0, confidence=0.4)
    assert again.prompt.startswith("Sorry, I did not catch that. I heard 'and put it there'")
    (dropped,) = say(fuser, "no", 4.0)
    assert dropped.prompt == "Dropped 'and put it there'. Say it again." and not dropped.cancelled
    assert [s.action for s in fuser.current().steps] == ["pick"]  # the sequence so far is kept
    assert fuser.current().steps[0].target == 3


def test_saying_it_again_replaces_the_held_words_and_a_stop_is_never_held():
    fuser = IntentFuser(ScriptedPointing([(0.0, 10.0, 3)]))
    unsure(fuser, "pour it", 0.2, 0.8)
    say(fuser, "pick this up", 1.0, 1.6)  # the repeat, heard clearly
    assert fuser.unsure is None and [s.action for s in fuser.current().steps] == ["pick"]
    unsure(fuser, "put it there", 2.0)
    (stop,) = unsure(fuser, "stop", 2.5, confidence=0.1)
    assert stop.stop and fuser.unsure is None


def test_confirm_below_is_checked_and_zero_turns_asking_off():
    with pytest.raises(ConfigError, match="confirm_below"):
        IntentFuser(confirm_below=1.5)
    fuser = IntentFuser(ScriptedPointing([(0.0, 10.0, 3)]), confirm_below=0.0)
    assert unsure(fuser, "pick this up", 0.2, 0.8, confidence=0.05)[-1].state == "awaiting_target"
