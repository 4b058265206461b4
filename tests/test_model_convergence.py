"""Convergence that means converged (issue 24, item 1): the stopping rule on hand-made
log-likelihood sequences, and on the dust data 30 more iterations after a reported convergence."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from workbench.io import load_dataset
from workbench.model import TPGMM, ConvergenceWarning
from workbench.model.convergence import SETTLE_WINDOW, is_settled, should_stop, unsettled_spread

TOL = 1e-5


@pytest.mark.parametrize(
    ("history", "settled"),
    [
        # flat to 1e-6 over the last 5 changes: settled
        ([1.0, 2.0, 2.5, 2.500001, 2.500002, 2.500001, 2.500003, 2.500002], True),
        # the stop: a drop of 1.29e-3 (129 x tol) after small rises is not convergence
        ([6.1, 6.13, 6.137544, 6.137545, 6.137546, 6.137547, 6.136254], False),
        # a turning point: one change below tol between two larger ones
        ([6.0, 6.00004, 6.00007, 6.00009, 6.000095, 6.0000951, 6.00008], False),
        # five changes of 3e-6, each below tol, adding up to 1.5e-5 over the window: still moving
        ([5.0, 5.000003, 5.000006, 5.000009, 5.000012, 5.000015], False),
        # fewer than SETTLE_WINDOW + 1 values cannot be judged
        ([1.0, 1.0, 1.0, 1.0, 1.0], False),
    ],
)
def test_settled_rule_on_hand_sequences(history, settled):
    assert is_settled(history, TOL) is settled
    assert should_stop(history, TOL, min_iter=0, rule="settled") is settled


def test_spread_and_the_pbdlib_rule_by_hand():
    history = [0.0, 1.0, 1.5, 1.5 + 4e-6, 1.5 + 1e-6, 1.5 + 5e-6, 1.5 + 2e-6]
    assert unsettled_spread(history) == pytest.approx(1.5 + 5e-6 - 1.0)  # last 6: 1.0 .. 1.5+5e-6
    assert SETTLE_WINDOW == 5
    # pbdlib's rule stops on any change below tol, a drop included, once past min_iter
    assert should_stop([0.0, 1.0, 0.5], TOL, min_iter=1, rule="pbdlib")
    assert not should_stop([0.0, 1.0, 0.5], TOL, min_iter=3, rule="pbdlib")
    assert not should_stop([0.0, 1.0, 1.1], TOL, min_iter=1, rule="pbdlib")


@pytest.fixture(scope="module")
def dust():
    return load_dataset().demos


def _fit_for(demos, n_iter: int, **params) -> TPGMM:
    """EM run for exactly ``n_iter`` iterations (min_iter = max_iter), without the warning."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        return TPGMM(max_iter=n_iter, min_iter=n_iter, **params).fit(demos)


@pytest.mark.parametrize(
    "params",
    [{"n_components": 6}, {"n_components": 4}, {"n_components": 8, "max_iter": 200},
     {"n_components": 6, "e_step": "frames"}],
    ids=["K6-issue", "K4", "K8-slow", "K6-frames"],
)
def test_thirty_more_iterations_after_convergence_move_at_most_30_tol(dust, params):
    """Issue 24: K = 6 used to stop at iteration 37 on a drop of 1.29e-3, LL 6.1387 against the
    fixed point's 6.1441."""
    with warnings.catch_warnings():
        warnings.simplefilter("error", ConvergenceWarning)
        model = TPGMM(**params).fit(dust)
    assert model.converged_
    history = model.log_likelihood_history_
    assert np.ptp(history[-(SETTLE_WINDOW + 1):]) < model.tol
    params = {k: v for k, v in params.items() if k != "max_iter"}
    longer = _fit_for(dust, model.n_iter_ + 30, **params)
    np.testing.assert_array_equal(longer.log_likelihood_history_[: model.n_iter_], history)  # same path
    assert abs(longer.log_likelihood_ - model.log_likelihood_) <= 30 * model.tol
    if params == {"n_components": 6}:  # the repro
        assert model.log_likelihood_ == pytest.approx(6.1441, abs=1e-4)  # the fixed point


def test_an_unsettled_stop_warns_with_how_far_it_was(dust):
    with pytest.warns(ConvergenceWarning) as record:
        model = TPGMM(n_components=6, max_iter=37).fit(dust)
    assert not model.converged_ and model.n_iter_ == 37
    spread = np.ptp(model.log_likelihood_history_[-6:])  # the last 5 changes, by hand
    message = str(record[0].message)
    assert message.startswith("EM did not converge in 37 iterations (tol=1e-05, min_iter=5)")
    assert f"moved by {spread:.3g} ({spread / 1e-5:.3g} x tol)" in message
    assert f"the last change {np.diff(model.log_likelihood_history_)[-1]:+.3g}" in message


def test_the_old_rule_is_kept_as_pbdlib_stopping_and_reports_unsettled(dust):
    """pbdlib's rule stops where the issue saw it stop (iteration 37, on the drop), and says so."""
    with pytest.warns(ConvergenceWarning, match=r"pbdlib's rule .* at iteration 37 before the"):
        model = TPGMM(n_components=6, stopping="pbdlib").fit(dust)
    assert model.n_iter_ == 37 and not model.converged_
    assert np.diff(model.log_likelihood_history_)[-1] == pytest.approx(-1.29e-3, abs=1e-5)


def test_stopping_must_be_a_known_rule():
    with pytest.raises(ValueError, match=r"stopping must be one of \('settled', 'pbdlib'\), got 'x'"):
        TPGMM(stopping="x").fit(load_dataset().demos)
