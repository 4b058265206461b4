"""Conformance with the authors' lab code (pbdlib-matlab) on its Data02 demonstrations."""

from __future__ import annotations

import numpy as np
import pytest
from _pbdlib import pbdlib_file

from workbench.io import load_pbdlib_mat
from workbench.model import TPGMM, Demonstration, TaskParameters

PBDLIB_PRIORS = [0.395113, 0.260413, 0.344474]  # EM_tensorGMM.m, K=3, after 6 iterations


@pytest.fixture(scope="module")
def data02() -> list[Demonstration]:
    return load_pbdlib_mat(pbdlib_file("Data02.mat"), time_scale=0.1)


def test_em_tensor_gmm_converges_like_pbdlib(data02):
    model = TPGMM(n_components=3, reg=1e-4, e_step="frames").fit(data02)
    assert model.n_iter_ == 6
    assert model.converged_
    np.testing.assert_allclose(model.priors_, PBDLIB_PRIORS, atol=1e-5)


def test_data02_shapes(data02):
    assert len(data02) == 4
    for demo in data02:
        assert demo.data.shape == (200, 3) and demo.A.shape == (200, 2, 3, 3)
        np.testing.assert_allclose(demo.data[-1, 0], 0.2)  # time runs to 2 s, x 0.1


def test_masking_frame_2_in_two_demos(data02):
    """Frame 2 unseen in the first half of demos 1 and 2: EM still converges; frame 2 still gets
    the end of the movement (where it is the only frame that matters), and a reproduction that
    hides frame 2 puts all importance on frame 1 and is less precise at the end."""
    masked = []
    for m, demo in enumerate(data02):
        available = demo.available.copy()
        if m in (1, 2):
            available[:100, 1] = False
        masked.append(Demonstration(demo.data, demo.A, demo.b, available))
    full = TPGMM(n_components=3, reg=1e-4, e_step="frames").fit(data02)
    model = TPGMM(n_components=3, reg=1e-4, e_step="frames").fit(masked)
    assert model.converged_ and np.all(np.isfinite(model.covariances_))
    np.testing.assert_allclose(model.priors_.sum(), 1.0)
    # the masked data changes the model, but not beyond recognition
    assert np.abs(model.priors_ - full.priors_).max() < 0.1

    demo = data02[0]
    t = demo.data[:, 0]
    both = model.reproduce(t, demo.task)
    hidden_task = TaskParameters(demo.A, demo.b, np.column_stack([np.ones(200, bool), np.zeros(200, bool)]))
    only_first = model.reproduce(t, hidden_task)
    assert both.importance[-1, 1] > 0.9  # frame 2 dominates the end of the movement
    np.testing.assert_array_equal(only_first.importance[:, 1], 0.0)
    np.testing.assert_allclose(only_first.importance[:, 0], 1.0)
    assert only_first.log_precision[-20:].mean() < both.log_precision[-20:].mean() - 1.0
    end_error_both = np.linalg.norm(both.mean[-1] - demo.data[-1, 1:])
    end_error_hidden = np.linalg.norm(only_first.mean[-1] - demo.data[-1, 1:])
    assert end_error_both < end_error_hidden
