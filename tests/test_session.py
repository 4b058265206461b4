"""The headless Session: every operation, refusals leave the state unchanged, lazy outputs, events."""

from __future__ import annotations

import json
import math
import threading
import time
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pytest
from _executors import HeldExecutor

from workbench import io
from workbench.model.settings import default
from workbench.session import MAX_COMPONENTS, Event, Session, flow_tube
from workbench.tasks import dust

K = dust.TASK.default_n_components
"""The bundled set's K (the task's default)."""


@pytest.fixture
def session() -> Session:
    return Session()


def state(s: Session) -> dict:
    """Everything a refused call must leave untouched."""
    return {
        "poses": s.poses,
        "observed": s.observed,
        "windows": s.windows,
        "time": s.time,
        "settings": s.settings,
        "threshold": s.confidence_threshold,
        "events": len(s.events),
        "versions": s.versions,
        "model": id(s.model),
        "dataset": s.dataset_path,
    }


def test_defaults(session: Session) -> None:
    s = session
    assert s.frame_names == dust.FRAME_NAMES
    assert s.movable_frames == ("dust_pan", "dust_1", "dust_2")
    for name, pose in dust.default_poses().items():
        assert s.poses[name] == pytest.approx(pose)
    assert all(s.observed.values())
    assert s.windows == {name: (0.0, dust.DURATION) for name in dust.FRAME_NAMES}
    assert s.time == 0.0
    assert s.settings == {  # the task's K, every other setting's spec default
        "n_components": dust.TASK.default_n_components,
        **{name: default(name) for name in ("reg", "e_step", "fusion", "covariance", "random_state")},
    }
    assert s.dataset_path is None and len(s.demoset.demos) == 6
    assert s.events == []
    rep = s.reproduction
    T = len(s.t)
    assert rep.mean.shape == (T, s.task.dim - 1) and rep.importance.shape == (T, len(s.frame_names))
    assert np.all(np.isfinite(rep.mean)) and np.all(np.isfinite(rep.log_precision))
    # With every frame observed, the default threshold gates nothing.
    assert s.confidence_gate.shape == (T,) and not s.confidence_gate.any()
    assert s.confidence_threshold == s.default_confidence_threshold


def test_move_frame_changes_outputs_without_refit(session: Session) -> None:
    s = session
    seen = []
    s.subscribe(lambda event, sess: seen.append((event, sess.poses["dust_1"])))
    before = s.reproduction.mean.copy()
    fits = s.stats["fits"]
    s.move_frame("dust_1", x=0.6, y=0.1, yaw=0.2)
    assert s.poses["dust_1"] == (0.6, 0.1, 0.2)
    assert s.stats["fits"] == fits  # moving a frame never refits
    after = s.reproduction.mean
    assert not np.allclose(before, after)
    # The subscriber ran after the state changed, with the full resolved pose.
    (event, pose_seen), = seen
    assert pose_seen == (0.6, 0.1, 0.2)
    assert event == Event(0, event.time, "move_frame", {"name": "dust_1", "x": 0.6, "y": 0.1,
                                                        "yaw": 0.2})
    assert abs(event.time - time.time()) < 60
    # Omitted coordinates keep their values.
    s.move_frame("dust_1", y=-0.2)
    assert s.poses["dust_1"] == (0.6, -0.2, 0.2)


def test_yaw_is_wrapped_and_branch_does_not_matter(session: Session) -> None:
    s = session
    s.move_frame("dust_2", yaw=0.5)
    a = s.reproduction.mean.copy()
    s.move_frame("dust_2", yaw=0.5 + 2 * math.pi)
    assert s.poses["dust_2"][2] == pytest.approx(0.5)
    np.testing.assert_allclose(s.reproduction.mean, a, atol=1e-9)
    s.move_frame("dust_2", yaw=math.pi)  # wrapped to [-pi, pi)
    assert s.poses["dust_2"][2] == pytest.approx(-math.pi)


REFUSALS = [
    ("move_frame", dict(name="nope", x=0.5)),
    ("move_frame", dict(name="robot", x=0.5)),
    ("move_frame", dict(name="dust_1")),
    ("move_frame", dict(name="dust_1", x=dust.TABLE_X[1] + 0.01)),
    ("move_frame", dict(name="dust_1", x=dust.TABLE_X[0] - 0.01)),
    ("move_frame", dict(name="dust_1", y=dust.TABLE_Y[1] + 0.01)),
    ("move_frame", dict(name="dust_1", x=float("nan"))),
    ("move_frame", dict(name="dust_1", yaw=float("inf"))),
    ("move_frame", dict(name="dust_1", x="0.5")),
    ("move_frame", dict(name="dust_1", x=True)),
    ("set_observed", dict(name="robot", flag=False)),
    ("set_observed", dict(name="dust_9", flag=False)),
    ("set_observed", dict(name="dust_1", flag="no")),
    ("set_observed", dict(name="dust_1", flag=0)),
    ("set_observation_window", dict(name="dust_1", t0=5.0, t1=5.0)),
    ("set_observation_window", dict(name="dust_1", t0=6.0, t1=2.0)),
    ("set_observation_window", dict(name="dust_1", t0=-1.0, t1=2.0)),
    ("set_observation_window", dict(name="dust_1", t0=1.0, t1=dust.DURATION + 1)),
    ("set_observation_window", dict(name="dust_1", t0=float("nan"), t1=2.0)),
    ("set_observation_window", dict(name="robot", t0=1.0, t1=2.0)),
    ("set_time", dict(t=-0.1)),
    ("set_time", dict(t=dust.DURATION + 0.1)),
    ("set_time", dict(t=float("nan"))),
    ("refit", dict(n_components=0)),
    ("refit", dict(n_components=MAX_COMPONENTS + 1)),
    ("refit", dict(n_components=2.5)),
    ("refit", dict(reg=0.0)),
    ("refit", dict(reg=float("nan"))),
    ("refit", dict(e_step="magic")),
    ("refit", dict(fusion="sum")),
    ("refit", dict(covariance="full")),
    ("refit", dict(colour="red")),
    ("set_confidence_threshold", dict(log10_value=float("nan"))),
    ("set_confidence_threshold", dict(log10_value="high")),
    ("select_model_size", dict(k_range=[])),
    ("select_model_size", dict(k_range=[0, 2])),
    ("select_model_size", dict(k_range=[2, MAX_COMPONENTS + 1])),
    ("select_model_size", dict(k_range="2-5")),
    ("load_demonstrations", dict(path="/nonexistent/demos.npz")),
    ("load_demonstrations", dict(path=None)),
]


@pytest.mark.parametrize(("name", "args"), REFUSALS, ids=[f"{n}-{a}" for n, a in REFUSALS])
def test_refusal_leaves_state_unchanged(session: Session, name: str, args: dict) -> None:
    s = session
    s.move_frame("dust_1", x=0.5)  # some non-default state
    calls = []
    s.subscribe(lambda event, sess: calls.append(event))
    before = state(s)
    rep = s.reproduction
    with pytest.raises(ValueError) as info:
        s.apply(name, args)
    assert str(info.value)  # says what is wrong
    assert state(s) == before
    assert calls == []
    assert s.reproduction is rep  # nothing recomputed either


def test_apply_refuses_unknown_operation_and_bad_arguments(session: Session) -> None:
    before = state(session)
    with pytest.raises(ValueError, match="unknown operation"):
        session.apply("delete_everything", {})
    with pytest.raises(ValueError, match="bad arguments"):
        session.apply("set_time", {"when": 1.0})
    with pytest.raises(ValueError, match="mapping of keyword arguments"):
        session.apply("set_time", [1.0])
    with pytest.raises(ValueError, match="mapping of keyword arguments"):
        session.apply("reset", "{}")
    assert state(session) == before


def test_load_garbage_file_is_refused(session: Session, tmp_path) -> None:
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"not a numpy archive")
    before = state(session)
    with pytest.raises(ValueError):
        session.load_demonstrations(bad)
    assert state(session) == before


def test_set_observed_zeroes_importance(session: Session) -> None:
    s = session
    s.set_observed("dust_2", False)
    j = s.frame_names.index("dust_2")
    assert not s.observed["dust_2"]
    assert not s.availability()[:, j].any()
    np.testing.assert_array_equal(s.reproduction.importance[:, j], 0.0)
    np.testing.assert_allclose(s.reproduction.importance.sum(axis=1), 1.0, atol=1e-9)
    assert s.events[-1].name == "set_observed" and s.events[-1].args == {"name": "dust_2",
                                                                         "flag": False}
    assert not s.is_observed_at("dust_2") and s.is_observed_at("dust_1")
    s.set_observed("dust_2", True)
    assert s.reproduction.importance[:, j].max() > 0.5


def test_observation_window_is_closed_interval(session: Session) -> None:
    s = session
    t = s.t
    t0, t1 = float(t[40]), float(t[100])
    s.set_observation_window("dust_1", t0, t1)
    j = s.frame_names.index("dust_1")
    available = s.availability()[:, j]
    np.testing.assert_array_equal(np.flatnonzero(available), np.arange(40, 101))
    importance = s.reproduction.importance[:, j]
    assert np.all(importance[~available] == 0.0)
    assert importance[available].max() > 0.5
    assert s.windows["dust_1"] == (t0, t1)
    assert not s.is_observed_at("dust_1", t=t1 + 0.5) and s.is_observed_at("dust_1", t=t0)
    # Hidden frame: the window alone does not make it observed.
    s.set_observed("dust_1", False)
    assert not s.availability()[:, j].any()


def test_a_drag_keeps_the_availability_and_a_flag_window_or_reset_renews_it(session: Session) -> None:
    """The availability depends on the observed flags and windows only: a drag (every 50 ms)
    reuses it; each change of a flag or a window, and a reset back to the defaults, gives the
    new one."""
    s = session
    j = s.frame_names.index("dust_1")
    before = s.current_availability()  # the cached array (availability() hands out a copy)
    s.move_frame("dust_1", x=0.6)
    assert s.current_availability() is before
    s.set_observation_window("dust_1", float(s.t[10]), float(s.t[20]))
    np.testing.assert_array_equal(np.flatnonzero(s.availability()[:, j]), np.arange(10, 21))
    s.set_observed("dust_1", False)
    assert not s.availability()[:, j].any()
    s.reset()
    assert s.availability().all()


def test_set_time_does_not_recompute(session: Session) -> None:
    s = session
    rep = s.reproduction
    count = s.stats["reproductions"]
    s.set_time(2.5)
    assert s.time == 2.5
    assert s.reproduction is rep and s.stats["reproductions"] == count
    # 2.5 s is step 49.75 of the 200-step grid: a hand interpolation (see test_reference_checks)
    np.testing.assert_allclose(s.output_at(), 0.25 * rep.mean[49] + 0.75 * rep.mean[50], atol=1e-12)
    assert s.events[-1].args == {"t": 2.5}


def test_outputs_are_lazy_and_cached(session: Session) -> None:
    s = session
    s.reproduction, s.tube, s.confidence_gate, s.frame_gaussians  # noqa: B018
    counts = dict(s.stats)
    for _ in range(3):
        s.reproduction, s.tube, s.confidence_gate, s.frame_gaussians  # noqa: B018
    assert s.stats == counts
    # A move invalidates the outputs but computes nothing until they are read.
    s.move_frame("dust_pan", x=0.5)
    assert s.stats == counts
    s.tube  # noqa: B018
    assert s.stats["reproductions"] == counts["reproductions"] + 1
    assert s.stats["tubes"] == counts["tubes"] + 1
    # The threshold only invalidates the gate.
    s.set_confidence_threshold(14.0)
    s.confidence_gate  # noqa: B018
    s.reproduction  # noqa: B018
    assert s.stats["gates"] == counts["gates"] + 1
    assert s.stats["reproductions"] == counts["reproductions"] + 1
    assert s.stats["fits"] == counts["fits"]


def test_refit_only_on_model_setting_changes() -> None:
    s = Session(use_cache=False)
    assert s.stats["fits"] == 1
    s.refit()  # same settings: deterministic fit, reused
    assert s.stats["fits"] == 1
    version = s.versions.model
    s.refit(fusion="frames", covariance="moment")  # reproduction settings: no refit
    assert s.stats["fits"] == 1 and s.versions.model == version + 1
    assert s.settings["fusion"] == "frames"
    old = s.model
    s.refit(n_components=4, reg=2e-4)
    assert s.stats["fits"] == 2 and s.model is not old and s.model.n_components == 4
    assert s.model.reg == 2e-4
    assert s.reproduction.weights.shape[1] == 4
    assert s.events[-1].name == "refit"
    assert s.events[-1].args == s.settings  # full settings, for replay


def test_confidence_gate_follows_threshold_and_missing_frames(session: Session) -> None:
    s = session
    log10 = s.log10_precision
    np.testing.assert_allclose(log10, s.reproduction.log_precision / math.log(10))
    s.set_confidence_threshold(float(np.median(log10)))
    gate = s.confidence_gate
    np.testing.assert_array_equal(gate, log10 < np.median(log10))
    assert 0 < gate.sum() < len(gate)
    s.reset(all=True)  # the threshold set above goes back to the default
    assert not s.confidence_gate.any()
    s.set_observed("dust_1", False)  # missing information: the robot should wait somewhere
    assert s.confidence_gate.any()


def test_reset_restores_frames_keeps_model() -> None:
    s = Session(n_components=5)
    s.move_frame("dust_1", x=0.7)
    s.set_observed("dust_2", False)
    s.set_observation_window("dust_pan", 1.0, 4.0)
    s.set_time(3.0)
    s.set_confidence_threshold(20.0)
    s.reset(all=True)
    fresh = Session(n_components=5)
    for key in ("poses", "observed", "windows", "time", "threshold", "settings"):
        assert state(s)[key] == state(fresh)[key]
    np.testing.assert_allclose(s.reproduction.mean, fresh.reproduction.mean)
    assert s.events[-1].name == "reset"


def test_replay_through_apply_gives_same_outputs(session: Session) -> None:
    s = session
    s.move_frame("dust_1", x=0.62, y=0.18, yaw=1.0)
    s.set_observed("dust_2", False)
    s.set_observation_window("dust_pan", 2.0, 9.0)
    s.refit(fusion="frames")
    s.set_time(4.0)
    s.set_confidence_threshold(12.0)
    for event in s.events:
        json.dumps(event.args)  # JSON-serialisable
    copy = Session()
    for event in s.events:
        copy.apply(event.name, event.args)
    assert state(copy)["poses"] == state(s)["poses"]
    assert [e.args for e in copy.events] == [e.args for e in s.events]
    np.testing.assert_allclose(copy.reproduction.mean, s.reproduction.mean)
    np.testing.assert_array_equal(copy.confidence_gate, s.confidence_gate)


def test_select_model_size_uses_bic(session: Session) -> None:
    s = session
    selection = s.select_model_size(range(2, 5))
    assert selection.k == [2, 3, 4]
    assert len(selection.bic) == 3 and np.all(np.isfinite(selection.bic))
    assert selection.bic[selection.k.index(selection.best_k)] == min(selection.bic)
    assert s.model_selection is selection
    assert s.settings["n_components"] == K  # the current model is unchanged
    assert s.events[-1].name == "select_model_size" and s.events[-1].args == {"k_range": [2, 3, 4]}
    # The selection's models are cached: choosing one fits nothing.
    fits = s.stats["fits"]
    s.refit(n_components=selection.best_k)
    assert s.stats["fits"] == fits
    assert s.model is selection.models[selection.k.index(selection.best_k)]
    # ... with their BIC: the current model's BIC is the selection's value for that K.
    assert s.bic == pytest.approx(selection.bic[selection.k.index(selection.best_k)], rel=1e-12)


def test_bic_of_the_current_model_is_computed_once_per_fit() -> None:
    s = Session(use_cache=False)
    assert s.bic == pytest.approx(s.model.bic(s.demoset.demos), rel=1e-12)
    assert s.bic is s.bic  # stored, not recomputed on each read
    s.move_frame("dust_1", x=0.5)  # the BIC is of the model on the demonstrations: unchanged
    s.refit(fusion="frames")
    assert s.bic == pytest.approx(s.model.bic(s.demoset.demos), rel=1e-12)
    before = s.bic
    s.refit(n_components=3)
    assert s.bic != before
    assert s.bic == pytest.approx(s.model.bic(s.demoset.demos), rel=1e-12)


def test_load_demonstrations(session: Session, tmp_path) -> None:
    path = io.save_dataset(tmp_path / "other.npz", dust.generate_dataset(n=3, seed=7))
    s = session
    version = s.versions.dataset
    s.load_demonstrations(path)
    assert s.dataset_path == str(path)
    assert len(s.demoset.demos) == 3
    assert s.versions.dataset == version + 1
    assert s.events[-1].name == "load_demonstrations"
    assert s.events[-1].args == {"path": str(path)}
    assert np.all(np.isfinite(s.reproduction.mean))
    assert Session(dataset=path).reproduction.mean == pytest.approx(s.reproduction.mean)


def test_subscribe_unsubscribe_and_broken_subscriber(session: Session) -> None:
    s = session
    calls = []

    def broken(event, sess):
        raise RuntimeError("subscriber bug")

    s.subscribe(broken)
    unsubscribe = s.subscribe(lambda event, sess: calls.append(event.seq))
    s.set_time(1.0)  # the broken subscriber does not stop the session or the others
    unsubscribe()
    s.set_time(2.0)
    assert calls == [0] and s.time == 2.0
    assert [e.seq for e in s.events] == [0, 1]
    with pytest.raises(ValueError):
        s.subscribe("not callable")


def test_operations_work_while_a_refit_runs() -> None:
    executor = HeldExecutor()
    s = Session(use_cache=False, fit_executor=executor)
    executor.hold()
    thread = threading.Thread(target=lambda: s.refit(n_components=K + 3))
    thread.start()
    try:
        assert executor.started.wait(60)  # the fit is in progress, and stays so until released
        for x in np.linspace(0.5, 0.6, 5):
            s.move_frame("dust_1", x=float(x))
            assert s.reproduction.weights.shape[1] == K  # the old model serves meanwhile
        s.set_observed("dust_2", False)
        s.set_time(2.0)
        assert s.confidence_gate.shape == (len(s.t),)
        assert thread.is_alive() and s.model.n_components == K
        assert s.settings["n_components"] == K
    finally:
        executor.release()
        thread.join()
    executor.shutdown()
    assert s.model.n_components == K + 3 and s.settings["n_components"] == K + 3
    assert s.reproduction.weights.shape[1] == K + 3
    assert s.poses["dust_1"][0] == 0.6 and not s.observed["dust_2"] and s.time == 2.0
    assert [e.name for e in s.events] == ["move_frame"] * 5 + ["set_observed", "set_time", "refit"]


def test_reproduce_settings_apply_while_a_refit_runs() -> None:
    executor = HeldExecutor()
    s = Session(use_cache=False, fit_executor=executor)
    before = s.reproduction.mean.copy()
    executor.hold()
    fitting = threading.Thread(target=lambda: s.refit(n_components=K - 2))
    fitting.start()
    try:
        assert executor.started.wait(60)
        changed = threading.Event()
        changer = threading.Thread(
            target=lambda: (s.refit(fusion="frames"), changed.set()), daemon=True
        )
        changer.start()
        assert changed.wait(60), "refit(fusion=...) waited for the running fit"
        assert fitting.is_alive() and s.model.n_components == K  # the fit is still held
        assert s.settings["fusion"] == "frames" and s.settings["n_components"] == K
        assert not np.allclose(s.reproduction.mean, before)
        assert s.stats["fits"] == 1
    finally:
        executor.release()
        fitting.join()
    executor.shutdown()
    # The fit landed keeping the fusion chosen meanwhile; the events replay to the same state.
    assert s.model.n_components == K - 2 and s.settings["fusion"] == "frames"
    assert [(e.args["n_components"], e.args["fusion"]) for e in s.events] == [
        (K, "frames"), (K - 2, "frames"),
    ]
    copy = Session()
    for event in s.events:
        copy.apply(event.name, event.args)
    assert copy.settings == s.settings
    np.testing.assert_allclose(copy.reproduction.mean, s.reproduction.mean)


def test_fits_count_only_fits_that_ran() -> None:
    Session(n_components=5)  # in the process-wide model cache now (if it was not already)
    s = Session(n_components=5)
    assert s.stats["fits"] == 0  # a cache hit is no fit
    s.refit(n_components=5, fusion="frames")
    assert s.stats["fits"] == 0
    fresh = Session(n_components=5, use_cache=False)
    assert fresh.stats["fits"] == 1


def test_default_threshold_follows_the_current_model() -> None:
    s = Session()
    initial = s.default_confidence_threshold
    assert s.confidence_threshold == initial
    s.move_frame("dust_1", x=0.7)
    s.set_observed("dust_2", False)
    assert s.default_confidence_threshold == initial  # not from the frames' current state
    s.refit(n_components=3)
    mark = len(s.events)  # a recording started here: its header has the settings below
    s.set_confidence_threshold(30.0)
    s.reset(all=True)
    fresh = Session(n_components=3)
    assert s.default_confidence_threshold == fresh.default_confidence_threshold != initial
    assert s.confidence_threshold == fresh.confidence_threshold
    # A session recorded mid-way replays ``reset`` with the same default threshold.
    replayed = Session(**s.settings)
    replayed.move_frame("dust_1", x=0.7)
    replayed.set_observed("dust_2", False)
    for event in s.events[mark:]:
        replayed.apply(event.name, event.args)
    assert replayed.confidence_threshold == s.confidence_threshold
    np.testing.assert_array_equal(replayed.confidence_gate, s.confidence_gate)


def test_flow_tube_geometry() -> None:
    T, ring, sigma = 50, 12, 0.02
    mean = np.stack([np.linspace(0, 1, T), np.zeros(T), np.zeros(T)], axis=1)
    cov = np.tile(np.eye(3) * sigma**2, (T, 1, 1))
    mesh = flow_tube(mean, cov, ring=ring)
    assert mesh.vertices.shape == (T * ring, 3)
    assert mesh.is_watertight and mesh.is_winding_consistent and mesh.volume > 0
    radius = np.linalg.norm(mesh.vertices.reshape(T, ring, 3)[:, :, 1:], axis=2)
    np.testing.assert_allclose(radius, sigma, rtol=1e-6)
    # The session's tube follows its reproduction.
    s = Session()
    tube = s.tube
    assert tube.vertices.shape == (len(s.t) * 16, 3) and tube.is_watertight
    centres = tube.vertices.reshape(len(s.t), 16, 3).mean(axis=1)
    np.testing.assert_allclose(centres, s.reproduction.mean[:, :3], atol=1e-9)
    with pytest.raises(ValueError):
        flow_tube(mean[:, :2], cov)


def test_the_coarse_tube_has_rings_at_every_kth_step_and_the_last() -> None:
    """``coarse_tube(3, 6)`` of T = 200 steps: rings at steps 0, 3, ..., 198 and 199 (68 of
    them), 6 vertices each, centred on the reproduction there (the ring geometry itself is
    flow_tube's, tested in test_tube.py); cached until the frames move."""
    s = Session()
    coarse = s.coarse_tube(3, 6)
    steps = [*range(0, 200, 3), 199]
    assert len(steps) == 68 and coarse.vertices.shape == (68 * 6, 3) and coarse.is_watertight
    rings = coarse.vertices.reshape(68, 6, 3)
    np.testing.assert_allclose(rings.mean(axis=1), s.reproduction.mean[steps, :3], atol=1e-9)
    assert s.coarse_tube(3, 6) is coarse
    s.move_frame("dust_1", x=s.poses["dust_1"][0] + 0.05)
    assert s.coarse_tube(3, 6) is not coarse
    for every, ring in ((0, 8), (2, 2)):
        with pytest.raises(ValueError, match="coarse_tube needs every >= 1 and ring >= 3"):
            s.coarse_tube(every, ring)


def test_frame_gaussians_follow_the_frame(session: Session) -> None:
    s = session
    before = s.frame_gaussians["dust_1"].means.copy()
    s.move_frame("dust_1", x=s.poses["dust_1"][0] + 0.1)
    after = s.frame_gaussians["dust_1"].means
    assert after.shape == (K, s.task.dim - 1)
    np.testing.assert_allclose(after[:, 0] - before[:, 0], 0.1, atol=1e-12)
    np.testing.assert_allclose(after[:, 1:], before[:, 1:], atol=1e-12)
    robot = s.frame_gaussians["robot"]
    np.testing.assert_allclose(robot.means, s.model.means_[0][:, 1:])


class CountingExecutor(ThreadPoolExecutor):
    """A real executor that counts what it is given."""

    def __init__(self) -> None:
        super().__init__(max_workers=1)
        self.submitted: list[str] = []

    def submit(self, fn, /, *args, **kwargs):
        self.submitted.append(fn.__name__)
        return super().submit(fn, *args, **kwargs)


def test_fits_run_on_the_fit_executor() -> None:
    executor = CountingExecutor()
    s = Session(use_cache=False, fit_executor=executor)
    s.refit(n_components=3)
    s.select_model_size([2])
    assert executor.submitted == ["_fit_model", "_fit_model", "_select_models"]
    assert s.model.n_components == 3
    executor.shutdown()
    s.refit(n_components=4)  # a shut-down executor: the session fits in the calling thread
    assert s.model.n_components == 4


def test_fit_is_refit() -> None:
    session = Session()
    session.fit(n_components=4)
    assert session.settings["n_components"] == 4
    assert session.model.n_components == 4
    assert session.events[-1].name == "refit"
