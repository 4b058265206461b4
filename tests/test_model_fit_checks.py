"""What fit and reproduce refuse, in words worked out by hand.

Time bins: the initialisation splits ``[t_min, t_max]`` into ``K`` equal intervals
``edges[i] <= t < edges[i+1]`` (``t_max`` left out); the expected counts below are worked out by
hand from the listed edges.
"""

from __future__ import annotations

import re
import warnings

import numpy as np
import pytest
from _problems import random_demos, random_model, stacked

from workbench.model import (
    TPGMM,
    Demonstration,
    TaskParameters,
    reference,
)


def _demo_at(times, n_frames: int = 1, seed: int = 0) -> Demonstration:
    """A 3-d demonstration at the given time stamps, identity frames."""
    rng = np.random.default_rng(seed)
    t = np.asarray(times, dtype=float)
    noise = rng.normal(0.0, 0.1, (len(t), 2))
    data = np.column_stack([t, np.sin(t) + noise[:, 0], np.cos(t) + noise[:, 1]])
    A = np.broadcast_to(np.eye(3), (len(t), n_frames, 3, 3))
    return Demonstration(data, A, np.zeros((len(t), n_frames, 3)))


def test_as_many_components_as_points_is_refused_for_its_empty_interval():
    """t = 0..4, K = 5: edges 0, 0.8, 1.6, 2.4, 3.2, 4; [3.2, 4) is empty; K = 4 (edges 0..4) works."""
    expected = (
        "n_components=5 leaves 1 of the equal time intervals of the initialisation without data "
        "(the data has 5 distinct time stamps); the largest usable n_components is 4"
    )
    with pytest.raises(ValueError, match=f"^{re.escape(expected)}$"):
        TPGMM(n_components=5).fit([_demo_at([0, 1, 2, 3, 4])])


def test_the_usable_number_of_components_named_is_below_the_one_asked_for():
    """t = 0, 2, 5, 6, 7: K = 3 (edges 0, 2.33, 4.67, 7) leaves [2.33, 4.67) empty, K = 2 (edges
    0, 3.5, 7) works. K = 4 (edges 0, 1.75, 3.5, 5.25, 7) would work too, but the message names
    the largest number below the one asked for."""
    expected = (
        "n_components=3 leaves 1 of the equal time intervals of the initialisation without data "
        "(the data has 5 distinct time stamps); the largest usable n_components is 2"
    )
    with pytest.raises(ValueError, match=f"^{re.escape(expected)}$"):
        TPGMM(n_components=3).fit([_demo_at([0, 2, 5, 6, 7])])


def test_one_component_can_be_the_only_usable_number():
    """t = 0, 0.1, 1, K = 3: [1/3, 2/3) and [2/3, 1) are empty; K = 2 leaves [0.5, 1) empty."""
    expected = (
        "n_components=3 leaves 2 of the equal time intervals of the initialisation without data "
        "(the data has 3 distinct time stamps); the largest usable n_components is 1"
    )
    with pytest.raises(ValueError, match=f"^{re.escape(expected)}$"):
        TPGMM(n_components=3).fit([_demo_at([0, 0.1, 1])])


def test_min_evidence_below_d_plus_one_is_refused_and_d_plus_one_is_accepted():
    demos = random_demos(2, n_demos=2, n_steps=30, n_frames=2, d=3)
    with pytest.raises(ValueError, match=r"^min_evidence must be >= 4; 3\.5 is out of range$"):
        TPGMM(n_components=2, min_evidence=3.5).fit(demos)
    model = TPGMM(n_components=2, min_evidence=4.0).fit(demos)
    assert model.min_evidence_ == 4.0


def test_a_frame_never_observed_is_named():
    demo = _demo_at(np.linspace(0, 1, 20), n_frames=2)
    available = np.ones((20, 2), dtype=bool)
    available[:, 1] = False
    hidden = Demonstration(demo.data, demo.A, demo.b, available)
    expected = (
        "frame 1 is never observed in any demonstration; every frame must be observed at least once "
        "to be learned (drop it or add a demonstration that sees it)"
    )
    with pytest.raises(ValueError, match=f"^{re.escape(expected)}$"):
        TPGMM(n_components=2).fit([hidden])


@pytest.fixture(scope="module")
def model() -> TPGMM:
    return TPGMM(n_components=3).fit(random_demos(5, n_demos=2, n_steps=30, n_frames=2, d=3))


def test_a_task_of_the_wrong_shape_is_named(model):
    task = TaskParameters(np.broadcast_to(np.eye(3), (3, 3, 3)), np.zeros((3, 3)), n_steps=4)
    expected = (
        "the task has 3 frames of dimension 3, but the model was trained with 2 frames of dimension 3"
    )
    with pytest.raises(ValueError, match=f"^{re.escape(expected)}$"):
        model.reproduce(np.linspace(0, 1, 4), task)


def test_non_numeric_times_are_a_value_error(model):
    task = TaskParameters(np.broadcast_to(np.eye(3), (2, 3, 3)), np.zeros((2, 3)), n_steps=2)
    with pytest.raises(ValueError):
        model.reproduce(np.array(["early", "late"]), task)


@pytest.mark.parametrize("change", ["A", "b", "available"])
def test_a_step_where_only_one_of_a_b_and_availability_changes_starts_a_new_run(change):
    """Constant frames but for one change at step 5 (a rotation of frame 1's outputs, a shift, or
    frame 2 hidden): the reproduction after it must use the new frames (loop reference)."""
    demo = random_demos(9, n_demos=1, n_steps=10, n_frames=3, d=3, missing=False)[0]
    _, A, b, available = stacked([demo])
    A, b, available = A.copy(), b.copy(), available.copy()
    if change == "A":
        turn = np.array([[0.0, -1.0], [1.0, 0.0]])
        A[5:, 1, 1:, 1:] = A[5:, 1, 1:, 1:] @ turn
    elif change == "b":
        b[5:, 1, 1:] += 0.7
    else:
        available[5:, 2] = False
    priors, means, covs = random_model(9, n_comp=2)
    fitted = TPGMM(n_components=2)
    fitted.priors_, fitted.means_, fitted.covariances_ = priors, means, covs
    fitted.n_frames_, fitted.n_features_ = 3, 3
    t = demo.data[:, 0]
    rep = fitted.reproduce(t, TaskParameters(A, b, available))
    mean, cov, *_ = reference.reproduce(t, A, b, available, priors, means, covs)
    np.testing.assert_allclose(rep.mean, mean, atol=1e-9)
    np.testing.assert_allclose(rep.covariance, cov, atol=1e-9)


@pytest.mark.parametrize("far", [1e200, 1e300])
def test_frames_absurdly_far_away_are_one_value_error_and_no_numpy_warning(model, far):
    b = np.zeros((4, 2, 3))
    b[:, 1, 1:] = far
    task = TaskParameters(np.broadcast_to(np.eye(3), (4, 2, 3, 3)), b)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises(ValueError, match="^the reproduction is not finite: the task's frames"):
            model.reproduce(np.linspace(0.0, 1.0, 4), task)


@pytest.mark.parametrize("e_step", ["paper", "frames"])
def test_scoring_with_a_local_covariance_that_is_not_positive_definite_names_it(model, e_step):
    broken = TPGMM(n_components=3, e_step=e_step)
    broken.priors_, broken.means_ = model.priors_, model.means_
    broken.covariances_ = model.covariances_.copy()
    broken.covariances_[1, 2] = np.diag([1.0, -1.0, 1.0])
    broken.n_frames_, broken.n_features_ = 2, 3
    demo = random_demos(5, n_demos=1, n_steps=30, n_frames=2, d=3)[0]
    with pytest.raises(ValueError, match=r"^a local covariance Z\^Sigma is not positive definite"):
        broken.score_samples(demo)
