"""The scikit-learn style surface of a fitted TPGMM: ``predict`` and ``sample`` pass every option
through to the reproduction, a relative regularisation reaches ``fusion="frames"``, ``sample``
validates its count, and ``select_n_components`` reports each fit's EM iterations.

Expected values: the loop reference (``workbench.model.reference``); for ``sample``, the
reference's mean and covariance against the empirical moments of many seeded draws.
"""

from __future__ import annotations

import numpy as np
import pytest
from _problems import random_demos

from workbench.model import TPGMM, TaskParameters, reference
from workbench.model.selection import select_n_components


@pytest.fixture(scope="module")
def demos():
    return random_demos(21, n_demos=3, n_steps=40, n_frames=2, d=3)


@pytest.fixture(scope="module")
def relative(demos) -> TPGMM:
    """Regularised relative to each frame's spread, so that ``reg_diagonal_`` is not ``reg * I``."""
    return TPGMM(n_components=3, reg=2e-2, reg_mode="relative").fit(demos)


def _share(model: TPGMM) -> np.ndarray:
    return np.maximum(model.evidence_share_.T, 1e-10)


def _frames_reference(model: TPGMM, t, task, covariance):
    return reference.reproduce_frames_detailed(
        t, task.A, task.b, task.available, model.priors_, model.means_, model.covariances_,
        model.reg_diagonal_, covariance, share=_share(model),
        time_trust=model.frame_evidence_.T * _share(model),
    )


def test_frames_fusion_adds_the_fitted_per_frame_regularisation(relative, demos):
    demo = demos[0]
    assert not np.allclose(relative.reg_diagonal_, relative.reg)
    rep = relative.reproduce(demo.data[:, 0], demo, fusion="frames", covariance="moment")
    mean, cov, *_ = _frames_reference(relative, demo.data[:, 0], demo.task, "moment")
    np.testing.assert_allclose(rep.mean, mean, atol=1e-9)
    np.testing.assert_allclose(rep.covariance, cov, atol=1e-10)


def test_predict_passes_the_fusion_through(relative, demos):
    demo = demos[1]
    mean = _frames_reference(relative, demo.data[:, 0], demo.task, "paper")[0]
    np.testing.assert_allclose(relative.predict(demo.data[:, 0], demo, fusion="frames"), mean, atol=1e-9)


def _assert_moments(samples: np.ndarray, mean: np.ndarray, cov: np.ndarray) -> None:
    """Empirical mean and covariance of ``samples (S, T, D)`` within 5 standard errors."""
    n = samples.shape[0]
    variance = np.diagonal(cov, axis1=-2, axis2=-1)
    assert np.all(np.abs(samples.mean(0) - mean) <= 5.0 * np.sqrt(variance / n))
    centred = samples - samples.mean(0)
    empirical = np.einsum("std,ste->tde", centred, centred) / (n - 1)
    spread = np.sqrt((variance[:, :, None] * variance[:, None, :] + cov**2) / n)
    assert np.all(np.abs(empirical - cov) <= 5.0 * spread)


def test_sample_draws_from_the_frames_fusion_it_is_asked_for(relative, demos):
    """The moment covariance of ``fusion="frames"`` is wider than the paper's ``sum phi^2``: the
    draws must follow the one asked for."""
    demo = demos[2]
    t = demo.data[::8, 0]
    task = TaskParameters(demo.A[::8], demo.b[::8], demo.available[::8])
    mean, cov, *_ = _frames_reference(relative, t, task, "moment")
    samples = relative.sample(4000, t, task, random_state=3, fusion="frames", covariance="moment")
    assert samples.shape == (4000, len(t), 2)
    _assert_moments(samples, mean, cov)


def test_sample_conditions_on_the_inputs_it_is_given(relative, demos):
    demo = demos[0]
    x = demo.data[::8, [1]]
    task = TaskParameters(demo.A[::8], demo.b[::8], demo.available[::8])
    mean, cov, *_ = reference.reproduce(
        x, task.A, task.b, task.available, relative.priors_, relative.means_, relative.covariances_,
        input_dims=(1,),
    )
    samples = relative.sample(4000, x, task, input_dims=(1,), random_state=4)
    _assert_moments(samples, mean, cov)


@pytest.mark.parametrize("bad", [0, -1, True, 2.0])
def test_sample_refuses_a_count_that_is_not_a_positive_integer(relative, demos, bad):
    with pytest.raises(ValueError, match="n_samples must be a positive integer"):
        relative.sample(bad, demos[0].data[:, 0], demos[0])


def test_a_single_sample_is_one_trajectory(relative, demos):
    demo = demos[0]
    one = relative.sample(1, demo.data[:, 0], demo, random_state=0)
    assert one.shape == (1, len(demo.data), 2) and np.all(np.isfinite(one))


def test_model_selection_reports_every_em_iteration_of_every_fit(demos):
    calls: list[tuple[int, int, float]] = []
    selection = select_n_components(
        demos, [2, 1], fit_progress=lambda k, it, ll: calls.append((k, it, ll))
    )
    expected = [
        (k, iteration, ll)
        for k, model in zip(selection.k, selection.models, strict=True)
        for iteration, ll in enumerate(model.log_likelihood_history_, start=1)
    ]
    assert selection.k == [1, 2]
    assert [model.n_components for model in selection.models] == [1, 2]
    assert len(calls) == sum(model.n_iter_ for model in selection.models) and calls == expected
