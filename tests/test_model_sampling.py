"""``sample`` draws whole trajectories whose law turns with the world (issue 24, item 5): the
cross-time covariances of the draws against ``sqrtm(Sigma_n) sqrtm(Sigma_m)`` from scipy, and
against the same model's draws for the world turned by 90 degrees."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg
from _two_frames import two_frame_demos

from workbench.model import TPGMM, TaskParameters
from workbench.model.regression import symmetric_sqrt

N_DRAWS = 20000
STEPS = [10, 45, 80]  # three steps where the GMR covariance is anisotropic


def _turn(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s], [s, c]])


@pytest.fixture(scope="module")
def model_and_task():
    demos = two_frame_demos(3)
    model = TPGMM(n_components=4).fit(demos)
    held_out = two_frame_demos(77, n_demos=1)[0]
    return model, held_out.data[:, 0], held_out.task


def _world_turned(task: TaskParameters, R: np.ndarray) -> TaskParameters:
    """Every frame turned by ``R`` about the world origin: ``A -> blockdiag(1, R) A``,
    ``b -> blockdiag(1, R) b``."""
    turn = np.eye(3)
    turn[1:, 1:] = R
    return TaskParameters(turn @ task.A, task.b @ turn.T, task.available)


def _cross_covariances(draws: np.ndarray, mean: np.ndarray) -> np.ndarray:
    """Empirical ``Cov(x_n, x_m)`` for the steps ``STEPS``: ``(S, S, D, D)``."""
    centred = draws[:, STEPS] - mean[STEPS]
    return np.einsum("kad,kbe->abde", centred, centred) / len(draws)


def test_symmetric_sqrt_by_hand():
    # [[2, 1], [1, 2]] has eigenvalues 3 and 1 along (1, 1) and (1, -1): the root is
    # ((sqrt 3 + 1) / 2, (sqrt 3 - 1) / 2) on and off the diagonal
    root = symmetric_sqrt(np.array([[2.0, 1.0], [1.0, 2.0]]))
    a, b = (np.sqrt(3) + 1) / 2, (np.sqrt(3) - 1) / 2
    np.testing.assert_allclose(root, [[a, b], [b, a]], atol=1e-15)
    R = _turn(0.7)
    cov = np.array([[4.0, 0.3], [0.3, 0.5]])
    np.testing.assert_allclose(symmetric_sqrt(R @ cov @ R.T), R @ symmetric_sqrt(cov) @ R.T, atol=1e-14)


def test_trajectory_law_is_sqrtm_products(model_and_task):
    model, t, task = model_and_task
    rep = model.reproduce(t, task)
    draws = model.sample(N_DRAWS, t, task, random_state=0)
    roots = [scipy.linalg.sqrtm(rep.covariance[n]).real for n in STEPS]
    expected = np.array([[roots[a] @ roots[b] for b in range(3)] for a in range(3)])
    scale = np.sqrt(np.einsum("add->a", np.array([rep.covariance[n] for n in STEPS])))
    norm = scale[:, None, None, None] * scale[None, :, None, None]
    error = np.abs(_cross_covariances(draws, rep.mean) - expected) / norm
    assert error.max() < 0.05  # sampling error of 20000 draws: ~1 / sqrt(20000) = 0.007 per entry


def test_trajectory_law_turns_with_the_world(model_and_task):
    """Before (Cholesky factor): turning the world by 90 degrees changed the normalised
    cross-time covariances by up to 1.14; the sampling error is about 0.005."""
    model, t, task = model_and_task
    R = _turn(np.pi / 2)
    rep = model.reproduce(t, task)
    turned_rep = model.reproduce(t, _world_turned(task, R))
    np.testing.assert_allclose(turned_rep.mean, rep.mean @ R.T, atol=1e-9)  # the reproduction turns
    base = _cross_covariances(model.sample(N_DRAWS, t, task, random_state=1), rep.mean)
    turned_draws = model.sample(N_DRAWS, t, _world_turned(task, R), random_state=2)
    turned = _cross_covariances(turned_draws, turned_rep.mean)
    scale = np.sqrt(np.einsum("abdd->a", base))[:, None]
    norm = (scale * scale.T)[..., None, None]
    difference = np.abs(R.T @ turned @ R - base) / norm
    assert difference.max() < 0.05
