"""Every equation of the paper against the loop-by-loop reference (workbench.model.reference)."""

from __future__ import annotations

import numpy as np
import pytest
from _problems import demo_index, random_demos, random_model, stacked
from hypothesis import given, settings
from hypothesis import strategies as st

from workbench.model import TPGMM, TaskParameters, reference
from workbench.model.products import FrameGroups, component_products
from workbench.model.tpgmm import TrainingSet, frame_marginals

seeds = st.integers(min_value=0, max_value=10_000)
SETTINGS = settings(max_examples=15, deadline=None, derandomize=True)  # same examples every run


def test_product_of_one_frame_is_that_frames_gaussian():
    rng = np.random.default_rng(0)
    priors, means, covs = random_model(1, n_frames=2, n_comp=2, d=3)
    A = np.stack([np.eye(3), np.linalg.qr(rng.normal(size=(3, 3)))[0] * 1.7])[None]
    b = rng.normal(size=(1, 2, 3))
    groups = FrameGroups.from_frames(A, b, np.array([[False, True]]))
    mean, precision, logdet = component_products(groups, means, covs)
    for i in range(2):
        sigma = A[0, 1] @ covs[1, i] @ A[0, 1].T
        np.testing.assert_allclose(mean[0, i], A[0, 1] @ means[1, i] + b[0, 1], atol=1e-12)
        np.testing.assert_allclose(np.linalg.inv(precision[0, i]), sigma, atol=1e-10)
        np.testing.assert_allclose(logdet[0, i], -np.log(np.linalg.det(sigma)), atol=1e-10)


def test_product_of_two_scalar_gaussians_by_hand():
    # N(0, 1) * N(2, 1) = N(1, 1/2); N(0, 1) * N(3, 2) = N(1, 2/3)
    for (m1, v1), (m2, v2), (m, v) in [((0, 1), (2, 1), (1, 0.5)), ((0, 1), (3, 2), (1, 2 / 3))]:
        means = np.array([[[0.0, m1]], [[0.0, m2]]])
        covs = np.array([[np.diag([1.0, v1])], [np.diag([1.0, v2])]])
        groups = FrameGroups.from_frames(
            np.broadcast_to(np.eye(2), (1, 2, 2, 2)), np.zeros((1, 2, 2)), np.ones((1, 2), bool)
        )
        mean, precision, _ = component_products(groups, means, covs)
        assert mean[0, 0, 1] == pytest.approx(m)
        assert 1 / precision[0, 0, 1, 1] == pytest.approx(v)


@SETTINGS
@given(seed=seeds)
def test_eq1_2_product_over_available_frames_matches_reference(seed):
    demos = random_demos(seed, n_demos=1, n_steps=12, n_frames=3, d=3, time_block=seed % 2 == 0)
    data, A, b, available = stacked(demos)
    _, means, covs = random_model(seed, n_frames=3, n_comp=2, d=3)
    groups = FrameGroups.from_frames(A, b, available)
    mean, precision, _ = component_products(groups, means, covs)
    for n in range(len(data)):
        for i in range(2):
            mu, sigma = reference.step_product(A, b, available, means, covs, n, i)
            np.testing.assert_allclose(mean[groups.index[n], i], mu, rtol=1e-8, atol=1e-9)
            np.testing.assert_allclose(np.linalg.inv(precision[groups.index[n], i]), sigma, atol=1e-9)


def test_unobserved_frame_does_not_change_the_product():
    demos = random_demos(3, n_demos=1, n_steps=5, n_frames=3, missing=False)
    _, A, b, _ = stacked(demos)
    _, means, covs = random_model(3)
    hidden = np.ones((5, 3), bool)
    hidden[:, 2] = False
    garbage_A, garbage_b = A.copy(), b.copy()
    garbage_A[:, 2] = 0.0  # a hidden frame's A may even be singular: it is never used
    garbage_b[:, 2] = 1e6
    two = FrameGroups.from_frames(A[:, :2], b[:, :2], np.ones((5, 2), bool))
    three = FrameGroups.from_frames(garbage_A, garbage_b, hidden)
    got = component_products(three, means, covs)
    want = component_products(two, means[:2], covs[:2])
    for g, w in zip(got, want, strict=True):
        np.testing.assert_allclose(g, w, atol=1e-12)


@SETTINGS
@given(seed=seeds, kind=st.sampled_from(["paper", "frames"]))
def test_eq3_e_step_matches_reference(seed, kind):
    demos = random_demos(seed, n_demos=2, n_steps=15, n_frames=3, d=3)
    data, A, b, available = stacked(demos)
    priors, means, covs = random_model(seed + 1)
    model = TPGMM(n_components=3, e_step=kind)
    gamma, ll = model._e_step(TrainingSet.from_demos(demos), priors, means, covs)
    ref_gamma, ref_ll = reference.e_step(data, A, b, available, priors, means, covs, kind)
    np.testing.assert_allclose(gamma, ref_gamma, atol=1e-10)
    assert ll == pytest.approx(ref_ll, rel=1e-10, abs=1e-10)


@SETTINGS
@given(seed=seeds)
def test_eq4_m_step_sums_over_w_j_only(seed):
    demos = random_demos(seed, n_demos=3, n_steps=30, n_frames=3, d=3)
    data, A, b, available = stacked(demos)
    rng = np.random.default_rng(seed)
    gamma = rng.dirichlet(np.ones(2), size=len(data))
    training = TrainingSet.from_demos(demos)
    model = TPGMM(n_components=2, reg=1e-3)
    priors, means, covs, stats = model._m_step(training, gamma, frame_marginals(training, 1e-3))
    assert stats.evidence.min() > model._min_evidence(3)  # no widening in points
    ref = reference.m_step(data, A, b, available, gamma, 1e-3, (demo_index(demos), 9.0, 3.0))
    for got, want in zip((priors, means, covs), ref, strict=True):
        np.testing.assert_allclose(got, want, atol=1e-10)


def test_time_based_initialisation_matches_reference():
    demos = random_demos(7, n_demos=3, n_steps=40, n_frames=3, d=3)
    data, A, b, available = stacked(demos)
    training = TrainingSet.from_demos(demos)
    model = TPGMM(n_components=4, reg=1e-4)
    *got, stats = model._initialise(training, frame_marginals(training, 1e-4))
    assert stats.evidence.min() > model._min_evidence(3)
    want = reference.initialise(data, A, b, available, 4, 1e-4, (demo_index(demos), 9.0, 3.0))
    for g, w in zip(got, want, strict=True):
        np.testing.assert_allclose(g, w, atol=1e-12)


def test_points_at_t_max_are_left_out_of_the_initialisation():
    demos = random_demos(8, n_demos=2, n_steps=20, missing=False)
    training = TrainingSet.from_demos(demos)
    priors, _, _, _ = TPGMM(n_components=4)._initialise(training, frame_marginals(training, 1e-4))
    # 2 demos x 20 steps, the 2 points at t = 1 fall in no bin: 38 points share the priors
    np.testing.assert_allclose(priors * 38, np.round(priors * 38), atol=1e-12)


@pytest.mark.filterwarnings("ignore:EM did not converge")
@pytest.mark.parametrize("kind", ["paper", "frames"])
@pytest.mark.parametrize("missing", [True, False], ids=["missing-frames", "all-observed-standard-tpgmm"])
def test_full_em_matches_reference(kind, missing):
    demos = random_demos(11, n_demos=3, n_steps=24, n_frames=3, d=3, missing=missing)
    assert any(not m.available.all() for m in demos) == missing
    data, A, b, available = stacked(demos)
    model = TPGMM(n_components=3, reg=1e-3, e_step=kind, max_iter=15).fit(demos)
    widen_with = (demo_index(demos), 9.0, 3.0)
    priors, means, covs, n_iter, history = reference.fit(
        data, A, b, available, 3, 1e-3, kind, 15, widen_with=widen_with
    )
    assert model.n_iter_ == n_iter
    np.testing.assert_allclose(model.log_likelihood_history_, history, rtol=1e-9)
    np.testing.assert_allclose(model.priors_, priors, atol=1e-8)
    np.testing.assert_allclose(model.means_, means, atol=1e-7)
    np.testing.assert_allclose(model.covariances_, covs, atol=1e-7)


@SETTINGS
@given(seed=seeds, covariance=st.sampled_from(["paper", "moment"]))
def test_eq5_10_reproduction_matches_reference(seed, covariance):
    demos = random_demos(seed, n_demos=1, n_steps=25, n_frames=3, d=3, time_block=seed % 3 != 0)
    _, A, b, available = stacked(demos)
    t = demos[0].data[:, 0]
    priors, means, covs = random_model(seed, n_comp=3)
    model = _fitted(priors, means, covs)
    rep = model.reproduce(t, TaskParameters(A, b, available), covariance=covariance)
    mean, cov, phi, importance, log_precision = reference.reproduce(
        t, A, b, available, priors, means, covs, covariance
    )
    np.testing.assert_allclose(rep.mean, mean, atol=1e-9)
    np.testing.assert_allclose(rep.covariance, cov, atol=1e-9)
    np.testing.assert_allclose(rep.weights, phi, atol=1e-10)
    np.testing.assert_allclose(rep.importance, importance, atol=1e-9)
    np.testing.assert_allclose(rep.log_precision, log_precision, rtol=1e-8)
    np.testing.assert_allclose(rep.precision, 1.0 / np.linalg.det(cov), rtol=1e-8)


@SETTINGS
@given(seed=seeds, covariance=st.sampled_from(["paper", "moment"]))
def test_frames_fusion_matches_pbdlib_style_reference(seed, covariance):
    demos = random_demos(seed, n_demos=1, n_steps=20, n_frames=3, d=3)
    _, A, b, available = stacked(demos)
    t = demos[0].data[:, 0]
    priors, means, covs = random_model(seed, n_comp=3)
    model = _fitted(priors, means, covs, reg=1e-3)
    rep = model.reproduce(t, TaskParameters(A, b, available), fusion="frames", covariance=covariance)
    mean, cov = reference.reproduce_frames(t, A, b, available, priors, means, covs, 1e-3, covariance)
    np.testing.assert_allclose(rep.mean, mean, atol=1e-9)
    np.testing.assert_allclose(rep.covariance, cov, atol=1e-9)
    assert np.allclose(rep.importance.sum(1), 1.0)
    assert np.all(rep.importance[~available] == 0.0)


@SETTINGS
@given(seed=seeds, fusion=st.sampled_from(["components", "frames"]))
def test_importance_is_zero_for_unobserved_frames_and_rows_sum_to_one(seed, fusion):
    demos = random_demos(seed, n_demos=1, n_steps=30, n_frames=4, d=3)
    _, A, b, available = stacked(demos)
    model = _fitted(*random_model(seed, n_frames=4, n_comp=3))
    rep = model.reproduce(demos[0].data[:, 0], TaskParameters(A, b, available), fusion=fusion)
    assert np.all(rep.importance[~available] == 0.0)
    np.testing.assert_allclose(rep.importance.sum(1), 1.0, atol=1e-12)
    assert np.all(np.isfinite(rep.mean)) and np.all(np.isfinite(rep.log_precision))


def test_importance_is_computed_from_log_determinants_without_overflow():
    # |Sigma^-1| of a 4-D covariance with variances 1e-90 is 1e360: it overflows as a determinant
    priors = np.array([1.0])
    means = np.zeros((2, 1, 5))
    covs = np.stack([np.diag([1.0, *[1e-90] * 4]), np.diag([1.0, *[1e-80] * 4])])[:, None]
    model = _fitted(priors, means, covs)
    task = TaskParameters(np.broadcast_to(np.eye(5), (2, 5, 5)), np.zeros((2, 5)), n_steps=3)
    rep = model.reproduce(np.zeros(3), task)
    assert np.all(np.isfinite(rep.importance))
    np.testing.assert_allclose(rep.importance[:, 0], 1.0 / (1.0 + 1e-40), rtol=1e-12)
    assert np.all(np.isfinite(rep.log_precision))


@pytest.mark.filterwarnings("ignore::workbench.model.ConvergenceWarning")  # max_iter == min_iter
def test_single_identity_frame_reduces_to_a_plain_gmm():
    """With one frame A = I, b = 0, TP-GMM EM is standard GMM EM on xi."""
    from scipy.stats import multivariate_normal

    demos = random_demos(5, n_demos=3, n_steps=30, n_frames=1, d=3, missing=False)
    data = np.concatenate([m.data for m in demos])
    model = TPGMM(n_components=3, reg=1e-4, max_iter=20, min_iter=20, tol=0).fit(demos)
    priors, means, covs, _ = TPGMM(n_components=3, reg=1e-4)._initialise(
        TrainingSet.from_demos(demos), frame_marginals(TrainingSet.from_demos(demos), 1e-4)
    )
    means, covs = means[0], covs[0]
    for _ in range(20):
        lik = np.column_stack(
            [p * multivariate_normal(m, c).pdf(data) for p, m, c in zip(priors, means, covs, strict=True)]
        )
        gamma = lik / lik.sum(1, keepdims=True)
        nk = gamma.sum(0)
        priors = nk / len(data)
        means = (gamma.T @ data) / nk[:, None]
        diffs = [data - means[i] for i in range(3)]
        covs = np.stack([(diffs[i].T * gamma[:, i]) @ diffs[i] / nk[i] + 1e-4 * np.eye(3) for i in range(3)])
    np.testing.assert_allclose(model.priors_, priors, atol=1e-8)
    np.testing.assert_allclose(model.means_[0], means, atol=1e-8)
    np.testing.assert_allclose(model.covariances_[0], covs, atol=1e-8)


def test_all_frames_observed_paper_and_frames_share_the_m_step():
    """With all frames observed both E-steps feed the same eq 4; one M-step from equal gammas agrees."""
    demos = random_demos(2, missing=False)
    training = TrainingSet.from_demos(demos)
    gamma = np.random.default_rng(0).dirichlet(np.ones(3), size=training.n_points)
    marg = frame_marginals(training, 1e-4)
    a = TPGMM(3, e_step="paper")._m_step(training, gamma, marg)
    b = TPGMM(3, e_step="frames")._m_step(training, gamma, marg)
    for x, y in zip(a[:3], b[:3], strict=True):
        np.testing.assert_array_equal(x, y)
    for x, y in zip(a[3], b[3], strict=True):
        np.testing.assert_array_equal(x, y)


@pytest.mark.filterwarnings("ignore::workbench.model.ConvergenceWarning")  # max_iter == min_iter
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_em_log_likelihood_never_decreases_frames_e_step(seed):
    """The "frames" E-step is the exact EM of eq 4's objective: monotone (reg kept negligible, and
    no widening for frames seen in fewer demonstrations: min_demonstrations=1)."""
    demos = random_demos(seed, n_demos=3, n_steps=40)
    model = TPGMM(
        n_components=3, reg=1e-9, e_step="frames", max_iter=40, min_iter=40, min_demonstrations=1
    ).fit(demos)
    assert np.all(np.diff(model.log_likelihood_history_) >= -1e-7)


def test_paper_e_step_log_likelihood_rises_overall():
    """The paper's E-step scores points under the product Gaussian, which eq 4 does not maximise
    exactly, so it is not guaranteed monotone step by step; it must still improve on the init
    (without the widening of frames seen in fewer demonstrations, which changes the objective)."""
    demos = random_demos(4, n_demos=3, n_steps=40)
    model = TPGMM(n_components=3, reg=1e-6, e_step="paper", max_iter=40, min_demonstrations=1).fit(demos)
    history = model.log_likelihood_history_
    assert history[-1] > history[0]
    assert model.log_likelihood_ >= history[0]


def _fitted(priors, means, covs, reg=1e-4) -> TPGMM:
    """A TPGMM with the given parameters set as if fitted."""
    model = TPGMM(n_components=len(priors), reg=reg)
    model.priors_, model.means_, model.covariances_ = priors, means, covs
    model.n_frames_, model.n_features_ = means.shape[0], means.shape[-1]
    return model
