"""Reproduction of a model whose components saw some frames with little evidence: each frame's
mixture weights each component by its evidence share there (``w_i share_ij``, normalised), in
the frame importance of ``fusion="components"`` (eq 9) and in every output of ``fusion="frames"``.

Expected values: the loop reference with ``share`` (``reference.reproduce`` and
``reference.reproduce_frames_detailed``), and a hand computation with one frame.
"""

from __future__ import annotations

import numpy as np
import pytest
from _problems import check_against_reference, random_demos, random_model, stacked

from workbench.model import TPGMM, TaskParameters, reference


def _fitted(priors, means, covs, share_kp, reg=1e-3) -> TPGMM:
    """A TPGMM holding the given parameters and evidence shares ``(K, P)`` as if fitted."""
    model = TPGMM(n_components=len(priors), reg=reg)
    model.priors_, model.means_, model.covariances_ = priors, means, covs
    model.n_frames_, model.n_features_ = means.shape[0], means.shape[-1]
    model.evidence_share_ = share_kp
    return model


def _shares(seed: int, n_comp: int, n_frames: int, all_low: bool) -> np.ndarray:
    """Shares ``(K, P)`` in (0.02, 0.9), every one below 1, or with the robot frame's at 1."""
    share = np.random.default_rng(seed).uniform(0.02, 0.9, size=(n_comp, n_frames))
    if not all_low:
        share[:, 0] = 1.0
    return share


@pytest.mark.parametrize("all_low", [True, False])
@pytest.mark.parametrize("n_steps", [12, 40])  # step by step (12) and gathered per run of frames (40)
def test_components_fusion_importance_weights_components_by_their_evidence(n_steps, all_low):
    demos = random_demos(4, n_demos=1, n_steps=n_steps, n_frames=3, d=3)
    data, A, b, available = stacked(demos)
    priors, means, covs = random_model(4, n_comp=3)
    share = _shares(1, 3, 3, all_low)
    rep = _fitted(priors, means, covs, share).reproduce(data[:, 0], TaskParameters(A, b, available))
    mean, cov, phi, importance, log_precision = reference.reproduce(
        data[:, 0], A, b, available, priors, means, covs, share=share.T
    )
    plain = reference.reproduce(data[:, 0], A, b, available, priors, means, covs)[3]
    assert np.abs(importance - plain).max() > 1e-2  # the shares matter here
    np.testing.assert_allclose(rep.importance, importance, atol=1e-9)
    np.testing.assert_allclose(rep.mean, mean, atol=1e-9)
    np.testing.assert_allclose(rep.weights, phi, atol=1e-10)
    np.testing.assert_allclose(rep.log_precision, log_precision, rtol=1e-8, atol=1e-8)


def test_components_fusion_importance_on_a_non_time_input_weights_by_evidence():
    demos = random_demos(6, n_demos=1, n_steps=10, n_frames=3, d=3, time_block=False)
    data, A, b, available = stacked(demos)
    priors, means, covs = random_model(6, n_comp=3)
    share = _shares(2, 3, 3, all_low=True)
    x = data[:, [2]]
    rep = _fitted(priors, means, covs, share).reproduce(x, TaskParameters(A, b, available), input_dims=(2,))
    expected = reference.reproduce(x, A, b, available, priors, means, covs, input_dims=(2,), share=share.T)
    np.testing.assert_allclose(rep.importance, expected[3], atol=1e-9)


@pytest.mark.parametrize("covariance", ["paper", "moment"])
@pytest.mark.parametrize("all_low", [True, False])
def test_frames_fusion_weights_each_frame_mixture_by_evidence(all_low, covariance):
    demos = random_demos(8, n_demos=1, n_steps=15, n_frames=3, d=3)
    data, A, b, available = stacked(demos)
    priors, means, covs = random_model(8, n_comp=3)
    share = _shares(3, 3, 3, all_low)
    model = _fitted(priors, means, covs, share)
    rep = model.reproduce(data[:, 0], TaskParameters(A, b, available), fusion="frames", covariance=covariance)
    expected = reference.reproduce_frames_detailed(
        data[:, 0], A, b, available, priors, means, covs, 1e-3, covariance, share=share.T
    )
    t = data[:, 0]
    plain_mean = reference.reproduce_frames(t, A, b, available, priors, means, covs, 1e-3, covariance)[0]
    assert np.abs(expected[0] - plain_mean).max() > 1e-2  # the shares matter here
    check_against_reference(rep, expected)


def test_frames_fusion_with_two_equal_components_by_hand():
    """One frame, two components with the same time marginal (so ``h = priors = (1/2, 1/2)``),
    outputs 0 and 4 with variance 1, shares 1 and 1/3: the frame's weights are ``(3/4, 1/4)``,
    mean ``1``, moment variance ``1 + 3/4 * 1 + 1/4 * 9 = 4``, ``weights`` stays ``h``."""
    means = np.array([[[0.5, 0.0], [0.5, 4.0]]])
    covs = np.broadcast_to(np.eye(2), (1, 2, 2, 2)).copy()
    model = _fitted(np.array([0.5, 0.5]), means, covs, np.array([[1.0], [1.0 / 3.0]]), reg=0.0)
    task = TaskParameters(np.eye(2)[None], np.zeros((1, 2)), n_steps=3)
    rep = model.reproduce(np.array([0.0, 0.5, 1.0]), task, fusion="frames", covariance="moment")
    np.testing.assert_allclose(rep.mean[:, 0], 1.0, atol=1e-12)
    np.testing.assert_allclose(rep.covariance[:, 0, 0], 4.0, atol=1e-12)
    np.testing.assert_allclose(rep.weights, 0.5, atol=1e-12)
