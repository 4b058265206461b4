"""Remembered frames in the Session (issue 23): the planned reproduction, the paper's drop beside
it, the ghost's uncertainty, and the online memory of a robot run, against hand formulas, the
dust generator's frames and independent reproductions."""

from __future__ import annotations

import numpy as np
import pytest

from workbench.model import TaskParameters
from workbench.model.field import ReferenceField
from workbench.session import Session
from workbench.session.robot import LiveRun

FRAME = "dust_1"


def diffusion(s: Session) -> float:
    """The documented memory noise, by hand: (0.05 x the RMS spread of the demonstrations'
    positions, the heading left out)^2 per the task's duration."""
    points = np.concatenate([d.data[:, [1 + i for i in s.task.position_dims]] for d in s.demoset.demos])
    spread = np.sqrt(np.mean(np.sum((points - points.mean(0)) ** 2, axis=1)))
    return (0.05 * spread) ** 2 / s.task.duration


def hand_task(s: Session, last_step: int) -> TaskParameters:
    """FRAME seen up to ``last_step``, then held at its (unchanged) pose with ``q (t - t_a) I`` on
    its origin's position outputs (not the heading); every other frame seen: built from the task's
    frames, not the memory."""
    t = s.t
    frames = s.task.task_parameters(s.poses, t)  # every frame seen, at its pose (static)
    j = s.frame_names.index(FRAME)
    cov = np.zeros(frames.A.shape)
    gap = np.arange(len(t)) > last_step
    variance = diffusion(s) * (t[gap] - t[last_step])
    for k in s.task.position_dims:
        cov[gap, j, 1 + k, 1 + k] = variance
    return TaskParameters(frames.A, frames.b, np.ones(frames.available.shape, bool), pose_covariance=cov)


@pytest.fixture(scope="module")
def windowed() -> Session:
    """FRAME seen only until t = 3 s, remembered."""
    s = Session()
    s.set_observation_window(FRAME, 0.0, 3.0)
    s.set_remember(FRAME, True)
    return s


def test_a_static_remembered_frame_is_held_at_its_true_pose_with_the_hand_uncertainty(windowed):
    s = windowed
    last = int(np.flatnonzero(s.t <= 3.0)[-1])
    expected = hand_task(s, last)
    memory = s.memory
    j = s.frame_names.index(FRAME)
    assert memory.estimated[:, j].tolist() == (np.arange(len(s.t)) > last).tolist()
    np.testing.assert_array_equal(memory.task.b, expected.b)  # the generator's pose: it did not move
    np.testing.assert_allclose(memory.pose_covariance, expected.pose_covariance, rtol=1e-12, atol=0)
    rep = s.model.reproduce(s.t, expected, fusion=s.settings["fusion"], covariance=s.settings["covariance"])
    np.testing.assert_allclose(s.reproduction.mean, rep.mean, rtol=0, atol=1e-12)


def test_the_remembered_reproduction_is_close_to_the_seen_one_and_the_drop_is_the_papers(windowed):
    s = windowed
    seen = Session()  # the frame seen throughout, at the same (default) poses
    paper = Session()
    paper.set_observation_window(FRAME, 0.0, 3.0)  # the paper: dropped outside its window
    np.testing.assert_array_equal(s.dropped_reproduction.mean, paper.reproduction.mean)
    remembered = np.abs(s.reproduction.mean - seen.reproduction.mean).max()
    dropped = np.abs(s.dropped_reproduction.mean - seen.reproduction.mean).max()
    assert dropped > 0.05 and remembered < 0.2 * dropped


def test_the_ghosts_radius_grows_as_the_hand_formula(windowed):
    s = windowed
    last = int(np.flatnonzero(s.t <= 3.0)[-1])
    assert s.remembered_pose(FRAME, float(s.t[last])) is None  # seen there: no ghost
    radii = []
    for n in range(last + 1, len(s.t), 17):
        ghost = s.remembered_pose(FRAME, float(s.t[n]))
        assert ghost.pose == s.poses[FRAME] and ghost.last_seen == s.t[last]
        np.testing.assert_allclose(ghost.radius, np.sqrt(diffusion(s) * (s.t[n] - s.t[last])), rtol=1e-12)
        radii.append(ghost.radius)
    assert np.all(np.diff(radii) > 0)


def test_an_unticked_remembered_frame_is_seen_at_the_start_only():
    s = Session()
    s.set_observed(FRAME, False)
    s.set_remember(FRAME, True)
    j = s.frame_names.index(FRAME)
    memory = s.memory
    assert not memory.estimated[0, j] and memory.estimated[1:, j].all()
    assert memory.task.available[:, j].all() and memory.held[:, j].all()
    start = s.remembered_pose(FRAME, 0.0)  # the ghost at the start: where it was placed, exactly known
    assert start.pose == s.poses[FRAME] and start.radius == 0.0 and start.last_seen == s.t[0]
    np.testing.assert_allclose(memory.variance[:, j], diffusion(s) * (s.t - s.t[0]), rtol=1e-12)


def test_nothing_is_remembered_before_a_frame_is_first_seen():
    s = Session()
    s.set_observation_window(FRAME, 4.0, 10.0)
    s.set_remember(FRAME, True)
    j = s.frame_names.index(FRAME)
    before = s.t < 4.0
    assert not s.memory.estimated[:, j].any()  # seen up to the end: nothing after, nothing made up before
    assert not s.memory.task.available[before, j].any()
    np.testing.assert_array_equal(s.reproduction.mean, s.dropped_reproduction.mean)


def test_without_remember_the_reproduction_is_the_papers_bit_for_bit():
    plain, toggled = Session(), Session()
    for s in (plain, toggled):
        s.set_observation_window(FRAME, 0.0, 3.0)
    toggled.set_remember(FRAME, True)
    toggled.set_remember(FRAME, False)
    assert toggled.memory.task.pose_covariance is None
    np.testing.assert_array_equal(toggled.reproduction.mean, plain.reproduction.mean)
    np.testing.assert_array_equal(toggled.reproduction.covariance, plain.reproduction.covariance)
    assert toggled.dropped_reproduction is toggled.reproduction


def test_set_remember_is_checked():
    s = Session()
    with pytest.raises(ValueError, match="unknown frame"):
        s.set_remember("cup", True)
    with pytest.raises(ValueError, match="fixed"):
        s.set_remember("robot", True)
    with pytest.raises(ValueError, match="True or False"):
        s.set_remember(FRAME, "yes")
    assert not any(s.remembered.values()) and not s.events


# -- the robot run: online, only what was seen in the run ----------------------------------------

def test_the_robot_follows_the_pre_occlusion_pose_of_a_frame_moved_while_unseen():
    s = Session()
    s.set_remember(FRAME, True)
    state = s.robot_state()
    run = LiveRun(s, dt=0.05, state=state)
    hidden = {**state, "observed": {**state["observed"], FRAME: False}}
    moved = {**hidden, "poses": {**state["poses"], FRAME: (0.7, 0.1, 0.4)}}
    for k in range(40):
        run.step(state if k < 20 else hidden if k < 25 else moved)
    stepper = run.stepper
    j = s.frame_names.index(FRAME)
    assert not stepper.recalled[19][0][j] and all(f[j] for f, _ in stepper.recalled[20:])
    # the expected reference at step 39, computed independently: the field of the poses seen before
    # the occlusion, FRAME's origin (its position outputs) with q (w - w_19) I, at the phase the
    # run was going to
    before = s.reference_field(state["poses"])
    cov = np.zeros(before.A.shape)
    variance = diffusion(s) * (39 * 0.05 - 19 * 0.05)
    for k in s.task.position_dims:
        cov[j, 1 + k, 1 + k] = variance
    field = ReferenceField(s.model, before.A, before.b, s.settings["fusion"], s.settings["covariance"], cov)
    next_phase = stepper.phases[39 + 1]
    expected, _ = field.evaluate(float(next_phase), np.ones(len(s.frame_names), bool))
    assert stepper.samples["phase"][39] == stepper.phases[39]  # never waited
    np.testing.assert_allclose(stepper.samples["reference"][39], expected, rtol=0, atol=1e-12)
    moved_field = s.reference_field(moved["poses"])
    wrong, _ = moved_field.evaluate(float(next_phase), np.ones(len(s.frame_names), bool))
    assert np.abs(wrong - expected).max() > 1e-2  # the moved pose would have led elsewhere
    np.testing.assert_allclose(run.result().remembered_variance[39, j], variance, rtol=1e-12)
    ghost = run.remembered()[FRAME]  # what the view draws during the run: the pre-occlusion pose
    assert ghost.pose == state["poses"][FRAME] != moved["poses"][FRAME]
    assert ghost.last_seen == 19 * 0.05
    np.testing.assert_allclose(ghost.radius, np.sqrt(variance), rtol=1e-12)
    assert set(run.remembered()) == {FRAME}


def test_a_frame_never_seen_in_the_run_stays_unobserved():
    s = Session()
    s.set_remember(FRAME, True)
    s.set_observed(FRAME, False)  # hidden before the run starts: the run never sees it
    run = s.execute(max_duration=2.0)
    assert not run.remembered.any()
    s.set_remember(FRAME, False)
    np.testing.assert_array_equal(s.execute(max_duration=2.0).reference, run.reference)


def test_an_occluded_remembered_frame_keeps_the_robot_going_with_a_linearly_growing_variance():
    s = Session()
    occlusion = {FRAME: [(3.0, 6.0)]}
    dropped = s.execute(occlusions=occlusion)
    s.set_remember(FRAME, True)
    run = s.execute(occlusions=occlusion)
    j = s.frame_names.index(FRAME)
    inside = (run.wall_time >= 3.0) & (run.wall_time <= 6.0)
    np.testing.assert_array_equal(run.remembered[:, j], inside)
    last_seen = run.wall_time[np.flatnonzero(run.wall_time < 3.0)[-1]]
    np.testing.assert_allclose(
        run.remembered_variance[inside, j], diffusion(s) * (run.wall_time[inside] - last_seen), rtol=1e-9
    )
    assert dropped.waits and not run.waits and run.completed and run.duration < dropped.duration


# -- recording and replay ------------------------------------------------------------------------

def _seen(s: Session) -> dict:
    memory = s.memory
    return {
        "remembered": s.remembered, "fill_gaps": s.fill_gaps_before_training,
        "mean": s.reproduction.mean.tolist(), "dropped": s.dropped_reproduction.mean.tolist(),
        "variance": memory.variance.tolist(), "estimated": memory.estimated.tolist(),
        "means": np.asarray(s.model.means_).tolist(),
    }


def test_a_recorded_session_with_remember_and_fill_gaps_replays_exactly(tmp_path):
    from workbench import recording

    live = Session()
    live.set_remember("dust_2", True)  # before the recording: the header's state must keep it
    folder = recording.record(live, tmp_path, rrd=False)
    live.set_observation_window(FRAME, 0.0, 4.0)
    live.set_remember(FRAME, True)
    live.set_fill_gaps(True)
    live.start_robot(dt=0.05)
    run = LiveRun(live, 0.05)
    state = live.robot_state()
    hidden = {**state, "observed": {**state["observed"], "dust_2": False}}
    for k in range(30):
        run.step(state if k < 10 else hidden, end=k == 29)
    live.stop_robot(**run.record())
    recording.stop_recording(folder)
    replayed = recording.replay(folder)
    assert replayed.fill_gaps_before_training and replayed.remembered["dust_2"]
    assert _seen(replayed) == _seen(live)
    j = live.frame_names.index("dust_2")
    assert live.last_execution.remembered[10:, j].all()
    for name in ("reference", "remembered", "remembered_variance", "position"):
        np.testing.assert_array_equal(getattr(replayed.last_execution, name), getattr(run.result(), name))


# -- fill gaps before training -------------------------------------------------------------------

def _filled_model(demoset, **settings):
    """The model of the demonstrations with their gaps filled (the origins' positions: the task's
    position outputs), fitted here through the public API."""
    from workbench.model import TPGMM, fill_gaps

    dims = [1 + k for k in demoset.task.position_dims]
    return TPGMM(**settings).fit([fill_gaps(d, motion="static", position_dims=dims) for d in demoset.demos])


def test_fill_gaps_before_training_fits_the_filled_demonstrations():
    s = Session()
    paper_means = np.asarray(s.model.means_).copy()
    assert not s.fill_gaps_before_training
    s.set_fill_gaps(True)
    expected = _filled_model(
        s.demoset, **{k: s.settings[k] for k in ("n_components", "reg", "e_step", "random_state")}
    )
    np.testing.assert_allclose(np.asarray(s.model.means_), np.asarray(expected.means_), rtol=0, atol=1e-12)
    assert np.abs(np.asarray(s.model.means_) - paper_means).max() > 1e-4  # the gaps changed the fit
    assert all(not d.available.all() for d in s.demoset.demos[1:3])  # the dataset keeps its gaps
    assert s.events[-1].name == "set_fill_gaps" and s.events[-1].args == {"flag": True}
    s.set_fill_gaps(False)
    np.testing.assert_array_equal(np.asarray(s.model.means_), paper_means)
    with pytest.raises(ValueError, match="True or False"):
        s.set_fill_gaps(1)


def test_the_fit_command_fills_gaps_on_request(tmp_path, capsys):
    from workbench import io
    from workbench.cli import main

    out = tmp_path / "filled.npz"
    assert main(["fit", "-k", "6", "--fill-gaps", "--out", str(out)]) == 0
    model, meta = io.load_model(out)
    expected = _filled_model(io.load_dataset(), n_components=6)
    np.testing.assert_allclose(np.asarray(model.means_), np.asarray(expected.means_), rtol=0, atol=1e-12)
    assert meta["fill_gaps"] is True


def test_remember_and_fill_gaps_are_undone():
    s = Session()
    s.set_observation_window(FRAME, 0.0, 3.0)
    paper, model = s.reproduction.mean.copy(), s.model
    s.set_remember(FRAME, True)
    s.set_fill_gaps(True)
    assert s.undoable == "set_fill_gaps" and s.model is not model
    assert s.undo() == "set_fill_gaps"
    assert not s.fill_gaps_before_training and s.model is model  # restored, not refitted
    assert s.remembered[FRAME] and s.memory.held.any()
    assert s.undo() == "set_remember"
    assert not s.remembered[FRAME]
    np.testing.assert_array_equal(s.reproduction.mean, paper)


def test_reset_forgets_remember_and_keeps_fill_gaps():
    s = Session()
    s.set_remember(FRAME, True)
    s.set_fill_gaps(True)
    model = s.model
    s.reset()
    assert not any(s.remembered.values())
    assert s.fill_gaps_before_training and s.model is model
