"""Edges of the model's public API that mutation testing found unchecked: per-point scores against
a loop, the frames-fusion time-block check frame by frame, model selection's arguments and
callback, the parameter helpers and ``Demonstration.local``."""

from __future__ import annotations

import re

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
        "random_state=None, min_evidence=None, reg_mode='absolute', stopping='settled', "
        "min_demonstrations=3.0)"
    )
    assert model.get_params() == {
        "n_components": 4, "reg": 1e-3, "e_step": "paper", "max_iter": 100, "min_iter": 5,
        "tol": 1e-5, "random_state": None, "min_evidence": None, "reg_mode": "absolute",
        "stopping": "settled", "min_demonstrations": 3.0,
    }
    with pytest.raises(
        ValueError,
        match=r"unknown parameter 'k'; valid: n_components, reg, e_step, max_iter, min_iter, tol, "
        r"random_state, min_evidence, reg_mode, stopping, min_demonstrations$",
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


EYE = np.broadcast_to(np.eye(3), (2, 3, 3))
NAN_AT_STEP_4 = np.where(
    np.arange(10)[:, None, None, None] == 4, np.nan, np.broadcast_to(np.eye(3), (10, 2, 3, 3))
)


def _demo(**overrides) -> dict:
    args = dict(data=np.column_stack([np.linspace(0, 1, 10), np.ones((10, 2))]), A=EYE, b=np.zeros((2, 3)))
    return {**args, **overrides}


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        ({"data": np.ones(10)}, "data must have shape (T, d) with d >= 2 (time first), got (10,)"),
        ({"data": np.ones((0, 3))}, "data must have shape (T, d) with d >= 2 (time first), got (0, 3)"),
        ({"data": np.full((10, 3), np.nan)}, "data has a non-finite value at step 0"),
        ({"A": np.eye(3)}, "A must have shape (T, P, d, d) or (P, d, d), got (3, 3)"),
        ({"A": np.broadcast_to(np.eye(4), (2, 4, 4))}, "data has dimension 3 but A acts on 4"),
        ({"b": np.zeros((3, 3))}, "b must have shape (10, 2, 3) or (2, 3), got (10, 3, 3)"),
        ({"b": np.array([[0, 0, 0], [0, np.inf, 0]])},
         "b has a non-finite value at step 0, frame 1, where the frame is observed; give its pose there, "
         "or mark it unobserved (available[0, 1] = False)"),
        ({"A": NAN_AT_STEP_4},
         "A has a non-finite value at step 4, frame 0, where the frame is observed; give its pose there, "
         "or mark it unobserved (available[4, 0] = False)"),
        ({"A": np.stack([np.eye(3), np.zeros((3, 3))])},
         "A is singular (condition number inf) at step 0, frame 1; a frame's A must be invertible "
         "(e.g. a rotation or a scaled reflection)"),
        ({"available": np.zeros((10, 2), bool)},
         "step 0 has no observed frame (10 such steps); at least one frame (e.g. the fixed robot frame) "
         "must be observed at every step"),
        ({"available": np.ones((9, 2), bool)}, "available must have shape (10, 2) or (2,), got (9, 2)"),
        ({"available": np.full((10, 2), 2)}, "available must be boolean (True where a frame is observed)"),
        ({"A": np.zeros((10, 0, 3, 3)), "b": np.zeros((10, 0, 3))},
         "at least one frame is needed, got A of shape (10, 0, 3, 3)"),
    ],
)
def test_demonstration_validation_messages(overrides, message):
    with pytest.raises(ValueError, match=f"^demonstration: {re.escape(message)}$"):
        Demonstration(**_demo(**overrides))


def test_demonstration_accepts_0_1_availability_and_names_itself():
    demo = Demonstration(**_demo(available=np.array([1, 0])))
    assert demo.available.dtype == bool and demo.available.shape == (10, 2)
    assert demo.available[:, 0].all() and not demo.available[:, 1].any()
    with pytest.raises(ValueError, match=r"^demo 3: data has a non-finite"):
        Demonstration(**_demo(data=np.full((10, 3), np.nan)), name="demo 3")


def test_task_parameters_validation_messages():
    with pytest.raises(ValueError, match=re.escape(
        "task parameters: A of shape (2, 3, 3) needs a number of time steps; pass A (T, P, d, d)"
    )):
        TaskParameters(EYE, np.zeros((2, 3)))
    with pytest.raises(ValueError, match=re.escape(
        "task parameters: A must have shape (T, P, d, d) or (P, d, d), got (2, 3, 3, 2)"
    )):
        TaskParameters(np.ones((2, 3, 3, 2)), np.zeros((2, 3)))


@pytest.mark.parametrize(
    ("params", "message"),
    [
        ({"n_components": 0}, "n_components (K) must be >= 1, whole number; 0 is out of range"),
        ({"n_components": True}, "n_components (K) must be a whole number (>= 1, whole number), got True"),
        ({"reg": -1.0}, "reg must be >= 0; -1 is out of range"),
        ({"reg": np.nan}, "reg must be a finite number (>= 0), got nan"),
        ({"reg": True}, "reg must be a number (>= 0), got True"),
        ({"e_step": "magic"}, "e_step must be one of ('paper', 'frames'), got 'magic'"),
        ({"max_iter": 0}, "max_iter must be >= 1, whole number; 0 is out of range"),
        ({"max_iter": None}, "max_iter must be a whole number (>= 1, whole number), got None"),
        ({"min_iter": -1}, "min_iter must be >= 0, whole number; -1 is out of range"),
        ({"min_iter": 1.5}, "min_iter must be a whole number (>= 0, whole number), got 1.5"),
        ({"tol": None}, "tol must be a number (>= 0), got None"),
        ({"tol": -1.0}, "tol must be >= 0; -1 is out of range"),
        ({"n_components": 1000}, "n_components=1000 is more than the 20 data points; use fewer components"),
    ],
)
def test_fit_parameter_messages(params, message):
    with pytest.raises(ValueError, match=f"^{re.escape(message)}$"):
        TPGMM(**params).fit(random_demos(0, n_demos=1, n_steps=20))


def test_fit_and_reproduce_messages():
    from workbench.model.data import stack

    (demo,) = random_demos(0, n_demos=1, n_steps=20)
    for call, message in [
        (lambda: stack([]), "no demonstrations given; pass a non-empty sequence of Demonstration"),
        (lambda: stack([demo, 1]), "item 1 is a int, not a Demonstration"),
        (lambda: TPGMM().reproduce(np.zeros(20), demo.task),
         "this TPGMM is not fitted yet; call fit(demos) first"),
        (lambda: TPGMM(2).fit([Demonstration(np.column_stack([np.zeros(20), demo.data[:, 1:]]), demo.A,
                                             demo.b)]),
         "all time stamps are equal; the time-based initialisation needs a time range"),
    ]:
        with pytest.raises(ValueError, match=f"^{re.escape(message)}$"):
            call()
    model = TPGMM(2).fit([demo])
    for call, message in [
        (lambda: model.reproduce(np.full(20, np.nan), demo.task), "t has a non-finite value"),
        (lambda: model.reproduce(np.zeros(20), demo.task, fusion="x"),
         "fusion must be one of ('components', 'frames'), got 'x'"),
        (lambda: model.reproduce(np.zeros(20), demo.task, covariance="x"),
         "covariance must be one of ('paper', 'moment'), got 'x'"),
        (lambda: model.reproduce(np.zeros(20), "task"), "task must be TaskParameters, got str"),
    ]:
        with pytest.raises(ValueError, match=f"^{re.escape(message)}$"):
            call()
    rep = model.reproduce(demo.data[:, 0], demo)  # a Demonstration reproduces its own frames
    np.testing.assert_array_equal(rep.mean, model.reproduce(demo.data[:, 0], demo.task).mean)
    not_converged = r"^EM did not converge in 6 iterations \(tol=0"
    with pytest.warns(UserWarning, match=not_converged):
        unconverged = TPGMM(2, max_iter=6, min_iter=6, tol=0).fit([demo])
    assert unconverged.n_iter_ == 6 and not unconverged.converged_


def test_em_stopping_rule_edges():
    (demo,) = random_demos(0, n_demos=1, n_steps=20)
    # min_iter=0: the first possible stop is iteration 6, the first with 5 changes to judge
    # (pbdlib's rule needs one previous log-likelihood: iteration 2)
    assert TPGMM(2, min_iter=0, tol=1e9).fit([demo]).n_iter_ == 6
    assert TPGMM(2, min_iter=0, tol=1e9, stopping="pbdlib").fit([demo]).n_iter_ == 2
    # K = 1 converges exactly (LL_2 == LL_3): a change of exactly 0 is not "< tol = 0", so EM goes on
    with pytest.warns(UserWarning, match="EM did not converge in 10 iterations"):
        model = TPGMM(1, min_iter=2, max_iter=10, tol=0).fit([demo])
    assert model.n_iter_ == 10 and model.converged_ is False
    with pytest.warns(UserWarning, match="EM did not converge in 1 iterations"):
        assert TPGMM(2, max_iter=1, min_iter=0).fit([demo]).n_iter_ == 1  # one iteration is allowed


def test_two_points_are_enough_for_one_component():
    """The time bins hold only the first point (t = t_max is in no bin): one point is data."""
    two = Demonstration(np.array([[0.0, 1.0, 2.0], [1.0, 2.0, 3.0]]), np.eye(3)[None], np.zeros((1, 3)))
    model = TPGMM(1).fit([two])
    np.testing.assert_allclose(model.priors_, [1.0])
    assert np.all(np.isfinite(model.covariances_))


def test_reproduction_records_its_availability_and_float_times():
    (demo,) = random_demos(1, n_demos=1, n_steps=20)
    model = TPGMM(2).fit([demo])
    rep = model.reproduce(list(range(20)), demo.task)  # integer times are times in seconds
    assert rep.t.dtype == np.float64
    np.testing.assert_array_equal(rep.available, demo.available)
    assert rep.available is not demo.task.available


def test_frames_far_away_are_refused_without_numpy_warnings():
    import warnings

    demos = random_demos(4, n_demos=2, n_steps=20, missing=False)
    model = TPGMM(n_components=2).fit(demos)
    b = demos[0].b.copy()
    b[:, 1, 1] = 1e160
    far = TaskParameters(demos[0].A, b, demos[0].available)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # an overflow warning would escape as an exception
        with pytest.raises(ValueError, match="too far outside the range of the training data"):
            model.reproduce(demos[0].data[:, 0], far)


def test_a_model_with_a_broken_covariance_names_it():
    """E.g. a hand-edited model file: the reproduction says which covariance is not SPD."""
    (demo,) = random_demos(1, n_demos=1, n_steps=20)
    model = TPGMM(2).fit([demo])
    model.covariances_ = model.covariances_.copy()
    model.covariances_[1, 0] = -np.eye(3)
    with pytest.raises(ValueError, match=r"^a local covariance Z\^Sigma is not positive definite; increase"):
        model.reproduce(demo.data[:, 0], demo.task)


def test_a_time_grid_of_the_wrong_length_is_named_with_the_users_shape():
    (demo,) = random_demos(0, n_demos=1, n_steps=20)
    model = TPGMM(2).fit([demo])
    with pytest.raises(ValueError, match=r"^t must have shape \(20,\) to match the task, got \(19,\)$"):
        model.reproduce(np.zeros(19), demo.task)
