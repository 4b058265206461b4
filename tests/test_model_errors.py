"""Bad input gets a clear ValueError, never a NaN or a numpy traceback."""

from __future__ import annotations

import numpy as np
import pytest
from _problems import random_demos

from workbench.model import TPGMM, Demonstration, TaskParameters, select_n_components

EYE = np.broadcast_to(np.eye(3), (2, 3, 3))


def demo(**overrides) -> dict:
    args = dict(data=np.column_stack([np.linspace(0, 1, 10), np.ones((10, 2))]), A=EYE, b=np.zeros((2, 3)))
    args.update(overrides)
    return args


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        ({"data": np.ones(10)}, "data must have shape"),
        ({"data": np.full((10, 3), np.nan)}, "non-finite value at step 0"),
        ({"A": np.eye(3)}, "A must have shape"),
        ({"A": np.broadcast_to(np.eye(4), (2, 4, 4))}, "dimension 3 but A acts on 4"),
        ({"b": np.zeros((3, 3))}, "b must have shape"),
        ({"b": np.array([[0, 0, 0], [0, np.inf, 0]])}, "b has a non-finite value at step 0, frame 1"),
        ({"A": np.stack([np.eye(3), np.zeros((3, 3))])}, "singular .* frame 1"),
        ({"available": np.zeros((10, 2), bool)}, "step 0 has no observed frame"),
        ({"available": np.ones((9, 2), bool)}, "available must have shape"),
        ({"available": np.full((10, 2), 2)}, "available must be boolean"),
    ],
)
def test_demonstration_validation(overrides, message):
    with pytest.raises(ValueError, match=message):
        Demonstration(**demo(**overrides))


def test_singular_A_of_a_hidden_frame_is_allowed():
    A = np.stack([np.eye(3), np.zeros((3, 3))])
    Demonstration(**demo(A=A, available=np.array([True, False])))


def test_task_parameters_need_steps_for_constant_frames():
    with pytest.raises(ValueError, match="needs a number of time steps"):
        TaskParameters(EYE, np.zeros((2, 3)))
    assert TaskParameters(EYE, np.zeros((2, 3)), n_steps=4).A.shape == (4, 2, 3, 3)


@pytest.mark.parametrize(
    ("params", "message"),
    [
        ({"n_components": 0}, r"n_components \(K\) must be >= 1"),
        ({"n_components": 2.5}, "must be a whole number"),
        ({"reg": -1.0}, "reg must be"),
        ({"reg": np.nan}, "reg must be"),
        ({"e_step": "magic"}, "e_step must be one of"),
        ({"max_iter": 0}, "max_iter"),
        ({"max_iter": None}, "max_iter must be a whole number"),
        ({"min_iter": -1}, "min_iter must be >= 0"),
        ({"reg": "a"}, "reg must be a number"),
        ({"tol": None}, "tol must be a number"),
        ({"n_components": 1000}, "more than the .* data points"),
    ],
)
def test_fit_parameter_validation(params, message):
    with pytest.raises(ValueError, match=message):
        TPGMM(**params).fit(random_demos(0, n_demos=1, n_steps=20))


def test_frame_never_observed_in_training_is_refused():
    demos = random_demos(0, n_demos=2, n_steps=20, missing=False)
    hidden = [Demonstration(m.data, m.A, m.b, np.array([True, True, False])) for m in demos]
    with pytest.raises(ValueError, match="frame 2 is never observed"):
        TPGMM(n_components=2).fit(hidden)


def test_mismatched_frame_counts():
    demos = random_demos(0, n_demos=1, n_steps=20, n_frames=3)
    others = random_demos(0, n_demos=1, n_steps=20, n_frames=2)
    with pytest.raises(ValueError, match="disagree on"):
        TPGMM(n_components=2).fit(demos + others)
    model = TPGMM(n_components=2).fit(demos)
    with pytest.raises(ValueError, match="has 2 frames of dimension 3, but the model was trained with 3"):
        model.reproduce(others[0].data[:, 0], others[0].task)


def test_reproduce_validation():
    demos = random_demos(0, n_demos=1, n_steps=20)
    with pytest.raises(ValueError, match="not fitted"):
        TPGMM().reproduce(np.zeros(20), demos[0].task)
    model = TPGMM(n_components=2).fit(demos)
    with pytest.raises(ValueError, match=r"t must have shape \(20,\)"):
        model.reproduce(np.zeros(19), demos[0].task)
    with pytest.raises(ValueError, match="non-finite"):
        model.reproduce(np.full(20, np.nan), demos[0].task)
    with pytest.raises(ValueError, match="fusion must be"):
        model.reproduce(np.zeros(20), demos[0].task, fusion="nope")
    with pytest.raises(ValueError, match="covariance must be"):
        model.reproduce(np.zeros(20), demos[0].task, covariance="nope")
    with pytest.raises(ValueError, match="TaskParameters"):
        model.reproduce(np.zeros(20), "task")


def test_degenerate_data_with_zero_reg_says_to_raise_reg():
    data = np.column_stack([np.linspace(0, 1, 20), np.zeros((20, 2))])  # outputs constant
    constant = Demonstration(data, np.eye(3)[None], np.zeros((1, 3)))
    no_reg = r"local coordinate \d has no regularisation \(reg = 0\); use a reg > 0"
    with pytest.raises(ValueError, match=no_reg):
        TPGMM(n_components=2, reg=0.0).fit([constant])
    model = TPGMM(n_components=2, reg=1e-6).fit([constant])
    assert np.all(np.isfinite(model.reproduce(data[:, 0], constant.task).mean))


@pytest.mark.filterwarnings("ignore::workbench.model.ExtrapolationWarning")  # t up to 1e6, on purpose
def test_far_away_points_do_not_underflow_to_nan():
    """Likelihoods of 1e-300 and below: the log domain keeps gamma and the reproduction finite."""
    demos = random_demos(1, n_demos=2, n_steps=30)
    model = TPGMM(n_components=3).fit(demos)
    far = Demonstration(demos[0].data * 1e3, demos[0].A, demos[0].b, demos[0].available)
    assert np.isfinite(model.score(far))
    rep = model.reproduce(far.data[:, 0] * 1e3, far.task)
    assert np.all(np.isfinite(rep.mean)) and np.all(np.isfinite(rep.weights))
    np.testing.assert_allclose(rep.weights.sum(1), 1.0)


def test_select_n_components_reports_bic_per_k():
    demos = random_demos(2, n_demos=3, n_steps=30)
    selection = select_n_components(demos, range(1, 5), reg=1e-3)
    assert selection.k == [1, 2, 3, 4]
    assert len(selection.bic) == 4 and all(np.isfinite(selection.bic))
    assert selection.best_model.n_components == selection.best_k
    with pytest.raises(ValueError, match="k_range is empty"):
        select_n_components(demos, [])


def test_get_set_params_round_trip():
    model = TPGMM(n_components=4, reg=1e-3, e_step="frames")
    clone = TPGMM(**model.get_params())
    assert clone.get_params() == model.get_params()
    assert model.set_params(n_components=5) is model and model.n_components == 5
    with pytest.raises(ValueError, match="unknown parameter"):
        model.set_params(k=3)


def test_min_iter_zero_runs_em():
    model = TPGMM(n_components=2, min_iter=0).fit(random_demos(0, n_demos=2, n_steps=20))
    assert model.n_iter_ >= 2 and model.converged_


def test_frames_fusion_refuses_frames_that_transform_time():
    demos = random_demos(3, n_demos=1, n_steps=20, time_block=False)
    model = TPGMM(n_components=2).fit(demos)
    with pytest.raises(ValueError, match='fusion="frames" needs frames that do not transform time'):
        model.reproduce(demos[0].data[:, 0], demos[0].task, fusion="frames")
    assert np.all(np.isfinite(model.reproduce(demos[0].data[:, 0], demos[0].task).mean))


def test_frames_absurdly_far_from_the_training_data_are_refused_not_nan():
    demos = random_demos(4, n_demos=2, n_steps=20, missing=False)
    model = TPGMM(n_components=2).fit(demos)
    task = demos[0].task
    b = task.b.copy()
    b[:, 1, 1] = 1e160  # one frame absurdly far away
    far = TaskParameters(task.A, b, task.available)
    with pytest.raises(ValueError, match="too far outside the range of the training data"):
        model.reproduce(demos[0].data[:, 0], far)
