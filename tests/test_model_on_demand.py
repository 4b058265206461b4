"""Fitted attributes computed on first access (``workbench.model.on_demand``): ``frame_relevance_``.

Expected values: the same fit read at once (a second model fitted on the same data), and the loop
reference's eq 8 on every training demonstration; what a model pickled before any read carries.
"""

from __future__ import annotations

import pickle
import warnings

import numpy as np
import pytest
from _problems import random_demos
from _relevance import loop_relevance

from workbench.model import TPGMM


def _fit(demos, k: int = 3) -> TPGMM:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return TPGMM(n_components=k).fit(demos)


def test_an_unfitted_model_has_no_frame_relevance():
    model = TPGMM(n_components=2)
    assert not hasattr(model, "frame_relevance_")
    with pytest.raises(AttributeError, match="frame_relevance_"):
        model.frame_relevance_  # noqa: B018


def test_frame_relevance_is_of_the_fitted_state_whatever_is_reassigned_after_the_fit():
    demos = random_demos(11, n_demos=2, n_steps=16)
    read_at_once = _fit(demos).frame_relevance_
    model = _fit(demos)
    fitted_covariances = model.covariances_
    model.covariances_ = fitted_covariances * 50.0  # an edit after the fit, before the first read
    np.testing.assert_array_equal(model.frame_relevance_, read_at_once)
    model.covariances_ = fitted_covariances
    np.testing.assert_allclose(model.frame_relevance_, loop_relevance(model, demos), atol=1e-9)


def test_a_refit_forgets_the_previous_relevance_and_an_assignment_replaces_it():
    first, second = random_demos(12, n_demos=2, n_steps=16), random_demos(13, n_demos=3, n_steps=16)
    model = _fit(first)
    before = model.frame_relevance_.copy()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        model.fit(second)
    np.testing.assert_allclose(model.frame_relevance_, loop_relevance(model, second), atol=1e-9)
    assert not np.allclose(model.frame_relevance_, before)
    model.frame_relevance_ = np.array([1.0, 0.5, 0.25])  # as load_model restores a saved one
    np.testing.assert_array_equal(model.frame_relevance_, [1.0, 0.5, 0.25])


def test_pickling_before_the_first_read_carries_the_relevance_and_no_training_data():
    demos = random_demos(14, n_demos=3, n_steps=40)
    model = _fit(demos)
    data = pickle.dumps(model)
    back = pickle.loads(data)
    np.testing.assert_array_equal(back.frame_relevance_, _fit(demos).frame_relevance_)
    assert len(data) < len(pickle.dumps(demos)) / 2  # the demonstrations did not travel with it
    np.testing.assert_array_equal(back.means_, model.means_)
