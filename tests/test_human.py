"""HumanCritic: the rules of a mark, undo, and the Critic seam of TeachingSession."""

import numpy as np
import pytest

from critique.battle import simulate
from critique.critics import SimulatedUser
from critique.human import HumanCritic, Label, decision_labels
from critique.teach import TeachingSession, TeachSettings


@pytest.fixture(scope="module")
def recording():
    return simulate(np.zeros(27), "map1", 1, np.random.default_rng(3), record=True)


@pytest.fixture
def critic(recording):
    c = HumanCritic()
    c.show(recording)
    return c


def test_mark_adds_removes_and_moves(critic):
    assert critic.mark(0, 1, 7, True) == "added"
    assert critic.labels == [Label(0, 1, 7, True)]
    assert critic.mark(0, 1, 7, False) == "moved"
    assert critic.labels == [Label(0, 1, 7, False)], "a moved label is never in both sets"
    assert critic.mark(0, 1, 7, False) == "removed"
    assert critic.labels == [] and critic.n_labels == 0


def test_illegal_targets_cannot_be_marked_and_say_why(critic, recording):
    with pytest.raises(ValueError, match="unit 2 cannot attack itself"):
        critic.mark(0, 2, 2, True)
    last = critic.steps - 1
    dead = np.flatnonzero(~recording.state(0, last).alive[0])
    unit = critic.decisions(last)[0]
    with pytest.raises(ValueError, match=f"unit {dead[0]} is dead at step {last}"):
        critic.mark(last, unit, int(dead[0]), False)
    with pytest.raises(ValueError, match="target must be a unit"):
        critic.mark(0, 0, 10, True)
    with pytest.raises(ValueError, match="step must be in"):
        critic.mark(critic.steps, 0, 7, True)
    assert critic.labels == []


def test_a_dead_unit_has_no_decision(critic, recording):
    last = critic.steps - 1
    gone = [u for u in range(5) if u not in critic.decisions(last)]
    assert gone, "in a finished battle of the random policy some friend has died"
    with pytest.raises(ValueError, match=f"unit {gone[0]} does not decide at step {last}"):
        critic.mark(last, gone[0], 7, True)


def test_undo_reverts_the_changes_last_first(critic):
    critic.mark(0, 0, 6, True)
    critic.mark(0, 0, 6, False)  # moved
    critic.mark(1, 2, 8, True)
    assert critic.undo() and critic.labels == [Label(0, 0, 6, False)]
    assert critic.undo() and critic.labels == [Label(0, 0, 6, True)]
    assert critic.undo() and critic.labels == []
    assert not critic.undo()


def test_critique_returns_the_labelled_decisions_in_scroll_order(critic, recording):
    critic.mark(3, 2, 8, False)
    critic.mark(0, 1, 7, True)
    critic.mark(0, 1, 9, False)
    c = critic.critique(recording, rng=np.random.default_rng(0))
    T = recording.trajectories
    rows = [critic.row(0, 1), critic.row(3, 2)]
    np.testing.assert_array_equal(c.features, T.features[rows])
    assert c.plus[0, 7] and c.minus[0, 9] and c.minus[1, 8] and c.n_labels == 3
    other = simulate(np.zeros(27), "map1", 1, np.random.default_rng(4), record=True)
    with pytest.raises(ValueError, match="not the battle shown"):
        critic.critique(other, rng=np.random.default_rng(0))


def test_a_simulated_users_labels_replay_to_the_same_critique_set(recording):
    user = SimulatedUser(look_rate=0.3)
    expected = user.critique(recording, rng=np.random.default_rng(5))
    labels = decision_labels(expected, recording)
    assert len(labels) == expected.n_labels > 0
    critic = HumanCritic()
    critic.show(recording)
    for lb in labels:
        critic.mark(lb.step, lb.unit, lb.target, lb.good)
    assert critic.critique(recording, rng=np.random.default_rng(0)) == expected


def test_teaching_session_drives_a_human_critic_through_the_shown_battle():
    settings = TeachSettings(practice_episodes=2, n_eval=2, lambdas=(0.0, 1.0), fit_max_iter=20)
    critic = HumanCritic()
    session = TeachingSession(settings, critic, rng=np.random.default_rng(0))
    recording = session.record_battle()
    critic.show(recording)
    critic.mark(0, 0, 7, True)
    state = session.rng.bit_generator.state
    new = session.critique_stage(recording)
    assert session.rng.bit_generator.state == state, "the given battle is not recorded again"
    assert new.n_labels == 1 and session.critiques.n_labels == 1
    critic.show(session.record_battle())
    critic.mark(0, 0, 6, False)
    row = session.run_stage(critic.recording)
    assert row["labels"] == 2 and len(session.history) == 1


def test_critique_stage_without_a_recording_records_one():
    settings = TeachSettings(practice_episodes=2, n_eval=2)
    user = SimulatedUser(look_rate=0.5)
    a = TeachingSession(settings, user, rng=np.random.default_rng(1))
    b = TeachingSession(settings, user, rng=np.random.default_rng(1))
    assert a.critique_stage() == b.critique_stage(b.record_battle())


def test_the_undo_log_replays_the_labels_and_restores_the_undo(critic, recording):
    critic.mark(0, 0, 6, True)
    critic.mark(0, 0, 6, False)  # moved
    critic.mark(1, 2, 8, True)
    critic.mark(1, 2, 9, True)
    critic.undo()
    labels, log = critic.labels, critic.undo_log
    assert log == [Label(0, 0, 6, True), Label(0, 0, 6, False), Label(1, 2, 8, True)]
    again = HumanCritic()
    again.show(recording, labels, log)
    assert again.labels == labels and again.undo_log == log
    assert again.undo() and again.labels == [Label(0, 0, 6, False)]
    assert again.undo() and again.labels == [Label(0, 0, 6, True)]
    plain = HumanCritic()
    plain.show(recording, labels)  # no log: the labels, nothing to undo
    assert plain.labels == labels and not plain.undo()
    with pytest.raises(ValueError, match="undo_log: replaying it does not give the labels"):
        HumanCritic().show(recording, labels, log[:2])


def test_the_last_legal_target_not_marked_bad_cannot_be_marked_bad(critic):
    legal = [int(k) for k in np.flatnonzero(critic.legal(0, 0))]
    for k in legal[:-1]:
        critic.mark(0, 0, k, False)
    with pytest.raises(ValueError, match=f"cannot mark target {legal[-1]} of unit 0 at step 0 "
                                         "bad: every other legal target is marked bad"):
        critic.mark(0, 0, legal[-1], False)
    assert critic.mark(0, 0, legal[-1], True) == "added"  # good is fine
    with pytest.raises(ValueError, match="every other legal target is marked bad"):
        critic.mark(0, 0, legal[-1], False)  # and moving it to bad is not
    assert critic.mark(0, 0, legal[0], False) == "removed"
    assert critic.mark(0, 0, legal[-1], False) == "moved"  # one target is unmarked now


def test_saved_labels_with_every_target_bad_are_refused(recording):
    legal = [int(k) for k in np.flatnonzero(_shown(recording).legal(0, 0))]
    labels = [Label(0, 0, k, False) for k in legal]
    with pytest.raises(ValueError, match="every legal target of unit 0 at step 0 is marked bad"):
        HumanCritic().show(recording, labels)


def _shown(recording):
    c = HumanCritic()
    c.show(recording)
    return c


def test_undo_of_an_old_log_stops_short_of_a_decision_with_every_target_bad(recording):
    # a log saved before the rule: every legal target of (0, 0) bad, then one unmarked
    legal = [int(k) for k in np.flatnonzero(_shown(recording).legal(0, 0))]
    log = [Label(0, 0, k, False) for k in legal] + [Label(0, 0, legal[-1], False),
                                                    Label(1, 2, 8, True)]
    labels = [Label(0, 0, k, False) for k in legal[:-1]] + [Label(1, 2, 8, True)]
    critic = HumanCritic()
    critic.show(recording, labels, log)
    assert critic.labels == sorted(labels)
    assert critic.undo() and critic.labels == sorted(labels[:-1])
    assert not critic.undo(), "one more undo would mark every target of (0, 0) bad"


@pytest.mark.parametrize(("args", "message"), [
    ((0, 1, 7, "no"), "must be good=True or good=False; got 'no'"),
    ((0, 1, 7, 2), "must be good=True or good=False; got 2"),
    ((0, 1, 7, None), "must be good=True or good=False; got None"),
    ((0, True, 7, True), "unit must be a friendly slot 0..4; got True"),
    ((0, 1, np.True_, True), r"target must be a unit 0..9; got np.True_"),
    ((False, 1, 7, True), "step must be in"),
])
def test_a_mark_takes_integers_and_a_bool_only(critic, args, message):
    with pytest.raises(ValueError, match=message):
        critic.mark(*args)
    assert critic.labels == []
    critic.mark(np.int64(0), np.int64(1), np.int64(7), np.True_)  # numpy's are fine
    assert critic.labels == [Label(0, 1, 7, True)]


def test_saved_labels_whose_mark_is_not_a_bool_are_refused(recording):
    with pytest.raises(ValueError, match="must be good=True or good=False; got 'false'"):
        HumanCritic().show(recording, [Label(0, 1, 7, "false")])
