"""The fast paths of the products and the E-step against the loop-by-loop reference.

Tracked frames (a little noise at every step), flickering availability (steps where only one frame
is observed, not always the same one) and a stretch of equal frames (the grouped path), split in
chunks that cut runs of equal frames. Equality at 1e-10, never timing.
"""

from __future__ import annotations

import numpy as np
import pytest
from _problems import random_frames, random_model, stacked

from workbench.cli import main
from workbench.commands import model as model_command
from workbench.model import TPGMM, Demonstration, TaskParameters, frame_covariances, products, reference
from workbench.model import chunks as chunks_module
from workbench.model.batched import (
    cholesky_entries,
    logdet_entries,
    quadratic_lower,
    solve_lower,
    solve_upper_transposed,
)
from workbench.model.gaussian import CovarianceError
from workbench.model.products import (
    FrameGroups,
    LocalPrecisions,
    component_moments,
    component_products,
    log_product_densities,
)
from workbench.model.tpgmm import TrainingSet

N_FRAMES, DIM = 3, 3


def tracked_frames(rng: np.random.Generator, n_steps: int):
    """Per-step frames ``A (T, P, d, d)``, ``b (T, P, d)`` and flickering ``available (T, P)``.

    Steps 10..19 share one configuration (a run of equal frames); steps 3, 7, 25, 31 see only one
    frame (frame 1, 2, 0, 2).
    """
    A0, b0 = random_frames(rng, N_FRAMES, DIM)
    A = np.repeat(A0[None], n_steps, axis=0)
    b = np.repeat(b0[None], n_steps, axis=0)
    A[:, 1:, 1:, 1:] += 0.05 * rng.normal(size=(n_steps, N_FRAMES - 1, DIM - 1, DIM - 1))
    b[:, 1:, 1:] += 0.05 * rng.normal(size=(n_steps, N_FRAMES - 1, DIM - 1))
    available = rng.random((n_steps, N_FRAMES)) > 0.3
    available[~available.any(1), 0] = True
    A[10:20], b[10:20], available[10:20] = A[10], b[10], available[10]
    for step, frame in ((3, 1), (7, 2), (25, 0), (31, 2)):
        available[step] = False
        available[step, frame] = True
    return A, b, available


def tracked_demos(seed: int, n_demos: int = 2, n_steps: int = 40) -> list[Demonstration]:
    rng = np.random.default_rng(seed)
    t = np.linspace(0.0, 1.0, n_steps)
    demos = []
    for _ in range(n_demos):
        A, b, available = tracked_frames(rng, n_steps)
        curve = np.sin(2.5 * t[:, None] + rng.uniform(0, np.pi, size=DIM - 1)) + 0.3 * b[0, -1, 1:]
        data = np.column_stack([t, curve + 0.05 * rng.normal(size=(n_steps, DIM - 1))])
        demos.append(Demonstration(data, A, b, available))
    return demos


@pytest.fixture
def small_chunks(monkeypatch):
    """Chunks of 7 points, so that chunk borders cut runs of equal frames."""
    monkeypatch.setattr(chunks_module, "CHUNK_BYTES", 1)
    monkeypatch.setattr(chunks_module, "MIN_POINTS", 7)


@pytest.mark.parametrize("seed", [0, 1])
def test_products_of_tracked_frames_match_the_reference_at_every_step(seed):
    demos = tracked_demos(seed)
    data, A, b, available = stacked(demos)
    _, means, covs = random_model(seed + 10, N_FRAMES, 4, DIM)
    groups = FrameGroups.from_frames(A, b, available)
    assert groups.n_groups < len(data)  # the run of equal frames is one group
    mean, precision, logdet = component_products(groups, means, covs)
    for n in range(0, len(data), 3):
        for i in range(4):
            mu, sigma = reference.step_product(A, b, available, means, covs, n, i)
            u = groups.index[n]
            np.testing.assert_allclose(mean[u, i], mu, rtol=0, atol=1e-10)
            np.testing.assert_allclose(precision[u, i], np.linalg.inv(sigma), rtol=1e-10, atol=1e-10)
            np.testing.assert_allclose(logdet[u, i], -np.linalg.slogdet(sigma)[1], rtol=0, atol=1e-10)


@pytest.mark.parametrize("few_products", [0, 10_000], ids=["entry-major", "stacked"])
def test_component_moments_of_either_path_match_the_reference(few_products, monkeypatch):
    """eq 2's mean and covariance per group, through the entry-major Cholesky (long stacks) or
    numpy's batched one (few products: a reproduction with constant frames), against the loop
    reference at every step; the tracked frames flicker, so some groups leave frames out."""
    monkeypatch.setattr(products, "FEW_PRODUCTS", few_products)
    demos = tracked_demos(2)
    data, A, b, available = stacked(demos)
    assert not available.all()
    _, means, covs = random_model(31, N_FRAMES, 4, DIM)
    groups = FrameGroups.from_frames(A, b, available)
    mean, covariance = component_moments(groups, means, covs)
    for n in range(len(data)):
        for i in range(4):
            mu, sigma = reference.step_product(A, b, available, means, covs, n, i)
            u = groups.index[n]
            np.testing.assert_allclose(mean[u, i], mu, rtol=0, atol=1e-10)
            np.testing.assert_allclose(covariance[u, i], sigma, rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize("kind", ["paper", "frames"])
@pytest.mark.parametrize("seed", [0, 1])
def test_e_step_on_tracked_frames_in_small_chunks_matches_the_reference(seed, kind, small_chunks):
    demos = tracked_demos(seed)
    data, A, b, available = stacked(demos)
    priors, means, covs = random_model(seed + 20, N_FRAMES, 3, DIM)
    model = TPGMM(n_components=3, e_step=kind)
    gamma, ll = model._e_step(TrainingSet.from_demos(demos), priors, means, covs)
    want_gamma, want_ll = reference.e_step(data, A, b, available, priors, means, covs, kind)
    np.testing.assert_allclose(gamma, want_gamma, rtol=0, atol=1e-10)
    assert ll == pytest.approx(want_ll, abs=1e-10)


def test_log_densities_of_any_span_of_steps_match_the_whole():
    """A span that starts and ends inside runs of equal frames gives the same rows as all steps."""
    demos = tracked_demos(3)
    training = TrainingSet.from_demos(demos)
    _, means, covs = random_model(4, N_FRAMES, 3, DIM)
    local = LocalPrecisions.from_model(means, covs)
    whole = log_product_densities(training.groups, local, training.data, 0, training.n_points)
    for start, stop in ((12, 17), (0, 1), (15, 45), (79, 80)):
        part = log_product_densities(training.groups, local, training.data, start, stop)
        np.testing.assert_allclose(part, whole[start:stop], rtol=0, atol=1e-12)


@pytest.mark.parametrize("covariance", ["paper", "moment"])
def test_reproduction_with_tracked_flickering_frames_matches_the_reference(covariance):
    rng = np.random.default_rng(5)
    A, b, available = tracked_frames(rng, 40)
    priors, means, covs = random_model(6, N_FRAMES, 3, DIM)
    model = TPGMM(n_components=3)
    model.priors_, model.means_, model.covariances_ = priors, means, covs
    model.n_frames_, model.n_features_ = N_FRAMES, DIM
    t = np.linspace(0.0, 1.0, 40)
    rep = model.reproduce(t, TaskParameters(A, b, available), covariance=covariance)
    mean, cov, phi, importance, log_precision = reference.reproduce(
        t, A, b, available, priors, means, covs, covariance
    )
    np.testing.assert_allclose(rep.mean, mean, rtol=0, atol=1e-10)
    np.testing.assert_allclose(rep.covariance, cov, rtol=0, atol=1e-10)
    np.testing.assert_allclose(rep.weights, phi, rtol=0, atol=1e-10)
    np.testing.assert_allclose(rep.importance, importance, rtol=0, atol=1e-9)
    np.testing.assert_allclose(rep.log_precision, log_precision, rtol=1e-10, atol=1e-9)


def test_batched_cholesky_and_solves_match_numpy_linalg():
    rng = np.random.default_rng(7)
    root = rng.normal(size=(4, 6, 5, 5))
    matrices = root @ np.swapaxes(root, -1, -2) + 0.1 * np.eye(5)  # (4, 6) batch of SPD 5 x 5
    rhs = rng.normal(size=(4, 6, 5))
    entries = matrices.transpose(2, 3, 0, 1)  # entry-major view, (5, 5, 4, 6)
    factor = cholesky_entries(entries)
    np.testing.assert_allclose(factor.transpose(2, 3, 0, 1), np.linalg.cholesky(matrices), atol=1e-12)
    np.testing.assert_allclose(logdet_entries(factor), np.linalg.slogdet(matrices)[1], atol=1e-12)
    solved = solve_upper_transposed(factor, solve_lower(factor, rhs.transpose(2, 0, 1)))
    np.testing.assert_allclose(
        solved.transpose(1, 2, 0), np.linalg.solve(matrices, rhs[..., None])[..., 0], atol=1e-10
    )
    quad = np.einsum("...d,...de,...e->...", rhs, matrices, rhs)
    np.testing.assert_allclose(quadratic_lower(factor, rhs.transpose(2, 0, 1)), quad, rtol=1e-12)


def test_batched_cholesky_refuses_a_matrix_that_is_not_positive_definite():
    matrices = np.broadcast_to(np.eye(3), (4, 3, 3)).copy()
    matrices[2, 1, 1] = -1.0
    with pytest.raises(CovarianceError, match="not positive definite; increase the regularisation"):
        cholesky_entries(matrices.transpose(1, 2, 0))


@pytest.mark.filterwarnings("ignore::workbench.model.ConvergenceWarning")  # max_iter = min_iter on purpose
def test_fit_reports_each_iteration_and_its_log_likelihood():
    demos = tracked_demos(8, n_demos=3)
    seen = []
    model = TPGMM(n_components=3, max_iter=8, min_iter=8)
    model.fit(demos, progress=lambda k, ll: seen.append((k, ll)))
    assert [k for k, _ in seen] == list(range(1, model.n_iter_ + 1))
    np.testing.assert_array_equal([ll for _, ll in seen], model.log_likelihood_history_)


def test_workbench_fit_prints_progress_of_a_long_fit(monkeypatch, capsys):
    monkeypatch.setattr(model_command, "PROGRESS_AFTER", 0.0)  # every fit counts as long
    assert main(["fit", "-k", "4", "--max-iter", "8"]) == 0
    err = capsys.readouterr().err
    assert "iteration 1: log-likelihood" in err and "per point" in err


def _spd_stack(rng: np.random.Generator, n: int, d: int) -> np.ndarray:
    x = rng.normal(size=(n, d, d + 2))
    return x @ np.swapaxes(x, -1, -2) + 0.1 * np.eye(d)


@pytest.mark.parametrize("n", [3, 200])
def test_log_determinants_of_either_path_match_slogdet(n):
    """``spd_logdet`` and ``gmr_logdet`` factorise a long stack entry-major, a short one with
    ``np.linalg``; both give ``slogdet``'s value."""
    from workbench.model.batched import spd_logdets
    from workbench.model.conditioning import gmr_logdet
    from workbench.model.gaussian import spd_logdet

    stack = _spd_stack(np.random.default_rng(n), n, 4)
    expected = np.linalg.slogdet(stack)[1]
    assert (spd_logdets(stack) is None) == (n < 64)
    np.testing.assert_allclose(spd_logdet(stack), expected, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(gmr_logdet(stack), expected, rtol=1e-12, atol=1e-12)


def test_a_long_stack_with_one_bad_matrix_keeps_the_error_that_names_it():
    """The entry-major path gives up on a matrix it cannot factorise, so the messages are those
    of the ``np.linalg`` path: which matrix, and what to do."""
    from workbench.model.conditioning import gmr_logdet
    from workbench.model.gaussian import spd_logdet

    stack = _spd_stack(np.random.default_rng(0), 100, 4)
    stack[37] = np.diag([1.0, 1.0, -1.0, 1.0])
    with pytest.raises(CovarianceError, match="a frame covariance .eq 9. is not positive definite"):
        spd_logdet(stack, "frame covariance (eq 9)")
    with pytest.raises(CovarianceError, match="GMR covariance at step 37 is not positive definite"):
        gmr_logdet(stack)
    stack[37] = np.nan  # np.linalg's answer (a NaN there, which reproduce checks first) stays
    logdet = gmr_logdet(stack)
    assert np.isnan(logdet[37]) and np.isfinite(np.delete(logdet, 37)).all()


def test_groups_of_frames_broadcast_over_the_steps_match_those_of_a_full_copy():
    """One ``(P, d, d)`` set of frames at every step (the workbench's reproductions) is grouped
    by its availability alone; the groups equal those of the same frames copied to every step."""
    rng = np.random.default_rng(5)
    T = 40
    A, b = random_frames(rng, N_FRAMES, DIM)
    available = rng.random((T, N_FRAMES)) < 0.6
    available[:, 0] = True
    available[10:20] = available[10]  # a run of equal availability
    broadcast = FrameGroups.from_frames(
        np.broadcast_to(A, (T, *A.shape)), np.broadcast_to(b, (T, *b.shape)), available
    )
    full = FrameGroups.from_frames(np.repeat(A[None], T, 0), np.repeat(b[None], T, 0), available)
    assert broadcast.n_groups == full.n_groups < T
    for name in ("A", "b", "available", "index"):
        np.testing.assert_array_equal(getattr(broadcast, name), getattr(full, name))


def test_a_singular_frame_of_constant_task_parameters_is_named_at_its_first_observed_step():
    """Constant frames are checked once each: a singular one that is hidden throughout is
    allowed, one observed from step 5 on is refused at step 5."""
    A = np.stack([np.eye(3), np.diag([1.0, 1.0, 0.0]), np.eye(3)])
    b = np.zeros((3, 3))
    available = np.ones((8, 3), dtype=bool)
    available[:, 1] = False
    TaskParameters(A, b, available, n_steps=8)  # singular but never observed: fine
    available[5:, 1] = True
    with pytest.raises(ValueError, match=r"A is singular \(condition number inf\) at step 5, frame 1"):
        TaskParameters(A, b, available, n_steps=8)
    A_bad = A.copy()
    A_bad[2, 0, 0] = np.inf
    with pytest.raises(ValueError, match="A has a non-finite value at step 0, frame 2"):
        TaskParameters(A_bad, b, n_steps=8)


@pytest.mark.parametrize("bad", [-1.0, 0.0, np.inf, np.nan])
def test_batched_cholesky_refuses_each_kind_of_bad_pivot_wherever_it_is(bad):
    """The pivots are checked once, after the factorisation: a negative, zero, infinite or NaN
    one in any matrix of a long batch (here the last pivot of matrix 40 of 80) is still refused,
    and the batch without it factorises to numpy's factors."""
    matrices = _spd_stack(np.random.default_rng(3), 80, 4)
    np.testing.assert_allclose(
        cholesky_entries(matrices.transpose(1, 2, 0)).transpose(2, 0, 1),
        np.linalg.cholesky(matrices), atol=1e-12,
    )
    broken = matrices.copy()
    broken[40, 3, :] = broken[40, :, 3] = 0.0
    broken[40, 3, 3] = bad
    with pytest.raises(CovarianceError, match="not positive definite"):
        cholesky_entries(broken.transpose(1, 2, 0))


def test_log_determinants_of_several_stacks_at_once_keep_each_stack_shape():
    """``spd_logdets_of`` factorises all stacks together and hands back one array per stack, in
    its own batch shape, equal to ``slogdet``; too few matrices or one bad matrix give None."""
    from workbench.model.batched import spd_logdets_of

    rng = np.random.default_rng(11)
    per_frame = _spd_stack(rng, 60, 4).reshape(20, 3, 4, 4)
    out = _spd_stack(rng, 20, 4)
    frames_logdet, out_logdet = spd_logdets_of(per_frame, out)
    assert frames_logdet.shape == (20, 3) and out_logdet.shape == (20,)
    np.testing.assert_allclose(frames_logdet, np.linalg.slogdet(per_frame)[1], rtol=1e-12)
    np.testing.assert_allclose(out_logdet, np.linalg.slogdet(out)[1], rtol=1e-12)
    assert spd_logdets_of(per_frame[:10], out[:10]) is None  # 40 matrices: np.linalg's turn
    out[7] = -out[7]
    assert spd_logdets_of(per_frame, out) is None


def test_a_reproduction_with_a_bad_gmr_covariance_still_names_it():
    """The frame and GMR log-determinants share one factorisation; when it fails, each is taken
    on its own, so the GMR covariance's own error (with its step) is what the caller sees."""
    from workbench.model.reproduction import _logdets

    rng = np.random.default_rng(2)
    per_frame = _spd_stack(rng, 80, 4).reshape(20, 4, 4, 4)
    out = _spd_stack(rng, 20, 4)
    out[13] = np.diag([1.0, -1.0, 1.0, 1.0])
    with pytest.raises(CovarianceError, match="GMR covariance at step 13 is not positive definite"):
        _logdets(per_frame, "frame covariance (eq 9)", out)
    out[13] = np.nan  # not finite: a NaN precision (reproduce refuses it with its own message)
    frames, gmr = _logdets(per_frame, "frame covariance (eq 9)", out)
    assert np.isnan(gmr).all() and np.isfinite(frames).all()


def test_a_model_keeps_its_local_precisions_only_while_its_covariances_stay_the_same():
    """The inverse local covariances are kept between reproductions; editing ``covariances_``
    in place or assigning new ones gives the reproduction of a copy that never kept any."""
    import copy

    demos = tracked_demos(4, n_demos=3)
    model = TPGMM(n_components=3).fit(demos)
    task, t = demos[0].task, demos[0].data[:, 0]
    first = model.reproduce(t, task)
    np.testing.assert_array_equal(model.reproduce(t, task).covariance, first.covariance)
    never_cached = copy.deepcopy(model)
    never_cached.__dict__.pop("_local_precision_cache")
    model.covariances_ *= 2.0  # in place: the kept precisions no longer match
    never_cached.covariances_ = never_cached.covariances_ * 2.0
    edited = model.reproduce(t, task)
    np.testing.assert_array_equal(edited.covariance, never_cached.reproduce(t, task).covariance)
    assert not np.allclose(edited.covariance, first.covariance)
    model.covariances_ = model.covariances_ / 2.0  # reassigned: the first model again
    np.testing.assert_allclose(model.reproduce(t, task).covariance, first.covariance, rtol=1e-12)


@pytest.mark.parametrize("frames", ["constant", "runs", "tracked", "tracked, mixing time"])
@pytest.mark.parametrize("per_frame_weights", [False, True], ids=["shared", "per-frame"])
def test_weighted_frame_covariances_match_eq_9_step_by_step(frames, per_frame_weights):
    """Eq 9 for every step and frame, by its definition: ``sum_i w_i`` times the output block of
    ``A Z^Sigma_ij A^T`` given the time coordinate, ``S_oo - S_o0 S_0o / S_00``. One group of
    constant frames, long runs of equal frames (the grouped path) and per-step frames."""
    rng = np.random.default_rng(21)
    T, K = 60, 4
    _, _, covs = random_model(5, N_FRAMES, K, DIM)
    A0, b0 = random_frames(rng, N_FRAMES, DIM)
    A, b = np.repeat(A0[None], T, 0), np.repeat(b0[None], T, 0)
    available = np.ones((T, N_FRAMES), dtype=bool)
    if frames == "runs":
        available[20:40, 2] = False
    if frames.startswith("tracked"):
        A, b, available = tracked_frames(rng, T)
    if frames == "tracked, mixing time":  # frames that also turn the time axis: the general path
        A = A + 0.05 * rng.normal(size=A.shape)
    weights = rng.dirichlet(np.ones(K), size=(T, N_FRAMES) if per_frame_weights else T)
    groups = FrameGroups.from_frames(A, b, available)
    assert groups.n_groups == {"constant": 1, "runs": 3}.get(frames, groups.n_groups)
    assert frame_covariances._leaves_time_alone(groups.A) == (frames != "tracked, mixing time")
    got = frame_covariances.weighted_frame_covariances(groups, covs, weights)
    masked = np.where(available[..., None, None], A, np.eye(DIM))
    for n in range(T):
        for j in range(N_FRAMES):
            w = weights[n, j] if per_frame_weights else weights[n]
            expected = np.zeros((DIM - 1, DIM - 1))
            for i in range(K):
                S = masked[n, j] @ covs[j, i] @ masked[n, j].T
                expected += w[i] * (S[1:, 1:] - np.outer(S[1:, 0], S[0, 1:]) / S[0, 0])
            np.testing.assert_allclose(got[n, j], expected, rtol=1e-10, atol=1e-12)


def _conditioner_fields(conditioner) -> list[np.ndarray]:
    return [getattr(conditioner, name) for name in conditioner.__dataclass_fields__]


def test_conditioning_a_long_stack_on_time_equals_the_factorised_way():
    """A long stack conditioned on time takes the Schur complement the Cholesky factorisation
    forms (no LAPACK call per matrix); every field equals the short stacks' factorised way."""
    from workbench.model.conditioning import Conditioner, Split

    rng = np.random.default_rng(8)
    cov = _spd_stack(rng, 120, 5).reshape(20, 6, 5, 5)
    mean = rng.normal(size=(20, 6, 5))
    split = Split.of((0,), 5)
    long = Conditioner.of(mean, cov, split, "component covariance (eq 2)")
    pieces = [Conditioner.of(mean[u:u + 1, :3], cov[u:u + 1, :3], split, "x") for u in range(20)]
    pieces += [Conditioner.of(mean[u:u + 1, 3:], cov[u:u + 1, 3:], split, "x") for u in range(20)]
    for f, got in enumerate(_conditioner_fields(long)):
        short = [_conditioner_fields(piece)[f] for piece in pieces]
        expected = np.concatenate([np.concatenate([a, b], axis=1)
                                   for a, b in zip(short[:20], short[20:], strict=True)])
        np.testing.assert_allclose(got, expected, rtol=1e-12, atol=1e-14)


@pytest.mark.parametrize("broken", ["time variance", "output block"])
def test_conditioning_a_long_stack_on_time_refuses_what_the_factorisation_refuses(broken):
    from workbench.model.conditioning import Conditioner, Split

    cov = _spd_stack(np.random.default_rng(9), 100, 5)
    if broken == "time variance":
        cov[17, 0, 0] = -1.0
    elif broken == "output block":  # Sigma_00 > 0 but the complement of an output is not
        cov[17] = np.diag([1.0, 1.0, -2.0, 1.0, 1.0])
    with pytest.raises(CovarianceError, match="a component covariance .eq 2. is not positive definite"):
        Conditioner.of(np.zeros((100, 5)), cov, Split.of((0,), 5), "component covariance (eq 2)")
    with pytest.raises(CovarianceError, match="not positive definite"):  # the short way agrees
        Conditioner.of(np.zeros((1, 5)), cov[17:18], Split.of((0,), 5), "x")


def test_a_long_stack_with_a_nan_is_conditioned_as_lapack_does_it():
    """A NaN is not a matter of regularisation: it goes through LAPACK's way (NaN fields, which
    the reproduction then refuses as not finite), not as "not positive definite"."""
    from workbench.model.conditioning import Conditioner, Split

    cov = _spd_stack(np.random.default_rng(9), 100, 5)
    cov[17, 2, 3] = cov[17, 3, 2] = np.nan
    fields = _conditioner_fields(Conditioner.of(np.zeros((100, 5)), cov, Split.of((0,), 5), "x"))
    assert np.isnan(fields[4][17]).any() and np.isfinite(np.delete(fields[4], 17, axis=0)).all()


def test_rigid_frames_are_inverted_by_their_transpose_and_the_others_by_lapack():
    """Rotations and reflections (a tracker's frames) are transposed, a scaled frame is
    inverted, identity frames stay: each equals ``np.linalg.inv``."""
    rng = np.random.default_rng(10)
    q, _ = np.linalg.qr(rng.normal(size=(6, 4, 4)))
    frames = np.broadcast_to(np.eye(5), (8, 5, 5)).copy()
    frames[:6, 1:, 1:] = q  # rigid, time left alone
    frames[3, 1:, 1:] *= np.array([1.0, -1.0, 1.0, 1.0])  # a reflection: rigid too
    frames[6] = np.eye(5) + 0.2 * rng.normal(size=(5, 5))  # general
    # frames[7] stays the identity
    inverse = products._inverse_frames(frames[None])[0]
    np.testing.assert_allclose(inverse, np.linalg.inv(frames), atol=1e-13)
    np.testing.assert_array_equal(inverse[:6], np.swapaxes(frames[:6], -1, -2))
    np.testing.assert_array_equal(inverse[7], np.eye(5))
