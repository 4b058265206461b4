"""fill_gaps (issue 23): remembered frames, against hand formulas, a generator's ground truth and
the loop-by-loop Kalman filter / RTS smoother of ``_kalman_reference``."""

from __future__ import annotations

import numpy as np
import pytest
from _kalman_reference import remembered

from workbench.model import Demonstration, TaskParameters, fill_gaps

MOTIONS = ("static", "constant_velocity")


def _task(b: np.ndarray, available: np.ndarray, A: np.ndarray | None = None) -> TaskParameters:
    N, P, d = b.shape
    if A is None:
        A = np.broadcast_to(np.eye(d), (N, P, d, d))
    return TaskParameters(A, b, available)


def _fixed_frame_task(N: int = 30) -> TaskParameters:
    """Frame 0 fixed at the origin and always seen; frame 1 fixed at (0.3, -0.7), hidden at steps
    5-11 and from 24 on."""
    b = np.zeros((N, 2, 3))
    b[:, 1, 1:] = [0.3, -0.7]
    available = np.ones((N, 2), dtype=bool)
    available[5:12, 1] = available[24:, 1] = False
    return _task(b, available)


@pytest.mark.parametrize("motion", MOTIONS)
@pytest.mark.parametrize("online", [False, True])
def test_a_static_frame_is_held_exactly(motion, online):
    task = _fixed_frame_task()
    filled = fill_gaps(task, motion=motion, online=online, times=np.linspace(0, 1, task.n_steps))
    assert filled.available.all()
    np.testing.assert_array_equal(filled.b[:, 1], np.broadcast_to([0.0, 0.3, -0.7], (task.n_steps, 3)))
    np.testing.assert_array_equal(filled.A, task.A)
    assert isinstance(filled, TaskParameters)


@pytest.mark.parametrize("motion", MOTIONS)
@pytest.mark.parametrize("online", [False, True])
def test_seen_steps_carry_zero_uncertainty_and_their_pose(motion, online):
    rng = np.random.default_rng(3)
    N = 40
    b = np.zeros((N, 3, 3))
    b[..., 1:] = np.cumsum(rng.normal(scale=0.05, size=(N, 3, 2)), axis=0)
    available = rng.random((N, 3)) > 0.4
    available[:, 0] = True
    task = _task(b, available)
    filled = fill_gaps(task, motion=motion, online=online)
    seen = task.available
    assert np.all(filled.pose_covariance[seen] == 0.0)
    np.testing.assert_array_equal(filled.b[seen], task.b[seen])
    hidden = filled.available & ~seen
    assert hidden.any()
    variance = filled.pose_covariance[hidden]
    assert np.all(variance[:, 1, 1] > 0) and np.all(variance[:, 1, 1] == variance[:, 2, 2])
    assert np.all(variance[:, 0, :] == 0) and np.all(variance[:, :, 0] == 0)  # time is known
    assert np.all(variance[:, 1, 2] == 0)


def test_static_offline_is_the_brownian_bridge_and_online_a_held_pose():
    """The random walk seen exactly at t_a and t_c: mean linear in t, variance q (t - t_a)(t_c - t) /
    (t_c - t_a), largest mid-gap; online q (t - t_a), growing. Hand formulas."""
    N, q = 21, 0.04
    t = np.linspace(0.0, 2.0, N)
    b = np.zeros((N, 2, 3))
    b[:, 1, 1:] = np.where(t[:, None] < 1.0, [1.0, 2.0], [3.0, -2.0])
    available = np.ones((N, 2), dtype=bool)
    available[6:15, 1] = False  # seen at t_a = 0.5 and t_c = 1.5
    task = _task(b, available)
    offline = fill_gaps(task, process_noise=q, times=t)
    online = fill_gaps(task, process_noise=q, times=t, online=True)
    ta, tc, tn = 0.5, 1.5, t[6:15]
    w = (tn - ta) / (tc - ta)
    line = (1 - w)[:, None] * [1.0, 2.0] + w[:, None] * [3.0, -2.0]
    np.testing.assert_allclose(offline.b[6:15, 1, 1:], line)
    bridge = q * (tn - ta) * (tc - tn) / (tc - ta)
    np.testing.assert_allclose(offline.pose_covariance[6:15, 1, 1, 1], bridge)
    assert np.argmax(offline.pose_covariance[6:15, 1, 1, 1]) == 4  # the middle step, t = 1.0
    np.testing.assert_array_equal(online.b[6:15, 1, 1:], np.broadcast_to([1.0, 2.0], (9, 2)))
    np.testing.assert_allclose(online.pose_covariance[6:15, 1, 2, 2], q * (tn - ta))
    assert np.all(np.diff(online.pose_covariance[6:15, 1, 1, 1]) > 0)


def test_constant_velocity_uncertainty_peaks_mid_gap_offline_and_grows_online():
    N = 60
    t = np.linspace(0.0, 3.0, N)
    b = np.zeros((N, 2, 3))
    b[:, 1, 1] = 0.4 * t
    available = np.ones((N, 2), dtype=bool)
    available[20:41, 1] = False
    task = _task(b, available)
    noise = dict(process_noise=0.01, measurement_noise=1e-4, velocity_noise=0.5)
    offline = fill_gaps(task, motion="constant_velocity", times=t, **noise).pose_covariance[20:41, 1, 1, 1]
    online = fill_gaps(task, motion="constant_velocity", online=True, times=t, **noise).pose_covariance
    assert abs(int(np.argmax(offline)) - 10) <= 1  # symmetric gap, sightings on both sides
    assert np.all(np.diff(online[20:41, 1, 1, 1]) > 0)
    assert np.all(offline <= online[20:41, 1, 1, 1] + 1e-15)


def _cv_scenes(rng, t, q, r, velocity, n_scenes=1, D=2):
    """Frame origins moving with white acceleration (density q) from velocities drawn from their
    prior, seen with noise r: the truth and the sightings ``(N, n_scenes, D)``."""
    N = len(t)
    v = rng.normal(scale=np.sqrt(velocity), size=(n_scenes, D))
    p = rng.normal(size=(n_scenes, D))
    truth = np.empty((N, n_scenes, D))
    truth[0] = p
    for n in range(1, N):
        h = t[n] - t[n - 1]
        L = np.linalg.cholesky(q * np.array([[h**3 / 3, h**2 / 2], [h**2 / 2, h]]))
        w = rng.normal(size=(n_scenes, D, 2)) @ L.T
        p, v = p + h * v + w[..., 0], v + w[..., 1]
        truth[n] = p
    return truth, truth + rng.normal(scale=np.sqrt(r), size=truth.shape)


@pytest.mark.parametrize("online", [False, True])
def test_a_frame_at_constant_velocity_is_within_its_reported_uncertainty(online):
    """Seeded generator with the filter's own model, 400 scenes as 400 frames of one task: the
    normalised errors at the middle of each gap have mean square 1 and 95 % of them lie within
    1.96 sd (800 values)."""
    rng = np.random.default_rng(11)
    N, S, q, r, velocity = 40, 400, 0.5, 1e-3, 0.3
    t = np.linspace(0.0, 2.0, N)
    truth, seen_at = _cv_scenes(rng, t, q, r, velocity, n_scenes=S)
    b = np.zeros((N, S + 1, 3))
    b[:, 1:, 1:] = seen_at
    available = np.ones((N, S + 1), dtype=bool)
    start = rng.integers(8, 20, size=S)
    for k in range(S):
        available[start[k] : start[k] + 12, k + 1] = False
    filled = fill_gaps(_task(b, available), motion="constant_velocity", online=online, times=t,
                       process_noise=q, measurement_noise=r, velocity_noise=np.sqrt(velocity), history=None)
    n, frame = start + 6, np.arange(1, S + 1)
    sd = np.sqrt(filled.pose_covariance[n, frame, 1, 1])
    z = (filled.b[n, frame, 1:] - truth[n, frame - 1]) / sd[:, None]
    assert 0.85 < np.mean(z**2) < 1.15  # chi-square(800) / 800 has sd 0.05
    assert 0.93 < np.mean(np.abs(z) < 1.96) < 0.97


def _random_problem(seed: int):
    """Three frames with irregular time stamps; frames 1 and 2 move, are seen with noise, hidden at
    the start, in the middle and at the end."""
    rng = np.random.default_rng(seed)
    N = 50
    t = np.cumsum(rng.uniform(0.02, 0.08, size=N))
    b = np.zeros((N, 3, 3))
    b[..., 1:] = np.cumsum(np.cumsum(rng.normal(scale=0.01, size=(N, 3, 2)), axis=0), axis=0)
    b[..., 1:] += 0.01 * rng.normal(size=(N, 3, 2))
    available = np.ones((N, 3), dtype=bool)
    available[:4, 1] = available[15:27, 1] = available[44:, 1] = False
    available[9:12, 2] = available[20:38, 2] = False
    available[30, 2] = True  # a single sighting inside a long gap
    return t, _task(b, available)


@pytest.mark.parametrize("online", [False, True])
@pytest.mark.parametrize("seed", [0, 1])
def test_constant_velocity_matches_a_loop_by_loop_kalman_and_rts(seed, online):
    t, task = _random_problem(seed)
    q, r, velocity = np.array([0.0, 0.3, 1.5]), np.array([0.0, 1e-4, 4e-4]), np.array([0.0, 0.2, 0.05])
    filled = fill_gaps(task, motion="constant_velocity", online=online, times=t, history=None,
                       process_noise=q, measurement_noise=r, velocity_noise=np.sqrt(velocity))
    for j in (1, 2):
        seen = task.available[:, j]
        mean, variance = remembered(t, task.b[:, j, 1:], seen, q[j], r[j], velocity[j], online)
        hidden = ~seen & ~np.isnan(variance)
        assert hidden.sum() >= 10
        np.testing.assert_allclose(filled.b[hidden, j, 1:], mean[hidden], rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(filled.pose_covariance[hidden, j, 1, 1], variance[hidden], rtol=1e-9)
        assert filled.available[hidden, j].all()
        assert not filled.available[~seen & np.isnan(variance), j].any()  # online: not seen yet


def test_the_default_history_is_close_to_the_whole_sequence():
    t, task = _random_problem(2)
    kwargs = dict(motion="constant_velocity", times=t, process_noise=0.3, measurement_noise=1e-4)
    full = fill_gaps(task, history=None, **kwargs)
    hidden = ~task.available
    scale = np.sqrt(full.pose_covariance[hidden][:, 1, 1])
    for history, bound in ((8, 0.3), (16, 1e-2)):  # the filter forgets geometrically
        short = fill_gaps(task, history=history, **kwargs)
        assert np.max(np.abs(short.b[hidden][:, 1:] - full.b[hidden][:, 1:]) / scale[:, None]) < bound
        np.testing.assert_allclose(short.pose_covariance[hidden], full.pose_covariance[hidden], rtol=bound)


@pytest.mark.parametrize("motion", MOTIONS)
def test_online_uses_only_the_past(motion):
    """The online result up to step n does not change when the steps after n change (with the
    noise levels given: the defaults are estimated from every sighting in what is passed)."""
    t, task = _random_problem(3)
    noise = dict(process_noise=0.2)
    if motion == "constant_velocity":
        noise.update(measurement_noise=1e-4, velocity_noise=0.3)
    whole = fill_gaps(task, motion=motion, online=True, times=t, **noise)
    for n in (10, 22, 35):
        prefix = TaskParameters(task.A[:n], task.b[:n], task.available[:n])
        part = fill_gaps(prefix, motion=motion, online=True, times=t[:n], **noise)
        np.testing.assert_allclose(part.b, whole.b[:n], rtol=1e-12, atol=1e-14)
        np.testing.assert_allclose(part.pose_covariance, whole.pose_covariance[:n], rtol=1e-12, atol=1e-16)


@pytest.mark.parametrize("motion", MOTIONS)
def test_a_frame_not_seen_yet_stays_unobserved_online(motion):
    task = _fixed_frame_task()
    available = np.array(task.available)
    available[:8, 1], available[8:12, 1] = False, True  # first seen at step 8; lost again at 24
    task = TaskParameters(task.A, task.b, available)
    online = fill_gaps(task, motion=motion, online=True)
    assert not online.available[:8, 1].any() and online.available[8:, 1].all()
    assert np.all(online.pose_covariance[:8] == 0)
    offline = fill_gaps(task, motion=motion)
    assert offline.available.all()
    np.testing.assert_array_equal(offline.b[:8, 1, 1:], np.broadcast_to([0.3, -0.7], (8, 2)))
    grows_back = offline.pose_covariance[:8, 1, 1, 1]
    assert np.all(np.diff(grows_back) < 0)  # the farther from the first sighting, the less known


def test_a_frame_never_seen_stays_unobserved_and_nothing_to_fill_gives_no_covariance():
    N = 10
    b = np.zeros((N, 2, 3))
    available = np.zeros((N, 2), dtype=bool)
    available[:, 0] = True
    for motion in MOTIONS:
        filled = fill_gaps(_task(b, available), motion=motion)
        np.testing.assert_array_equal(filled.available, available)
        assert filled.pose_covariance is None


def test_the_rotation_is_held_from_the_nearest_sighting_and_a_demonstration_stays_one():
    N = 12
    A = np.broadcast_to(np.eye(3), (N, 2, 3, 3)).copy()
    turn = np.array([[0.0, -1.0], [1.0, 0.0]])
    A[7:, 1, 1:, 1:] = turn
    b = np.zeros((N, 2, 3))
    available = np.ones((N, 2), dtype=bool)
    available[3:7, 1] = False  # sightings at steps 2 (identity) and 7 (turned)
    data = np.column_stack([np.linspace(0, 1, N), np.zeros((N, 2))])
    demo = Demonstration(data, A, b, available)
    filled = fill_gaps(demo)
    assert isinstance(filled, Demonstration)
    np.testing.assert_array_equal(filled.data, demo.data)
    np.testing.assert_array_equal(filled.A[3:5, 1, 1:, 1:], np.broadcast_to(np.eye(2), (2, 2, 2)))
    np.testing.assert_array_equal(filled.A[5:7, 1, 1:, 1:], np.broadcast_to(turn, (2, 2, 2)))
    online = fill_gaps(demo, online=True)
    np.testing.assert_array_equal(online.A[3:7, 1, 1:, 1:], np.broadcast_to(np.eye(2), (4, 2, 2)))
    np.testing.assert_array_equal(filled.task.pose_covariance, filled.pose_covariance)


def test_default_noise_levels_recover_a_generator_and_grow_for_a_static_frame():
    """The method of moments on a long constant-velocity sequence recovers q and r (within 25 %);
    a frame that never moves still gets a positive, slowly growing uncertainty."""
    rng = np.random.default_rng(5)
    N, q, r = 4000, 2.0, 1e-7  # q h^3 = 2e-6 against 6 r = 6e-7: both visible
    t = np.arange(N) * 0.01
    _, seen_at = _cv_scenes(rng, t, q, r, velocity=0.1)
    b = np.zeros((N, 2, 3))
    b[:, 1, 1:] = seen_at[:, 0]
    available = np.ones((N, 2), dtype=bool)
    available[2000:2050, 1] = False
    from workbench.model.memory_noise import noise_levels

    noise = noise_levels("constant_velocity", t, b[..., 1:], available, None, None, None, None)
    assert noise.process[1] == pytest.approx(q, rel=0.25)
    assert noise.measurement[1] == pytest.approx(r, rel=0.25)
    held = fill_gaps(_fixed_frame_task(), times=np.linspace(0, 1, 30)).pose_covariance[5:12, 1, 1, 1]
    assert np.all(held > 0)
    assert np.sqrt(held.max()) < 0.05 * 0.8  # (5 % of the scene per whole duration: slowly)


def test_bad_input_is_a_value_error_that_says_what_is_wrong():
    task = _fixed_frame_task()
    with pytest.raises(ValueError, match="motion must be one of"):
        fill_gaps(task, motion="spline")
    with pytest.raises(ValueError, match="process_noise must be finite and >= 0"):
        fill_gaps(task, process_noise=-1.0)
    with pytest.raises(ValueError, match="measurement_noise must be finite and >= 0"):
        fill_gaps(task, motion="constant_velocity", measurement_noise=np.array([0.1, -0.1]))
    with pytest.raises(ValueError, match="one per frame"):
        fill_gaps(task, process_noise=[0.1, 0.2, 0.3])
    with pytest.raises(ValueError, match="for motion=\"constant_velocity\""):
        fill_gaps(task, measurement_noise=0.1)
    with pytest.raises(ValueError, match=r"frame 1 is not seen for 8 .*longer than max_gap = 5"):
        fill_gaps(task, max_gap=5.0)  # seen at steps 4 and 12
    with pytest.raises(ValueError, match="strictly increasing"):
        fill_gaps(task, times=np.r_[np.arange(29.0), 3.0])
    with pytest.raises(ValueError, match="history"):
        fill_gaps(task, history=1)
    with pytest.raises(ValueError, match="TaskParameters or a Demonstration"):
        fill_gaps(task.b)
    assert fill_gaps(task, max_gap=8.0).available.all()  # the trailing gap: steps 23 -> 29 is 6


def test_pose_covariance_is_validated_and_zero_means_none():
    N = 5
    A, b = np.broadcast_to(np.eye(3), (2, 3, 3)), np.zeros((2, 3))
    assert TaskParameters(A, b, n_steps=N, pose_covariance=np.zeros((3, 3))).pose_covariance is None
    cov = np.diag([0.0, 0.1, 0.2])
    task = TaskParameters(A, b, n_steps=N, pose_covariance=cov)
    assert task.pose_covariance.shape == (N, 2, 3, 3)
    np.testing.assert_array_equal(task.pose_covariance[3, 1], cov)
    hidden = np.ones((N, 2), dtype=bool)
    hidden[2, 1] = False
    junk = np.where(hidden[..., None, None], cov, 5.0 * cov)
    task = TaskParameters(A, b, hidden, n_steps=N, pose_covariance=junk)
    assert np.all(task.pose_covariance[2, 1] == 0)  # where unobserved, ignored (set to zero)
    nan = np.where(hidden[..., None, None], cov, np.nan)
    with pytest.raises(ValueError, match="step 2, frame 1, where the frame is not observed"):  # NaN: refused
        TaskParameters(A, b, hidden, n_steps=N, pose_covariance=nan)
    with pytest.raises(ValueError, match="not a covariance"):
        TaskParameters(A, b, n_steps=N, pose_covariance=np.diag([0.0, 0.1, -0.2]))
    with pytest.raises(ValueError, match="not a covariance"):
        TaskParameters(A, b, n_steps=N, pose_covariance=np.array([[0, 0, 0], [0, 1, 0.5], [0, 0, 1.0]]))
    with pytest.raises(ValueError, match="must have shape"):
        TaskParameters(A, b, n_steps=N, pose_covariance=np.zeros((2, 2)))
    with pytest.raises(ValueError, match="non-finite"):
        TaskParameters(A, b, n_steps=N, pose_covariance=np.full((3, 3), np.inf))
    data = np.column_stack([np.linspace(0, 1, N), np.zeros((N, 2))])
    demo = Demonstration(data, A, b, pose_covariance=cov)
    np.testing.assert_array_equal(demo.task.pose_covariance, demo.pose_covariance)
