"""Small random TP-GMM problems with missing frames, for the equation tests."""

from __future__ import annotations

import numpy as np

from workbench.model import Demonstration


def random_frames(rng: np.random.Generator, n_frames: int, d: int, time_block: bool = True):
    """Well-conditioned random frames ``A (P, d, d)``, ``b (P, d)``; frame 0 is the identity.

    With ``time_block`` the time row and column of ``A`` are ``e_0`` and ``b[0] = 0`` (our tasks);
    without, ``A`` mixes all coordinates (the equations do not need the block structure).
    """
    A = np.empty((n_frames, d, d))
    b = np.empty((n_frames, d))
    A[0], b[0] = np.eye(d), 0.0
    for j in range(1, n_frames):
        b[j] = rng.normal(size=d)
        if time_block:  # a rotation and scaling of the outputs only (condition number <= 4)
            q, _ = np.linalg.qr(rng.normal(size=(d - 1, d - 1)))
            A[j] = np.eye(d)
            A[j, 1:, 1:] = q @ np.diag(rng.uniform(0.5, 2.0, size=d - 1))
            b[j, 0] = 0.0
        else:
            q, _ = np.linalg.qr(rng.normal(size=(d, d)))
            A[j] = q @ np.diag(rng.uniform(0.5, 2.0, size=d))
    return A, b


def random_demos(
    seed: int,
    n_demos: int = 3,
    n_steps: int = 40,
    n_frames: int = 3,
    d: int = 3,
    missing: bool = True,
    time_block: bool = True,
) -> list[Demonstration]:
    """Smooth curves relative to random frames; each non-robot frame hidden for a random window."""
    rng = np.random.default_rng(seed)
    demos = []
    t = np.linspace(0.0, 1.0, n_steps)
    for _ in range(n_demos):
        A, b = random_frames(rng, n_frames, d, time_block)
        phase = rng.uniform(0, np.pi, size=d - 1)
        anchor = A[-1, 1:, 1:] @ np.ones(d - 1) + b[-1, 1:]
        curve = np.sin(2.5 * t[:, None] + phase) + 0.3 * anchor
        noise = 0.05 * rng.normal(size=(n_steps, d - 1))
        data = np.column_stack([t, curve + noise])
        available = np.ones((n_steps, n_frames), dtype=bool)
        if missing:
            for j in range(1, n_frames):
                if rng.random() < 0.7:
                    start = rng.integers(0, n_steps - n_steps // 4)
                    available[start : start + n_steps // 4, j] = False
        demos.append(Demonstration(data, A, b, available))
    return demos


def demo_index(demos) -> np.ndarray:
    """The demonstration of each stacked point, ``(N,)`` (the reference's ``widen_with``)."""
    return np.repeat(np.arange(len(demos)), [m.n_steps for m in demos])


def stacked(demos):
    """``data, A, b, available`` of the concatenated demos (for the reference code)."""
    return (
        np.concatenate([m.data for m in demos]),
        np.concatenate([m.A for m in demos]),
        np.concatenate([m.b for m in demos]),
        np.concatenate([m.available for m in demos]),
    )


def random_model(seed: int, n_frames: int = 3, n_comp: int = 3, d: int = 3):
    """Random priors ``(K,)``, means ``(P, K, d)`` and SPD covariances ``(P, K, d, d)``."""
    rng = np.random.default_rng(seed)
    priors = rng.dirichlet(np.ones(n_comp) * 3)
    means = rng.normal(size=(n_frames, n_comp, d))
    means[..., 0] = np.linspace(0.1, 0.9, n_comp)
    root = rng.normal(size=(n_frames, n_comp, d, d)) * 0.4
    covs = root @ np.swapaxes(root, -1, -2) + 0.05 * np.eye(d)
    return priors, means, covs


def check_against_reference(rep, ref) -> None:
    """A :class:`Reproduction` against the loop reference's ``(mean, covariance, weights,
    importance, log_precision)``, at the tolerances every reference test uses."""
    mean, cov, weights, importance, log_precision = ref
    np.testing.assert_allclose(rep.mean, mean, atol=1e-9)
    np.testing.assert_allclose(rep.covariance, cov, atol=1e-9)
    np.testing.assert_allclose(rep.weights, weights, atol=1e-10)
    np.testing.assert_allclose(rep.importance, importance, atol=1e-9)
    np.testing.assert_allclose(rep.log_precision, log_precision, rtol=1e-8, atol=1e-8)
