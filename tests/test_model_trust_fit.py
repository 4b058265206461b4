"""Fit-time trust (issue 13, items 4, 7, 9): components that cannot live, convergence warnings
users can filter, and regularisation that does not depend on units."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from _pbdlib import pbdlib_file
from _two_frames import START, start_frame_seen_until, two_frame_demos

from workbench.model import (
    TPGMM,
    ConvergenceWarning,
    DeadComponentWarning,
    Demonstration,
)


def _largest_k_without_empty_bins(time: np.ndarray, k_max: int) -> int:
    """Slow re-derivation: the largest K <= k_max whose equal time bins all hold a point."""
    for k in range(k_max, 0, -1):
        edges = np.linspace(time.min(), time.max(), k + 1)
        if all(np.any((time >= edges[i]) & (time < edges[i + 1])) for i in range(k)):
            return k
    raise AssertionError("no usable K")


def test_more_components_than_time_bins_is_a_value_error_naming_the_largest_k_issue_150_on_100():
    """Issue 13: K = 150 on 100 distinct time stamps converged silently with 71 live components."""
    demos = two_frame_demos(0)  # 6 demonstrations x 100 time stamps
    usable = _largest_k_without_empty_bins(np.concatenate([m.data[:, 0] for m in demos]), 150)
    with pytest.raises(
        ValueError, match=rf"100 distinct time stamps.*largest usable n_components is {usable}"
    ):
        TPGMM(n_components=150).fit(demos)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeadComponentWarning)
        warnings.simplefilter("ignore", ConvergenceWarning)
        TPGMM(n_components=usable, max_iter=3, min_iter=1).fit(demos)  # that one can be initialised


def test_dead_components_warn_with_their_count_and_bic_counts_only_live_ones():
    demos = two_frame_demos(0)
    with pytest.warns(DeadComponentWarning, match=r"(\d+) of the 70 components") as record:
        model = TPGMM(n_components=70).fit(demos)
    n_points = 600
    live = int(np.sum(model.priors_ * n_points >= 1.0))
    dead = 70 - live
    dead_warnings = [w for w in record if issubclass(w.category, DeadComponentWarning)]
    assert dead > 0 and f"{dead} of the 70" in str(dead_warnings[0].message)
    assert model.n_live_components_ == live
    per_component = 1 + 2 * (3 + 6)  # a prior, and per frame a mean (3) and a covariance (6)
    log_lik = model.score_samples(demos).sum()
    counting_all = -2 * log_lik + (70 * per_component - 1) * np.log(n_points)
    assert model.bic(demos) == pytest.approx(counting_all - dead * per_component * np.log(n_points))


@pytest.mark.parametrize(("max_iter", "min_iter"), [(3, 5), (5, 5), (2, 1)])
def test_stopping_at_max_iter_unconverged_is_a_convergence_warning_issue_silent_when_max_le_min(
    max_iter, min_iter
):
    """Issue 13: silent when max_iter <= min_iter, and a plain UserWarning otherwise."""
    demos = two_frame_demos(1)
    with pytest.warns(ConvergenceWarning, match=f"did not converge in {max_iter} iterations"):
        model = TPGMM(n_components=3, max_iter=max_iter, min_iter=min_iter).fit(demos)
    assert not model.converged_ and model.n_iter_ == max_iter
    assert issubclass(ConvergenceWarning, UserWarning)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        warnings.simplefilter("ignore", ConvergenceWarning)  # users can filter exactly this
        TPGMM(n_components=3, max_iter=max_iter, min_iter=min_iter).fit(demos)


def test_a_converged_fit_does_not_warn():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert TPGMM(n_components=3).fit(two_frame_demos(1)).converged_


def test_frames_e_step_docstring_does_not_claim_monotonicity_issue_step_minus_7_6e_4_on_data02():
    """Issue 13: the docstring said the frames E-step's log-likelihood "never decreases"; with
    reg = 1e-4 on Data02 the smallest step of log_likelihood_history_ is -7.6e-4."""
    from workbench.io import load_pbdlib_mat

    assert "never decreases" not in TPGMM.__doc__
    data02 = load_pbdlib_mat(pbdlib_file("Data02.mat"), time_scale=0.1)
    model = TPGMM(n_components=3, reg=1e-4, e_step="frames").fit(data02)
    assert np.diff(model.log_likelihood_history_).min() == pytest.approx(-7.6e-4, abs=0.5e-4)


# -- units ---------------------------------------------------------------------------------------


def _rescaled(demos: list[Demonstration], time: float = 1.0, space: float = 1.0, frame_gain=None):
    """The same demonstrations with time and positions in other units (``frame_gain``: one
    frame's ``A`` output block scaled, i.e. its local coordinates in other units)."""
    out = []
    for m in demos:
        data = m.data * [time, space, space]
        b = m.b * [time, space, space]
        A = m.A.copy()
        if frame_gain is not None:
            j, gain = frame_gain
            A[:, j, 1:, 1:] *= gain
        out.append(Demonstration(data, A, b, m.available))
    return out


def _reproduce(model, demo, time=1.0):
    return model.reproduce(demo.data[:, 0], demo.task)


@pytest.mark.parametrize(
    ("time", "space"),
    [(1.0, 1e3), (1.0, 1e-3), (1e3, 1.0)],
    ids=["millimetres", "kilometres", "milliseconds"],
)
def test_relative_regularisation_gives_the_same_reproduction_in_any_units_issue_km_0_30_vs_0_146(time, space):
    """Issue 13: with absolute reg, data in km had a relative error of 0.30 against 0.146 in
    metres, time in ms 0.156. reg_mode="relative" scales reg by the data's spread, never on time."""
    demos = start_frame_seen_until(two_frame_demos(3), 0.5)
    metres = TPGMM(n_components=4, reg=1e-3, reg_mode="relative").fit(demos)
    scaled_demos = _rescaled(demos, time, space)
    scaled = TPGMM(n_components=4, reg=1e-3, reg_mode="relative").fit(scaled_demos)
    assert scaled.n_iter_ == metres.n_iter_
    a, b = _reproduce(metres, demos[0]), _reproduce(scaled, scaled_demos[0])
    np.testing.assert_allclose(b.mean, a.mean * space, rtol=1e-6, atol=1e-9 * space)
    np.testing.assert_allclose(b.covariance, a.covariance * space**2, rtol=1e-5, atol=1e-12 * space**2)
    np.testing.assert_allclose(b.importance, a.importance, atol=1e-7)
    np.testing.assert_allclose(b.weights, a.weights, atol=1e-7)
    # the absolute default does depend on the units (pbdlib-compatible)
    absolute = TPGMM(n_components=4, reg=1e-3).fit(demos)
    absolute_scaled = TPGMM(n_components=4, reg=1e-3).fit(scaled_demos)
    moved = np.abs(
        _reproduce(absolute_scaled, scaled_demos[0]).mean / space - _reproduce(absolute, demos[0]).mean
    )
    assert moved.max() > 1e-4


def test_relative_regularisation_keeps_a_frame_in_other_units_important_issue_a_times_1e8():
    """Issue 13: one frame's A scaled by 1e8 dropped that frame's importance to 0."""
    demos = two_frame_demos(4)
    plain = TPGMM(n_components=4, reg=1e-3, reg_mode="relative").fit(demos)
    gained_demos = _rescaled(demos, frame_gain=(START, 1e8))
    gained = TPGMM(n_components=4, reg=1e-3, reg_mode="relative").fit(gained_demos)
    a, b = _reproduce(plain, demos[0]), _reproduce(gained, gained_demos[0])
    assert a.importance[:, START].max() > 0.9
    np.testing.assert_allclose(b.importance, a.importance, atol=1e-6)
    np.testing.assert_allclose(b.mean, a.mean, atol=1e-6)
    absolute = TPGMM(n_components=4, reg=1e-3).fit(gained_demos)
    assert _reproduce(absolute, gained_demos[0]).importance[:, START].max() < 0.01  # the issue's failure


def test_relative_regularisation_refuses_data_without_spread():
    t = np.linspace(0, 1, 30)
    flat = Demonstration(np.column_stack([t, np.zeros(30), np.sin(t)]), np.eye(3)[None], np.zeros((1, 3)))
    with pytest.raises(ValueError, match="does not vary along local coordinate 1 of frame 0"):
        TPGMM(n_components=2, reg_mode="relative").fit([flat])
    with pytest.raises(ValueError, match="reg_mode must be one of"):
        TPGMM(reg_mode="metres").fit([flat])


def test_relative_time_regularises_time_by_its_spread():
    demos = two_frame_demos(5)
    model = TPGMM(n_components=3, reg=1e-2, reg_mode="relative_time").fit(demos)
    outputs_only = TPGMM(n_components=3, reg=1e-2, reg_mode="relative").fit(demos)
    np.testing.assert_array_equal(model.reg_diagonal_[:, 1:], outputs_only.reg_diagonal_[:, 1:])
    t = np.concatenate([m.data[:, 0] for m in demos])
    # "relative" keeps time to one sampling step, Delta^2 / 12, whatever reg (issue 24, item 4)
    step = np.median(np.diff(np.unique(t)))
    np.testing.assert_allclose(outputs_only.reg_diagonal_[:, 0], step**2 / 12, rtol=1e-12)
    spread = t.var()  # frames leave time alone: the data's time variance, seen twice (Psi)
    np.testing.assert_allclose(model.reg_diagonal_[:, 0], 1e-2 * 2 * spread, rtol=1e-10)
