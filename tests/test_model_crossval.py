"""Cross-validation over held-out demonstrations: folds, scores against a hand computation, the
same table bit for bit on every executor (in-process, process pool, a real dask LocalCluster)."""

from __future__ import annotations

import os
import pickle
from concurrent.futures import ProcessPoolExecutor, ThreadPoolExecutor

import numpy as np
import pytest
from scipy.stats import multivariate_normal

from workbench import io
from workbench.model import Demonstration, cross_validate
from workbench.model.channels import TrainingData
from workbench.model.crossval import make_folds
from workbench.model.data import broadcast_over_steps

REG = 1e-3


@pytest.fixture(scope="module")
def bundled():
    return io.load_dataset(None).demos


def line_demos(n_demos: int = 3, n_steps: int = 20, seed: int = 0) -> list[Demonstration]:
    """Demonstrations ``(t, x, y)`` of noisy lines, one identity frame given as (P, d, d)."""
    rng = np.random.default_rng(seed)
    demos = []
    for m in range(n_demos):
        t = np.linspace(0.0, 1.0, n_steps)
        x = 0.5 * t + 0.1 * m + 0.05 * rng.normal(size=n_steps)
        y = -0.3 * t + 0.05 * rng.normal(size=n_steps)
        demos.append(Demonstration(np.column_stack([t, x, y]), np.eye(3)[None], np.zeros((1, 3))))
    return demos


# -- folds ----------------------------------------------------------------------------------------


@pytest.mark.parametrize("n_demos, folds, seed", [(6, "loo", 0), (7, 3, 0), (7, 3, 5), (10, 4, 1), (5, 5, 2),
                                                  (2, 2, 0)])
def test_folds_are_disjoint_and_cover_every_demonstration(n_demos, folds, seed):
    parts = make_folds(n_demos, folds, seed)
    flat = [m for part in parts for m in part]
    assert sorted(flat) == list(range(n_demos))  # cover, and disjoint (no index twice)
    assert len(flat) == len(set(flat))
    assert len(parts) == (n_demos if folds == "loo" else folds)
    sizes = [len(part) for part in parts]
    assert max(sizes) - min(sizes) <= 1 and min(sizes) >= 1
    assert all(list(part) == sorted(part) for part in parts)
    assert make_folds(n_demos, folds, seed) == parts  # seeded


def test_k_folds_follow_the_seed():
    assert make_folds(10, 3, 0) != make_folds(10, 3, 1)
    assert make_folds(6, "loo", 0) == make_folds(6, "loo", 9) == tuple((m,) for m in range(6))


# -- the scores, by hand --------------------------------------------------------------------------


def gaussian_by_hand(train: list[Demonstration]) -> tuple[np.ndarray, np.ndarray]:
    """K = 1 with one identity frame: the M-step's mean and (1/N) covariance, plus reg * I."""
    points = np.concatenate([d.data for d in train])
    mean = points.mean(0)
    cov = (points - mean).T @ (points - mean) / len(points) + REG * np.eye(points.shape[1])
    return mean, cov


def test_heldout_scores_match_a_hand_computation():
    demos = line_demos()
    table = cross_validate(demos, 1, folds="loo", reg=REG)
    logliks, rmses = [], []
    for m, held in enumerate(demos):
        mean, cov = gaussian_by_hand([d for j, d in enumerate(demos) if j != m])
        logliks.append(multivariate_normal(mean, cov).logpdf(held.data).mean())
        t = held.data[:, 0]
        predicted = mean[1:] + np.outer(t - mean[0], cov[1:, 0] / cov[0, 0])  # GMR, one Gaussian
        rmses.append(np.sqrt(np.mean((predicted - held.data[:, 1:]) ** 2)))
        score = table.scores[m]
        assert score.held_out == (m,) and score.fold == m
        np.testing.assert_allclose(score.heldout_loglik, logliks[-1], rtol=1e-10)
        np.testing.assert_allclose(score.rmse, rmses[-1], rtol=1e-8)
    (row,) = table.rows
    np.testing.assert_allclose(row.heldout_loglik, np.mean(logliks), rtol=1e-10)
    np.testing.assert_allclose(row.heldout_loglik_sd, np.std(logliks, ddof=1), rtol=1e-8)
    np.testing.assert_allclose(row.rmse, np.mean(rmses), rtol=1e-8)
    np.testing.assert_allclose(row.rmse_sd, np.std(rmses, ddof=1), rtol=1e-6)
    mean, cov = gaussian_by_hand(demos)
    points = np.concatenate([d.data for d in demos])
    n_parameters = 3 + 3 * 4 // 2  # one Gaussian in d = 3: mean and covariance, no free prior
    bic = -2 * multivariate_normal(mean, cov).logpdf(points).sum() + n_parameters * np.log(len(points))
    np.testing.assert_allclose(row.bic, bic, rtol=1e-10)
    assert row.n_folds == 3 and row.n_components == 1 and row.reg == REG


def test_the_best_setting_has_the_highest_heldout_loglik(bundled):
    table = cross_validate(bundled[:4], [2, 3, 4], folds=2, reg=[1e-4, 1e-2])
    assert [(r.n_components, r.reg) for r in table.rows] == [(k, r) for k in (2, 3, 4) for r in (1e-4, 1e-2)]
    logliks = [r.heldout_loglik for r in table.rows]
    assert table.best.heldout_loglik == max(logliks)
    assert table.best_k == table.rows[int(np.argmax(logliks))].n_components
    shape = table.to_dict()
    assert shape["best"] == table.best_k and shape["executor"] == "in-process"
    assert [r["n_components"] for r in shape["results"]] == [2, 2, 3, 3, 4, 4]
    assert set(shape["results"][0]) >= {"n_components", "heldout_loglik", "heldout_loglik_sd", "rmse", "bic"}


# -- the same on every executor -------------------------------------------------------------------


def test_the_demonstrations_travel_compactly_and_faithfully():
    demos = line_demos(n_steps=500)
    assert all(broadcast_over_steps(d.A) for d in demos)
    back = pickle.loads(pickle.dumps(TrainingData(demos)))
    for a, b in zip(demos, back.demos, strict=True):
        for name in ("data", "A", "b", "available"):
            np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
            assert getattr(a, name).strides == getattr(b, name).strides
    data_bytes = sum(d.data.nbytes for d in demos)
    compact = len(pickle.dumps(TrainingData(demos)))
    assert compact < data_bytes + 4000  # the frames as one step each, not T of them
    assert compact < len(pickle.dumps(demos)) / 3


class SizeRecordingPool(ProcessPoolExecutor):
    """A process pool that notes the pickled size of each task's arguments."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.sizes = []

    def submit(self, fn, /, *args, **kwargs):
        self.sizes.append(len(pickle.dumps(args)))
        return super().submit(fn, *args, **kwargs)


def test_in_process_threads_and_processes_give_the_same_table_bit_for_bit(bundled):
    demos = bundled[:4]
    here = cross_validate(demos, [2, 3], folds="loo")
    with ThreadPoolExecutor(2) as threads:
        threaded = cross_validate(demos, [2, 3], folds="loo", executor=threads)
    with SizeRecordingPool(2) as pool:
        pooled = cross_validate(demos, [2, 3], folds="loo", executor=pool)
    assert here == threaded == pooled  # every float compared exactly
    assert [s.warnings for s in pooled.scores] == [s.warnings for s in here.scores]
    assert pooled.executor == "processes:2" and here.executor == "in-process"
    assert os.getpid() not in {int(w.rsplit(":", 1)[1]) for w in pooled.workers}
    # each task carries a file reference, not the demonstrations
    assert len(pool.sizes) == len(pooled.scores)
    assert max(pool.sizes) < len(pickle.dumps(TrainingData(demos))) / 20


def test_a_dask_local_cluster_gives_the_same_table_on_its_workers(bundled):
    distributed = pytest.importorskip("distributed")
    demos = bundled[:4]
    here = cross_validate(demos, [2, 3], folds=2)
    with distributed.LocalCluster(
        n_workers=2, processes=True, threads_per_worker=1, host="127.0.0.1", dashboard_address="127.0.0.1:0"
    ) as cluster, distributed.Client(cluster) as client:
        worker_pids = set(client.run(os.getpid).values())
        on_cluster = cross_validate(demos, [2, 3], folds=2, executor=client.get_executor())
        with_client = cross_validate(demos, [2, 3], folds=2, executor=client)
    assert here == on_cluster == with_client
    assert [s.warnings for s in on_cluster.scores] == [s.warnings for s in here.scores]
    ran_on = {int(w.rsplit(":", 1)[1]) for w in on_cluster.workers}
    assert ran_on <= worker_pids and os.getpid() not in ran_on
    assert on_cluster.executor.startswith("dask tcp://127.0.0.1:")


def test_progress_counts_every_fit_in_the_calling_thread(bundled):
    calls = []
    table = cross_validate(bundled[:3], [2, 3], progress=lambda done, total: calls.append((done, total)))
    assert calls == [(i, 8) for i in range(1, 9)] and len(table.scores) == 8
    with ThreadPoolExecutor(2) as threads:
        calls.clear()
        cross_validate(bundled[:3], [2], executor=threads, progress=lambda d, n: calls.append((d, n)))
    assert calls == [(1, 4), (2, 4), (3, 4), (4, 4)]


# -- refusals -------------------------------------------------------------------------------------


@pytest.mark.parametrize("kwargs, message", [
    (dict(n_components=[0, 1, 2]), "positive integers"),
    (dict(n_components=[]), "empty"),
    (dict(n_components=2.5), "integer"),
    (dict(n_components=2, folds=4), "need 2 to 3 folds"),
    (dict(n_components=2, folds=1), "need 2 to 3 folds"),
    (dict(n_components=2, folds="lpo"), '"loo"'),
    (dict(n_components=2, folds=True), '"loo"'),
    (dict(n_components=41), "K = 41 cannot .* training set of fold 0 .* more than the 40 data points"),
    (dict(n_components=25), "the largest usable n_components is 19"),
    (dict(n_components=2, reg=-1.0), "reg must be finite"),
    (dict(n_components=2, reg=float("nan")), "reg must be finite"),
    (dict(n_components=2, e_step="nope"), "e_step"),
    (dict(n_components=2, colour="red"), "unknown fit setting"),
    (dict(n_components=2, executor="processes"), "concurrent.futures.Executor"),
])
def test_bad_input_is_refused_before_any_fit(kwargs, message):
    with pytest.raises(ValueError, match=message):
        cross_validate(line_demos(), **kwargs)


def test_one_demonstration_cannot_be_cross_validated():
    with pytest.raises(ValueError, match="at least 2 demonstrations"):
        cross_validate(line_demos(n_demos=1), 2)
