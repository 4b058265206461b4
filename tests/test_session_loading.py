"""Loading another task's dataset, what a reset restores afterwards, removing demonstrations,
playback, and the refusals on the way, each checked against a fresh Session built directly in
the same state or against the message written out by hand."""

from __future__ import annotations

import numpy as np
import pytest
from _pbdlib import pbdlib_file

from workbench.recording import record, replay, stop_recording
from workbench.session import Session


@pytest.fixture(scope="module")
def data02() -> str:
    return str(pbdlib_file("Data02.mat"))


def test_loading_another_tasks_dataset_is_a_fresh_session_of_it(data02: str) -> None:
    s = Session()
    s.move_frame("dust_1", x=0.5)
    s.set_time(4.0)
    s.set_confidence_threshold(12.0)
    _ = s.reproduction, s.confidence_gate  # computed (and cached) before the load
    before = s.versions
    s.load_demonstrations(data02, time_scale=0.1)
    fresh = Session(dataset=data02, time_scale=0.1, n_components=s.settings["n_components"])  # kept
    after = s.versions
    assert after.frames > before.frames and after.time > before.time and after.threshold > before.threshold
    np.testing.assert_array_equal(s.t, fresh.t)
    np.testing.assert_allclose(s.reproduction.mean, fresh.reproduction.mean, atol=1e-12)
    assert s.confidence_threshold == fresh.confidence_threshold
    assert s.poses == fresh.poses and s.time == fresh.time
    np.testing.assert_array_equal(s.confidence_gate, fresh.confidence_gate)
    loaded = [demo.data for demo in s.loaded_demoset.demos]
    assert len(loaded) == fresh.loaded_demoset.n_demos
    for mine, theirs in zip(loaded, fresh.loaded_demoset.demos, strict=True):
        np.testing.assert_array_equal(mine, theirs.data)
    assert s.events[-1].name == "load_demonstrations"
    assert s.events[-1].args == {"path": data02, "time_scale": 0.1}


def test_a_recorded_load_with_a_time_scale_replays(data02: str, tmp_path) -> None:
    s = Session()
    folder = record(s, sessions_dir=tmp_path, rrd=False)
    s.load_demonstrations(data02, time_scale=0.1)
    stop_recording(folder)
    replayed = replay(folder)
    np.testing.assert_array_equal(replayed.t, s.t)
    np.testing.assert_allclose(replayed.reproduction.mean, s.reproduction.mean, atol=1e-12)


def test_a_threshold_set_before_loading_another_task_is_not_kept_by_a_later_reset(data02: str) -> None:
    s = Session()
    s.set_confidence_threshold(12.0)
    s.load_demonstrations(data02, time_scale=0.1)
    s.refit(n_components=2)
    s.reset()  # the threshold was not set on this task: it becomes the current model's default
    fresh = Session(dataset=data02, time_scale=0.1, n_components=2)
    assert s.confidence_threshold == fresh.confidence_threshold


def test_after_reset_all_a_later_reset_follows_the_models_default_again() -> None:
    s = Session()
    s.set_confidence_threshold(12.0)
    s.reset(all=True)
    s.refit(n_components=4)
    s.reset()
    expected = Session(n_components=4).confidence_threshold
    assert s.confidence_threshold == expected != Session().confidence_threshold


def test_a_bad_time_scale_is_refused_by_name(data02: str) -> None:
    with pytest.raises(ValueError) as error:
        Session().load_demonstrations(data02, time_scale="0.1")
    assert str(error.value) == "time_scale must be a number, got '0.1'"


# -- removing demonstrations --------------------------------------------------------------------


def taught(session: Session) -> np.ndarray:
    demo = session.demoset.demos[0]
    samples = demo.data[np.linspace(0, demo.n_steps - 1, 60).astype(int)].copy()
    samples[:, 1:3] += 0.01
    return samples


def test_removing_the_last_demonstration_that_saw_a_frame_names_it() -> None:
    s = Session()
    s.set_observed("dust_2", False)
    s.add_demonstration(taught(s))
    for _ in range(s.demoset.n_demos - 2):
        s.remove_demonstration(0)
    events = len(s.events)
    with pytest.raises(ValueError) as error:
        s.remove_demonstration(0)
    assert str(error.value) == (
        "removing demonstration 0 would leave frame(s) ['dust_2'] never observed; "
        "the model needs each frame seen in at least one demonstration"
    )
    assert len(s.events) == events


def test_a_demonstration_index_past_the_list_is_refused_with_the_range() -> None:
    s = Session()
    n = s.demoset.n_demos
    with pytest.raises(ValueError) as error:
        s.remove_demonstration(n)
    assert str(error.value) == f"no demonstration {n}; the training list has 0..{n - 1}"
    with pytest.raises(ValueError, match=r"^index must be"):
        s.remove_demonstration("first")


def test_the_only_demonstration_cannot_be_removed(data02: str) -> None:
    s = Session(dataset=data02, time_scale=0.1, n_components=3)
    for _ in range(s.demoset.n_demos - 1):
        s.remove_demonstration(0)
    with pytest.raises(ValueError) as error:
        s.remove_demonstration(0)
    assert str(error.value) == "cannot remove the only demonstration; teach or load another first"


def test_removing_a_demonstration_keeps_the_others_poses_and_origins() -> None:
    s = Session()
    s.add_demonstration(taught(s))
    poses = list(s.demoset.poses)
    origins = [d.origin for d in s.demonstrations]
    assert origins[-1] == "taught" and set(origins[:-1]) == {"dataset"}
    s.remove_demonstration(1)
    assert list(s.demoset.poses) == poses[:1] + poses[2:]
    assert [d.origin for d in s.demonstrations] == origins[:1] + origins[2:]


def test_a_dataset_that_cannot_be_written_says_where(tmp_path) -> None:
    blocked = tmp_path / "a_file"
    blocked.write_text("not a folder")
    target = blocked / "set.npz"
    with pytest.raises(ValueError) as error:
        Session().save_dataset(target)
    assert str(error.value).startswith(f"cannot write the dataset to {str(target)!r}: ")


# -- playback -----------------------------------------------------------------------------------


def test_playback_moves_the_time_version_and_refuses_out_of_order_calls() -> None:
    s = Session()
    with pytest.raises(ValueError) as error:
        s.pause()
    assert str(error.value) == "playback is not running; nothing to pause"
    with pytest.raises(ValueError) as error:
        s.advance(1.0)
    assert str(error.value) == "advance moves the time only while playing; use set_time instead"
    versions = [s.versions.time]
    s.play()
    versions.append(s.versions.time)
    with pytest.raises(ValueError) as error:
        s.play()
    assert str(error.value) == "playback is already running; pause it first"
    s.advance(1.0)
    versions.append(s.versions.time)
    s.pause()
    versions.append(s.versions.time)
    assert np.all(np.diff(versions) >= 1), versions


# -- the reference reproduction -----------------------------------------------------------------


@pytest.mark.parametrize(("fusion", "covariance"), [("frames", "paper"), ("components", "moment")])
def test_the_reference_reproduction_uses_the_sessions_reproduction_settings(
    fusion: str, covariance: str
) -> None:
    s = Session(fusion=fusion, covariance=covariance)
    s.set_observed("dust_1", False)
    fresh = Session(fusion=fusion, covariance=covariance)  # every frame seen
    np.testing.assert_allclose(s.reference_reproduction.mean, fresh.reproduction.mean, atol=1e-12)
    np.testing.assert_allclose(
        s.reference_reproduction.log_precision, fresh.reproduction.log_precision, atol=1e-9
    )
