"""Products, reproductions and E-step likelihoods of more steps than one chunk holds.

With 12 components, 10 frames and 4 dimensions a chunk holds the minimum of 256 steps or groups
(``workbench.model.chunks``), so a few hundred tracked steps span two chunks. Each step's result
depends on its own frames only, so a few steps around the chunk boundary are checked against the
loop reference run on those steps alone.
"""

from __future__ import annotations

import numpy as np
import pytest
from _problems import random_frames, random_model
from scipy.special import logsumexp
from scipy.stats import multivariate_normal

from workbench.model import TPGMM, Demonstration, TaskParameters, reference
from workbench.model.chunks import points_per_chunk
from workbench.model.products import FrameGroups, component_products

N_FRAMES, N_COMP, DIM = 10, 12, 4
CHECKED = [0, 1, 254, 255, 256, 257, 258, 259]


@pytest.fixture(scope="module")
def problem():
    priors, means, covs = random_model(31, n_frames=N_FRAMES, n_comp=N_COMP, d=DIM)
    A0, b0 = random_frames(np.random.default_rng(32), N_FRAMES, DIM)
    return priors, means, covs, A0, b0


def _tracked(A0, b0, n_steps: int, runs: list[int] | None = None):
    """Frames ``(T, P, d, d)``, ``(T, P, d)`` that move (their outputs' offset) at each step, or
    at the start of each run of ``runs`` steps; frame 2 hidden at every fifth step."""
    step = np.arange(n_steps) if runs is None else np.repeat(np.arange(len(runs)), runs)
    A = np.repeat(A0[None], n_steps, 0)
    b = np.repeat(b0[None], n_steps, 0)
    b[:, 1:, 1:] += 0.002 * step[:, None, None]
    available = np.ones((n_steps, N_FRAMES), dtype=bool)
    available[::5, 2] = False
    return A, b, available


def test_the_problem_spans_more_than_one_chunk():
    assert points_per_chunk(N_COMP, N_FRAMES, DIM) == 256


def test_component_products_across_chunks_match_the_loop_products(problem):
    priors, means, covs, A0, b0 = problem
    A, b, available = _tracked(A0, b0, 300)
    groups = FrameGroups.from_frames(A, b, available)
    assert groups.n_groups == 300
    mean, precision, logdet = component_products(groups, means, covs)
    for n in CHECKED + [299]:
        for i in (0, N_COMP - 1):
            mu, sigma = reference.step_product(A, b, available, means, covs, n, i)
            np.testing.assert_allclose(mean[n, i], mu, atol=1e-9)
            np.testing.assert_allclose(precision[n, i], np.linalg.inv(sigma), rtol=1e-8, atol=1e-8)
            np.testing.assert_allclose(logdet[n, i], -np.linalg.slogdet(sigma)[1], rtol=1e-9)


def test_a_reproduction_across_chunks_matches_the_reference(problem):
    priors, means, covs, A0, b0 = problem
    A, b, available = _tracked(A0, b0, 300)
    t = np.linspace(0.0, 1.0, 300)
    model = TPGMM(n_components=N_COMP)
    model.priors_, model.means_, model.covariances_ = priors, means, covs
    model.n_frames_, model.n_features_ = N_FRAMES, DIM
    rep = model.reproduce(t, TaskParameters(A, b, available))
    steps = CHECKED + [299]
    mean, cov, phi, importance, log_precision = reference.reproduce(
        t[steps], A[steps], b[steps], available[steps], priors, means, covs
    )
    np.testing.assert_allclose(rep.mean[steps], mean, atol=1e-9)
    np.testing.assert_allclose(rep.covariance[steps], cov, atol=1e-9)
    np.testing.assert_allclose(rep.weights[steps], phi, atol=1e-9)
    np.testing.assert_allclose(rep.importance[steps], importance, atol=1e-9)
    np.testing.assert_allclose(rep.log_precision[steps], log_precision, rtol=1e-8)


def test_e_step_likelihoods_across_chunks_of_runs_match_the_loop_densities(problem):
    """260 steps in runs of 255, 3 and 2 equal frames: the second chunk (steps 256-259) holds
    parts of two runs, which must be gathered back to its four steps."""
    priors, means, covs, A0, b0 = problem
    A, b, _ = _tracked(A0, b0, 260, runs=[255, 3, 2])
    available = np.ones((260, N_FRAMES), dtype=bool)
    rng = np.random.default_rng(33)
    data = np.column_stack([np.linspace(0.0, 1.0, 260), rng.normal(size=(260, DIM - 1))])
    model = TPGMM(n_components=N_COMP)
    model.priors_, model.means_, model.covariances_ = priors, means, covs
    model.n_frames_, model.n_features_ = N_FRAMES, DIM
    scores = model.score_samples(Demonstration(data, A, b, available))
    for n in CHECKED:
        terms = []
        for i in range(N_COMP):
            mu, sigma = reference.step_product(A, b, available, means, covs, n, i)
            terms.append(np.log(priors[i]) + multivariate_normal(mu, sigma).logpdf(data[n]))
        np.testing.assert_allclose(scores[n], logsumexp(terms), rtol=1e-9)
