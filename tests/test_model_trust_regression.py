"""Regression trust (issue 13, items 3, 5, 10): inputs outside the training range, a moment
covariance that stays sound far from the origin, GMR on any inputs, predict and sample."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from _two_frames import two_frame_demos
from scipy.special import logsumexp
from scipy.stats import multivariate_normal, norm

from workbench.model import TPGMM, Demonstration, ExtrapolationWarning, TaskParameters
from workbench.model.conditioning import gmr_logdet


@pytest.fixture(scope="module")
def model() -> TPGMM:
    return TPGMM(n_components=5).fit(two_frame_demos(6))


@pytest.fixture(scope="module")
def demo() -> Demonstration:
    return two_frame_demos(6)[0]


def _constant_task(demo: Demonstration, n_steps: int) -> TaskParameters:
    return TaskParameters(demo.A[0], demo.b[0], n_steps=n_steps)


def _hand_time_density(model: TPGMM, demo: Demonstration, t: float) -> float:
    """``log sum_i pi_i N(t | mu_i0, Sigma_i00)`` of the products over both frames, by explicit
    inverses (eqs 1-2) and scipy."""
    A, b = demo.A[0], demo.b[0]
    terms = []
    for i in range(model.n_components):
        precisions = [np.linalg.inv(A[j] @ model.covariances_[j, i] @ A[j].T) for j in range(2)]
        sigma = np.linalg.inv(sum(precisions))
        mu = sigma @ sum(p @ (A[j] @ model.means_[j, i] + b[j]) for j, p in enumerate(precisions))
        terms.append(np.log(model.priors_[i]) + norm(mu[0], np.sqrt(sigma[0, 0])).logpdf(t))
    return float(logsumexp(terms))


def test_time_outside_the_training_range_warns_naming_it_issue_t_10_for_range_0_1(model, demo):
    """Issue 13: asked at t = 10 (training t in [0, 1]) the mean was 10x outside the workspace,
    with the same log-precision as inside the range, and nothing warned."""
    t = np.array([0.2, 0.5, 1.0, 1.03, 10.0])
    with pytest.warns(ExtrapolationWarning, match=r"1 of 5 inputs .*coordinate 0 in \[0, 1\].*10"):
        rep = model.reproduce(t, _constant_task(demo, 5))
    np.testing.assert_array_equal(rep.extrapolated, [False, False, False, False, True])
    inside = -np.linalg.slogdet(rep.covariance[:3])[1]
    np.testing.assert_allclose(rep.log_precision[:3], inside, rtol=1e-12)  # unchanged in the range
    # beyond the range the precision falls with the inputs' density, D = 2 times its log-ratio
    for n in (3, 4):
        drop = _hand_time_density(model, demo, t[n]) - _hand_time_density(model, demo, 1.0)
        own = -np.linalg.slogdet(rep.covariance[n])[1]
        assert rep.log_precision[n] - own == pytest.approx(2 * drop, rel=1e-6)
    assert rep.log_precision[4] < inside.min() - 100  # a confidence gate sees it


def test_inside_the_range_and_within_the_margin_nothing_warns(model, demo):
    t = np.linspace(-0.04, 1.04, 50)  # within 5 % of the range
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        rep = model.reproduce(t, _constant_task(demo, 50))
    assert not rep.extrapolated.any()
    # continuous at the edge: a step just beyond it is barely lowered
    edge = model.reproduce(np.array([1.0, 1.0 + 1e-6]), _constant_task(demo, 2))
    assert abs(edge.log_precision[1] - edge.log_precision[0]) < 1e-3


@pytest.mark.parametrize("offset", [1e5, 3e5, 1e6], ids=["1e5", "3e5", "1e6"])
def test_moment_covariance_far_from_the_origin_issue_rel_err_6_4e_5_6_6e_4_and_error_at_1e6(
    model, demo, offset
):
    """Issue 13: E[m m^T] - mean mean^T lost 6.4e-5 (at 1e5) and 6.6e-4 (3e5) relative, and
    raised "not positive definite; increase the regularisation" at 1e6."""
    t = demo.data[:, 0]
    near = model.reproduce(t, demo.task, covariance="moment")
    b = demo.b.copy()
    b[..., 1:] += offset
    far = model.reproduce(t, TaskParameters(demo.A, b, demo.available), covariance="moment")
    error = np.abs(far.covariance - near.covariance).max() / np.abs(near.covariance).max()
    assert error < 1e-7, f"relative error {error:.2g} at offset {offset:g}"
    np.testing.assert_allclose(far.mean - offset, near.mean, atol=1e-7)


def test_a_non_positive_definite_gmr_covariance_says_what_is_wrong():
    cov = np.stack([np.eye(2), np.array([[1.0, 1.0], [1.0, 1.0 - 1e-17]])])
    with pytest.raises(ValueError, match=r"step 1 is not positive definite \(condition number") as error:
        gmr_logdet(cov)
    assert "increase the regularisation" not in str(error.value)


# -- GMR on any inputs ---------------------------------------------------------------------------


def _one_frame_demos() -> list[Demonstration]:
    """Identity-frame demonstrations: the model is a plain GMM on ``[t, x, y]``."""
    rng = np.random.default_rng(8)
    demos = []
    for _ in range(4):
        t = np.linspace(0, 1, 60)
        xy = np.column_stack([np.sin(2 * t) + 0.3 * t, np.cos(3 * t)]) + 0.02 * rng.normal(size=(60, 2))
        demos.append(Demonstration(np.column_stack([t, xy]), np.eye(3)[None], np.zeros((1, 3))))
    return demos


def _hand_gmr(model: TPGMM, x: np.ndarray, inputs: list[int], covariance: str):
    """GMR of the single-frame model by explicit Schur complements and scipy densities."""
    outputs = [k for k in range(3) if k not in inputs]
    means, covs = model.means_[0], model.covariances_[0]
    out_mean, out_cov = [], []
    for point in x:
        act = np.array(
            [
                p * multivariate_normal(m[inputs], c[np.ix_(inputs, inputs)]).pdf(point)
                for p, m, c in zip(model.priors_, means, covs, strict=True)
            ]
        )
        h = act / act.sum()
        conds = []
        for m, c in zip(means, covs, strict=True):
            gain = c[np.ix_(outputs, inputs)] @ np.linalg.inv(c[np.ix_(inputs, inputs)])
            conds.append(
                (
                    m[outputs] + gain @ (point - m[inputs]),
                    c[np.ix_(outputs, outputs)] - gain @ c[np.ix_(inputs, outputs)],
                )
            )
        mean = sum(w * m for w, (m, _) in zip(h, conds, strict=True))
        if covariance == "paper":
            cov = sum(w**2 * s for w, (_, s) in zip(h, conds, strict=True))
        else:
            cov = sum(w * (s + np.outer(m - mean, m - mean)) for w, (m, s) in zip(h, conds, strict=True))
        out_mean.append(mean)
        out_cov.append(cov)
    return np.array(out_mean), np.array(out_cov)


@pytest.mark.parametrize("input_dims", [(0,), (1,), (0, 2)], ids=["time", "x", "time-and-y"])
@pytest.mark.parametrize("covariance", ["paper", "moment"])
@pytest.mark.parametrize("fusion", ["components", "frames"])
def test_reproduce_conditions_on_any_input_dims_like_a_hand_gmr(input_dims, covariance, fusion):
    demos = _one_frame_demos()
    model = TPGMM(n_components=4).fit(demos)
    data = demos[1].data
    inputs = data[:, list(input_dims)]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ExtrapolationWarning)
        rep = model.reproduce(
            inputs, demos[1].task, input_dims=input_dims, fusion=fusion, covariance=covariance
        )
    mean, cov = _hand_gmr(model, inputs, list(input_dims), covariance)
    if fusion == "frames":
        cov = cov + model.reg * np.eye(cov.shape[-1])  # pbdlib adds reg to each frame's GMR
    np.testing.assert_allclose(rep.mean, mean, atol=1e-9)
    np.testing.assert_allclose(rep.covariance, cov, atol=1e-9)
    assert rep.output_dims == tuple(k for k in range(3) if k not in input_dims)
    np.testing.assert_array_equal(rep.inputs, inputs)
    np.testing.assert_allclose(
        model.predict(inputs, demos[1].task, input_dims=input_dims, fusion=fusion, covariance=covariance),
        mean,
        atol=1e-9,
    )


def test_time_is_the_default_input_and_old_calls_keep_working(model, demo):
    t = demo.data[:, 0]
    a = model.reproduce(t, demo.task, fusion="frames", covariance="moment")
    b = model.reproduce(t[:, None], demo.task, input_dims=(0,), fusion="frames", covariance="moment")
    np.testing.assert_array_equal(a.mean, b.mean)
    np.testing.assert_array_equal(a.t, t)


@pytest.mark.parametrize(
    ("input_dims", "message"),
    [
        ((3,), "distinct coordinates in 0..2"),
        ((0, 0), "distinct"),
        ((0, 1, 2), "leaves no output"),
        ("x", "sequence of coordinate"),
    ],
)
def test_bad_input_dims_are_value_errors(model, demo, input_dims, message):
    with pytest.raises(ValueError, match=message):
        model.reproduce(demo.data[:, :1], demo.task, input_dims=input_dims)


def test_frames_fusion_refuses_frames_that_rotate_the_input(model, demo):
    with pytest.raises(ValueError, match=r"do not transform the input coordinates \(1,\)"):
        model.reproduce(demo.data[:, 1], demo.task, input_dims=(1,), fusion="frames")
    with pytest.raises(ValueError, match=r"inputs must have shape \(100, 2\)"):
        model.reproduce(demo.data[:, 1], demo.task, input_dims=(0, 1))


def test_sample_draws_seeded_trajectories_from_the_gmr_distribution(model, demo):
    t = demo.data[:, 0]
    rep = model.reproduce(t, demo.task)
    draws = model.sample(4000, t, demo.task, random_state=0)
    assert draws.shape == (4000, 100, 2)
    np.testing.assert_array_equal(
        model.sample(5, t, demo.task, random_state=7), model.sample(5, t, demo.task, random_state=7)
    )
    spread = np.sqrt(np.diagonal(rep.covariance, axis1=1, axis2=2))
    # 4000 draws: the mean is within 4 standard errors, the covariance within 10 %
    assert np.all(np.abs(draws.mean(0) - rep.mean) < 4 * spread / np.sqrt(4000))
    centred = draws - rep.mean
    empirical = np.einsum("std,ste->tde", centred, centred) / 4000
    np.testing.assert_allclose(empirical, rep.covariance, rtol=0.1, atol=0.1 * spread.max() ** 2)
    # each trajectory is as smooth as the mean: no white noise from step to step
    roughness = np.abs(np.diff(draws, 2, axis=1)).max()
    assert (
        roughness
        < 20 * np.abs(np.diff(rep.mean, 2, axis=0)).max()
        + 10 * np.abs(np.diff(spread, 2, axis=0)).max()
        + 1e-6
    )
    with pytest.raises(ValueError, match="n_samples must be a positive integer"):
        model.sample(0, t, demo.task)
