"""Sessions on other tasks (pbdlib's Data02) and demonstrations taught through the Session API."""

from __future__ import annotations

import json

import numpy as np
import pytest
from _pbdlib import pbdlib_file

from workbench import io
from workbench.model import TPGMM
from workbench.recording import record, replay, stop_recording
from workbench.session import Session


@pytest.fixture(scope="module")
def data02():
    return str(pbdlib_file("Data02.mat"))


def test_a_session_on_data02_has_its_two_frames_and_a_2d_reproduction(data02):
    s = Session(dataset=data02, time_scale=0.1, n_components=3)
    assert s.frame_names == ("frame_1", "frame_2") and s.movable_frames == s.frame_names
    assert s.settings["n_components"] == 3 and s.time_range == pytest.approx((0.001, 0.2))
    rep = s.reproduction
    assert rep.mean.shape == (200, 2)
    # the default poses are the first demonstration's: the reproduction is the model's own
    demos = io.load_dataset(data02, time_scale=0.1).demos
    model = TPGMM(n_components=3).fit(demos)
    expected = model.reproduce(demos[0].data[:, 0], demos[0].task)
    assert rep.mean == pytest.approx(expected.mean, abs=1e-10)
    assert s.tube.is_watertight or len(s.tube.vertices) > 0


def test_data02_frames_move_within_the_workspace_and_keep_their_reflection(data02):
    s = Session(dataset=data02, time_scale=0.1, n_components=3)
    s.move_frame("frame_2", x=0.1, y=0.2, yaw=0.3)
    A = s.reproduction  # recomputed
    assert A.mean.shape == (200, 2)
    (x0, x1), _ = s.task.workspace
    with pytest.raises(ValueError, match="outside the workspace"):
        s.move_frame("frame_2", x=x1 + 1.0)
    assert s.poses["frame_2"] == pytest.approx((0.1, 0.2, 0.3))


def test_hiding_the_last_observed_frame_is_refused(data02):
    s = Session(dataset=data02, time_scale=0.1, n_components=3)
    s.set_observed("frame_1", False)
    n_events = len(s.events)
    rule = "the model needs at least one observed frame at every step (observe another frame first)"
    with pytest.raises(ValueError) as error:
        s.set_observed("frame_2", False)
    assert str(error.value) == (
        f"hiding 'frame_2' there would leave no observed frame at t = {s.t[0]:g}..{s.t[-1]:g}; {rule}"
    )
    with pytest.raises(ValueError) as error:
        s.set_observation_window("frame_2", 0.05, 0.2)
    before = s.t[s.t < 0.05]  # the steps the window leaves out
    assert str(error.value) == (
        f"hiding 'frame_2' there would leave no observed frame at t = {before[0]:g}..{before[-1]:g}; {rule}"
    )
    assert s.observed["frame_2"] and len(s.events) == n_events


def _take(session: Session, n: int = 60) -> np.ndarray:
    """A taught movement near the first demonstration: its samples, a little shifted."""
    demo = session.demoset.demos[0]
    rows = np.linspace(0, demo.n_steps - 1, n).astype(int)
    samples = demo.data[rows].copy()
    samples[:, 1:3] += 0.01
    return samples


def test_a_taught_demonstration_joins_with_the_current_frames_and_availability():
    s = Session()
    before = s.demoset.n_demos
    s.move_frame("dust_1", x=0.5, y=0.3, yaw=0.2)
    s.set_observation_window("dust_2", 2.0, 6.0)
    samples = _take(s)
    s.add_demonstration(samples)
    demo = s.demoset.demos[-1]
    assert s.demoset.n_demos == before + 1
    assert np.array_equal(demo.data, samples)
    j1, j2 = s.frame_names.index("dust_1"), s.frame_names.index("dust_2")
    # the current pose of dust_1 is its task parameter (A = blockdiag(1, R(0.2), 1), b = pose)
    assert demo.b[0, j1, 1:3] == pytest.approx([0.5, 0.3]) and demo.b[0, j1, 4] == pytest.approx(0.2)
    t = samples[:, 0]
    assert np.array_equal(demo.available[:, j2], (t >= 2.0) & (t <= 6.0))
    info = s.demonstrations[-1]
    assert info.origin == "taught" and info.frames_missing == ("dust_2",)
    assert s.events[-1].name == "add_demonstration"
    assert s.settings["n_components"] == s.model.n_components


def test_a_frame_hidden_while_teaching_is_missing_in_that_demonstration():
    s = Session()
    s.set_observed("dust_1", False)
    s.add_demonstration(_take(s))
    j = s.frame_names.index("dust_1")
    assert not s.demoset.demos[-1].available[:, j].any()
    assert "dust_1" not in s.demonstrations[-1].frames_seen


@pytest.mark.parametrize(
    ("samples", "message"),
    [
        (np.zeros((1, 5)), "at least two samples"),
        (np.zeros((5, 4)), r"shape \(T, 5\)"),
        (np.array([[0.0, 0.5, 0.0, 0.1, 0.0], [0.0, 0.5, 0.0, 0.1, 0.0]]), "strictly increasing"),
        (np.array([[0.0, 0.5, 0.0, 0.1, 0.0], [1.0, np.nan, 0.0, 0.1, 0.0]]), "finite"),
        (np.array([[0.0, 0.5, 0.0, 0.1, 0.0], [1.0, 50.0, 0.0, 0.1, 0.0]]), "far outside the workspace"),
        ("abc", "rows"),
    ],
)
def test_bad_samples_are_refused_changing_nothing(samples, message):
    s = Session()
    n_events, n_demos = len(s.events), s.demoset.n_demos
    with pytest.raises(ValueError, match=message):
        s.add_demonstration(samples)
    assert len(s.events) == n_events and s.demoset.n_demos == n_demos


def test_removing_a_demonstration_refits_and_refuses_what_would_break_the_model(data02):
    s = Session(dataset=data02, time_scale=0.1, n_components=3)
    s.remove_demonstration(3)
    assert s.demoset.n_demos == 3 and s.events[-1].name == "remove_demonstration"
    expected = TPGMM(n_components=3).fit(io.load_dataset(data02, time_scale=0.1).demos[:3])
    assert s.model.priors_ == pytest.approx(expected.priors_, abs=1e-12)
    with pytest.raises(ValueError, match="no demonstration 7"):
        s.remove_demonstration(7)
    one = Session(dataset=data02, time_scale=0.1, n_components=3)
    for _ in range(3):
        one.remove_demonstration(0)
    with pytest.raises(ValueError, match="only demonstration"):
        one.remove_demonstration(0)


def test_removing_the_only_demonstration_that_saw_a_frame_is_refused():
    s = Session()
    s.set_observed("dust_2", False)
    s.add_demonstration(_take(s))
    for _ in range(s.demoset.n_demos - 2):
        s.remove_demonstration(0)
    # left: bundled demo 5 (sees dust_2) and the taught one (does not)
    with pytest.raises(ValueError, match=r"never observed"):
        s.remove_demonstration(0)


def test_save_dataset_reads_back_with_the_same_demonstrations(tmp_path):
    s = Session()
    s.add_demonstration(_take(s))
    path = s.save_dataset(tmp_path / "taught.npz")
    again = Session(dataset=path)
    assert again.demoset.n_demos == s.demoset.n_demos
    assert [d.origin for d in again.demonstrations] == [d.origin for d in s.demonstrations]
    for a, b in zip(again.demoset.demos, s.demoset.demos, strict=True):
        assert np.array_equal(a.data, b.data) and np.array_equal(a.available, b.available)
    assert again.model.priors_ == pytest.approx(s.model.priors_, abs=1e-12)
    side = json.loads((tmp_path / "taught.json").read_text())
    assert side["meta"]["task"] == "dust_sweep" and "task" not in side  # named, not copied
    assert again.task == s.task


def test_teaching_replays_to_the_same_training_set_and_model(tmp_path):
    s = Session()
    folder = record(s, sessions_dir=tmp_path)
    s.set_observed("dust_2", False)
    s.add_demonstration(_take(s))
    s.set_observed("dust_2", True)
    s.remove_demonstration(0)
    stop_recording(folder)
    replayed = replay(folder)
    assert replayed.training_record == s.training_record
    assert replayed.model.priors_ == pytest.approx(s.model.priors_, abs=1e-12)
    assert replayed.reproduction.mean == pytest.approx(s.reproduction.mean, abs=1e-12)


def test_a_recording_started_after_teaching_restores_the_training_set(tmp_path):
    s = Session()
    s.add_demonstration(_take(s))
    s.remove_demonstration(1)
    folder = record(s, sessions_dir=tmp_path)
    s.move_frame("dust_1", x=0.6)
    stop_recording(folder)
    replayed = replay(folder)
    assert replayed.training_record == s.training_record
    assert replayed.reproduction.mean == pytest.approx(s.reproduction.mean, abs=1e-12)


def test_a_data02_session_records_its_time_scale_and_replays(tmp_path, data02):
    s = Session(dataset=data02, time_scale=0.1, n_components=3)
    folder = record(s, sessions_dir=tmp_path)
    s.move_frame("frame_2", x=0.0, y=0.1, yaw=0.2)
    stop_recording(folder)
    replayed = replay(folder)
    assert replayed.time_scale == 0.1
    assert replayed.reproduction.mean == pytest.approx(s.reproduction.mean, abs=1e-12)


def test_frame_gaussians_carry_the_evidence_of_each_component():
    s = Session(n_components=6)
    gaussians = s.frame_gaussians
    for name in s.frame_names:
        evidence = gaussians[name].evidence
        assert evidence.shape == (6,) and np.all((evidence >= 0) & (evidence <= 1))
        # by hand: the share is the frame's observed responsibility over min_evidence, capped at 1
        j = s.frame_names.index(name)
        expected = np.minimum(1.0, s.model.frame_evidence_[:, j] / s.model.min_evidence_)
        assert evidence == pytest.approx(expected)


@pytest.mark.filterwarnings("ignore::workbench.model.exceptions.ConvergenceWarning")
def test_a_frame_seen_at_15_points_gives_its_gaussians_the_evidence_15_of_20(tmp_path):
    """dust_2 observed only at the first 15 steps of the first demonstration: the component
    that holds the start has 15 observed points of the 20 (``min_evidence``) that count as
    plenty, 0.75 in points; but they all come from one demonstration, which says nothing of the
    variation between demonstrations (issue 24, item 2), so its share is the floor 1e-10; every
    other component saw none of dust_2 (the overlay fades them all)."""
    import dataclasses

    from workbench.model import Demonstration

    bundled = io.load_dataset(io.bundled_dataset_path())
    demos = []
    for i, demo in enumerate(bundled.demos):
        available = np.array(demo.available)
        available[15 if i == 0 else 0 :, bundled.frame_names.index("dust_2")] = False
        demos.append(Demonstration(demo.data, demo.A, demo.b, available))
    path = io.save_dataset(tmp_path / "rare.npz", dataclasses.replace(bundled, demos=demos))
    s = Session(dataset=path, n_components=6)
    assert s.model.min_evidence_ == 20.0
    before = s.stats["gaussians"]
    j = bundled.frame_names.index("dust_2")
    points = np.sort(s.model.frame_evidence_[:, j])
    assert points[-1] / s.model.min_evidence_ == pytest.approx(15 / 20, abs=0.01)
    np.testing.assert_allclose(points[:-1], 0.0, atol=0.02)
    assert s.model.demo_evidence_[np.argmax(s.model.frame_evidence_[:, j]), j] == pytest.approx(1.0)
    assert np.all(s.frame_gaussians["dust_2"].evidence <= 1e-10)
    assert np.all(s.frame_gaussians["dust_1"].evidence == 1.0)  # seen everywhere: plenty
    s.move_frame("dust_1", x=0.6, y=0.2)
    s.frame_gaussians  # noqa: B018
    assert s.stats["gaussians"] == before + 2  # once per frames version


def test_frame_gaussians_are_the_local_gaussians_moved_by_the_frame_pose_by_hand():
    """Fig. 3 overlay of a moved, turned dust_1: ``A Z^mu + b`` and ``A Z^Sigma A^T`` output
    blocks, with the dust task's frame written out by hand: A = blockdiag(1, R(yaw), 1, 1),
    b = (0, x, y, table height, yaw) (x, y and the broom angle follow the frame)."""
    from workbench.tasks.dust import TABLE_HEIGHT

    s = Session(n_components=6)
    x, y, yaw = 0.55, 0.25, 0.7
    s.move_frame("dust_1", x=x, y=y, yaw=yaw)
    c, si = np.cos(yaw), np.sin(yaw)
    A = np.eye(5)
    A[1:3, 1:3] = [[c, -si], [si, c]]
    b = np.array([0.0, x, y, TABLE_HEIGHT, yaw])
    j = s.frame_names.index("dust_1")
    got = s.frame_gaussians["dust_1"]
    for i in range(6):
        mean = A @ s.model.means_[j, i] + b
        cov = A @ s.model.covariances_[j, i] @ A.T
        np.testing.assert_allclose(got.means[i], mean[1:], atol=1e-12)
        np.testing.assert_allclose(got.covariances[i], cov[1:, 1:], atol=1e-12)
    # the fixed robot frame at the origin: the model's own Gaussians, outputs only
    robot = s.frame_gaussians["robot"]
    k = s.frame_names.index("robot")
    rx, ry, ryaw = s.task.default_poses["robot"]
    assert (rx, ry, ryaw) == (0.0, 0.0, 0.0)
    np.testing.assert_allclose(robot.means, s.model.means_[k][:, 1:] + [0, 0, TABLE_HEIGHT, 0], atol=1e-12)
    np.testing.assert_allclose(robot.covariances, s.model.covariances_[k][:, 1:, 1:], atol=1e-12)


@pytest.mark.parametrize(
    ("samples", "message"),
    [
        ([[0.0, 0.5, 0.0, 0.1, 0.0], [1.0, 0.5, 0.0, 0.1, 0.0], [1.0, 0.5, 0.0, 0.1, 0.0],
          [2.0, 0.5, 0.0, 0.1, 0.0]],
         "sample times must be strictly increasing; row 2 has t = 1 after 1"),
        ([[0.0, 0.5, 0.0, 0.1, 0.0], [2.0, 0.5, 0.0, 0.1, 0.0], [1.0, 0.5, 0.0, 0.1, 0.0]],
         "sample times must be strictly increasing; row 2 has t = 1 after 2"),
        ([[0.0, 0.5, 0.0, 0.1, 0.0], [1.0, 0.5, 0.0, 0.1, 0.0], [2.0, 0.5, np.inf, 0.1, 0.0]],
         "samples must be finite; row 2 is [2.0, 0.5, inf, 0.1, 0.0]"),
        (None, "samples must be a (T, 5) array of rows [t, x, y, z, angle]"),
        (b"abc", "samples must be a (T, 5) array of rows [t, x, y, z, angle]"),
        ([["a", "b", "c", "d", "e"]] * 2, "samples must be numbers in rows [t, x, y, z, angle], got list"),
        (np.zeros((3, 4)), "samples must have shape (T, 5): rows [t, x, y, z, angle]; got shape (3, 4)"),
        (np.zeros((1, 5)), "a demonstration needs at least two samples, got 1"),
    ],
    ids=["repeated time", "time going back", "inf", "None", "bytes", "text", "columns", "one row"],
)
def test_refused_samples_say_exactly_what_is_wrong(samples, message):
    """The messages as a user reads them, written out by hand (rows counted from 0)."""
    s = Session()
    assert s.task.output_names == ("x", "y", "z", "angle")
    with pytest.raises(ValueError) as error:
        s.add_demonstration(samples)
    assert str(error.value) == message
