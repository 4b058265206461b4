"""Every Session operation against a fresh Session brought to the same state by another path.

For each operation: a session in a busy state (a frame moved, one hidden, a window narrowed, a
threshold and a time set) has every output read (so every cache is warm), the operation is
applied, and the state and outputs are compared with a *fresh* Session constructed with the
expected settings and dataset and given only the expected net state, outputs read once at the end.
A cache that is not invalidated by an operation (e.g. ``reset`` not bumping the frames version)
shows up as a stale output here. The expected net state is written out by hand per operation.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pytest

from workbench import io
from workbench.model import Demonstration
from workbench.session import OPERATIONS, Session
from workbench.tasks import dust
from workbench.tasks.demoset import DemoSet

# The busy state every case starts from (chosen so that every field differs from the default).
BUSY_POSES = {"dust_pan": (0.5, -0.3, -1.2)}
BUSY_OBSERVED = {"dust_2": False}
BUSY_WINDOWS = {"dust_1": (1.0, 6.0)}
BUSY_TIME = 2.0
BUSY_THRESHOLD_ABOVE_DEFAULT = 3.0  # gates some steps: the default gates none


@dataclass
class Expected:
    """The net state after the operation, relative to the busy state (None: unchanged)."""

    settings: dict = field(default_factory=dict)
    poses: dict = field(default_factory=dict)
    observed: dict = field(default_factory=dict)
    windows: dict = field(default_factory=dict)
    time: float | None = None
    threshold: float | None = None
    dataset: str | None = None
    default_state: bool = False  # reset: everything back to the defaults of a fresh session
    same_path: bool = True  # False: the fresh session reads the expected training set from a file
    keep_threshold: bool = False  # reset: the defaults but the threshold the user set
    novelty_gate: bool = False
    playing: bool = False
    default_threshold: bool = False  # undo of the busy threshold: the model's default again
    remember: dict = field(default_factory=dict)
    fill_gaps: bool = False


@dataclass
class Case:
    name: str
    args: dict
    expected: Expected


TAKE_ROWS = slice(0, 200, 4)  # a taught take: every 4th sample of demonstration 0, shifted
TAKE_SHIFT = (0.0, 0.01, -0.01, 0.0, 0.0)


def take() -> np.ndarray:
    return io.load_dataset().demos[0].data[TAKE_ROWS] + np.array(TAKE_SHIFT)


def cases(subset_path: str, taught_path: str = "", removed_path: str = "") -> list[Case]:
    return [
        Case("move_frame", {"name": "dust_1", "x": 0.62, "y": 0.2, "yaw": 0.5},
             Expected(poses={"dust_1": (0.62, 0.2, 0.5)})),
        Case("move_frame", {"name": "dust_pan", "yaw": 0.3},
             Expected(poses={"dust_pan": (0.5, -0.3, 0.3)})),
        Case("set_observed", {"name": "dust_2", "flag": True}, Expected(observed={"dust_2": True})),
        Case("set_observed", {"name": "dust_pan", "flag": False},
             Expected(observed={"dust_pan": False})),
        Case("set_observation_window", {"name": "dust_pan", "t0": 2.0, "t1": 8.0},
             Expected(windows={"dust_pan": (2.0, 8.0)})),
        Case("set_observation_window", {"name": "dust_1", "t0": 0.0, "t1": 10.0},
             Expected(windows={"dust_1": (0.0, 10.0)})),
        Case("set_time", {"t": 7.5}, Expected(time=7.5)),
        Case("refit", {"n_components": dust.TASK.default_n_components - 1},
             Expected(settings={"n_components": dust.TASK.default_n_components - 1})),
        Case("refit", {"reg": 1e-3}, Expected(settings={"reg": 1e-3})),
        Case("refit", {"e_step": "frames"}, Expected(settings={"e_step": "frames"})),
        Case("refit", {"fusion": "frames"}, Expected(settings={"fusion": "frames"})),
        Case("refit", {"covariance": "moment"}, Expected(settings={"covariance": "moment"})),
        Case("reset", {}, Expected(default_state=True, keep_threshold=True)),
        Case("reset", {"all": True}, Expected(default_state=True)),
        Case("play", {"t": 3.0}, Expected(time=3.0, playing=True)),
        Case("pause", {"t": 4.0}, Expected(time=4.0)),  # after a play (see the test)
        Case("set_novelty_gate", {"flag": True}, Expected(novelty_gate=True)),
        Case("set_remember", {"name": "dust_2", "flag": True}, Expected(remember={"dust_2": True})),
        Case("set_fill_gaps", {"flag": True}, Expected(fill_gaps=True)),
        Case("set_confidence_threshold", {"log10_value": 9.5}, Expected(threshold=9.5)),
        Case("restore_state", {"state": {"poses": {"dust_1": [0.4, 0.1, 0.2]}, "observed": {"dust_2": True},
                                         "time": 6.0, "novelty_gate": True}},
             Expected(poses={"dust_1": (0.4, 0.1, 0.2)}, observed={"dust_2": True}, time=6.0,
                      novelty_gate=True)),
        Case("select_model_size", {"k_range": [5, 6]}, Expected()),
        Case("cross_validate_model_size", {"k_range": [2, 3], "folds": 2}, Expected()),
        Case("load_demonstrations", {"path": subset_path}, Expected(dataset=subset_path)),
        Case("add_demonstration", {"samples": take()}, Expected(dataset=taught_path, same_path=False)),
        Case("remove_demonstration", {"index": 0}, Expected(dataset=removed_path, same_path=False)),
        Case("start_robot", {"dt": 0.05, "omega": 30.0}, Expected()),
        Case("stop_robot", {"steps": 3}, Expected()),  # args: a 3-step run's record (robot_record)
        # the busy state's last change is its threshold (its time is no change to undo)
        Case("undo", {"undoes": "set_confidence_threshold"}, Expected(default_threshold=True)),
    ]


def robot_record(s: Session, steps: int) -> dict:
    """Start a robot run on ``s`` and return the record of its first ``steps`` control steps."""
    from workbench.session.robot import LiveRun

    s.start_robot(dt=0.05)
    run = LiveRun(s, 0.05)
    for k in range(steps):
        run.step(end=k == steps - 1)
    return run.record()


def outputs(s: Session) -> dict[str, Any]:
    """Everything a user sees of a session."""
    rep = s.reproduction
    return {
        "mean": rep.mean,
        "covariance": rep.covariance,
        "importance": rep.importance,
        "weights": rep.weights,
        "log_precision": rep.log_precision,
        "tube": np.asarray(s.tube.vertices),
        "gate": s.confidence_gate,
        "gaussian_means": np.stack([g.means for g in s.frame_gaussians.values()]),
        "output_at": s.output_at(),
        "default_threshold": s.default_confidence_threshold,
    }


def state(s: Session) -> dict[str, Any]:
    return {
        "poses": s.poses,
        "observed": s.observed,
        "windows": s.windows,
        "time": s.time,
        "threshold": s.confidence_threshold,
        "settings": s.settings,
        "dataset": s.dataset_path,
        "playing": s.playing,
        "novelty_gate": s.novelty_gate,
        "remembered": s.remembered,
        "fill_gaps": s.fill_gaps_before_training,
    }


def busy(s: Session, threshold: float) -> None:
    for name, (x, y, yaw) in BUSY_POSES.items():
        s.move_frame(name, x=x, y=y, yaw=yaw)
    for name, flag in BUSY_OBSERVED.items():
        s.set_observed(name, flag)
    for name, (t0, t1) in BUSY_WINDOWS.items():
        s.set_observation_window(name, t0, t1)
    s.set_confidence_threshold(threshold)
    s.set_time(BUSY_TIME)


def fresh_in(expected: Expected, threshold: float) -> Session:
    """A new Session given only the expected net state, in another order than ``busy`` uses."""
    s = Session(dataset=expected.dataset, **expected.settings)
    if expected.novelty_gate:
        s.set_novelty_gate(True)
    if expected.fill_gaps:
        s.set_fill_gaps(True)
    for name, flag in expected.remember.items():
        s.set_remember(name, flag)
    if expected.default_state:
        if expected.keep_threshold:
            s.set_confidence_threshold(threshold)
        return s
    s.set_time(BUSY_TIME if expected.time is None else expected.time)
    if not expected.default_threshold:
        s.set_confidence_threshold(threshold if expected.threshold is None else expected.threshold)
    for name, (t0, t1) in {**BUSY_WINDOWS, **expected.windows}.items():
        s.set_observation_window(name, t0, t1)
    for name, flag in {**BUSY_OBSERVED, **expected.observed}.items():
        s.set_observed(name, flag)
    for name, (x, y, yaw) in {**BUSY_POSES, **expected.poses}.items():
        s.move_frame(name, x=x, y=y, yaw=yaw)
    return s


@pytest.fixture(scope="module")
def subset_path(tmp_path_factory) -> str:
    """A second dataset: the first four bundled demonstrations."""
    bundled = io.load_dataset()
    subset = DemoSet(
        bundled.demos[:4], bundled.frame_names, bundled.output_names, bundled.output_units,
        bundled.poses[:4], task=bundled.task,
    )
    return str(io.save_dataset(tmp_path_factory.mktemp("subset") / "subset.npz", subset))


@pytest.fixture(scope="module")
def taught_path(tmp_path_factory) -> str:
    """The bundled set plus the take taught in the busy state, built by hand from the dust frames:
    the busy poses, dust_2 unobserved, dust_1 observed in its busy window only."""
    bundled = io.load_dataset()
    samples = take()
    t = samples[:, 0]
    poses = {**dust.default_poses(), **BUSY_POSES}
    available = {"dust_2": np.zeros(len(t), dtype=bool), "dust_1": (t >= 1.0) & (t <= 6.0)}
    frames = dust.task_parameters(
        {n: p for n, p in poses.items() if n != "robot"}, t, available,
        reference_yaws=bundled.reference_yaws(),
    )
    demo = Demonstration(samples, frames.A, frames.b, frames.available)
    taught = DemoSet(
        [*bundled.demos, demo], bundled.frame_names, bundled.output_names, bundled.output_units,
        [*bundled.poses, poses], task=bundled.task,
    )
    return str(io.save_dataset(tmp_path_factory.mktemp("taught") / "taught.npz", taught))


@pytest.fixture(scope="module")
def removed_path(tmp_path_factory) -> str:
    """The bundled set without its first demonstration."""
    bundled = io.load_dataset()
    rest = DemoSet(
        bundled.demos[1:], bundled.frame_names, bundled.output_names, bundled.output_units,
        bundled.poses[1:], task=bundled.task,
    )
    return str(io.save_dataset(tmp_path_factory.mktemp("removed") / "removed.npz", rest))


@pytest.fixture(scope="module")
def threshold() -> float:
    return Session().default_confidence_threshold + BUSY_THRESHOLD_ABOVE_DEFAULT


def test_the_cases_cover_every_operation(subset_path):
    assert {case.name for case in cases(subset_path)} == set(OPERATIONS)


def _case_ids() -> list[str]:
    """Short ids that pytest can select by name (an array argument reads as its shape: its repr
    spans lines, and a test id with a newline cannot be passed back to pytest, e.g. by mutmut)."""

    def short(value) -> str:
        if isinstance(value, np.ndarray):
            return "x".join(map(str, value.shape))
        return str(value)

    return [f"{c.name}-{'-'.join(map(short, c.args.values())) or 'noargs'}" for c in cases("subset")]


@pytest.mark.parametrize("index", range(len(cases(""))), ids=_case_ids())
def test_operation_after_reading_outputs_equals_a_fresh_session_in_that_state(
    index, subset_path, taught_path, removed_path, threshold
):
    case = cases(subset_path, taught_path, removed_path)[index]
    s = Session()
    busy(s, threshold)
    before = outputs(s)  # warm every cache
    assert before["gate"].any(), "the busy state should gate some steps"
    args = robot_record(s, case.args["steps"]) if case.name == "stop_robot" else case.args
    if case.name == "pause":
        s.play()
    s.apply(case.name, args)
    got_state, got = state(s), outputs(s)
    fresh = fresh_in(case.expected, threshold)
    want_state, want = state(fresh), outputs(fresh)

    assert got_state["playing"] == case.expected.playing
    for key in ("observed", "windows", "settings", "dataset", "novelty_gate"):
        if key != "dataset" or case.expected.same_path:
            assert got_state[key] == want_state[key], key
    for name in want_state["poses"]:
        np.testing.assert_allclose(got_state["poses"][name], want_state["poses"][name], atol=1e-12)
    assert got_state["time"] == pytest.approx(want_state["time"], abs=1e-12)
    assert got_state["threshold"] == pytest.approx(want_state["threshold"], abs=1e-12)
    for key, value in want.items():
        np.testing.assert_allclose(got[key], value, rtol=1e-10, atol=1e-10, err_msg=key)
    if case.name in ("move_frame", "set_observed", "set_observation_window", "refit", "reset",
                     "load_demonstrations", "add_demonstration", "remove_demonstration"):
        # the operation changes what the user sees: a stale cache would have passed otherwise
        assert not np.allclose(before["mean"], got["mean"]) or not np.allclose(
            before["covariance"], got["covariance"]
        ), "this case should change the reproduction"


def test_reset_matches_a_fresh_session_after_every_output_was_read(threshold):
    """The issue's scenario: read, move a frame, read, reset, read: back to the default."""
    s = Session()
    default = outputs(s)
    s.move_frame("dust_1", x=0.7, y=0.1)
    moved = outputs(s)
    assert np.abs(moved["mean"] - default["mean"]).max() > 0.05
    s.reset()
    after = outputs(s)
    for key, value in default.items():
        np.testing.assert_allclose(after[key], value, rtol=1e-10, atol=1e-10, err_msg=key)
    assert s.poses == Session().poses


def test_default_pose_move_is_the_same_as_never_moving():
    """Moving a frame to where it already is changes no output (the cache key moves anyway)."""
    s = Session()
    before = outputs(s)
    x, y, yaw = dust.default_poses()["dust_1"]
    s.move_frame("dust_1", x=x, y=y, yaw=yaw)
    for key, value in before.items():
        np.testing.assert_allclose(outputs(s)[key], value, rtol=1e-12, atol=1e-12, err_msg=key)
