"""Inputs beyond the training range: which steps are flagged, how far ``log_precision`` falls, and
what the ``ExtrapolationWarning`` says.

The model is fitted on times in [1, 3] (so the margin of 5 % is 0.1 and the range is not
[0, 1], where ``margin * (high - low)``, ``margin / (high - low)`` and ``margin * (high + low)``
coincide). Expected drops come from the input densities re-derived with explicit products
(``reference.step_product``) and ``scipy.stats.norm``; expected flags and messages by hand.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from _problems import random_demos
from scipy.special import logsumexp
from scipy.stats import norm

from workbench.model import TPGMM, Demonstration, ExtrapolationWarning, TaskParameters, reference
from workbench.model.reproduction import reproduce

LOW, HIGH = 1.0, 3.0


def _demos_on_one_to_three() -> list[Demonstration]:
    """Random smooth demos (two frames, one hidden for a while) with time mapped to [1, 3]."""
    demos = []
    for demo in random_demos(11, n_demos=3, n_steps=41, n_frames=2, d=3):
        data = demo.data.copy()
        data[:, 0] = LOW + (HIGH - LOW) * data[:, 0]
        demos.append(Demonstration(data, demo.A, demo.b, demo.available))
    return demos


@pytest.fixture(scope="module")
def fitted() -> tuple[TPGMM, Demonstration]:
    demos = _demos_on_one_to_three()
    return TPGMM(n_components=3).fit(demos), demos[0]


def _task(demo: Demonstration, available: np.ndarray) -> TaskParameters:
    n = len(available)
    return TaskParameters(np.repeat(demo.A[:1], n, 0), np.repeat(demo.b[:1], n, 0), available)


def _reproduce_quietly(model, t, task, **kwargs):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ExtrapolationWarning)
        return model.reproduce(t, task, **kwargs)


def _components_time_density(model: TPGMM, task: TaskParameters, n: int, t: float) -> float:
    """``log sum_i pi_i N(t | mu_{n,i,0}, Sigma_{n,i,00})`` of the products at step ``n``."""
    terms = []
    for i in range(model.n_components):
        mu, sigma = reference.step_product(
            task.A, task.b, task.available, model.means_, model.covariances_, n, i
        )
        terms.append(np.log(model.priors_[i]) + norm(mu[0], np.sqrt(sigma[0, 0])).logpdf(t))
    return float(logsumexp(terms))


def _frames_time_density(model: TPGMM, task: TaskParameters, n: int, t: float) -> float:
    """The mean over the frames seen at step ``n`` of each frame's own log time density."""
    per_frame = [
        logsumexp(
            [
                np.log(model.priors_[i])
                + norm(model.means_[j, i, 0], np.sqrt(model.covariances_[j, i, 0, 0])).logpdf(t)
                for i in range(model.n_components)
            ]
        )
        for j in range(model.n_frames_)
        if task.available[n, j]
    ]
    return float(np.mean(per_frame))


def test_steps_beyond_the_range_by_more_than_the_margin_are_flagged(fitted):
    """Margin ``0.05 * (3 - 1) = 0.1``: 0.9 and 3.1 are on the edge (not flagged), 0.85 and 3.15
    beyond it, 3.05 inside the margin."""
    model, demo = fitted
    t = np.array([0.85, 0.9, 2.0, 3.05, 3.1, 3.15])
    rep = _reproduce_quietly(model, t, _task(demo, np.ones((6, 2), dtype=bool)))
    assert rep.extrapolated.dtype == bool
    np.testing.assert_array_equal(rep.extrapolated, [True, False, False, False, False, True])


@pytest.mark.parametrize("fusion", ["components", "frames"])
def test_log_precision_falls_with_the_input_density_on_both_sides(fitted, fusion):
    """``log_precision = log |Sigma^-1| + D min(0, log p(t) - log p(clip t))`` with ``D = 2``,
    below and above the range, a hidden frame at some steps, 0 drop inside."""
    model, demo = fitted
    t = np.array([0.4, 0.8, 2.0, 2.9, 3.3, 3.8])
    available = np.ones((6, 2), dtype=bool)
    available[[1, 4], 1] = False
    task = _task(demo, available)
    rep = _reproduce_quietly(model, t, task, fusion=fusion, covariance="moment")
    if fusion == "components":
        density = _components_time_density
        *_, log_precision = reference.reproduce(
            t, task.A, task.b, task.available, model.priors_, model.means_, model.covariances_, "moment"
        )
    else:
        density = _frames_time_density
        *_, log_precision = reference.reproduce_frames_detailed(
            t, task.A, task.b, task.available, model.priors_, model.means_, model.covariances_,
            model.reg_diagonal_, "moment", share=np.maximum(model.evidence_share_.T, 1e-10),
            time_trust=model.frame_evidence_.T * np.maximum(model.evidence_share_.T, 1e-10),
        )
    drop = [
        min(0.0, density(model, task, n, x) - density(model, task, n, np.clip(x, LOW, HIGH)))
        for n, x in enumerate(t)
    ]
    assert drop[0] < -1.0 and drop[-1] < -1.0 and drop[2] == drop[3] == 0.0
    np.testing.assert_allclose(rep.log_precision, log_precision + 2 * np.array(drop), rtol=1e-8, atol=1e-8)


def test_log_precision_is_never_raised_where_the_density_grows_beyond_the_range():
    """One frame, one component centred at t = 1.5 while the training range is [0, 1]: the
    density at 1.2 is higher than at 1.0, yet ``log_precision`` keeps its in-range value."""
    mean = np.array([[[1.5, 0.0]]])
    cov = np.array([[[[0.04, 0.0], [0.0, 0.5]]]])
    model = TPGMM(n_components=1)
    model.priors_, model.means_, model.covariances_ = np.array([1.0]), mean, cov
    model.n_frames_, model.n_features_ = 1, 2
    model.data_min_, model.data_max_ = np.array([0.0, -1.0]), np.array([1.0, 1.0])
    task = TaskParameters(np.eye(2)[None], np.zeros((1, 2)), n_steps=2)
    rep = _reproduce_quietly(model, np.array([0.5, 1.2]), task)
    assert norm(1.5, 0.2).logpdf(1.2) > norm(1.5, 0.2).logpdf(1.0)
    np.testing.assert_allclose(rep.log_precision, -np.log(0.5), rtol=1e-12)
    np.testing.assert_array_equal(rep.extrapolated, [False, True])


def test_reproduce_flags_beyond_five_percent_by_default_and_returns_float_inputs():
    """The module function's default margin is 5 % of the range; integer times come back as floats;
    without an input range nothing is flagged (a bool array)."""
    means = np.zeros((1, 1, 2))
    covs = np.eye(2)[None, None]
    task = TaskParameters(np.eye(2)[None], np.zeros((1, 2)), n_steps=3)
    unit_range = np.array([[0.0], [1.0]])
    rep = reproduce(np.array([1.0]), means, covs, np.array([0, 1, 2]), task, input_range=unit_range)
    np.testing.assert_array_equal(rep.extrapolated, [False, False, True])
    assert rep.t.dtype == np.float64 and rep.inputs.dtype == np.float64
    np.testing.assert_array_equal(rep.t, [0.0, 1.0, 2.0])
    unknown = reproduce(np.array([1.0]), means, covs, np.array([0.0, 1.0, 2.0]), task)
    assert unknown.extrapolated.dtype == bool and not unknown.extrapolated.any()
    nudged = reproduce(
        np.array([1.0]), means, covs, np.array([0.0, 1.06, 1.2]), task, input_range=unit_range
    )
    np.testing.assert_array_equal(nudged.extrapolated, [False, True, True])


def _message(model, t, task, **kwargs) -> str:
    with pytest.warns(ExtrapolationWarning) as caught:
        model.reproduce(t, task, **kwargs)
    assert len(caught) == 1
    return str(caught[0].message)


TAIL = "; the reproduction extrapolates there and its log_precision is lowered accordingly"


def test_the_warning_names_the_input_farthest_from_the_centre_of_the_range(fitted):
    """Centre 2: of -0.5 (2.5 away) and 4.2 (2.2 away) the example is -0.5; of -0.2 (2.2 away)
    and 4.412345 (2.41 away) it is 4.412345, printed with 4 decimals."""
    model, demo = fitted
    task = _task(demo, np.ones((3, 2), dtype=bool))
    first = _message(model, np.array([-0.5, 2.0, 4.2]), task)
    head = "2 of 3 inputs lie outside the training range (coordinate 0 in [1, 3]), e.g. "
    assert first == head + "[-0.5]" + TAIL
    second = _message(model, np.array([-0.2, 2.0, 4.412345]), task)
    assert second == head + "[4.4123]" + TAIL


def test_the_warning_lists_the_range_of_every_input_coordinate(fitted):
    model, demo = fitted
    data = np.concatenate([d.data for d in _demos_on_one_to_three()])
    lo, hi = data[:, 1].min(), data[:, 1].max()
    inside = (lo + hi) / 2
    inputs = np.array([[2.0, inside], [5.0, inside], [2.5, inside]])
    message = _message(model, inputs, _task(demo, np.ones((3, 2), dtype=bool)), input_dims=(0, 1))
    ranges = f"coordinate 0 in [1, 3], coordinate 1 in [{lo:.4g}, {hi:.4g}]"
    example = np.array2string(np.array([5.0, inside]), precision=4)
    assert message == f"1 of 3 inputs lie outside the training range ({ranges}), e.g. {example}" + TAIL
