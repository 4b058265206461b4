"""GMR conditioned on coordinates other than time, and the errors of the conditioning path.

Expected values come from the loop reference (``reference.reproduce`` with ``input_dims``), from
matrices whose determinant or condition number is known by hand, and from ``numpy.linalg``.
"""

from __future__ import annotations

import re

import numpy as np
import pytest
from _problems import check_against_reference, random_demos, random_model, stacked

from workbench.model import TPGMM, TaskParameters, reference
from workbench.model.batched import cholesky_entries, logdet_entries, quadratic_lower
from workbench.model.conditioning import gmr_logdet
from workbench.model.gaussian import CovarianceError


def _fitted(priors, means, covs, reg=1e-3) -> TPGMM:
    """A TPGMM holding the given parameters as if fitted (no evidence shares, no input range)."""
    model = TPGMM(n_components=len(priors), reg=reg)
    model.priors_, model.means_, model.covariances_ = priors, means, covs
    model.n_frames_, model.n_features_ = means.shape[0], means.shape[-1]
    return model


@pytest.mark.parametrize("n_comp", [1, 2])
@pytest.mark.parametrize("input_dims", [(1,), (0, 1), (2, 0)])
def test_components_fusion_on_any_inputs_matches_the_reference(input_dims, n_comp):
    """Frames that mix every coordinate, some hidden; one component (the conditional Gaussian
    itself) and two; one input coordinate and two. Importance conditions each frame's
    ``A Z^Sigma A^T`` on the same inputs (eq 10)."""
    demos = random_demos(3, n_demos=1, n_steps=12, n_frames=3, d=3, time_block=False)
    data, A, b, available = stacked(demos)
    assert not available.all()
    priors, means, covs = random_model(5, n_comp=n_comp)
    inputs = data[:, list(input_dims)]
    rep = _fitted(priors, means, covs).reproduce(
        inputs, TaskParameters(A, b, available), input_dims=input_dims
    )
    expected = reference.reproduce(inputs, A, b, available, priors, means, covs, input_dims=input_dims)
    assert rep.output_dims == tuple(k for k in range(3) if k not in input_dims)
    check_against_reference(rep, expected)


def test_one_component_one_frame_is_the_conditional_gaussian_by_hand():
    """K = 1, the identity frame, inputs (0, 1) of a 3-d Gaussian: the GMR output is
    ``mu_2 + S_2i S_ii^-1 (x - mu_i)`` with variance ``S_22 - S_2i S_ii^-1 S_i2``."""
    mu = np.array([0.5, -1.0, 2.0])
    sigma = np.array([[2.0, 0.3, 0.8], [0.3, 1.0, -0.4], [0.8, -0.4, 1.5]])
    model = _fitted(np.array([1.0]), mu[None, None], sigma[None, None])
    x = np.array([[0.0, 0.0], [1.0, -2.0], [3.0, 1.0]])
    task = TaskParameters(np.eye(3)[None, None].repeat(3, 0), np.zeros((3, 1, 3)))
    rep = model.reproduce(x, task, input_dims=(0, 1))
    s_ii, s_oi = sigma[:2, :2], sigma[2, :2]
    gain = np.linalg.solve(s_ii, s_oi)
    np.testing.assert_allclose(rep.mean[:, 0], mu[2] + (x - mu[:2]) @ gain, atol=1e-12)
    np.testing.assert_allclose(rep.covariance[:, 0, 0], sigma[2, 2] - s_oi @ gain, atol=1e-12)
    np.testing.assert_allclose(rep.weights, 1.0)


@pytest.mark.parametrize("fusion", ["components", "frames"])
def test_a_local_covariance_that_is_not_positive_definite_is_named(fusion):
    priors, means, covs = random_model(0, n_comp=2)
    covs = covs.copy()
    covs[1, 0] = np.diag([1.0, -1.0, 1.0])
    task = TaskParameters(np.eye(3)[None].repeat(3, 0)[None].repeat(4, 0), np.zeros((4, 3, 3)))
    with pytest.raises(CovarianceError, match=r"a local covariance Z\^Sigma is not positive definite"):
        _fitted(priors, means, covs).reproduce(np.linspace(0.0, 1.0, 4), task, fusion=fusion)


def test_frames_fusion_refuses_a_frame_that_moves_a_non_time_input():
    priors, means, covs = random_model(1, n_comp=2)
    A = np.eye(3)[None].repeat(3, 0)[None].repeat(4, 0)
    b = np.zeros((4, 3, 3))
    b[:, 2, 1] = 0.5  # frame 2 shifts coordinate 1, the input
    expected = (
        'fusion="frames" needs frames that do not transform the input coordinates (1,) '
        "(A[in] = e_in, A[out, in] = 0, b[in] = 0); frame 2 does. "
        'Use fusion="components", which works with any frames'
    )
    with pytest.raises(ValueError, match=re.escape(expected)):
        _fitted(priors, means, covs).reproduce(
            np.zeros((4, 1)), TaskParameters(A, b), input_dims=(1,), fusion="frames"
        )


def test_gmr_logdet_of_positive_definite_covariances_is_the_log_determinant():
    cov = np.array([np.diag([2.0, 3.0]), [[2.0, 1.0], [1.0, 2.0]]])
    np.testing.assert_allclose(gmr_logdet(cov), np.log([6.0, 3.0]), rtol=1e-12)


def test_gmr_logdet_names_the_first_bad_step_when_it_is_not_finite():
    """Step 1 is not finite and step 2 is indefinite: the message names step 1."""
    cov = np.stack([np.eye(2), np.full((2, 2), np.inf), np.diag([1.0, -1.0])])
    expected = (
        "the GMR covariance at step 1 is not finite: the task's frames are too far from "
        "the training data; move them closer to where they were demonstrated"
    )
    with pytest.raises(ValueError, match=f"^{re.escape(expected)}$"):
        gmr_logdet(cov)


def test_gmr_logdet_names_the_first_indefinite_step_and_its_condition_number():
    """Step 1 has eigenvalues 1 and -1 (condition number 1), step 2 is not finite: the message
    names step 1."""
    cov = np.stack([np.eye(2), np.diag([1.0, -1.0]), np.full((2, 2), np.inf)])
    expected = (
        "the GMR covariance at step 1 is not positive definite (condition number 1): it is below "
        "double precision's resolution relative to its largest direction, because the components' "
        "conditional covariances span too many orders of magnitude; regularise relative to the "
        "data (reg_mode='relative') or rescale the data"
    )
    with pytest.raises(CovarianceError, match=f"^{re.escape(expected)}$"):
        gmr_logdet(cov)


def test_batched_quadratic_forms_broadcast_the_batch_like_numpy():
    """``|L^T x|^2`` with a factor shared along one batch axis or a difference shared along it."""
    rng = np.random.default_rng(7)
    root = rng.normal(size=(4, 5, 3, 3))
    spd = root @ np.swapaxes(root, -1, -2) + 0.5 * np.eye(3)  # (4, 5, 3, 3)
    factor = cholesky_entries(np.moveaxis(spd, (2, 3), (0, 1)))  # (3, 3, 4, 5)
    np.testing.assert_allclose(logdet_entries(factor), np.linalg.slogdet(spd)[1], rtol=1e-12)
    diff = rng.normal(size=(4, 5, 3))
    full = np.einsum("nkd,nkde,nke->nk", diff, spd, diff)
    np.testing.assert_allclose(quadratic_lower(factor, np.moveaxis(diff, 2, 0)), full, rtol=1e-12)
    shared_factor = factor[:, :, :1]  # (3, 3, 1, 5) against differences (3, 4, 5)
    expected = np.einsum("nkd,kde,nke->nk", diff, spd[0], diff)
    np.testing.assert_allclose(quadratic_lower(shared_factor, np.moveaxis(diff, 2, 0)), expected, rtol=1e-12)
    shared_diff = np.moveaxis(diff[:1], 2, 0)  # (3, 1, 5) against factors (3, 3, 4, 5)
    expected = np.einsum("kd,nkde,ke->nk", diff[0], spd, diff[0])
    np.testing.assert_allclose(quadratic_lower(factor, shared_diff), expected, rtol=1e-12)
