"""Live and replay agree after every event of a session with refits, thresholds, play/pause and
resets (issue: Reset showed one threshold live and another on replay)."""

from __future__ import annotations

import numpy as np
import pytest

from workbench import recording
from workbench.model.settings import default
from workbench.session import Session
from workbench.tasks.dust import TASK


def state(session: Session) -> dict:
    """Everything a user sees that events change, plus the confidence gate."""
    return {
        "poses": session.poses,
        "observed": session.observed,
        "windows": session.windows,
        "time": session.time,
        "threshold": session.confidence_threshold,
        "settings": session.settings,
        "playing": session.playing,
        "novelty_gate": session.novelty_gate,
        "gate": session.confidence_gate.tolist(),
    }


def drive(session: Session) -> None:
    """The issue's scenario, then play/pause, a novel placement with its gate, and Reset all."""
    session.refit(n_components=20, reg=1.0)
    session.refit(n_components=20, reg=1e-8)
    session.refit(n_components=TASK.default_n_components, reg=default("reg"))  # the defaults again
    for value in (19.0, -50.0, 13.0):
        session.set_confidence_threshold(value)
    session.set_observed("dust_2", False)
    session.reset()
    session.play()
    for t in (0.5, 1.0, 1.55):
        session.advance(t)
    session.pause()
    session.set_observation_window("dust_1", 2.0, 5.0)
    session.move_frame("dust_2", x=0.98, y=-0.55)
    session.set_novelty_gate(True)
    session.reset(all=True)


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """(live states by seq, session folder): a live session whose subscriber reads the outputs
    after every event, as the viser view does."""
    live = Session()
    states: dict[int, dict] = {}
    live.subscribe(lambda event, s: states.__setitem__(event.seq, state(s)))
    folder = recording.record(live, tmp_path_factory.mktemp("sessions"), rrd=False)
    drive(live)
    recording.stop_recording(folder)
    return states, folder


def test_replay_equals_live_after_every_event(recorded) -> None:
    states, folder = recorded
    assert len(states) == 14  # 3 refits, 3 thresholds, hide, reset, play, pause, window,
    # move, novelty gate, reset all -- the three advances are no events
    for seq, live_state in states.items():
        assert state(recording.replay(folder, until=seq)) == live_state, f"after event {seq}"


def test_reset_keeps_the_users_threshold_and_reset_all_restores_a_fresh_sessions(recorded) -> None:
    states, _ = recorded
    fresh = Session().confidence_threshold  # the default K and reg: the settings after the refits
    assert states[7]["threshold"] == 13.0  # "reset": the threshold the user set stays
    assert states[7]["observed"]["dust_2"] and states[7]["time"] == 0.0
    assert states[13]["threshold"] == fresh  # "reset all"


def test_play_is_recorded_as_play_and_pause_with_the_time_at_pause(recorded) -> None:
    states, folder = recorded
    names = [event["name"] for _, event in recording.read_events(folder).events]
    assert names.count("set_time") == 0
    assert names[8:10] == ["play", "pause"]
    assert states[8]["time"] == 0.0 and states[8]["playing"]
    assert states[9]["time"] == 1.55 and not states[9]["playing"]


def test_an_old_log_reset_without_all_replays_as_reset_all(tmp_path) -> None:
    live = Session()
    folder = recording.record(live, tmp_path, rrd=False)
    live.set_confidence_threshold(20.0)
    live.reset(all=True)
    recording.stop_recording(folder)
    events = folder / recording.EVENTS_FILE
    events.write_text(events.read_text().replace('"args":{"all":true}', '"args":{}'))
    assert '"all"' not in events.read_text()
    assert recording.replay(folder).confidence_threshold == Session().confidence_threshold
    np.testing.assert_array_equal(recording.replay(folder).confidence_gate, live.confidence_gate)
