"""Edges of the model's public API that mutation testing found unchecked: per-point scores against
a loop, the frames-fusion time-block check frame by frame, model selection's arguments and
callback, the parameter helpers and ``Demonstration.local``."""

from __future__ import annotations

import numpy as np
import pytest
from _problems import random_demos, stacked
from scipy.special import logsumexp
from scipy.stats import multivariate_normal

from workbench.model import TPGMM, Demonstration, TaskParameters, reference, select_n_components


@pytest.mark.parametrize("e_step", ["paper", "frames"])
def test_score_samples_is_each_points_log_likelihood_by_a_loop(e_step):
    demos = random_demos(3, n_demos=2, n_steps=15)
    model = TPGMM(n_components=2, e_step=e_step).fit(demos)
    data, A, b, available = stacked(demos)
    expected = []
    for n in range(len(data)):
        terms = []
        for i in range(2):
            if e_step == "paper":
                mu, sigma = reference.step_product(A, b, available, model.means_, model.covariances_, n, i)
                log_density = multivariate_normal(mu, sigma).logpdf(data[n])
            else:
                log_density = sum(
                    multivariate_normal(model.means_[j, i], model.covariances_[j, i]).logpdf(
                        np.linalg.solve(A[n, j], data[n] - b[n, j])
                    )
                    for j in range(3)
                    if available[n, j]
                )
            terms.append(np.log(model.priors_[i]) + log_density)
        expected.append(logsumexp(terms))
    np.testing.assert_allclose(model.score_samples(demos), expected, rtol=1e-10)
    assert model.score(demos) == pytest.approx(np.mean(expected), rel=1e-10)


def test_score_samples_refuses_data_of_another_shape():
    model = TPGMM(n_components=2).fit(random_demos(3, n_demos=2, n_steps=15))
    other = random_demos(3, n_demos=1, n_steps=15, n_frames=2)
    with pytest.raises(
        ValueError, match=r"^the data has 2 frames of dimension 3, but the model was trained with 3 frames"
    ):
        model.score_samples(other)


def _time_block_task(bad: str, frame: int = 2) -> TaskParameters:
    """Three identity frames over 4 steps, frame ``frame`` breaking one time-block condition."""
    A = np.broadcast_to(np.eye(3), (3, 3, 3)).copy()
    b = np.zeros((3, 3))
    if bad == "row":
        A[frame, 0, 1] = 0.5  # time depends on an output
    elif bad == "column":
        A[frame, 2, 0] = 0.5  # the last output depends on time
    elif bad == "first-column":
        A[frame, 1, 0] = 0.5  # the first output depends on time
    elif bad == "offset":
        b[frame, 0] = 0.1  # time shifted
    return TaskParameters(A, b, n_steps=4)


@pytest.mark.parametrize("bad", ["row", "column", "first-column", "offset"])
@pytest.mark.parametrize("frame", [1, 2])
def test_frames_fusion_names_the_frame_that_transforms_time(bad, frame):
    demos = random_demos(5, n_demos=2, n_steps=20)
    model = TPGMM(n_components=2).fit(demos)
    task = _time_block_task(bad, frame)
    with pytest.raises(ValueError, match=rf"A\[1:, 0\] = 0, b\[0\] = 0\); frame {frame} does\. Use"):
        model.reproduce(np.linspace(0, 1, 4), task, fusion="frames")
    model.reproduce(np.linspace(0, 1, 4), task, fusion="components")  # any frames work there
    hidden = TaskParameters(task.A, task.b, np.array([True, True, True]) != (np.arange(3) == frame), 4)
    model.reproduce(np.linspace(0, 1, 4), hidden, fusion="frames")  # unobserved: never checked


def test_select_n_components_passes_settings_and_reports_progress():
    demos = random_demos(2, n_demos=2, n_steps=25)
    calls = []
    selection = select_n_components(
        demos, [2, 1], progress=lambda k, bic: calls.append((k, bic)), reg=1e-3, e_step="frames"
    )
    assert calls == list(zip(selection.k, selection.bic, strict=True)) and [k for k, _ in calls] == [1, 2]
    assert all(m.reg == 1e-3 and m.e_step == "frames" for m in selection.models)
    with pytest.raises(ValueError, match=r"^k_range is empty; give at least one number of components"):
        select_n_components(demos, [])
    for bad in ([0], [0, 2], [-1, 3]):
        with pytest.raises(ValueError, match=rf"^numbers of components must be >= 1, got {min(bad)}$"):
            select_n_components(demos, bad)


def test_parameter_helpers():
    model = TPGMM(n_components=4, reg=1e-3)
    assert repr(model) == (
        "TPGMM(n_components=4, reg=0.001, e_step='paper', max_iter=100, min_iter=5, tol=1e-05, "
        "random_state=None, min_evidence=None, reg_mode='absolute')"
    )
    assert model.get_params() == {
        "n_components": 4, "reg": 1e-3, "e_step": "paper", "max_iter": 100, "min_iter": 5,
        "tol": 1e-5, "random_state": None, "min_evidence": None, "reg_mode": "absolute",
    }
    with pytest.raises(
        ValueError,
        match=r"unknown parameter 'k'; valid: n_components, reg, e_step, max_iter, min_iter, tol, "
        r"random_state, min_evidence, reg_mode$",
    ):
        model.set_params(k=3)


def test_demonstration_local_is_each_frames_view_by_hand():
    data = np.array([[0.0, 1.0, 2.0], [0.5, 3.0, -1.0]])
    A = np.stack([np.eye(3), np.diag([1.0, 2.0, 4.0])])
    b = np.array([[0.0, 0.0, 0.0], [0.0, 1.0, 1.0]])
    local = Demonstration(data, A, b).local()
    np.testing.assert_allclose(local[:, 0], data)
    np.testing.assert_allclose(local[:, 1], [[0.0, 0.0, 0.25], [0.5, 1.0, -0.5]])


def test_spd_helpers_name_the_matrix_that_is_not_positive_definite():
    from workbench.model.gaussian import CovarianceError, spd_logdet, spd_solve_identity

    bad = np.array([[1.0, 2.0], [2.0, 1.0]])
    np.testing.assert_allclose(spd_logdet(np.diag([2.0, 3.0])), np.log(6.0), rtol=1e-14)
    np.testing.assert_allclose(spd_solve_identity(np.diag([2.0, 4.0])), np.diag([0.5, 0.25]), rtol=1e-14)
    fix = r" is not positive definite; increase the regularisation `reg` \(e\.g\. to 1e-3\)"
    for call, what in [
        (lambda: spd_logdet(bad), "a covariance"),
        (lambda: spd_logdet(bad, "GMR covariance"), "a GMR covariance"),
        (lambda: spd_solve_identity(bad), "a precision"),
        (lambda: spd_solve_identity(bad, "frame covariance"), "a frame covariance"),
    ]:
        with pytest.raises(CovarianceError, match=f"^{what}{fix}"):
            call()


def test_reproduce_function_defaults_are_the_papers_components_fusion_without_reg():
    from workbench.model.reproduction import reproduce

    demos = random_demos(6, n_demos=2, n_steps=20)
    model = TPGMM(n_components=2, reg=1e-3).fit(demos)
    t, task = demos[0].data[:, 0], demos[0].task
    args = (model.priors_, model.means_, model.covariances_, t, task)
    default = reproduce(*args)
    explicit = model.reproduce(t, task, fusion="components", covariance="paper")
    np.testing.assert_array_equal(default.mean, explicit.mean)
    np.testing.assert_array_equal(default.covariance, explicit.covariance)
    frames = reproduce(*args, fusion="frames")
    no_reg = TPGMM(n_components=2, reg=0.0)
    no_reg.priors_, no_reg.means_, no_reg.covariances_ = model.priors_, model.means_, model.covariances_
    no_reg.n_frames_, no_reg.n_features_ = 3, 3
    np.testing.assert_array_equal(frames.covariance, no_reg.reproduce(t, task, fusion="frames").covariance)
