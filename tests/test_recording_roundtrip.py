"""A recording started mid-way, after every field of the session state was changed, replays to the
same state and the same outputs (the header must carry all of it: dataset, settings, poses,
observed flags, observation windows, threshold and time)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest

from workbench import io, recording
from workbench.session import Session
from workbench.tasks.demoset import DemoSet


@pytest.fixture(scope="module")
def subset_path(tmp_path_factory) -> Path:
    """A dataset other than the bundled one: its first four demonstrations."""
    bundled = io.load_dataset()
    subset = DemoSet(
        bundled.demos[:4], bundled.frame_names, bundled.output_names, bundled.output_units,
        bundled.poses[:4],
    )
    return io.save_dataset(tmp_path_factory.mktemp("subset") / "subset.npz", subset)


def state(s: Session) -> dict[str, Any]:
    return {
        "dataset": s.dataset_path,
        "settings": s.settings,
        "poses": s.poses,
        "observed": s.observed,
        "windows": s.windows,
        "time": s.time,
        "threshold": s.confidence_threshold,
    }


def outputs(s: Session) -> dict[str, np.ndarray]:
    rep = s.reproduction
    return {
        "mean": rep.mean,
        "covariance": rep.covariance,
        "importance": rep.importance,
        "log_precision": rep.log_precision,
        "availability": s.availability(),
        "gate": s.confidence_gate,
        "tube": np.asarray(s.tube.vertices),
    }


def change_everything(s: Session, dataset: Path) -> None:
    """Every field of the state away from its default (settings both fit and reproduction ones)."""
    s.load_demonstrations(dataset)
    s.refit(n_components=5, reg=1e-3, e_step="frames", fusion="frames", covariance="moment",
            random_state=1)
    s.move_frame("dust_pan", x=0.5, y=-0.3, yaw=-1.2)
    s.move_frame("dust_1", x=0.6, y=0.3, yaw=0.7)
    s.move_frame("dust_2", x=0.8, y=0.0, yaw=-0.5)
    s.set_observed("dust_2", False)
    s.set_observation_window("dust_1", 1.0, 6.0)
    s.set_observation_window("dust_pan", 2.5, 9.5)
    s.set_confidence_threshold(s.default_confidence_threshold + 2.5)
    s.set_time(3.25)


def assert_same(replayed: Session, live: Session) -> None:
    assert state(replayed) == state(live)
    want = outputs(live)
    for key, value in outputs(replayed).items():
        np.testing.assert_allclose(value, want[key], rtol=1e-10, atol=1e-12, err_msg=key)


@pytest.mark.parametrize("later_events", [False, True], ids=["header-only", "with-later-events"])
def test_recording_started_mid_way_replays_every_field(subset_path, tmp_path, later_events):
    live = Session()
    change_everything(live, subset_path)
    assert live.confidence_gate.any() and not live.availability().all()
    default = state(Session())
    changed = state(live)
    assert all(changed[key] != default[key] for key in default), "every field must differ"

    folder = recording.record(live, tmp_path, rrd=False)
    if later_events:
        live.move_frame("dust_1", yaw=1.1)
        live.set_observation_window("dust_2", 0.5, 4.0)
        live.set_observed("dust_2", True)
        live.refit(covariance="paper")
        live.set_time(8.0)
    recording.stop_recording(live)

    assert_same(recording.replay(folder), live)


def test_replay_until_the_first_event_stops_in_that_state(subset_path, tmp_path):
    live = Session()
    change_everything(live, subset_path)
    folder = recording.record(live, tmp_path, rrd=False)
    live.set_observation_window("dust_pan", 0.0, 5.0)
    first = state(live), outputs(live)
    live.set_observed("dust_pan", False)
    recording.stop_recording(live)
    first_seq = recording.read_events(folder).events[0][1]["seq"]
    replayed = recording.replay(folder, until=first_seq)
    assert state(replayed) == first[0]
    for key, value in outputs(replayed).items():
        np.testing.assert_allclose(value, first[1][key], rtol=1e-10, atol=1e-12, err_msg=key)


def test_recording_started_after_a_reset_replays_the_default_threshold(tmp_path):
    """After a reset the threshold is the model's default, which replay must not overwrite."""
    live = Session(n_components=5)
    live.set_confidence_threshold(40.0)
    live.move_frame("dust_1", x=0.7)
    live.reset()
    folder = recording.record(live, tmp_path, rrd=False)
    live.set_time(1.0)
    recording.stop_recording(live)
    assert_same(recording.replay(folder), live)
