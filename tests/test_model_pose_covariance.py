"""A frame observed with an uncertain origin (issue 23): ``A Sigma A^T + pose_covariance`` in the
products, the importance and the per-frame GMR, against the loop-by-loop reference; no pose
covariance (or a zero one) is the paper, bit for bit."""

from __future__ import annotations

import numpy as np
import pytest
from _problems import random_demos, random_model, stacked

from workbench.model import TaskParameters, reference
from workbench.model.reproduction import reproduce


def _pose_covariances(seed: int, T: int, P: int, d: int = 3) -> np.ndarray:
    """Random position covariances (zero on time), some steps zero."""
    rng = np.random.default_rng(seed + 1000)
    root = rng.normal(size=(T, P, d - 1, d - 1)) * 0.5
    cov = np.zeros((T, P, d, d))
    cov[..., 1:, 1:] = root @ np.swapaxes(root, -1, -2) * (rng.random((T, P, 1, 1)) < 0.6)
    return cov


def _problem(seed: int, time_block: bool = True):
    demos = random_demos(seed, n_demos=1, n_steps=20, n_frames=3, d=3, time_block=time_block)
    _, A, b, available = stacked(demos)
    t = demos[0].data[:, 0]
    priors, means, covs = random_model(seed, n_comp=3)
    pose = _pose_covariances(seed, len(t), 3)
    pose[~available] = 0.0
    return t, A, b, available, priors, means, covs, pose


@pytest.mark.parametrize("covariance", ["paper", "moment"])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_components_fusion_with_pose_covariance_matches_the_reference(seed, covariance):
    t, A, b, available, priors, means, covs, pose = _problem(seed, time_block=seed != 2)
    rep = reproduce(priors, means, covs, t, TaskParameters(A, b, available, pose_covariance=pose),
                    covariance=covariance)
    ref = reference.reproduce(t, A, b, available, priors, means, covs, covariance, pose_covariance=pose)
    for got, want in zip((rep.mean, rep.covariance, rep.weights, rep.importance), ref[:4], strict=True):
        np.testing.assert_allclose(got, want, atol=1e-9)
    np.testing.assert_allclose(rep.log_precision, ref[4], rtol=1e-8)
    plain = reference.reproduce(t, A, b, available, priors, means, covs, covariance)
    assert np.max(np.abs(rep.mean - plain[0])) > 1e-3  # the pose covariance did change something


@pytest.mark.parametrize("seed", [3, 4])
def test_conditioning_on_another_coordinate_with_pose_covariance_matches_the_reference(seed):
    t, A, b, available, priors, means, covs, pose = _problem(seed)
    inputs = np.column_stack([t, np.linspace(-0.5, 0.5, len(t))])
    rep = reproduce(priors, means, covs, inputs, TaskParameters(A, b, available, pose_covariance=pose),
                    input_dims=(0, 1))
    ref = reference.reproduce(inputs, A, b, available, priors, means, covs, input_dims=(0, 1),
                              pose_covariance=pose)
    for got, want in zip((rep.mean, rep.covariance, rep.weights, rep.importance), ref[:4], strict=True):
        np.testing.assert_allclose(got, want, atol=1e-9)


@pytest.mark.parametrize("covariance", ["paper", "moment"])
def test_frames_fusion_with_pose_covariance_matches_the_reference(covariance):
    t, A, b, available, priors, means, covs, pose = _problem(5)
    rep = reproduce(priors, means, covs, t, TaskParameters(A, b, available, pose_covariance=pose),
                    fusion="frames", covariance=covariance, reg=1e-3)
    ref = reference.reproduce_frames_detailed(t, A, b, available, priors, means, covs, 1e-3, covariance,
                                              pose_covariance=pose)
    for got, want in zip((rep.mean, rep.covariance, rep.importance), (ref[0], ref[1], ref[3]), strict=True):
        np.testing.assert_allclose(got, want, atol=1e-9)


@pytest.mark.parametrize("fusion", ["components", "frames"])
def test_no_or_zero_pose_covariance_is_the_paper_bit_for_bit(fusion):
    t, A, b, available, priors, means, covs, _ = _problem(6)
    plain = reproduce(priors, means, covs, t, TaskParameters(A, b, available), fusion=fusion)
    zero = TaskParameters(A, b, available, pose_covariance=np.zeros((len(t), 3, 3, 3)))
    assert zero.pose_covariance is None
    again = reproduce(priors, means, covs, t, zero, fusion=fusion)
    for name in ("mean", "covariance", "weights", "importance", "log_precision"):
        np.testing.assert_array_equal(getattr(again, name), getattr(plain, name))


def test_a_frame_remembered_badly_fades_out_and_one_remembered_well_keeps_its_say():
    """Frame 2 tells nothing about time here (its time variance is huge and uncorrelated), so with
    a huge pose covariance it tells nothing at all: the reproduction is the one without it."""
    t, A, b, available, priors, means, covs, _ = _problem(7)
    covs[2, :, 0, 1:] = covs[2, :, 1:, 0] = 0.0
    covs[2, :, 0, 0] = 1e10
    available = np.ones_like(available)
    seen = reproduce(priors, means, covs, t, TaskParameters(A, b, available))
    hidden_mask = available.copy()
    hidden_mask[:, 2] = False
    hidden = reproduce(priors, means, covs, t, TaskParameters(A, b, hidden_mask))
    for scale, near in ((1e-10, seen), (1e8, hidden)):
        pose = np.zeros((len(t), 3, 3, 3))
        pose[:, 2, 1:, 1:] = scale * np.eye(2)
        rep = reproduce(priors, means, covs, t, TaskParameters(A, b, available, pose_covariance=pose))
        np.testing.assert_allclose(rep.mean, near.mean, atol=1e-6)
        np.testing.assert_allclose(rep.importance[:, :2] / rep.importance[:, :2].sum(1, keepdims=True),
                                   near.importance[:, :2] / near.importance[:, :2].sum(1, keepdims=True),
                                   atol=1e-6)
    assert np.all(rep.importance[:, 2] < 1e-6)


def test_pose_covariance_on_time_is_refused():
    cov = np.zeros((3, 3))
    cov[0, 0] = 0.1
    with pytest.raises(ValueError, match="first row and column"):
        TaskParameters(np.eye(3)[None], np.zeros((1, 3)), n_steps=4, pose_covariance=cov)


# -- training: EM with the frame's origin latent (pose_training) ---------------------------------

def _training_problem(seed: int):
    from workbench.model import Demonstration

    demos = random_demos(seed, n_demos=3, n_steps=60, n_frames=3, d=3, missing=False)
    rng = np.random.default_rng(seed)
    out = []
    for demo in demos:
        pose = np.zeros((demo.n_steps, 3, 3, 3))
        steps = rng.random(demo.n_steps) < 0.5
        root = rng.normal(size=(int(steps.sum()), 2, 2)) * 0.3
        pose[steps, 1, 1:, 1:] = root @ np.swapaxes(root, -1, -2)
        out.append(Demonstration(demo.data, demo.A, demo.b, demo.available, pose_covariance=pose))
    return demos, out


def _loop_em_step(data, A, b, available, pose, priors, means, covs, reg):
    """One EM iteration with the latent origin, loop by loop (e_step="paper"): gamma from the
    products of N(A mu + b, A Sigma A^T + C), then the extreme-deconvolution M-step per frame."""
    from scipy.stats import multivariate_normal

    N, P = available.shape
    K, d = len(priors), data.shape[1]
    log_lik = np.zeros((N, K))
    for n in range(N):
        for i in range(K):
            mu, sigma = reference.step_product(A, b, available, means, covs, n, i, pose)
            log_lik[n, i] = np.log(priors[i]) + multivariate_normal(mu, sigma).logpdf(data[n])
    gamma = np.exp(log_lik - np.logaddexp.reduce(log_lik, axis=1, keepdims=True))
    new_means, new_covs = np.zeros_like(means), np.zeros_like(covs)
    for j in range(P):
        for i in range(K):
            ys, Bs, ws = [], [], []
            for n in range(N):
                if not available[n, j]:
                    continue
                inv = np.linalg.inv(A[n, j])
                x = inv @ (data[n] - b[n, j])
                T = inv @ pose[n, j] @ inv.T
                W = covs[j, i] @ np.linalg.inv(covs[j, i] + T)
                ys.append(means[j, i] + W @ (x - means[j, i]))
                Bs.append(covs[j, i] - W @ covs[j, i])
                ws.append(gamma[n, i])
            ws = np.array(ws) / np.sum(ws)
            mean = sum(w * y for w, y in zip(ws, ys, strict=True))
            cov = sum(w * (np.outer(y - mean, y - mean) + B) for w, y, B in zip(ws, ys, Bs, strict=True))
            new_means[j, i], new_covs[j, i] = mean, cov + reg * np.eye(d)
    return gamma, gamma.mean(0), new_means, new_covs


def test_one_em_iteration_with_estimated_poses_matches_a_loop_re_derivation():
    from workbench.model import TPGMM
    from workbench.model.pose_training import deconvolve
    from workbench.model.tpgmm import TrainingSet, frame_marginals

    _, demos = _training_problem(8)
    data, A, b, available = stacked(demos)
    pose = np.concatenate([demo.pose_covariance for demo in demos])
    priors, means, covs = random_model(8, n_comp=3)
    model = TPGMM(n_components=3, reg=1e-4)  # >= 9 points per component: no widening
    training = TrainingSet.from_demos(demos)
    gamma, _ = model._e_step(training, priors, means, covs)
    _, new_means, new_covs, _ = model._m_step(training, gamma, frame_marginals(training, 1e-4))
    new_means, new_covs = deconvolve(training.pose, training.centred, training.centre, gamma,
                                     (means, covs), (new_means, new_covs), training.available)
    want = _loop_em_step(data, A, b, available, pose, priors, means, covs, 1e-4)
    want_gamma, _, want_means, want_covs = want
    np.testing.assert_allclose(gamma, want_gamma, atol=1e-10)
    np.testing.assert_allclose(new_means, want_means, atol=1e-9)
    np.testing.assert_allclose(new_covs, want_covs, atol=1e-9)


def test_training_without_or_with_zero_pose_covariance_is_the_paper_bit_for_bit():
    import warnings

    from workbench.model import TPGMM, Demonstration

    plain, _ = _training_problem(9)
    zero = [Demonstration(m.data, m.A, m.b, m.available, pose_covariance=np.zeros((m.n_steps, 3, 3, 3)))
            for m in plain]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        one = TPGMM(n_components=3).fit(plain)
        two = TPGMM(n_components=3).fit(zero)
    for name in ("priors_", "means_", "covariances_", "log_likelihood_history_"):
        np.testing.assert_array_equal(getattr(one, name), getattr(two, name))


def test_cross_validation_workers_receive_the_pose_covariance():
    import pickle

    from workbench.model.channels import TrainingData

    _, demos = _training_problem(10)
    back = pickle.loads(pickle.dumps(TrainingData(demos))).demos
    for sent, got in zip(demos, back, strict=True):
        np.testing.assert_array_equal(got.pose_covariance, sent.pose_covariance)


@pytest.mark.parametrize("observed", [True, False])
def test_a_non_finite_pose_covariance_is_refused_also_where_the_frame_is_not_observed(observed):
    available = np.ones((4, 2), dtype=bool)
    available[2, 1] = observed
    cov = np.zeros((4, 2, 3, 3))
    cov[2, 1, 1, 1] = np.nan
    where = "where the frame is observed" if observed else "where the frame is not observed"
    A, b = np.broadcast_to(np.eye(3), (4, 2, 3, 3)), np.zeros((4, 2, 3))
    with pytest.raises(ValueError, match=f"non-finite value at step 2, frame 1, {where}"):
        TaskParameters(A, b, available, pose_covariance=cov)
    from workbench.model import Demonstration

    data = np.c_[np.arange(4.0), np.zeros((4, 2))]
    with pytest.raises(ValueError, match=f"non-finite value at step 2, frame 1, {where}"):
        Demonstration(data, A, b, available, pose_covariance=cov)


def test_frame_precisions_factorised_once_per_run_equal_each_steps_inverse():
    from workbench.model.pose_products import _frame_precisions

    rng = np.random.default_rng(7)
    T, P, K, d = 12, 3, 2, 3
    A = np.broadcast_to(np.eye(d), (T, P, d, d)).copy()
    A[:, 1, 1:, 1:] = [[0.0, -1.0], [1.0, 0.0]]  # frame 1: turned, the same at every step
    A[6:, 2, 1:, 1:] = [[0.6, -0.8], [0.8, 0.6]]  # frame 2: two runs
    C = np.zeros((T, P, d, d))
    C[3:9, 0, 1:, 1:] = np.eye(d - 1) * np.arange(1, 7)[:, None, None] * 0.01  # frame 0: a gap
    L = rng.normal(size=(P, K, d, d))
    covariances = L @ np.swapaxes(L, -1, -2) + np.eye(d)
    expected = np.linalg.inv(A[:, :, None] @ covariances[None] @ np.swapaxes(A, -1, -2)[:, :, None]
                             + C[:, :, None])
    np.testing.assert_allclose(_frame_precisions(A, C, covariances), expected, rtol=1e-10, atol=1e-12)
