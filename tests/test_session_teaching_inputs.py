"""What ``Session.add_demonstration`` accepts besides the samples: the frames it was taught with
(poses, observed flags, windows), per-sample availability, and the workspace it must stay near.
Expected values are written out by hand from the dust task (workspace x in [0.15, 1], y in
[-0.6, 0.6]; frames robot (fixed), dust_pan, dust_1, dust_2) and pbdlib's Data02 (two movable
frames, no fixed one)."""

from __future__ import annotations

import numpy as np
import pytest
from _pbdlib import pbdlib_file

from workbench.session import Session

FRAMES = "['robot', 'dust_pan', 'dust_1', 'dust_2']"


def take(n: int = 6, x: float = 0.5, y: float = 0.0) -> np.ndarray:
    """``n`` samples at 0, 1, ... s of a broom standing at (x, y, 0.1), angle 0."""
    return np.column_stack([np.arange(n, dtype=float), np.full(n, x), np.full(n, y),
                            np.full(n, 0.1), np.zeros(n)])


@pytest.fixture(scope="module")
def fitted() -> Session:
    """One fitted session; each test teaches on a copy of its state (refused calls change
    nothing, accepted ones are checked on a fresh Session)."""
    return Session()


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"poses": [(0.5, 0.0, 0.0)]}, "poses must map frame names to values, got [(0.5, 0.0, 0.0)]"),
        ({"observed": "dust_1"}, "observed must map frame names to values, got 'dust_1'"),
        ({"windows": 3}, "windows must map frame names to values, got 3"),
        ({"poses": {"nope": (0.5, 0.0, 0.0)}}, f"poses: unknown frame(s) ['nope']; the frames are {FRAMES}"),
        ({"observed": {"dust_3": False, "a": True}},
         f"observed: unknown frame(s) ['a', 'dust_3']; the frames are {FRAMES}"),
        ({"windows": {"pan": (0.0, 1.0)}}, f"windows: unknown frame(s) ['pan']; the frames are {FRAMES}"),
        ({"poses": {"dust_1": (0.5, 0.0)}}, "pose of 'dust_1' must be (x, y, yaw), got (0.5, 0.0)"),
        ({"observed": {"dust_1": 1}}, "observed['dust_1'] must be True or False, got 1"),
        ({"windows": {"dust_2": (5.0, 4.0)}}, "window of 'dust_2' must have t0 <= t1, got (5.0, 4.0)"),
        ({"available": [True] * 6}, "available must map frame names to lists of booleans, got "
                                    "[True, True, True, True, True, True]"),
        ({"available": {"robot": [True] * 6}},
         "available: 'robot' is not a frame the user may hide; those are ['dust_pan', 'dust_1', 'dust_2']"),
        ({"available": {"dust_1": [True] * 5}},
         "available['dust_1'] must be 6 booleans, one per sample, got [True, True, True, True, True]"),
        ({"available": {"dust_1": [1, 1, 1, 1, 1, 1]}},
         "available['dust_1'] must be 6 booleans, one per sample, got [1, 1, 1, 1, 1, 1]"),
        ({"available": {"dust_1": True}}, "available['dust_1'] must be 6 booleans, one per sample, got True"),
        ({"poses": {"dust_1": (0.5, "a", 0.0)}}, "pose of dust_1 must be a number, got 'a'"),
        ({"windows": {"dust_2": (0.0, "b")}}, "window of dust_2 must be a number, got 'b'"),
        ({"poses": {"robot": (0.1, 0.0, 0.0)}},
         "cannot teach this demonstration: task parameters: the robot frame is fixed at (0.0, 0.0, 0.0), "
         "got (0.1, 0.0, 0.0)"),
    ],
    ids=["poses list", "observed str", "windows int", "unknown pose", "unknown observed",
         "unknown window", "short pose", "int flag", "window backwards", "available list",
         "available fixed", "available short", "available ints", "available scalar",
         "pose not a number", "window not a number", "fixed frame moved"],
)
def test_bad_teaching_frames_are_refused_with_what_is_wrong(fitted, kwargs, message):
    n_demos, n_events = fitted.demoset.n_demos, len(fitted.events)
    with pytest.raises(ValueError) as error:
        fitted.add_demonstration(take(), **kwargs)
    assert str(error.value) == message
    assert fitted.demoset.n_demos == n_demos and len(fitted.events) == n_events


def test_given_poses_observed_flags_and_windows_replace_the_current_ones():
    """The demonstration is built from the frames given, whatever the session shows; a window
    may be a single instant (t0 = t1)."""
    s = Session()
    s.add_demonstration(
        take(), poses={"dust_2": (0.6, -0.2, 0.3)}, observed={"dust_1": False},
        windows={"dust_pan": (2.0, 2.0)},
    )
    demo = s.demoset.demos[-1]
    j_pan, j1, j2 = (s.frame_names.index(n) for n in ("dust_pan", "dust_1", "dust_2"))
    np.testing.assert_allclose(demo.b[0, j2, 1:3], [0.6, -0.2])
    assert demo.b[0, j2, 4] == pytest.approx(0.3)  # the angle coordinate follows the frame's yaw
    assert not demo.available[:, j1].any()
    assert demo.available[:, j_pan].tolist() == [False, False, True, False, False, False]
    assert s.poses["dust_2"] != (0.6, -0.2, 0.3) and s.observed["dust_1"]  # the session unchanged


def test_per_sample_availability_replaces_the_flag_and_the_window_still_applies():
    s = Session()
    s.set_observation_window("dust_2", 1.0, 4.0)
    flags = [True, False, True, True, False, True]
    s.add_demonstration(take(), available={"dust_2": flags, "dust_1": np.array(flags[::-1])})
    demo = s.demoset.demos[-1]
    j1, j2 = s.frame_names.index("dust_1"), s.frame_names.index("dust_2")
    # t = 0..5 s: dust_2's window keeps t in [1, 4] of its flags
    assert demo.available[:, j2].tolist() == [False, False, True, True, False, False]
    assert demo.available[:, j1].tolist() == flags[::-1]
    assert demo.available[:, s.frame_names.index("robot")].all()
    # the event holds the flags (a replay rebuilds the same demonstration), the training set the
    # poses it was taught with
    event = s.events[-1]
    assert event.name == "add_demonstration"
    assert event.args["available"] == {"dust_2": flags, "dust_1": flags[::-1]}
    assert s.demoset.poses[-1] == s.poses


def test_a_sample_with_no_observed_frame_is_refused_at_its_time():
    """Data02 has no fixed frame: hiding both frames at some samples leaves those unseen."""
    s = Session(dataset=str(pbdlib_file("Data02.mat")), time_scale=0.1, n_components=3)
    demo = s.demoset.demos[0]
    samples = demo.data[::20][:6]
    t = samples[:, 0]
    n_demos = s.demoset.n_demos
    with pytest.raises(ValueError) as error:
        s.add_demonstration(samples, available={
            "frame_1": [True, True, False, False, True, True],
            "frame_2": [True, False, True, False, False, True],
        })
    assert str(error.value) == (
        f"cannot teach this demonstration: no frame is observed at t = {t[3]:g}; the model needs "
        "one observed frame at every step (tick a frame's 'observed' or widen its window)"
    )
    assert s.demoset.n_demos == n_demos


@pytest.mark.parametrize(
    ("x", "y", "inside"),
    [
        # slack: half the workspace's size, 0.425 in x and 0.6 in y
        (0.15 - 0.425 + 1e-9, 0.0, True), (0.15 - 0.425 - 1e-3, 0.0, False),
        (1.0 + 0.425 - 1e-9, 0.0, True), (1.0 + 0.425 + 1e-3, 0.0, False),
        (0.5, -0.6 - 0.6 + 1e-9, True), (0.5, -0.6 - 0.6 - 1e-3, False),
        (0.5, 0.6 + 0.6 - 1e-9, True), (0.5, 0.6 + 0.6 + 1e-3, False),
        # exactly half the size out is still allowed ("not more"), on every side
        (0.15 - 0.5 * (1.0 - 0.15), 0.0, True), (1.0 + 0.5 * (1.0 - 0.15), 0.0, True),
        (0.5, -0.6 - 0.5 * (0.6 + 0.6), True), (0.5, 0.6 + 0.5 * (0.6 + 0.6), True),
    ],
)
def test_a_take_may_leave_the_workspace_by_half_its_size(fitted, x, y, inside):
    samples = take()
    samples[3, 1:3] = x, y
    if inside:
        fitted._check_in_workspace(samples)  # noqa: SLF001 -- the check alone (no refit)
        return
    with pytest.raises(ValueError) as error:
        fitted.add_demonstration(samples)
    assert str(error.value) == (
        f"sample 3 at ({x:.3g}, {y:.3g}) is far outside the workspace x in [0.15, 1], y in [-0.6, 0.6]"
    )


def test_a_taught_frames_yaw_takes_the_branch_nearest_the_training_data(fitted):
    """A dust area is an ellipse (symmetric under a half turn). Taught at yaw 1.45, dust_2's
    heading stays 1.45: within a quarter turn of its demonstrations' mean yaw (0.05), whereas
    the branch nearest its default pose's yaw (-0.3) would be 1.45 - pi."""
    s = Session()
    s.add_demonstration(take(), poses={"dust_2": (0.78, -0.05, 1.45)})
    j = s.frame_names.index("dust_2")
    heading = s.demoset.demos[-1].b[:, j, 4]
    np.testing.assert_allclose(heading, 1.45, atol=1e-12)


def test_a_sample_that_is_not_finite_is_named_by_its_row(fitted):
    samples = take()
    samples[4, 2] = np.nan
    with pytest.raises(ValueError) as error:
        fitted.add_demonstration(samples)
    assert str(error.value) == "samples must be finite; row 4 is [4.0, 0.5, nan, 0.1, 0.0]"
