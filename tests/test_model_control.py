"""lqr_tracking against an independent optimum of the same problem: the batch least-squares form
over all the controls (``tests/_batch_lqr.py``), on small random problems, on precisions that
span 16 decades, on the dust task's reproduction and on pbdlib's Data02; plus the cases worked
out by hand and the argument checks.
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest
from _batch_lqr import batch_gains, batch_optimum

from workbench.model import lqr_tracking
from workbench.model.control import stationary_gains

RTOL = 1e-6


def assert_relative(actual: np.ndarray, expected: np.ndarray, scale: float, what: str) -> None:
    """``|actual - expected| <= RTOL |expected|`` (Frobenius); a zero ``expected`` (the last
    step's gains) is compared to ``RTOL * scale`` instead."""
    error = np.linalg.norm(actual - expected)
    bound = RTOL * (np.linalg.norm(expected) if np.linalg.norm(expected) > 0 else scale)
    assert error <= bound, f"{what}: |error| {error:.3g} > {bound:.3g}"


def random_problem(rng: np.random.Generator, n_steps: int, d: int, decades: float = 3.0):
    """A wandering mean and covariances with random axes and variances over ``decades``."""
    mean = np.cumsum(rng.normal(scale=0.1, size=(n_steps, d)), axis=0)
    q, _ = np.linalg.qr(rng.normal(size=(n_steps, d, d)))
    variances = 10.0 ** rng.uniform(-decades / 2, decades / 2, size=(n_steps, d))
    cov = q @ (variances[..., None] * np.swapaxes(q, -1, -2))
    return mean, 0.5 * (cov + np.swapaxes(cov, -1, -2))


def compare(mean, cov, dt, r, steps=None, start=None, velocity=None) -> None:
    """Path, velocity and the gains at ``steps`` (default: every step) against the batch form."""
    d = mean.shape[1]
    x0 = mean[0] if start is None else start
    v0 = np.zeros(d) if velocity is None else velocity
    tr = lqr_tracking(SimpleNamespace(mean=mean, covariance=cov), dt=dt, control_cost=r,
                      start=start, velocity=velocity)
    path, vel, u, first = batch_optimum(mean, cov, dt, r, x0, v0)
    assert tr.path.shape == tr.velocity.shape == mean.shape
    assert tr.stiffness.shape == tr.damping.shape == (len(mean) - 1, d, d)
    assert tr.feedforward.shape == (len(mean) - 1, d)
    np.testing.assert_array_equal(tr.path[0], x0)
    np.testing.assert_array_equal(tr.velocity[0], v0)
    assert_relative(tr.path, path, 1.0, "path")
    assert_relative(tr.velocity, vel, 1.0, "velocity")
    assert_relative(tr.control, u, 1.0, "controls")
    steps = range(len(mean) - 1) if steps is None else steps
    scale = np.linalg.norm(first[0]) + 1.0
    for t in steps:
        kp, kv, k = first if t == 0 else batch_gains(mean, cov, dt, r, t)
        assert_relative(tr.stiffness[t], kp, scale, f"Kp_{t}")
        assert_relative(tr.damping[t], kv, scale, f"Kv_{t}")
        assert_relative(tr.feedforward[t], k, scale, f"k_{t}")


@pytest.mark.parametrize(("n_steps", "d"), [(2, 1), (3, 2), (7, 1), (12, 3), (25, 2)])
@pytest.mark.parametrize("r", [1e-2, 1.0])
def test_small_problems_are_the_batch_optimum_at_every_step(n_steps: int, d: int, r: float) -> None:
    rng = np.random.default_rng(n_steps * 10 + d)
    mean, cov = random_problem(rng, n_steps, d)
    compare(mean, cov, 0.1, r)
    compare(mean, cov, 0.1, r, start=mean[0] + rng.normal(size=d), velocity=rng.normal(size=d))


@pytest.mark.parametrize("r", [1e-2, 1.0])
def test_precisions_spanning_sixteen_decades_still_give_the_optimum(r: float) -> None:
    """Variances from 1e-8 to 1e8 along random axes that turn from step to step."""
    rng = np.random.default_rng(16)
    mean, cov = random_problem(rng, 40, 3, decades=16.0)
    precisions = 1.0 / np.linalg.eigvalsh(cov)
    assert np.log10(precisions.max() / precisions.min()) > 15.0
    compare(mean, cov, 0.05, r, steps=[0, 1, 10, 20, 37, 38])


@pytest.fixture(scope="module")
def dust():
    from workbench.session import Session

    return Session().reproduction


@pytest.fixture(scope="module")
def data02():
    from _pbdlib import pbdlib_file

    from workbench.session import Session

    return Session(dataset=pbdlib_file("Data02.mat"), time_scale=0.1, n_components=3).reproduction


@pytest.mark.parametrize("r", [1e-2, 1.0])
@pytest.mark.parametrize("name", ["dust", "data02"])
def test_the_dust_and_data02_reproductions_are_tracked_optimally(name: str, r: float, request) -> None:
    rep = request.getfixturevalue(name)
    n_steps = len(rep.mean)
    if name == "dust":  # |Sigma^-1| from 1e11.9 to 1e15.7 along the movement
        assert rep.mean.shape == (200, 4) and rep.log_precision.max() / np.log(10.0) > 15.0
    steps = [0, n_steps // 2, n_steps - 3, n_steps - 2]
    compare(rep.mean, rep.covariance, float(rep.t[1] - rep.t[0]), r, steps=steps)


def test_three_steps_in_one_dimension_by_hand() -> None:
    """``x_1 = x_0 + dt v_0`` whatever ``u_0``; ``x_2 = x_0 + 2 dt v_0 + dt^2 u_0``; ``u_1`` moves
    only ``v_2``, which costs nothing, so ``u_1 = 0``. Minimising
    ``q (x_2 - m)^2 + r u_0^2`` gives ``u_0 = -q dt^2 (x_0 + 2 dt v_0 - m) / (r + q dt^4)``."""
    dt, r, q, m = 0.1, 0.01, 4.0, 1.0
    mean = np.array([[0.0], [5.0], [m]])
    cov = np.array([[[1.0]], [[2.0]], [[1.0 / q]]])
    x0, v0 = 0.3, -0.2
    tr = lqr_tracking(SimpleNamespace(mean=mean, covariance=cov), dt=dt, control_cost=r,
                      start=[x0], velocity=[v0])
    gain = q * dt**2 / (r + q * dt**4)
    np.testing.assert_allclose(tr.stiffness[:, 0, 0], [gain, 0.0], rtol=1e-12)
    np.testing.assert_allclose(tr.damping[:, 0, 0], [2 * dt * gain, 0.0], rtol=1e-12)
    np.testing.assert_allclose(tr.feedforward[:, 0], [-gain * m, 0.0], rtol=1e-12)
    u0 = -gain * (x0 + 2 * dt * v0 - m)
    np.testing.assert_allclose(tr.path[:, 0], [x0, x0 + dt * v0, x0 + 2 * dt * v0 + dt**2 * u0], rtol=1e-12)
    np.testing.assert_allclose(tr.velocity[:, 0], [v0, v0 + dt * u0, v0 + dt * u0], rtol=1e-12)


def test_a_diagonal_covariance_gives_diagonal_gains_softer_where_the_variance_is_high() -> None:
    """Axes that do not interact in the cost are controlled apart; each is the one-dimensional
    problem, and the axis with 100 times the variance gets less stiffness and damping."""
    n_steps, dt, r = 60, 0.05, 1e-2
    mean = np.zeros((n_steps, 2))
    cov = np.broadcast_to(np.diag([1e-4, 1e-2]), (n_steps, 2, 2))
    tr = lqr_tracking(SimpleNamespace(mean=mean, covariance=cov), dt=dt, control_cost=r)
    for axis in (0, 1):
        alone = lqr_tracking(SimpleNamespace(mean=mean[:, [axis]], covariance=cov[:, [axis]][:, :, [axis]]),
                             dt=dt, control_cost=r)
        np.testing.assert_allclose(tr.stiffness[:, axis, axis], alone.stiffness[:, 0, 0], rtol=1e-12)
    off = ~np.eye(2, dtype=bool)
    assert np.all(tr.stiffness[:, off] == 0.0) and np.all(tr.damping[:, off] == 0.0)
    assert np.all(tr.stiffness[:-1, 0, 0] > tr.stiffness[:-1, 1, 1])
    assert np.all(tr.damping[:-1, 0, 0] > tr.damping[:-1, 1, 1])


def test_the_stationary_gains_are_the_long_horizons_first_gains_and_a_fixed_point() -> None:
    rng = np.random.default_rng(3)
    _, cov = random_problem(rng, 1, 3)
    dt, r = 0.05, 1e-2
    kp, kv = stationary_gains(cov[0], dt, r)
    constant = SimpleNamespace(mean=np.zeros((600, 3)), covariance=np.broadcast_to(cov[0], (600, 3, 3)))
    tr = lqr_tracking(constant, dt=dt, control_cost=r)
    np.testing.assert_allclose(tr.stiffness[0], kp, rtol=1e-8, atol=1e-8 * np.abs(kp).max())
    np.testing.assert_allclose(tr.damping[0], kv, rtol=1e-8, atol=1e-8 * np.abs(kv).max())
    closed = np.block([[np.eye(3), dt * np.eye(3)], [-dt * kp, np.eye(3) - dt * kv]])
    assert np.abs(np.linalg.eigvals(closed)).max() < 1.0


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"dt": 0.0}, "dt must be a finite positive number, got 0.0"),
        ({"dt": -0.1}, "dt must be a finite positive number"),
        ({"dt": float("nan")}, "dt must be a finite positive number"),
        ({"dt": "0.1"}, "dt must be a positive number"),
        ({"dt": 0.1, "control_cost": 0.0}, "control_cost must be a finite positive number"),
        ({"dt": 0.1, "control_cost": -1.0}, "control_cost must be a finite positive number"),
        ({"dt": 0.1, "start": [0.0, 1.0, 2.0]}, r"start must be 2 finite numbers \(one per output\)"),
        ({"dt": 0.1, "start": [0.0, float("inf")]}, "start must be 2 finite numbers"),
        ({"dt": 0.1, "velocity": [[0.0, 1.0]]}, "velocity must be 2 finite numbers"),
    ],
)
def test_bad_arguments_are_value_errors(kwargs: dict, message: str) -> None:
    rep = SimpleNamespace(mean=np.zeros((5, 2)), covariance=np.broadcast_to(np.eye(2), (5, 2, 2)))
    with pytest.raises(ValueError, match=message):
        lqr_tracking(rep, **kwargs)


def test_a_reproduction_of_the_wrong_shape_or_not_finite_is_refused() -> None:
    with pytest.raises(ValueError, match=r"a mean \(T, D\) and a covariance \(T, D, D\)"):
        lqr_tracking(SimpleNamespace(mean=np.zeros((5, 2)), covariance=np.zeros((5, 3, 3))), dt=0.1)
    bad = np.broadcast_to(np.eye(2), (5, 2, 2)).copy()
    bad[2, 0, 0] = np.nan
    with pytest.raises(ValueError, match="not finite"):
        lqr_tracking(SimpleNamespace(mean=np.zeros((5, 2)), covariance=bad), dt=0.1)
    bad[2, 0, 0] = -1.0
    with pytest.raises(ValueError, match="not positive definite"):
        lqr_tracking(SimpleNamespace(mean=np.zeros((5, 2)), covariance=bad), dt=0.1)
