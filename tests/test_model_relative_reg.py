"""Relative regularisation that cannot be singular, and a singular fit's error that says what
helps (issue 24, item 4)."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from workbench.model import TPGMM, ConvergenceWarning, DeadComponentWarning, Demonstration
from workbench.model.gaussian import CovarianceError


def _one_fixed_frame(seed: int = 0, time_scale: float = 1.0) -> list[Demonstration]:
    """The issue's repro: one fixed frame, 6 demos x 20 steps, one output coordinate."""
    rng = np.random.default_rng(seed)
    t = np.linspace(0.0, 1.0, 20)
    return [
        Demonstration(
            np.column_stack([t * time_scale, np.sin(3 * t) + 0.05 * rng.standard_normal(20)]),
            np.eye(2)[None], np.zeros((1, 2)),
        )
        for _ in range(6)
    ]


def _fit(demos, **params) -> TPGMM:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)  # K = 10 on 20 stamps settles slowly
        warnings.simplefilter("ignore", DeadComponentWarning)
        return TPGMM(**params).fit(demos)


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("reg", [1e-4, 0.1])
def test_relative_mode_fits_the_issue_repro(seed, reg):
    """Before: CovarianceError for every seed at reg = 1e-4, and still at reg = 0.1."""
    model = _fit(_one_fixed_frame(seed), n_components=10, reg_mode="relative", reg=reg)
    # time is known to one sampling step: Delta = 1/19 between stamps, variance Delta^2 / 12
    np.testing.assert_allclose(model.reg_diagonal_[:, 0], (1 / 19) ** 2 / 12, rtol=1e-12)
    assert np.all(model.covariances_[..., 0, 0] >= (1 / 19) ** 2 / 12)  # no component narrower
    assert np.all(np.linalg.eigvalsh(model.covariances_) > 0)


def test_relative_mode_still_does_not_depend_on_the_time_unit():
    seconds = _fit(_one_fixed_frame(0), n_components=4, reg_mode="relative")
    millis = _fit(_one_fixed_frame(0, 1000.0), n_components=4, reg_mode="relative")
    np.testing.assert_allclose(millis.reg_diagonal_[:, 0], seconds.reg_diagonal_[:, 0] * 1e6, rtol=1e-9)
    demo = _one_fixed_frame(5)[0]
    t = demo.data[:, 0]
    np.testing.assert_allclose(
        millis.reproduce(t * 1000, demo.task).mean, seconds.reproduce(t, demo.task).mean, atol=1e-8
    )


def test_a_singular_fit_says_what_helps_and_each_advice_does():
    """reg = 0 leaves time unregularised: component 9 collapses onto the last stamp in its bin."""
    demos = _one_fixed_frame(0)
    with pytest.raises(CovarianceError) as caught:
        _fit(demos, n_components=10, reg=0.0)
    message = str(caught.value)
    assert "component 9 in frame 0 is singular: it has no spread in time" in message
    assert "n_components=5" in message and "a reg > 0" in message and 'reg_mode="relative"' in message
    for advice in ({"n_components": 5, "reg": 0.0}, {"n_components": 10, "reg": 1e-4},
                   {"n_components": 10, "reg": 0.0, "reg_mode": "relative"}):
        model = _fit(demos, **advice)
        assert np.all(np.linalg.eigvalsh(model.covariances_) > 0), advice
