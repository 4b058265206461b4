"""Undo of the last change (#29): each undoable operation taken back to the state before it,
checked against a fresh Session driven to that state directly; nothing-to-undo refusals; and the
``undo`` event replays exactly, through ``apply`` and from a recorded session folder."""

from __future__ import annotations

import numpy as np
import pytest
from _pbdlib import pbdlib_file

from workbench.recording import record, replay, stop_recording
from workbench.session import Session
from workbench.session.undoing import MAX_UNDO


def visible(s: Session) -> dict:
    """What a user sees of a session's state, and its outputs."""
    return {
        "poses": s.poses, "observed": s.observed, "windows": s.windows, "time": s.time,
        "threshold": s.confidence_threshold, "by_user": s.threshold_set_by_user,
        "settings": s.settings, "novelty_gate": s.novelty_gate, "training": s.training_record,
        "mean": s.reproduction.mean.tolist(), "gate": s.confidence_gate.tolist(),
    }


def test_each_change_is_undone_back_to_a_fresh_sessions_state() -> None:
    s, fresh = Session(), Session()
    s.set_time(2.0)
    fresh.set_time(2.0)
    steps = [
        lambda x: x.move_frame("dust_1", x=0.5, y=0.1, yaw=0.3),
        lambda x: x.set_observed("dust_2", False),
        lambda x: x.set_observation_window("dust_1", 1.0, 6.0),
        lambda x: x.set_confidence_threshold(14.0),
        lambda x: x.set_novelty_gate(True),
        lambda x: x.refit(reg=1e-3),
    ]
    states = [visible(s)]
    for step in steps:
        step(s)
        states.append(visible(s))
    for k in range(len(steps), 0, -1):
        undone = s.undo()
        assert visible(s) == states[k - 1], f"undo of step {k} ({undone})"
    assert visible(s) == visible(fresh) and not s.can_undo
    assert [e.args["undoes"] for e in s.events if e.name == "undo"] == [
        "refit", "set_novelty_gate", "set_confidence_threshold", "set_observation_window",
        "set_observed", "move_frame",
    ]


def test_nothing_to_undo_is_refused_without_an_event_and_unchanged_changes_leave_nothing() -> None:
    s = Session()
    with pytest.raises(ValueError, match="nothing to undo"):
        s.undo()
    assert not s.events
    pose = s.poses["dust_1"]
    s.move_frame("dust_1", x=pose[0], y=pose[1], yaw=pose[2])  # where it was: no change
    s.reset()  # at the defaults already: no change
    s.refit(**s.settings)  # the same settings: no change
    s.set_time(3.0)
    s.play()
    s.pause()
    assert not s.can_undo and s.undoable is None
    with pytest.raises(ValueError, match="nothing to undo"):
        s.undo()
    assert [e.name for e in s.events] == ["move_frame", "reset", "refit", "set_time", "play", "pause"]


def test_undo_keeps_the_time_but_undoing_reset_restores_it() -> None:
    s = Session()
    s.move_frame("dust_1", x=0.5)
    s.set_time(4.0)
    s.undo()  # the move; the time stays where the user put it
    assert s.time == 4.0 and s.poses == Session().poses
    s.move_frame("dust_2", x=0.9)
    s.set_confidence_threshold(15.0)
    moved, threshold = s.poses, s.confidence_threshold
    s.reset(all=True)
    assert s.time == 0.0
    assert s.undo() == "reset"
    assert s.time == 4.0 and s.poses == moved and s.confidence_threshold == threshold
    assert s.threshold_set_by_user


def test_undoing_a_refit_and_a_taught_demonstration_restores_the_model_without_fitting() -> None:
    s = Session()
    model, bic = s.model, s.bic
    s.refit(n_components=3)
    refitted = s.model
    samples = np.column_stack([s.t, s.reproduction.mean])
    s.add_demonstration(samples)
    fits = s.stats["fits"]
    assert s.undo() == "add_demonstration"
    assert s.model is refitted and len(s.demonstrations) == s.loaded_demoset.n_demos
    assert s.undo() == "refit"
    assert s.model is model and s.bic == bic and s.settings == Session().settings
    assert s.stats["fits"] == fits  # nothing refitted
    s.remove_demonstration(0)
    assert s.undo() == "remove_demonstration"
    assert s.training_record == Session().training_record and s.model is model


def test_undoing_another_tasks_dataset_brings_the_first_task_back() -> None:
    s = Session()
    s.move_frame("dust_1", x=0.5)
    s.set_time(4.0)
    before = visible(s)
    s.load_demonstrations(str(pbdlib_file("Data02.mat")), time_scale=0.1)
    assert s.frame_names == ("frame_1", "frame_2")
    assert s.undo() == "load_demonstrations"
    assert s.frame_names == Session().frame_names and visible(s) == before
    assert s.dataset_path is None


def test_undo_names_what_it_undoes_and_refuses_another_name() -> None:
    s = Session()
    s.set_observed("dust_1", False)
    assert s.undoable == "set_observed"
    with pytest.raises(ValueError, match="undo of 'move_frame' asked, but the last change is 'set_observed'"):
        s.apply("undo", {"undoes": "move_frame"})
    assert s.events[-1].name == "set_observed"
    s.apply("undo", {"undoes": "set_observed"})
    assert s.observed["dust_1"] and s.events[-1].args == {"undoes": "set_observed"}


def test_at_most_max_undo_changes_are_kept() -> None:
    s = Session()
    for i in range(MAX_UNDO + 5):
        s.set_confidence_threshold(10.0 + i * 0.01)
    for _ in range(MAX_UNDO):
        s.undo()
    assert s.confidence_threshold == pytest.approx(10.0 + 4 * 0.01) and not s.can_undo


def drive(s: Session) -> None:
    """Changes and undos interleaved (an undo in the middle of a run of changes, twice in a row,
    after a taught demonstration)."""
    s.move_frame("dust_1", x=0.5, y=0.1)
    s.set_observed("dust_2", False)
    s.undo()
    s.move_frame("dust_pan", x=0.8)
    s.set_confidence_threshold(13.0)
    s.set_time(2.5)
    s.undo()
    s.undo()
    s.refit(n_components=4)
    s.add_demonstration(np.column_stack([s.t, s.reproduction.mean]))
    s.undo()
    s.set_observation_window("dust_1", 1.0, 5.0)


def test_undo_replays_exactly_through_apply_and_from_a_recording(tmp_path) -> None:
    live = Session()
    states: dict[int, dict] = {}
    live.subscribe(lambda event, s: states.__setitem__(event.seq, visible(s)))
    folder = record(live, sessions_dir=tmp_path, rrd=False)
    drive(live)
    stop_recording(folder)
    again = Session()
    for event in live.events:
        again.apply(event.name, event.args)
    assert visible(again) == visible(live)
    assert [e.args for e in again.events] == [e.args for e in live.events]
    for seq, state in states.items():
        assert visible(replay(folder, until=seq)) == state, f"after event {seq}"
    assert live.poses["dust_1"][:2] == (0.5, 0.1) and live.observed["dust_2"]
    assert live.poses["dust_pan"] == Session().poses["dust_pan"]
