"""The reproduction's fast paths (a drag reproduces at every pointer move) against the loop-by-loop
reference and against the general path they stand in for.

- eq 8's log-determinants from the model's own conditionals given time and ``log |det M|`` of the
  frames (``frame_covariances.frame_logdets_given_time``), without eq 9 per step;
- GMR on time for few runs of equal frames with 2-d arrays (``conditioning.gmr_on_time``);
- one group for constant frames seen throughout, log-determinants by symmetric elimination, the
  shortcut of ``logsumexp`` where every slice has a finite peak.

Static frames (one group), frames unseen for a while (several groups) and tracked ones (a group
per step); rigid and scaled frames; with and without evidence shares; paper and moment covariances.
"""

from __future__ import annotations

import numpy as np
import pytest
from _problems import random_frames, random_model
from scipy.special import logsumexp as scipy_logsumexp

from workbench.model import TPGMM, TaskParameters, frame_covariances, reference, reproduction
from workbench.model.batched import spd_logdets_entries
from workbench.model.conditioning import Conditioner, Split, gmr_on_time, mix
from workbench.model.gaussian import CovarianceError, logsumexp, normalize_rows
from workbench.model.products import FrameGroups
from workbench.model.reproduction import reproduce

P, K, D, T = 3, 4, 4, 30
FIELDS = ("mean", "covariance", "weights", "importance", "log_precision")


def _task(kind: str, scaled: bool, seed: int = 0) -> TaskParameters:
    """Frames of one reproduction: ``static`` (one set, every frame seen), ``partly`` (one set,
    frames unseen for a while: several groups) or ``tracked`` (a new pose at every step)."""
    rng = np.random.default_rng(seed)
    A, b = random_frames(rng, P, D)
    if not scaled:  # rotations only: rigid frames, inverted by their transpose
        for j in range(1, P):
            q, _ = np.linalg.qr(A[j, 1:, 1:])
            A[j, 1:, 1:] = q
    available = np.ones((T, P), dtype=bool)
    if kind == "static":
        return TaskParameters(A, b, available, n_steps=T)
    if kind == "partly":
        available[T // 3 : 2 * T // 3, 1] = False
        available[3 * T // 4 :, 2] = False
        return TaskParameters(A, b, available, n_steps=T)
    turn = np.broadcast_to(np.eye(D), (T, P, D, D)).copy()
    angle = 0.02 * rng.normal(size=(T, P))
    turn[..., 1, 1], turn[..., 1, 2] = np.cos(angle), -np.sin(angle)
    turn[..., 2, 1], turn[..., 2, 2] = np.sin(angle), np.cos(angle)
    b_steps = b + 0.01 * rng.normal(size=(T, P, D)) * [0, 1, 1, 1]
    available[rng.random((T, P)) < 0.2] = False
    available[:, 0] = True
    return TaskParameters(turn @ A, b_steps, available)


def _model(seed: int = 3):
    priors, means, covs = random_model(seed, P, K, D)
    means[..., 0] = np.linspace(0.1, 0.9, K)  # components along time, as a fitted model's
    return priors, means, covs


def _general_path(monkeypatch) -> None:
    """Switch the fast paths off: eq 9 per step and the ``Conditioner`` (what ran before them)."""
    monkeypatch.setattr(reproduction, "frame_importance_given_time", lambda *args: None)
    monkeypatch.setattr(reproduction, "FEW_PRODUCTS", -1)


@pytest.mark.parametrize("kind", ["static", "partly", "tracked"])
@pytest.mark.parametrize("scaled", [False, True], ids=["rigid", "scaled"])
@pytest.mark.parametrize("covariance", ["paper", "moment"])
@pytest.mark.parametrize("with_share", [False, True], ids=["plenty", "shares"])
def test_the_fast_paths_match_the_loop_reference(kind, scaled, covariance, with_share):
    priors, means, covs = _model()
    task = _task(kind, scaled)
    t = np.linspace(0.0, 1.0, T)
    share = np.random.default_rng(4).uniform(0.05, 1.0, (P, K)) if with_share else None
    rep = reproduce(priors, means, covs, t, task, covariance=covariance, share=share)
    want = reference.reproduce(t, task.A, task.b, task.available, priors, means, covs, covariance,
                               share=share)
    for name, expected in zip(FIELDS, want, strict=True):
        np.testing.assert_allclose(getattr(rep, name), expected, rtol=1e-9, atol=1e-10, err_msg=name)


@pytest.mark.parametrize("kind", ["static", "partly", "tracked"])
@pytest.mark.parametrize("scaled", [False, True], ids=["rigid", "scaled"])
@pytest.mark.parametrize("covariance", ["paper", "moment"])
def test_the_fast_paths_agree_with_the_general_path_to_rounding(kind, scaled, covariance, monkeypatch):
    priors, means, covs = _model(5)
    task = _task(kind, scaled, seed=1)
    t = np.linspace(-0.1, 1.2, T)  # beyond the range at both ends: the input density is read too
    share = np.random.default_rng(6).uniform(0.05, 1.0, (P, K))
    kwargs = {"covariance": covariance, "share": share, "input_range": np.array([[0.0], [1.0]])}
    fast = reproduce(priors, means, covs, t, task, **kwargs)
    _general_path(monkeypatch)
    general = reproduce(priors, means, covs, t, task, **kwargs)
    for name in (*FIELDS, "extrapolated"):
        np.testing.assert_allclose(getattr(fast, name), getattr(general, name), rtol=1e-12, atol=1e-300,
                                   err_msg=name)


def test_gmr_on_time_is_the_conditioners_gmr():
    """Against ``Conditioner.of``, ``take``, ``log_marginal``, ``mean`` and ``mix`` (with three
    groups gathered to the steps, and one broadcast over them)."""
    rng = np.random.default_rng(8)
    root = rng.normal(size=(3, K, 5, 5))
    cov = root @ np.swapaxes(root, -1, -2) + 0.1 * np.eye(5)
    mean = rng.normal(size=(3, K, 5))
    log_prior = np.log(rng.dirichlet(np.ones(K)))
    t = rng.normal(size=(T, 1))
    for index in (np.repeat([0, 1, 2], T // 3), np.zeros(T, dtype=int)):
        groups = mean[: index.max() + 1], cov[: index.max() + 1]
        for covariance in ("paper", "moment"):
            phi, log_norm, out_mean, out_cov, density = gmr_on_time(*groups, index, t, log_prior,
                                                                    covariance, "x")
            conditioner = Conditioner.of(*groups, Split.of((0,), 5), "x")
            if index.max() > 0:
                conditioner = conditioner.take(index)
            log_joint = log_prior + conditioner.log_marginal(t[:, None, :])
            want_norm = scipy_logsumexp(log_joint, axis=-1)
            want_phi = np.exp(log_joint - want_norm[:, None])
            want_mean, want_cov = mix(want_phi, conditioner.mean(t[:, None, :]), conditioner.cond_cov,
                                      covariance)
            for got, want in ((phi, want_phi), (log_norm, want_norm), (out_mean, want_mean),
                              (out_cov, want_cov), (density(t + 0.5),
                              scipy_logsumexp(log_prior + conditioner.log_marginal(t[:, None] + 0.5), -1))):
                np.testing.assert_allclose(got, want, rtol=1e-13, atol=1e-15)


def test_frame_log_determinants_are_those_of_eq_9_per_step():
    """``log |M (sum_i w_i C_ij) M^T|`` against ``slogdet`` of eq 9 as the general path forms it,
    with per-frame weights and scaled frames (``log |det M|`` not 0)."""
    priors, means, covs = _model(7)
    task = _task("tracked", scaled=True, seed=2)
    groups = FrameGroups.from_frames(task.A, task.b, task.available)
    assert not groups.rigid.all()
    rng = np.random.default_rng(9)
    weights = rng.dirichlet(np.ones(K), size=(T, P))
    out_root = rng.normal(size=(T, D - 1, D - 1))
    out_cov = out_root @ np.swapaxes(out_root, -1, -2) + 0.1 * np.eye(D - 1)
    frames, gmr = frame_covariances.frame_logdets_given_time(groups, covs, weights, out_cov)
    per_step = frame_covariances.weighted_frame_covariances(groups, covs, weights)
    np.testing.assert_allclose(frames, np.linalg.slogdet(per_step)[1], rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(gmr, np.linalg.slogdet(out_cov)[1], rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(groups.log_abs_det, np.linalg.slogdet(groups.A)[1], atol=1e-13)


@pytest.mark.parametrize("scale", [1.0, 1e-110], ids=["determinants", "logarithms"])
def test_importance_from_the_determinants_is_the_softmax_of_their_logarithms(scale):
    """Eq 8 straight from ``|Sigma_{n,j}|^-1`` against the softmax of ``-log |Sigma_{n,j}|`` over the
    observed frames; covariances scaled by 1e-110 (determinants below ``DET_RANGE``) take the
    logarithms."""
    priors, means, covs = _model(18)
    covs = covs * scale
    task = _task("partly", scaled=True, seed=3)
    groups = FrameGroups.from_frames(task.A, task.b, task.available)
    rng = np.random.default_rng(19)
    weights = rng.dirichlet(np.ones(K), size=T)
    out_cov = scale * np.broadcast_to(np.eye(D - 1), (T, D - 1, D - 1))
    importance, gmr = frame_covariances.frame_importance_given_time(groups, covs, weights, out_cov,
                                                                   task.available)
    logdets, want_gmr = frame_covariances.frame_logdets_given_time(groups, covs, weights, out_cov)
    scores = np.where(task.available, -logdets, -np.inf)
    want = np.exp(scores - scipy_logsumexp(scores, axis=1, keepdims=True))
    np.testing.assert_allclose(importance, want, rtol=1e-12, atol=1e-300)
    assert np.all(importance[~task.available] == 0.0)
    np.testing.assert_allclose(gmr, want_gmr, rtol=1e-13)


def test_frames_that_transform_time_or_a_bad_covariance_take_the_general_path():
    priors, means, covs = _model(11)
    rng = np.random.default_rng(12)
    A, b = random_frames(rng, P, D, time_block=False)
    task = TaskParameters(A, b, np.ones((T, P), dtype=bool), n_steps=T)
    mixing = FrameGroups.from_frames(task.A, task.b, task.available)
    weights = rng.dirichlet(np.ones(K), size=T)
    out_cov = np.broadcast_to(np.eye(D - 1), (T, D - 1, D - 1)).copy()
    assert frame_covariances.frame_logdets_given_time(mixing, covs, weights, out_cov) is None
    t = np.linspace(0.0, 1.0, T)
    rep = reproduce(priors, means, covs, t, task)
    want = reference.reproduce(t, task.A, task.b, task.available, priors, means, covs)
    np.testing.assert_allclose(rep.importance, want[3], rtol=1e-9, atol=1e-10)

    static = _task("static", scaled=False)
    groups = FrameGroups.from_frames(static.A, static.b, static.available)
    assert frame_covariances.frame_logdets_given_time(groups, covs, weights, out_cov) is not None
    out_cov[7] = np.diag([1.0, -1.0, 1.0])  # not positive definite: the general path names it
    assert frame_covariances.frame_logdets_given_time(groups, covs, weights, out_cov) is None
    with pytest.raises(CovarianceError, match="GMR covariance at step 7 is not positive definite"):
        reproduction._component_importance(
            _problem(priors, means, covs), static, Split.of((0,), D), groups, weights, out_cov
        )
    out_cov[7] = np.nan  # not finite: NaN there (reproduce refuses it with its own message)
    assert frame_covariances.frame_logdets_given_time(groups, covs, weights, out_cov) is None


def _problem(priors, means, covs):
    return reproduction.GMRProblem(priors, means, covs, np.zeros((P, D)))


def test_log_determinants_by_elimination_match_slogdet_and_refuse_what_is_not_spd():
    rng = np.random.default_rng(13)
    root = rng.normal(size=(200, 4, 4))
    stack = root @ np.swapaxes(root, -1, -2) + 1e-3 * np.eye(4)
    for scale in (1.0, 1e-120, 1e150):  # the product of the pivots under- or overflows at the ends
        got = spd_logdets_entries(np.ascontiguousarray((scale * stack).transpose(1, 2, 0)))
        np.testing.assert_allclose(got, np.linalg.slogdet(scale * stack)[1], rtol=1e-12, atol=1e-12)
    for bad in (np.diag([1.0, 1.0, -1e-9, 1.0]), np.diag([-1.0, -1.0, 1.0, 1.0]), np.full((4, 4), np.nan),
                np.diag([1.0, np.inf, 1.0, 1.0])):
        broken = stack.copy()
        broken[57] = bad
        assert spd_logdets_entries(broken.transpose(1, 2, 0)) is None


def test_logsumexp_with_and_without_a_finite_peak_in_every_slice():
    rng = np.random.default_rng(14)
    values = rng.normal(size=(6, 5)) * 300
    np.testing.assert_allclose(logsumexp(values, axis=-1), scipy_logsumexp(values, axis=-1), rtol=1e-14)
    np.testing.assert_allclose(logsumexp(values, axis=0, keepdims=True),
                               scipy_logsumexp(values, axis=0, keepdims=True), rtol=1e-14)
    values[2] = -np.inf
    values[4, 1] = -np.inf
    got = logsumexp(values, axis=-1)
    assert got[2] == -np.inf
    np.testing.assert_allclose(np.delete(got, 2), np.delete(scipy_logsumexp(values, axis=-1), 2), rtol=1e-14)


def test_constant_frames_seen_throughout_are_one_group_as_their_full_copy_is():
    task = _task("static", scaled=True)
    one = FrameGroups.from_frames(task.A, task.b, task.available)
    full = FrameGroups.from_frames(np.array(task.A), np.array(task.b), task.available)
    assert one.n_groups == full.n_groups == 1
    for name in ("A", "b", "available", "index", "extended_inverse", "rigid", "log_abs_det"):
        np.testing.assert_array_equal(getattr(one, name), getattr(full, name))
    one.A.flags.writeable = True  # a private copy, not a view of the task's read-only frames


def test_a_model_keeps_what_its_covariances_give_only_while_they_stay_the_same():
    """The local precisions and the conditionals given time are kept between reproductions; a
    refit, an assigned or an in-place edited ``covariances_`` gives what a model that never kept
    them gives (eq 8's importance reads the conditionals, the GMR covariance the precisions)."""
    priors, means, covs = _model(15)
    task, t = _task("partly", scaled=True), np.linspace(0.0, 1.0, T)

    def fresh(covariances) -> TPGMM:
        model = TPGMM(n_components=K)
        model.priors_, model.means_, model.covariances_ = priors, means, np.array(covariances)
        model.n_frames_, model.n_features_ = P, D
        return model

    model = fresh(covs)
    first = model.reproduce(t, task)
    assert "_local_precision_cache" in model.__dict__
    widened = covs.copy()
    widened[1] = widened[1] * np.linspace(1.0, 3.0, D)[:, None] * np.linspace(1.0, 3.0, D)
    for change in ("in place", "assigned"):
        if change == "in place":
            model.covariances_[...] = widened
        else:
            model.covariances_ = widened.copy()
        got, want = model.reproduce(t, task), fresh(widened).reproduce(t, task)
        for name in FIELDS:
            np.testing.assert_array_equal(getattr(got, name), getattr(want, name), err_msg=name)
        assert not np.allclose(got.importance, first.importance)
        model.covariances_ = covs.copy()
        np.testing.assert_array_equal(model.reproduce(t, task).importance, first.importance)


def test_a_model_pickled_with_the_earlier_cache_of_precisions_alone_reproduces():
    priors, means, covs = _model(16)
    model = TPGMM(n_components=K)
    model.priors_, model.means_, model.covariances_ = priors, means, covs
    model.n_frames_, model.n_features_ = P, D
    task, t = _task("static", scaled=False), np.linspace(0.0, 1.0, T)
    want = model.reproduce(t, task)
    model._local_precision_cache = model._local_precision_cache[:2]  # (covariances, precisions)
    got = model.reproduce(t, task)
    for name in FIELDS:
        np.testing.assert_array_equal(getattr(got, name), getattr(want, name), err_msg=name)


def test_weights_normalised_row_by_row_are_softmax_over_the_first_axis():
    rng = np.random.default_rng(17)
    values = rng.normal(size=(6, 40)) * 400 - 300  # some arguments of exp far below its range
    weights, log_norm = normalize_rows(values)
    np.testing.assert_allclose(log_norm, scipy_logsumexp(values, axis=0), rtol=1e-14)
    want = np.exp(values - scipy_logsumexp(values, axis=0))
    np.testing.assert_allclose(weights, want, rtol=1e-12, atol=1e-300)
    assert np.all(weights[values - values.max(0) < -746.0] == 0.0)
    values[:, 3] = -np.inf  # a column with no weight at all
    weights, log_norm = normalize_rows(values)
    assert log_norm[3] == -np.inf and np.isnan(weights[:, 3]).all()
    np.testing.assert_allclose(np.delete(weights, 3, axis=1), np.delete(want, 3, axis=1), rtol=1e-12,
                               atol=1e-300)


def test_a_kept_split_is_the_validated_one_and_bad_input_dims_are_still_refused():
    assert Split.of((0,), 5) == Split.of([0], 5) == Split.of(np.array([0]), 5) == Split((0,), (1, 2, 3, 4))
    assert Split.of((np.int64(2), 0), 4) == Split((2, 0), (1, 3))
    for bad, message in ((((0, 0), 5), "distinct"), (((5,), 5), "distinct"), (((0, 1, 2), 3), "no output"),
                         ((([0],), 5), "sequence of coordinate indices"), ((("a",), 5), "sequence")):
        with pytest.raises(ValueError, match=message):
            Split.of(*bad)
