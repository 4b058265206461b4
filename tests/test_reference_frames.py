"""``fusion="frames"`` (pbdlib demo_TPGMR01) against the loop-by-loop reference: every output,
importance and weights included, on random problems with missing frames and on the dust task."""

from __future__ import annotations

import numpy as np
import pytest
from _problems import check_against_reference, random_demos, random_model, stacked

from workbench.io import load_dataset
from workbench.model import TPGMM, TaskParameters, reference


def _fitted(priors, means, covs, reg) -> TPGMM:
    """A TPGMM holding the given parameters as if fitted."""
    model = TPGMM(n_components=len(priors), reg=reg)
    model.priors_, model.means_, model.covariances_ = priors, means, covs
    model.n_frames_, model.n_features_ = means.shape[0], means.shape[-1]
    return model


@pytest.mark.parametrize("covariance", ["paper", "moment"])
@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_frames_fusion_importance_and_weights_match_the_reference(seed, covariance):
    demos = random_demos(seed, n_demos=1, n_steps=20, n_frames=3, d=3)
    _, A, b, available = stacked(demos)
    t = demos[0].data[:, 0]
    priors, means, covs = random_model(seed, n_comp=3)
    model = _fitted(priors, means, covs, reg=1e-3)
    rep = model.reproduce(t, TaskParameters(A, b, available), fusion="frames", covariance=covariance)
    ref = reference.reproduce_frames_detailed(t, A, b, available, priors, means, covs, 1e-3, covariance)
    check_against_reference(rep, ref)


def test_frames_fusion_importance_by_hand_two_frames_one_component():
    """One component, two frames with isotropic output variances 1 and 4 (d = 2, D = 1): eq 8
    gives importance ``(1/1) / (1/1 + 1/4) = 0.8`` and ``0.2``; weights are all 1; the fused
    variance is ``1 / (1 + 1/4) = 0.8``."""
    means = np.zeros((2, 1, 2))
    covs = np.stack([np.diag([1.0, 1.0]), np.diag([1.0, 4.0])])[:, None]
    model = _fitted(np.array([1.0]), means, covs, reg=0.0)
    task = TaskParameters(np.broadcast_to(np.eye(2), (2, 2, 2)), np.zeros((2, 2)), n_steps=3)
    rep = model.reproduce(np.array([0.0, 0.5, 1.0]), task, fusion="frames", covariance="moment")
    np.testing.assert_allclose(rep.importance, [[0.8, 0.2]] * 3, atol=1e-12)
    np.testing.assert_allclose(rep.weights, 1.0)
    np.testing.assert_allclose(rep.covariance[:, 0, 0], 0.8, atol=1e-12)
    np.testing.assert_allclose(rep.log_precision, -np.log(0.8), atol=1e-12)


@pytest.fixture(scope="module")
def dust():
    dataset = load_dataset()
    return dataset, TPGMM(n_components=6).fit(dataset.demos)


@pytest.mark.parametrize("demo_index", [1])
def test_frames_fusion_on_the_dust_task_matches_the_reference(dust, demo_index):
    """The bundled dust data, every 4th step (demo 1 has dust 2 occluded between 4 and 7 s)."""
    dataset, model = dust
    demo = dataset.demos[demo_index]
    every = slice(None, None, 4)
    t, A, b, available = demo.data[every, 0], demo.A[every], demo.b[every], demo.available[every]
    assert not available.all()
    rep = model.reproduce(t, TaskParameters(A, b, available), fusion="frames", covariance="moment")
    share = np.maximum(model.evidence_share_.T, 1e-10)
    trust = model.frame_evidence_.T * share  # the evidence of each frame's time marginal
    assert not np.all(trust == trust[:1])  # the occluded frame saw less: the time weights are pooled
    ref = reference.reproduce_frames_detailed(
        t, A, b, available, model.priors_, model.means_, model.covariances_, model.reg, "moment",
        share=share, time_trust=trust,
    )
    check_against_reference(rep, ref)
