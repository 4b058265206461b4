"""The fit's fast paths against the fit as it was before them (``_fit_reference``, a frozen copy).

Where every frame is observed at every step the E- and M-steps take shortcuts (no weights of 1,
all frames at once, the evidence in demonstrations from that of all points, the settings checked
once per fit, broadcasts along the short component axis column by column): the fitted model must
be the same bit for bit (``np.array_equal``), on pbdlib's Data02 and on seeded problems, in one
chunk and in many. With frames unobserved the general path runs and must not change either.

``frame_relevance_`` is the exception: the training demonstrations are now reproduced as one task
of all their steps, where they were reproduced one by one; a reproduction is step by step, but
numpy's batched algebra over 1 group of frames and over several groups rounds differently in the
last bits (2e-15 measured), so it is held to 1e-12.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from _fit_reference import ReferenceTPGMM
from _pbdlib import pbdlib_file
from _problems import random_demos

from workbench.io import load_dataset, load_pbdlib_mat
from workbench.model import TPGMM
from workbench.model import chunks as chunks_module
from workbench.model.columns import FEW_ROWS, add_last, last_max, logsumexp_last, logsumexp_rows, sum_rows
from workbench.model.gaussian import logsumexp
from workbench.model.tpgmm import TrainingSet, frame_marginals

EXACT = (
    "priors_", "means_", "covariances_", "frame_evidence_", "demo_evidence_", "evidence_share_",
    "n_iter_", "converged_", "log_likelihood_history_", "log_likelihood_", "data_min_", "data_max_",
    "reg_diagonal_", "n_live_components_", "n_frames_", "n_features_", "min_evidence_",
)


def fit_both(demos, **settings) -> tuple[TPGMM, TPGMM]:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return TPGMM(**settings).fit(demos), ReferenceTPGMM(**settings).fit(demos)


def assert_same_fit(fast: TPGMM, slow: TPGMM) -> None:
    for name in EXACT:
        assert np.array_equal(getattr(fast, name), getattr(slow, name)), name
    np.testing.assert_allclose(fast.frame_relevance_, slow.frame_relevance_, rtol=0, atol=1e-12)


@pytest.mark.parametrize("e_step", ["frames", "paper"])
@pytest.mark.parametrize("stopping", ["pbdlib", "settled"])
def test_data02_fit_is_bit_identical_to_the_reference(e_step, stopping):
    demos = load_pbdlib_mat(pbdlib_file("Data02.mat"), time_scale=0.1)
    assert TrainingSet.from_demos(demos).all_observed
    fast, slow = fit_both(demos, n_components=3, reg=1e-4, e_step=e_step, stopping=stopping)
    assert fast.n_iter_ == slow.n_iter_ >= 6
    assert_same_fit(fast, slow)


@pytest.mark.parametrize(
    "seed, settings",
    [
        (3, {"n_components": 3}),
        (4, {"n_components": 4, "e_step": "frames", "reg_mode": "relative"}),
        (5, {"n_components": 2, "e_step": "frames", "min_evidence": 40.0}),  # widened by points
    ],
)
def test_seeded_fully_observed_fit_is_bit_identical(seed, settings):
    demos = random_demos(seed, n_demos=4, n_steps=50, missing=False)
    fast, slow = fit_both(demos, **settings)
    assert_same_fit(fast, slow)


def test_fully_observed_fit_in_many_chunks_is_bit_identical(monkeypatch):
    """Chunks of 7 points in the M-step and 256 in the E-step: the sums over chunks keep their order."""
    monkeypatch.setattr(chunks_module, "STATISTICS_CHUNK_BYTES", 1)
    monkeypatch.setattr(chunks_module, "MIN_POINTS", 7)
    monkeypatch.setattr(chunks_module, "CHUNK_BYTES", 1)
    demos = random_demos(6, n_demos=3, n_steps=40, missing=False)
    for e_step in ("frames", "paper"):
        fast, slow = fit_both(demos, n_components=3, e_step=e_step)
        assert_same_fit(fast, slow)


@pytest.mark.parametrize("e_step", ["frames", "paper"])
def test_fit_with_unobserved_frames_is_unchanged(e_step):
    """The general path (frames hidden for part of the demonstrations, the dust data)."""
    demos = random_demos(7, n_demos=4, n_steps=50, missing=True)
    assert not TrainingSet.from_demos(demos).all_observed
    assert_same_fit(*fit_both(demos, n_components=3, e_step=e_step))
    dust = load_dataset().demos
    assert_same_fit(*fit_both(dust, n_components=6, e_step=e_step, max_iter=12))


def test_column_operations_are_numpys_broadcasts_bit_for_bit():
    rng = np.random.default_rng(0)
    a = rng.normal(size=(2, 50, 4)) * 40.0
    a[0, 3] = [-np.inf, -np.inf, -np.inf, -np.inf]
    a[1, 5, 2] = np.inf
    v = rng.normal(size=(2, 1, 4))
    with np.errstate(invalid="ignore"):
        assert np.array_equal(add_last(a.copy(), v), a + v)
        assert np.array_equal(add_last(a.copy(), v[0, 0]), a + v[0, 0])
        wide, row = rng.normal(size=(30, 7)), rng.normal(size=7)  # more columns than FEW_COLUMNS
        assert np.array_equal(add_last(wide.copy(), row), wide + row)
        assert np.array_equal(last_max(a), a.max(axis=-1, keepdims=True))
        flat = a.reshape(-1, 4)
        assert np.array_equal(logsumexp_last(flat), logsumexp(flat, axis=-1, keepdims=True), equal_nan=True)
    nan = np.array([[1.0, np.nan, 0.0]])
    assert np.isnan(last_max(nan)).all()  # NaN propagates as in numpy's max


@pytest.mark.parametrize("k", [1, 2, 3, 4, 5, 6, 7, 8, 11])
def test_row_operations_are_numpys_point_major_sums_bit_for_bit(k):
    """The E-step's component-major sums (``columns.sum_rows``, ``logsumexp_rows``) against
    numpy's own on the point-major array: the left-to-right order of a short last axis (up to
    FEW_ROWS), numpy's pairwise sum beyond it."""
    rng = np.random.default_rng(k)
    a = rng.normal(size=(997, k)) * np.exp(rng.normal(size=(997, k)) * 4.0)  # wide range: order shows
    a[3] = -np.inf
    rows = np.ascontiguousarray(a.T)
    assert np.array_equal(sum_rows(rows), a.sum(axis=-1))
    with np.errstate(invalid="ignore"):
        expected = logsumexp(a, axis=-1)
        assert np.array_equal(logsumexp_rows(rows.copy()), expected, equal_nan=True)
        assert np.array_equal(logsumexp_last(a.copy())[:, 0], expected, equal_nan=True)
    if 3 <= k <= FEW_ROWS:  # the order matters: another one rounds differently somewhere
        assert not np.array_equal(a[:, 0] + (a[:, 1:].sum(axis=-1)), a.sum(axis=-1))


def test_training_sets_centred_points_are_the_broadcast_subtraction_bit_for_bit():
    """``TrainingSet`` centres coordinate by coordinate; the frozen reference reads its centred
    points, so they are held here to the broadcast ``local - centre`` of the fit before."""
    for demos in (random_demos(8, n_demos=3, n_steps=30, missing=True), load_dataset().demos[:3]):
        training = TrainingSet.from_demos(demos)
        local = np.ascontiguousarray(training.groups.local(training.data).transpose(1, 0, 2))
        seen = training.available
        centre = np.stack([seen[:, j].astype(float) @ local[j] for j in range(seen.shape[1])])
        centre /= np.maximum(training.available.sum(0), 1).astype(float)[:, None]
        assert np.array_equal(training.centre, centre)
        assert np.array_equal(training.centred, local - centre[:, None, :])


def test_frame_marginals_are_the_weighted_products_bit_for_bit():
    """Where every frame is observed the marginal second moments skip the weights of 1; the frozen
    reference reads them, so they are held here to the weighted product of the fit before."""
    for demos in (load_pbdlib_mat(pbdlib_file("Data02.mat"), time_scale=0.1), random_demos(9, missing=True)):
        training = TrainingSet.from_demos(demos)
        weights = training.available.T.astype(float)
        counts = np.maximum(weights.sum(1), 1.0)
        centred = training.centred
        marginal = np.stack(
            [(centred[j] * weights[j, :, None]).T @ centred[j] for j in range(len(weights))]
        ) / counts[:, None, None]
        prior = frame_marginals(training, 1e-4)
        assert np.array_equal(prior.covariance, marginal + 1e-4 * np.eye(centred.shape[2]))
        assert prior.time_resolution == float(np.median(np.diff(np.unique(training.data[:, 0])))) ** 2 / 12
