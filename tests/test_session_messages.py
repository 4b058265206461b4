"""Each refused Session operation says exactly what is wrong and how to fix it (the full message),
and the accepted edge values land exactly (closed windows, wrapped yaws, integral floats)."""

from __future__ import annotations

import math
import re
import threading
from concurrent.futures import BrokenExecutor, Future, ThreadPoolExecutor

import numpy as np
import pytest
from _executors import HeldExecutor

from workbench import io
from workbench.model import Demonstration
from workbench.session import MAX_COMPONENTS, MAX_REG, MODEL_CACHE, OPERATIONS, FittedModel, Session
from workbench.session.fitting import ModelCache as _ModelCache
from workbench.tasks import dust
from workbench.tasks.demoset import DemoSet

FRAMES = "['robot', 'dust_pan', 'dust_1', 'dust_2']"
K_RANGE = f"1 to {MAX_COMPONENTS}, whole number"
SETTINGS = "['n_components', 'reg', 'e_step', 'random_state', 'fusion', 'covariance']"

MESSAGES = [
    ("move_frame", {"name": "robot", "x": 0.5},
     "the robot frame is fixed and always observed; "
     "move or hide one of ['dust_pan', 'dust_1', 'dust_2']"),
    ("move_frame", {"name": "dust_9", "x": 0.5}, f"unknown frame 'dust_9'; the frames are {FRAMES}"),
    ("move_frame", {"name": "dust_1"}, "move_frame('dust_1') needs at least one of x, y, yaw"),
    ("move_frame", {"name": "dust_1", "x": 1.01},
     "pose (1.010, 0.250) of 'dust_1' is off the table; x must be in [0.15, 1] m and y in [-0.6, 0.6] m"),
    ("move_frame", {"name": "dust_1", "y": -0.61},
     "pose (0.550, -0.610) of 'dust_1' is off the table; x must be in [0.15, 1] m and y in [-0.6, 0.6] m"),
    ("move_frame", {"name": "dust_1", "x": float("nan")}, "x must be a finite number, got nan"),
    ("move_frame", {"name": "dust_1", "y": "0.5"}, "y must be a number, got '0.5'"),
    ("move_frame", {"name": "dust_1", "yaw": float("inf")}, "yaw must be a finite number, got inf"),
    ("move_frame", {"name": "dust_1", "x": True}, "x must be a number, got True"),
    ("set_observed", {"name": "robot", "flag": False},
     "the robot frame is fixed and always observed; "
     "move or hide one of ['dust_pan', 'dust_1', 'dust_2']"),
    ("set_observed", {"name": "dust_1", "flag": "no"}, "flag must be True or False, got 'no'"),
    ("set_observed", {"name": "dust_1", "flag": 0}, "flag must be True or False, got 0"),
    ("set_observation_window", {"name": "dust_1", "t0": 5.0, "t1": 5.0},
     "observation window (5.0, 5.0) of 'dust_1' is invalid; need 0 <= t0 < t1 <= 10 s"),
    ("set_observation_window", {"name": "dust_1", "t0": -1.0, "t1": 2.0},
     "observation window (-1.0, 2.0) of 'dust_1' is invalid; need 0 <= t0 < t1 <= 10 s"),
    ("set_observation_window", {"name": "dust_1", "t0": 1.0, "t1": 10.5},
     "observation window (1.0, 10.5) of 'dust_1' is invalid; need 0 <= t0 < t1 <= 10 s"),
    ("set_observation_window", {"name": "dust_1", "t0": 1.0, "t1": float("nan")},
     "t1 must be a finite number, got nan"),
    ("set_observation_window", {"name": "dust_1", "t0": "a", "t1": 2.0}, "t0 must be a number, got 'a'"),
    ("set_time", {"t": -0.1}, "time -0.1 s is outside the movement; need 0 <= t <= 10"),
    ("set_time", {"t": 10.1}, "time 10.1 s is outside the movement; need 0 <= t <= 10"),
    ("set_time", {"t": None}, "t must be a number, got None"),
    ("refit", {"n_components": 0}, f"n_components (K) must be {K_RANGE}; 0 is out of range"),
    ("refit", {"n_components": 21}, f"n_components (K) must be {K_RANGE}; 21 is out of range"),
    ("refit", {"n_components": 2.5}, f"n_components (K) must be a whole number ({K_RANGE}), got 2.5"),
    ("refit", {"n_components": True}, f"n_components (K) must be a whole number ({K_RANGE}), got True"),
    ("refit", {"reg": 0.0}, f"reg must be > 0 and <= {MAX_REG:g}; 0 is out of range"),
    ("refit", {"reg": 1.5}, f"reg must be > 0 and <= {MAX_REG:g}; 1.5 is out of range"),
    ("refit", {"reg": float("nan")}, f"reg must be a finite number (> 0 and <= {MAX_REG:g}), got nan"),
    ("refit", {"e_step": "magic"}, "e_step must be one of ('paper', 'frames'), got 'magic'"),
    ("refit", {"fusion": "sum"}, "fusion must be one of ('components', 'frames'), got 'sum'"),
    ("refit", {"covariance": "full"}, "covariance must be one of ('paper', 'moment'), got 'full'"),
    ("refit", {"random_state": "x"}, "random_state must be a whole number (any whole number), got 'x'"),
    ("refit", {"colour": "red", "size": 1},
     f"unknown model setting(s) ['colour', 'size']; known settings are {SETTINGS}"),
    ("set_confidence_threshold", {"log10_value": float("nan")},
     "confidence threshold (log10 precision) must be a finite number, got nan"),
    ("set_confidence_threshold", {"log10_value": "high"},
     "confidence threshold (log10 precision) must be a number, got 'high'"),
    ("select_model_size", {"k_range": []}, "k_range is empty; give e.g. range(2, 11)"),
    ("select_model_size", {"k_range": [0, 2]},
     f"every K of k_range must be between 1 and {MAX_COMPONENTS}, got [0, 2]"),
    ("select_model_size", {"k_range": [2, 21]},
     f"every K of k_range must be between 1 and {MAX_COMPONENTS}, got [2, 21]"),
    ("select_model_size", {"k_range": "2-5"}, "k_range must be a sequence of integers, got '2-5'"),
    ("select_model_size", {"k_range": 5}, "k_range must be a sequence of integers, got 5"),
    ("select_model_size", {"k_range": [2.5]}, "each K of k_range must be an integer, got 2.5"),
    ("load_demonstrations", {"path": "/nonexistent/demos.npz"},
     "no demonstration file at '/nonexistent/demos.npz'; give the path of a dataset .npz or a pbdlib .mat"),
    ("load_demonstrations", {"path": None},
     "load_demonstrations needs a path to a dataset .npz or a pbdlib .mat"),
]


@pytest.fixture(scope="module")
def session() -> Session:
    return Session()


@pytest.mark.parametrize(("name", "args", "message"), MESSAGES, ids=[f"{n}-{a}" for n, a, _ in MESSAGES])
def test_refusal_message(session, name, args, message):
    with pytest.raises(ValueError, match=f"^{re.escape(message)}$"):
        session.apply(name, args)


def test_apply_messages(session):
    known = ", ".join(repr(n) for n in OPERATIONS)
    unknown = f"unknown operation 'fly'; known operations are [{known}]"
    with pytest.raises(ValueError, match=re.escape(unknown)):
        session.apply("fly", {})
    with pytest.raises(ValueError, match=r"^bad arguments for set_time: \{'when': 1.0\} \(.*when.*\)$"):
        session.apply("set_time", {"when": 1.0})
    with pytest.raises(ValueError, match=re.escape("bad arguments for reset: [1]; give a mapping")):
        session.apply("reset", [1])
    with pytest.raises(ValueError, match="^subscribe needs a callable, got 3$"):
        session.subscribe(3)


def test_apply_without_arguments_and_its_return_value():
    s = Session()
    s.move_frame("dust_1", x=0.7)
    assert s.apply("reset") is None and s.events[-1].name == "reset" and s.events[-1].args == {"all": False}
    selection = s.apply("select_model_size", {"k_range": [6]})
    assert selection is s.model_selection and selection.k == [6]


def test_integral_floats_are_accepted_as_integers():
    s = Session()
    k = dust.TASK.default_n_components
    s.refit(n_components=float(k), random_state=0.0)  # the same K: nothing refits
    assert s.settings["n_components"] == k and type(s.settings["n_components"]) is int
    assert type(s.settings["random_state"]) is int
    s.refit(random_state=None)
    assert s.settings["random_state"] is None
    assert s.select_model_size([6.0, 6]).k == [6]


@pytest.mark.parametrize(
    ("yaw", "wrapped"),
    [(1.0, 1.0), (-math.pi, -math.pi), (math.pi, -math.pi), (3 * math.pi, -math.pi),
     (math.pi / 2 + 2 * math.pi, math.pi / 2), (-math.pi - 0.5, math.pi - 0.5)],
)
def test_yaw_is_wrapped_to_minus_pi_pi(yaw, wrapped):
    s = Session()
    s.move_frame("dust_1", yaw=yaw)
    assert s.poses["dust_1"][2] == pytest.approx(wrapped, abs=1e-12)
    assert -math.pi <= s.poses["dust_1"][2] < math.pi
    if -math.pi <= yaw < math.pi:
        assert s.poses["dust_1"][2] == yaw  # bit for bit
    assert s.events[-1].args["yaw"] == s.poses["dust_1"][2]


def test_windows_are_closed_intervals_and_flags_combine():
    s = Session()
    t = s.t
    s.set_observation_window("dust_1", float(t[40]), float(t[80]))
    available = s.availability()[:, s.frame_names.index("dust_1")]
    np.testing.assert_array_equal(np.flatnonzero(available), np.arange(40, 81))
    s.set_time(float(t[40]))
    assert s.is_observed_at("dust_1") and s.is_observed_at("dust_1", float(t[80]))
    assert not s.is_observed_at("dust_1", float(t[81])) and not s.is_observed_at("dust_1", 0.0)
    s.set_observed("dust_1", False)
    assert not s.availability()[:, s.frame_names.index("dust_1")].any()
    assert not s.is_observed_at("dust_1")
    assert s.is_observed_at("robot", 10.0) and s.availability()[:, 0].all()
    with pytest.raises(ValueError, match="unknown frame 'dust_7'"):
        s.is_observed_at("dust_7")
    assert s.frame_names == dust.FRAME_NAMES and s.movable_frames == ("dust_pan", "dust_1", "dust_2")


def test_edges_of_the_table_and_of_the_movement_are_accepted():
    s = Session()
    (x0, x1), (y0, y1) = dust.TABLE_X, dust.TABLE_Y
    for x, y in [(x0, y0), (x1, y1), (x0, y1), (x1, y0)]:
        s.move_frame("dust_2", x=x, y=y)
        assert s.poses["dust_2"][:2] == (x, y)
    for t in (0.0, 0.5, s.duration):
        s.set_time(t)
        assert s.time == t
    with pytest.raises(ValueError, match=r"^t must be a number, got 'x'$"):
        s.is_observed_at("dust_1", "x")
    with pytest.raises(ValueError, match=r"^t must be a finite number, got inf$"):
        s.output_at(float("inf"))
    with pytest.raises(ValueError, match=r"^t must be a number, got 'x'$"):
        s.output_at("x")


def test_model_size_selection_accepts_the_whole_range_and_uses_the_current_settings():
    s = Session(reg=1e-3)
    selection = s.select_model_size([1, MAX_COMPONENTS])
    assert selection.k == [1, MAX_COMPONENTS]
    assert all(m.reg == 1e-3 and m.e_step == "paper" for m in selection.models)


def test_version_counters_move_with_what_changed(tmp_path):
    s = Session()
    v = s.versions
    s.set_time(1.0)
    assert s.versions == v._replace(time=v.time + 1)
    v = s.versions
    s.set_confidence_threshold(3.0)
    assert s.versions == v._replace(threshold=v.threshold + 1)
    v = s.versions
    s.reset()  # the frames were at their defaults and the user's threshold is kept
    assert s.versions == v._replace(time=v.time + 1)
    s.move_frame("dust_1", x=0.3)
    s.set_observed("dust_2", False)
    v = s.versions
    s.reset(all=True)  # two frame parts and two threshold parts change: each counter moves once
    assert s.versions == v._replace(frames=v.frames + 1, threshold=v.threshold + 1)
    v = s.versions
    s.select_model_size([s.settings["n_components"]])
    path = io.save_dataset(tmp_path / "same.npz", io.load_dataset())
    model = s.model
    s.load_demonstrations(path)  # the same content: the model moves only if another object came
    assert s.versions == v._replace(dataset=v.dataset + 1, model=v.model + (s.model is not model))
    assert s.model_selection is None  # the selection was of the old demonstrations


def test_loaded_demonstrations_set_the_time_grid_from_the_first_one(tmp_path):
    bundled = io.load_dataset()
    first, second = bundled.demos[0], bundled.demos[1]
    short = Demonstration(second.data[:150], second.A[:150], second.b[:150], second.available[:150])
    demoset = DemoSet([first, short, *bundled.demos[2:]], bundled.frame_names, bundled.output_names,
                      bundled.output_units, bundled.poses)
    path = io.save_dataset(tmp_path / "uneven.npz", demoset)
    s = Session()
    s.load_demonstrations(path)
    np.testing.assert_array_equal(s.t, first.data[:, 0])
    assert s.t.dtype == np.float64 and s.reproduction.mean.shape == (200, 4)


def test_a_dataset_loaded_during_model_selection_makes_it_fail():
    executor = HeldExecutor()
    s = Session(fit_executor=executor)
    executor.hold()
    errors = []

    def select():
        try:
            s.select_model_size([3])
        except ValueError as error:
            errors.append(str(error))

    thread = threading.Thread(target=select)
    thread.start()
    assert executor.started.wait(60)
    s.fit_executor = None  # the load fits here, while the selection's fit is held
    s.load_demonstrations(io.bundled_dataset_path())
    executor.release()
    thread.join(60)
    executor.shutdown()
    assert errors == ["the demonstrations changed during model selection; run it again"]
    assert s.model_selection is None and s.events[-1].name == "load_demonstrations"


def test_model_cache_is_a_small_lru():
    cache = _ModelCache(size=2)
    a, b, c = (FittedModel(None, float(i)) for i in range(3))
    cache.put(("a",), a)
    cache.put(("b",), b)
    assert cache.get(("a",)) is a  # a is now the most recent
    cache.put(("c",), c)
    assert cache.get(("b",)) is None and cache.get(("a",)) is a and cache.get(("c",)) is c
    cache.put(("c",), b)  # replacing keeps the size
    assert cache.get(("a",)) is a and cache.get(("c",)) is b
    cache.clear()
    assert cache.get(("a",)) is None
    assert MODEL_CACHE._size == 16


def test_reference_yaws_of_a_loaded_dataset_choose_the_angle_branch(tmp_path):
    """A dust area turned half a turn is the same area; after a load the branch nearest the new
    demonstrations is chosen, as a fresh session on that dataset does."""
    bundled = io.load_dataset()
    path = io.save_dataset(tmp_path / "same.npz", bundled)
    s = Session()
    s.load_demonstrations(path)
    x, y, yaw = s.poses["dust_1"]
    s.move_frame("dust_1", yaw=yaw + math.pi)
    fresh = Session(dataset=path)
    fresh.move_frame("dust_1", yaw=yaw + math.pi)
    np.testing.assert_allclose(s.reproduction.mean, fresh.reproduction.mean, atol=1e-12)
    np.testing.assert_allclose(s.reproduction.mean, Session(dataset=path).reproduction.mean, atol=1e-9)


def test_a_broken_subscriber_is_logged_with_its_name_and_the_event(caplog):
    s = Session()

    def broken(event, session):
        raise RuntimeError("boom")

    s.subscribe(broken)
    with caplog.at_level("ERROR", logger="workbench.session"):
        s.set_time(1.0)
    assert s.time == 1.0
    (record,) = [r for r in caplog.records if r.name.startswith("workbench.session")]
    assert record.getMessage() == f"session subscriber {broken!r} failed on set_time"


class _BrokenPool(ThreadPoolExecutor):
    """A real executor whose jobs fail as a crashed process pool's do."""

    def submit(self, fn, /, *args, **kwargs):
        future: Future = Future()
        future.set_exception(BrokenExecutor("the worker died"))
        return future


def test_fits_fall_back_to_the_calling_thread_with_a_warning(caplog):
    stopped = ThreadPoolExecutor(max_workers=1)
    stopped.shutdown()
    for executor, message in [
        (stopped, "fit executor unavailable; fitting in the calling thread"),
        (_BrokenPool(max_workers=1), "fit executor broke; fitting in the calling thread"),
    ]:
        s = Session(reg=2e-3, use_cache=False, fit_executor=executor)
        caplog.clear()
        with caplog.at_level("WARNING", logger="workbench.session"):
            selection = s.select_model_size([2])
        assert selection.models[0].reg == 2e-3
        logged = [r.getMessage() for r in caplog.records if r.name.startswith("workbench.session")]
        assert logged == [message]


def test_model_selection_on_a_fit_executor_keeps_the_settings():
    with ThreadPoolExecutor(max_workers=1) as executor:
        s = Session(reg=1e-3, e_step="frames", fit_executor=executor)
        selection = s.select_model_size([3])
    assert selection.models[0].reg == 1e-3 and selection.models[0].e_step == "frames"


def test_a_new_session_starts_from_zero_counters(tmp_path):
    s = Session()
    assert s.versions == (0, 0, 0, 0, 0) and s.model_selection is None
    # the default threshold is the default placement's precision, not an output; nothing was computed yet
    assert {k: v for k, v in s.stats.items() if k != "fits"} == {
        "reproductions": 0, "tubes": 0, "gates": 0, "gaussians": 0,
    }
    s.tube, s.confidence_gate, s.frame_gaussians  # noqa: B018 - computing them is the point
    assert {k: v for k, v in s.stats.items() if k != "fits"} == {
        "reproductions": 1, "tubes": 1, "gates": 1, "gaussians": 1,
    }


def test_fitted_models_are_shared_through_the_cache():
    MODEL_CACHE.clear()
    first = Session(n_components=7)
    assert first.stats["fits"] == 1
    second = Session(n_components=7)
    assert second.stats["fits"] == 0 and second.model is first.model and second.bic == first.bic


def test_setting_bounds_are_inclusive():
    s = Session()
    for settings in ({"n_components": 1}, {"n_components": MAX_COMPONENTS}, {"reg": 1.0}):
        s.refit(**settings)
        assert all(s.settings[k] == v for k, v in settings.items())


def test_a_session_on_a_dataset_takes_its_time_grid_from_the_first_demonstration(tmp_path):
    bundled = io.load_dataset()
    second = bundled.demos[1]
    short = Demonstration(second.data[:150], second.A[:150], second.b[:150], second.available[:150])
    demoset = DemoSet([bundled.demos[0], short, *bundled.demos[2:]], bundled.frame_names,
                      bundled.output_names, bundled.output_units, bundled.poses)
    s = Session(dataset=io.save_dataset(tmp_path / "uneven.npz", demoset))
    np.testing.assert_array_equal(s.t, bundled.demos[0].data[:, 0])


def _turned_dataset(path, extra_yaw: float) -> str:
    """The bundled set with dust 1 turned by ``extra_yaw`` in every demonstration (its reference
    yaw moves with it)."""
    bundled = io.load_dataset()
    j = bundled.frame_names.index("dust_1")
    demos, poses = [], []
    for demo, pose in zip(bundled.demos, bundled.poses, strict=True):
        x, y, yaw = pose["dust_1"]
        A, b = demo.A.copy(), demo.b.copy()
        A[:, j], b[:, j] = dust.planar_frame(x, y, yaw + extra_yaw)
        demos.append(Demonstration(demo.data, A, b, demo.available))
        poses.append({**pose, "dust_1": (x, y, yaw + extra_yaw)})
    turned = DemoSet(demos, bundled.frame_names, bundled.output_names, bundled.output_units, poses)
    return str(io.save_dataset(path, turned))


@pytest.mark.parametrize("how", ["constructed", "loaded"])
def test_the_angle_branch_follows_the_datasets_reference_yaws(tmp_path, how):
    """Dust 1 demonstrated about 1.2 rad further round: a yaw of 2.5 rad is then the branch the
    model knows (2.5), where the nominal reference (0.4) would pick 2.5 - pi."""
    path = _turned_dataset(tmp_path / "turned.npz", 1.2)
    s = Session(dataset=path) if how == "constructed" else Session()
    if how == "loaded":
        s.load_demonstrations(path)
    s.move_frame("dust_1", yaw=2.5)
    demoset = io.load_dataset(path)
    assert demoset.reference_yaws()["dust_1"] == pytest.approx(1.6, abs=0.4)
    task = dust.task_parameters(s.poses, s.t, reference_yaws=demoset.reference_yaws())
    expected = s.model.reproduce(s.t, task)
    np.testing.assert_allclose(s.reproduction.mean, expected.mean, atol=1e-12)
    nominal = s.model.reproduce(s.t, dust.task_parameters(s.poses, s.t))
    assert np.abs(nominal.mean - expected.mean).max() > 0.05  # the branch matters here


def test_a_frame_moved_out_of_a_workspace_without_table_or_unit_is_refused_by_name() -> None:
    """pbdlib's Data02 (a task inferred from data: no table, outputs without a unit)."""
    from _pbdlib import pbdlib_file

    s = Session(dataset=str(pbdlib_file("Data02.mat")), time_scale=0.1, n_components=3)
    (x0, x1), (y0, y1) = s.task.workspace
    with pytest.raises(ValueError) as error:
        s.move_frame("frame_2", x=x1 + 1.0)
    y = s.poses["frame_2"][1]
    assert str(error.value) == (
        f"pose ({x1 + 1.0:.3f}, {y:.3f}) of 'frame_2' is outside the workspace; "
        f"x must be in [{x0:g}, {x1:g}] and y in [{y0:g}, {y1:g}]"
    )
