"""Independent checks of what used to be tested by restating the code's own formula: the BIC and
its parameter count, the best K of a model selection, the precision and ``Session.output_at``."""

from __future__ import annotations

import numpy as np
import pytest
from _problems import random_demos, stacked

from workbench.model import TPGMM, ModelSelection, reference, select_n_components
from workbench.session import Session


def _reference_bic(model: TPGMM, demos, n_parameters: int) -> float:
    """``-2 log L + n_parameters log N`` with ``log L`` from the loop-by-loop E-step."""
    data, A, b, available = stacked(demos)
    _, mean_ll = reference.e_step(
        data, A, b, available, model.priors_, model.means_, model.covariances_, model.e_step
    )
    n = len(data)
    return -2.0 * mean_ll * n + n_parameters * np.log(n)


@pytest.mark.parametrize("e_step", ["paper", "frames"])
def test_bic_by_hand(e_step):
    """K = 2 components, P = 3 frames, d = 3: 1 free prior + 2 * 3 * (3 mean + 6 covariance) = 55."""
    demos = random_demos(2, n_demos=2, n_steps=30)
    model = TPGMM(n_components=2, e_step=e_step).fit(demos)
    assert model.n_parameters == 55
    assert model.bic(demos) == pytest.approx(_reference_bic(model, demos, 55), rel=1e-10)


def test_n_parameters_by_hand_for_other_shapes():
    # K = 3, P = 2, d = 2: 2 priors + 3 * 2 * (2 + 3) = 32;  K = 1, P = 1, d = 3: 0 + 1 * (3 + 6) = 9
    model = TPGMM(n_components=3).fit(random_demos(1, n_demos=2, n_steps=30, n_frames=2, d=2))
    assert model.n_parameters == 32
    model = TPGMM(n_components=1).fit(random_demos(1, n_demos=1, n_steps=30, n_frames=1, d=3))
    assert model.n_parameters == 9


def test_model_selection_picks_the_lowest_bic_by_hand():
    selection = ModelSelection(k=[2, 3, 4], bic=[5.0, -1.0, 3.0], models=["two", "three", "four"])
    assert (selection.best_index, selection.best_k, selection.best_model) == (1, 3, "three")
    first_of_ties = ModelSelection(k=[5, 6], bic=[2.0, 2.0], models=["five", "six"])
    assert first_of_ties.best_k == 5  # the smaller model on a tie


def test_select_n_components_reports_each_ks_independent_bic():
    demos = random_demos(2, n_demos=3, n_steps=30)
    selection = select_n_components(demos, [3, 1, 2, 2], reg=1e-3)
    assert selection.k == [1, 2, 3]  # sorted, duplicates dropped
    d, P = 3, 3
    expected = []
    for k, model in zip(selection.k, selection.models, strict=True):
        assert model.n_components == k and model.reg == 1e-3
        expected.append(_reference_bic(model, demos, (k - 1) + k * P * (d + d * (d + 1) // 2)))
    np.testing.assert_allclose(selection.bic, expected, rtol=1e-10)
    assert selection.best_k == selection.k[min(range(3), key=lambda i: expected[i])]


def test_precision_is_the_inverse_determinant_of_the_covariance():
    session = Session()
    session.set_observed("dust_2", False)
    rep = session.reproduction
    np.testing.assert_allclose(rep.precision, 1.0 / np.linalg.det(rep.covariance), rtol=1e-8)
    np.testing.assert_allclose(
        session.log10_precision, -np.log10(np.linalg.det(rep.covariance)), rtol=1e-9, atol=1e-9
    )


def test_output_at_grid_points_midpoints_and_the_playback_time():
    session = Session()
    rep = session.reproduction
    t = session.t
    for n in (0, 57, len(t) - 1):
        np.testing.assert_allclose(session.output_at(t[n]), rep.mean[n], atol=1e-12)
    middle = 0.5 * (t[10] + t[11])
    np.testing.assert_allclose(session.output_at(middle), 0.5 * (rep.mean[10] + rep.mean[11]), atol=1e-12)
    quarter = 0.75 * t[20] + 0.25 * t[21]
    np.testing.assert_allclose(
        session.output_at(quarter), 0.75 * rep.mean[20] + 0.25 * rep.mean[21], atol=1e-12
    )
    session.set_time(float(t[42]))
    np.testing.assert_allclose(session.output_at(), rep.mean[42], atol=1e-12)
    with pytest.raises(ValueError, match="t must be a finite number"):
        session.output_at(float("nan"))
