"""The M-step's chunked weighted statistics and the cheap invertibility check.

The M-step and the initialisation, with chunk borders every 7 points, against the loop-by-loop
reference (``workbench.model.reference``) on tracked frames with flickering availability; the masked
``(N, K)`` form against the explicit ``(N, P, K)`` weights; and ``_check_invertible`` against
``np.linalg.cond`` of every frame, one step at a time. Equality at 1e-10, never timing.
"""

from __future__ import annotations

import numpy as np
import pytest
from _problems import demo_index, stacked
from test_model_speed_paths import N_FRAMES, tracked_demos

from workbench.model import TPGMM, Demonstration, reference
from workbench.model import chunks as chunks_module
from workbench.model.data import MAX_CONDITION
from workbench.model.evidence import frame_marginals, weighted_frame_statistics
from workbench.model.products import FrameGroups
from workbench.model.tpgmm import TrainingSet


@pytest.fixture
def small_statistics_chunks(monkeypatch):
    """Chunks of 7 points in the M-step's statistics."""
    monkeypatch.setattr(chunks_module, "STATISTICS_CHUNK_BYTES", 1)
    monkeypatch.setattr(chunks_module, "MIN_POINTS", 7)


@pytest.mark.parametrize("seed", [0, 1])
def test_m_step_in_small_chunks_matches_the_reference(seed, small_statistics_chunks):
    demos = tracked_demos(seed, n_demos=2, n_steps=60)
    data, A, b, available = stacked(demos)
    gamma = np.random.default_rng(seed).dirichlet(np.ones(2), size=len(data))
    training = TrainingSet.from_demos(demos)
    model = TPGMM(n_components=2, reg=1e-3)
    priors, means, covs, stats = model._m_step(training, gamma, frame_marginals(training, 1e-3))
    assert stats.evidence.min() > model._min_evidence(data.shape[1])  # no widening in points
    np.testing.assert_allclose(stats.evidence, (gamma[:, None, :] * available[:, :, None]).sum(0), atol=1e-10)
    widen_with = (demo_index(demos), model._min_evidence(data.shape[1]), 3.0)
    want = reference.m_step(data, A, b, available, gamma, 1e-3, widen_with)
    for got, expected in zip((priors, means, covs), want, strict=True):
        np.testing.assert_allclose(got, expected, rtol=0, atol=1e-10)


def test_initialisation_in_small_chunks_matches_the_reference(small_statistics_chunks):
    demos = tracked_demos(2, n_demos=3, n_steps=60)
    data, A, b, available = stacked(demos)
    training = TrainingSet.from_demos(demos)
    model = TPGMM(n_components=2, reg=1e-4)
    *got, stats = model._initialise(training, frame_marginals(training, 1e-4))
    assert stats.evidence.min() > model._min_evidence(data.shape[1])
    widen_with = (demo_index(demos), model._min_evidence(data.shape[1]), 3.0)
    want = reference.initialise(data, A, b, available, 2, 1e-4, widen_with)
    for g, w in zip(got, want, strict=True):
        np.testing.assert_allclose(g, w, rtol=0, atol=1e-10)


def test_masked_responsibilities_give_the_statistics_of_the_explicit_weights(small_statistics_chunks):
    """Low evidence included (a component that sees frame 2 at a few points only)."""
    demos = tracked_demos(4)
    training = TrainingSet.from_demos(demos)
    prior = frame_marginals(training, 1e-4)
    gamma = np.random.default_rng(4).dirichlet(np.ones(3), size=training.n_points)
    gamma[:, 2] *= 1e-3
    explicit = gamma[:, None, :] * training.available[:, :, None]
    assert explicit.shape[1] == N_FRAMES
    want = weighted_frame_statistics(explicit, training, prior.scale, 1e-4, 9.0)
    got = weighted_frame_statistics(gamma, training, prior.scale, 1e-4, 9.0, mask=training.available)
    assert want[2][:, 2].max() < 9.0  # the widened branch is exercised
    for g, w in zip(got, want, strict=True):
        np.testing.assert_allclose(g, w, rtol=1e-12, atol=1e-14)


def _frames_with(bad: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Six steps of two frames: frame 1 is a rotation except at step 4, where it is ``bad``."""
    A = np.repeat(np.eye(3)[None, None], 6, axis=0).repeat(2, axis=1)
    for n in range(6):
        c, s = np.cos(0.3 * n), np.sin(0.3 * n)
        A[n, 1, 1:, 1:] = [[c, -s], [s, c]]
    A[4, 1] = bad
    data = np.column_stack([np.arange(6.0), np.zeros((6, 2))])
    return data, A, np.zeros((6, 2, 3))


@pytest.mark.parametrize(
    "bad",
    [
        np.diag([1.0, 1.0, 0.0]),  # exactly singular
        np.diag([1.0, 1.0, 1e-13]),  # condition number 1e13
        np.diag([1e7, 1.0, 1e-6]),  # 1e13 again, with large and small singular values
        np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 1.0], [0.0, 1.0, 1.0 + 1e-13]]),
    ],
)
def test_an_ill_conditioned_frame_is_reported_at_its_step(bad):
    data, A, b = _frames_with(bad)
    assert not np.linalg.cond(bad) <= MAX_CONDITION  # the independent check
    with pytest.raises(ValueError, match="singular .* at step 4, frame 1"):
        Demonstration(data, A, b)
    available = np.ones((6, 2), dtype=bool)
    available[4, 1] = False  # unobserved there: not checked
    Demonstration(data, A, b, available)


@pytest.mark.parametrize("scale", [1e-5, 1e5])
def test_a_well_conditioned_frame_of_any_scale_is_accepted(scale):
    """Scaled and sheared frames with a condition number up to ~1e11 (np.linalg.cond) pass."""
    rng = np.random.default_rng(int(scale > 1))
    for condition in (1.0, 1e3, 1e8, 1e11):
        q1, _ = np.linalg.qr(rng.normal(size=(3, 3)))
        q2, _ = np.linalg.qr(rng.normal(size=(3, 3)))
        frame = scale * q1 @ np.diag([1.0, condition**0.5, condition]) @ q2
        assert np.linalg.cond(frame) <= MAX_CONDITION
        data, A, b = _frames_with(frame)
        Demonstration(data, A, b)


@pytest.mark.parametrize("seed", [0, 1])
def test_training_groups_hold_the_inverses_of_the_masked_frames(seed, monkeypatch):
    """``inverses_of_frames`` (chunks of 7 steps) against ``from_frames``, and the centred local
    points of the observed steps against ``solve(A, xi - b)`` minus their mean."""
    monkeypatch.setattr(chunks_module, "CHUNK_BYTES", 1)
    monkeypatch.setattr(chunks_module, "MIN_POINTS", 7)
    demos = tracked_demos(seed)
    data, A, b, available = stacked(demos)
    hidden = ~available
    A[hidden] = 1e3 * np.random.default_rng(seed).normal(size=(hidden.sum(), *A.shape[2:]))
    b[hidden] = 7.0  # what an unobserved frame holds must not matter
    full = FrameGroups.from_frames(A, b, available)
    light = FrameGroups.inverses_of_frames(A, b, available)
    assert light.A is None and light.n_groups == full.n_groups < len(data)
    np.testing.assert_array_equal(light.index, full.index)
    np.testing.assert_array_equal(light.available, full.available)
    np.testing.assert_allclose(light.extended_inverse, full.extended_inverse, rtol=0, atol=1e-12)
    training = TrainingSet.from_demos(demos)
    local = np.concatenate([demo.local() for demo in demos])  # (N, P, d)
    for j in range(N_FRAMES):
        centre = local[available[:, j], j].mean(0)
        np.testing.assert_allclose(training.centre[j], centre, rtol=0, atol=1e-12)
        seen = available[:, j]  # unobserved steps read the identity frame; EM never uses them
        np.testing.assert_allclose(training.centred[j, seen], local[seen, j] - centre, rtol=0, atol=1e-12)
