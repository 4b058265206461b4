"""Conformance with the authors' lab code (pbdlib-matlab) on its Data02 demonstrations.

The expected values come from ``_pbdlib_port``, a line-by-line numpy port of pbdlib-matlab's
``init_tensorGMM_timeBased`` + ``EM_tensorGMM`` + ``demo_TPGMR01`` that reads the ``.mat`` files
itself; the port is first checked against the numbers pbdlib's own run prints (6 iterations, the
three priors), then the workbench is checked against the port: the fitted Gaussians, the
log-likelihood of every iteration, and the demo_TPGMR01 reproductions of the four training
situations and of taskParams.mat's four new ones (``fusion="frames"``, ``covariance="moment"``).
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from _pbdlib import pbdlib_file
from _pbdlib_port import (
    PbdlibModel,
    demo_tpgmr01,
    em_tensor_gmm,
    init_tensor_gmm_time_based,
    load_samples,
    load_task_params,
    observations,
)
from _pbdlib_port import reproduce as pbdlib_reproduce

from workbench.cli import main
from workbench.io import load_pbdlib_mat, load_pbdlib_task_params
from workbench.model import TPGMM, ConvergenceWarning, Demonstration, TaskParameters

PBDLIB_PRIORS = [0.395113, 0.260413, 0.344474]  # EM_tensorGMM.m, K=3, after 6 iterations


@pytest.fixture(scope="module")
def data02() -> list[Demonstration]:
    return load_pbdlib_mat(pbdlib_file("Data02.mat"), time_scale=0.1)


@pytest.fixture(scope="module")
def port():
    return demo_tpgmr01(pbdlib_file("Data02.mat"))


@pytest.fixture(scope="module")
def model(data02) -> TPGMM:
    """pbdlib's settings and its stopping rule (``stopping="pbdlib"``): its run, iteration for
    iteration. It stops at iteration 6 on a drop of 7.6e-4, before the log-likelihood settled."""
    with pytest.warns(ConvergenceWarning, match=r"pbdlib's rule .* at iteration 6 before"):
        return TPGMM(n_components=3, reg=1e-4, e_step="frames", stopping="pbdlib").fit(data02)


def test_the_port_reproduces_pbdlibs_own_run(port):
    """What pbdlib-matlab prints for this demo: EM converges after 6 iterations, these priors."""
    assert port.model.nbIter == 6
    np.testing.assert_allclose(port.model.Priors, PBDLIB_PRIORS, atol=1e-6)


def test_em_tensor_gmm_stops_like_pbdlib(model):
    """pbdlib calls iteration 6 converged; the log-likelihood still moves there (LL_6 - LL_5 =
    -7.6e-4, 76 x tol), so ``converged_`` says it had not settled."""
    assert model.n_iter_ == 6
    assert not model.converged_
    np.testing.assert_allclose(model.priors_, PBDLIB_PRIORS, atol=1e-5)
    assert np.diff(model.log_likelihood_history_)[-1] == pytest.approx(-7.6e-4, abs=1e-5)


def test_the_settled_fit_is_pbdlibs_em_run_to_its_fixed_point(data02):
    """The default rule runs pbdlib's EM iteration further, to where it settles: the port, made
    to run exactly as many iterations (its own loop, its own arithmetic), ends at the same
    parameters; and those are the fixed point (300 iterations of the port move the priors by
    less than 1e-6). pbdlib's 6-iteration priors are 3e-4 away from it (notes/MODEL.md)."""
    settled = TPGMM(n_components=3, reg=1e-4, e_step="frames").fit(data02)
    assert settled.converged_ and settled.n_iter_ > 6
    samples = load_samples(pbdlib_file("Data02.mat"))

    def port_run(n_iter: int) -> PbdlibModel:
        # pbdlib's loop stops at nbMaxSteps - 1 when its LL rule never fires (maxDiffLL = -inf)
        pbd = PbdlibModel(
            3, 2, 3, params_nbMinSteps=1, params_nbMaxSteps=n_iter + 1, params_maxDiffLL=-np.inf
        )
        data = observations([dict(s, Data0=s["Data0"].copy()) for s in samples], pbd)
        return em_tensor_gmm(data, init_tensor_gmm_time_based(data, pbd))

    same = port_run(settled.n_iter_)
    assert same.nbIter == settled.n_iter_
    np.testing.assert_allclose(settled.log_likelihood_history_, same.LL, rtol=1e-10)
    np.testing.assert_allclose(settled.priors_, same.Priors, rtol=1e-9)
    np.testing.assert_allclose(settled.means_, same.Mu.transpose(1, 2, 0), rtol=1e-8, atol=1e-10)
    np.testing.assert_allclose(settled.covariances_, same.Sigma.transpose(2, 3, 0, 1), rtol=1e-8, atol=1e-11)
    fixed_point = port_run(300)
    np.testing.assert_allclose(settled.priors_, fixed_point.Priors, atol=1e-6)
    np.testing.assert_allclose(settled.means_, fixed_point.Mu.transpose(1, 2, 0), atol=1e-5)
    assert np.abs(settled.priors_ - PBDLIB_PRIORS).max() > 1e-4  # pbdlib stopped short of it


def test_data02_is_read_as_pbdlib_reads_it(data02):
    samples = load_samples(pbdlib_file("Data02.mat"))
    assert len(data02) == len(samples) == 4
    for demo, sample in zip(data02, samples, strict=True):
        expected = sample["Data0"].T.copy()
        expected[:, 0] *= 0.1
        np.testing.assert_array_equal(demo.data, expected)
        for m, p in enumerate(sample["p"]):
            np.testing.assert_array_equal(demo.A[:, m], np.broadcast_to(p["A"], (200, 3, 3)))
            np.testing.assert_array_equal(demo.b[:, m], np.broadcast_to(p["b"] * [0.1, 1, 1], (200, 3)))
        assert demo.available.all()


def test_fitted_gaussians_and_log_likelihood_history_match_pbdlib(model, port):
    pbd = port.model
    np.testing.assert_allclose(model.priors_, pbd.Priors, rtol=1e-9)
    np.testing.assert_allclose(model.means_, pbd.Mu.transpose(1, 2, 0), rtol=1e-8, atol=1e-10)
    np.testing.assert_allclose(
        model.covariances_, pbd.Sigma.transpose(2, 3, 0, 1), rtol=1e-8, atol=1e-11
    )
    np.testing.assert_allclose(model.log_likelihood_history_, pbd.LL, rtol=1e-10)


def test_first_em_iteration_matches_pbdlib(data02):
    """One iteration: the initialisation (through LL_1, computed from it) and one M-step."""
    pbd = PbdlibModel(nbStates=3, nbFrames=2, nbVar=3, params_nbMaxSteps=1)
    data = observations(load_samples(pbdlib_file("Data02.mat")), pbd)
    pbd = em_tensor_gmm(data, init_tensor_gmm_time_based(data, pbd))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # one iteration does not converge, as asked
        model = TPGMM(n_components=3, reg=1e-4, e_step="frames", max_iter=1, min_iter=0).fit(data02)
    np.testing.assert_allclose(model.log_likelihood_history_, pbd.LL, rtol=1e-12)
    np.testing.assert_allclose(model.priors_, pbd.Priors, rtol=1e-12)
    np.testing.assert_allclose(model.means_, pbd.Mu.transpose(1, 2, 0), rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(model.covariances_, pbd.Sigma.transpose(2, 3, 0, 1), rtol=1e-10, atol=1e-13)


def _check_reproduction(rep, expected_data, expected_sigma) -> None:
    np.testing.assert_allclose(rep.mean, expected_data.T, rtol=1e-8, atol=1e-10)
    np.testing.assert_allclose(rep.covariance, expected_sigma.transpose(2, 0, 1), rtol=1e-7, atol=1e-12)


def test_demo_tpgmr01_reproductions_of_the_training_situations(model, port, data02):
    t = port.data_in
    for demo, sample in zip(data02, port.samples, strict=True):
        rep = model.reproduce(t, TaskParameters(demo.A, demo.b), fusion="frames", covariance="moment")
        _check_reproduction(rep, *pbdlib_reproduce(port.mu_gmr, port.sigma_gmr, sample["p"]))


def test_demo_tpgmr01_reproductions_of_the_new_situations(model, port):
    t = port.data_in
    path = pbdlib_file("taskParams.mat")
    situations = load_task_params(path)
    tasks = load_pbdlib_task_params(path, t, time_scale=0.1)
    assert len(tasks) == len(situations) == 4
    for task, p in zip(tasks, situations, strict=True):
        rep = model.reproduce(t, task, fusion="frames", covariance="moment")
        _check_reproduction(rep, *pbdlib_reproduce(port.mu_gmr, port.sigma_gmr, p))


def test_cli_fit_and_reproduce_with_task_params_gives_pbdlibs_values(tmp_path, capsys, port):
    data02, task_params = pbdlib_file("Data02.mat"), pbdlib_file("taskParams.mat")
    model_path, out = tmp_path / "pbd.npz", tmp_path / "rep.npz"
    argv = ["fit", str(data02), "-k", "3", "--e-step", "frames", "--time-scale", "0.1",
            "--stopping", "pbdlib", "--out", str(model_path)]
    assert main(argv) == 0
    argv = ["reproduce", str(model_path), "--task-params", str(task_params), "--situation", "2",
            "--fusion", "frames", "--covariance", "moment", "--out", str(out)]
    assert main(argv) == 0
    capsys.readouterr()
    with np.load(out) as npz:
        t, mean, covariance = npz["t"], npz["mean"], npz["covariance"]
    np.testing.assert_allclose(t, port.data_in, rtol=1e-12, atol=1e-15)
    expected_data, expected_sigma = pbdlib_reproduce(
        port.mu_gmr, port.sigma_gmr, load_task_params(task_params)[2]
    )
    np.testing.assert_allclose(mean, expected_data.T, rtol=1e-8, atol=1e-10)
    np.testing.assert_allclose(covariance, expected_sigma.transpose(2, 0, 1), rtol=1e-7, atol=1e-12)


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
