"""Timings of the numerical core: pbdlib's Data02 fit against a numpy port of pbdlib's EM, and
the bundled dust data (N = 1200, K = 6, P = 4, D = 4).

First the Data02 fit (K = 3 on 800 points, 2 frames, pbdlib's settings and stopping rule: 6
iterations) against the numpy port of pbdlib-matlab's ``init_tensorGMM_timeBased`` +
``EM_tensorGMM`` of the conformance tests (``tests/_pbdlib_port.py``), in the same run: ``3``
runs (``--runs``), each the median of ``--repeat`` rounds that time each once in turn; it prints each run's
ratio port / fit (above 1: the fit is faster), their median and spread. The port is timed with
EM_tensorGMM's ``DataTmp * diag(GAMMA2(i,:)) * DataTmp'`` written as a broadcast product (what
a numpy port writes; the literal dense ``diag`` of the conformance port is x10 slower, printed
once for reference). The fit is the whole ``TPGMM.fit`` (validation, the training set, the
frame marginals, the evidence, the final log-likelihood); "EM" is its initialisation and
iterations alone; "+ relevance" is the fit and a first read of ``frame_relevance_``, which is
computed on first access (it reproduces every training demonstration), printed for reference.

Then the dust data: the fit time, the reproduce time for T = 200, and the same work done by the
slow loop-by-loop reference (``workbench.model.reference``) as ratios. Not a test: run it by
hand, ``python benchmarks/bench_model.py [--repeat 20] [--runs 3] [--data02 PATH]``.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
import warnings
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))  # the numpy port of pbdlib-matlab (conformance tests)

from _pbdlib_port import (  # noqa: E402
    PbdlibModel,
    em_tensor_gmm,
    init_tensor_gmm_time_based,
    load_samples,
    observations,
)

from workbench.io import load_dataset, load_pbdlib_mat  # noqa: E402
from workbench.model import TPGMM, reference  # noqa: E402
from workbench.model.tpgmm import TrainingSet, frame_marginals  # noqa: E402

DATA02 = ROOT.parent / "shared" / "data" / "pbdlib" / "Data02.mat"


def best_of(fn, repeat: int) -> float:
    """Fastest wall time of ``repeat`` calls, in seconds."""
    times = []
    for _ in range(repeat):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return min(times)


def median_of(fn, repeat: int) -> float:
    """Median wall time of ``repeat`` calls, in seconds."""
    times = []
    for _ in range(repeat):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def interleaved_medians(fns: list, repeat: int) -> list[float]:
    """Median wall time of each of ``fns`` over ``repeat`` rounds, each round calling each once
    in turn (starting one further each round, so that none always runs after the same one), in
    seconds."""
    times: list[list[float]] = [[] for _ in fns]
    for round_ in range(repeat):
        for i in range(len(fns)):
            which = (round_ + i) % len(fns)
            start = time.perf_counter()
            fns[which]()
            times[which].append(time.perf_counter() - start)
    return [statistics.median(spent) for spent in times]


def em_tensor_gmm_numpy(data: np.ndarray, model: PbdlibModel) -> PbdlibModel:
    """``EM_tensorGMM.m`` as the conformance port, with ``DataTmp * diag(GAMMA2(i,:)) * DataTmp'``
    as a broadcast product (no dense ``(N, N)`` diagonal)."""
    return em_tensor_gmm(data, model, dense_diag=False)


def port_fit(samples: list[dict], em=em_tensor_gmm_numpy) -> PbdlibModel:
    """demo_TPGMR01's learning: the data seen from each frame, the time-based init, EM."""
    model = PbdlibModel(nbStates=3, nbFrames=2, nbVar=3, params_diagRegFact=1e-4)
    data = observations([dict(s, Data0=s["Data0"].copy()) for s in samples], model)
    return em(data, init_tensor_gmm_time_based(data, model))


def data02_against_the_port(path: Path, runs: int, repeat: int) -> None:
    """The Data02 fit against the numpy port of pbdlib's EM, ``runs`` runs in one process."""
    if not path.exists():
        print(f"Data02: {path} not found (pass --data02 PATH); skipped")
        return
    demos = load_pbdlib_mat(path, time_scale=0.1)
    samples = load_samples(path)
    model = TPGMM(n_components=3, reg=1e-4, e_step="frames", stopping="pbdlib")
    with warnings.catch_warnings():  # pbdlib's rule stops before the log-likelihood settled
        warnings.simplefilter("ignore")
        model.fit(demos)
        pbd = port_fit(samples)
        assert pbd.nbIter == model.n_iter_, (pbd.nbIter, model.n_iter_)
        assert np.allclose(model.priors_, pbd.Priors, rtol=1e-9)
        training = TrainingSet.from_demos(demos)
        prior = frame_marginals(training, model.reg)
        literal = median_of(lambda: port_fit(samples, em_tensor_gmm), 3)
        ratios, em_ratios, relevance_ms = [], [], []
        timed = {  # each repeat times each of them in turn: a swing of the load hits them all
            "fit": lambda: model.fit(demos),
            "em": lambda: model._run_em(training, prior, None),
            "port": lambda: port_fit(samples),
            "relevance": lambda: model.fit(demos).frame_relevance_,
        }
        for run in range(1, runs + 1):
            fit_s, em_s, port_s, relevance_s = interleaved_medians(list(timed.values()), repeat)
            relevance_ms.append(relevance_s * 1e3)
            ratios.append(port_s / fit_s)
            em_ratios.append(port_s / em_s)
            print(
                f"Data02 run {run}: fit {fit_s * 1e3:6.2f} ms (EM {em_s * 1e3:5.2f}, + relevance "
                f"{relevance_ms[-1]:5.2f}), numpy port {port_s * 1e3:6.2f} ms: port / fit "
                f"x{ratios[-1]:.2f}, port / EM x{em_ratios[-1]:.2f}"
            )
    print(
        f"Data02 ({model.n_iter_} iterations, K = 3, N = 800), median of {runs} runs (spread):\n"
        f"  port / whole fit x{statistics.median(ratios):.2f} (x{min(ratios):.2f}-{max(ratios):.2f})\n"
        f"  port / EM alone  x{statistics.median(em_ratios):.2f} (x{min(em_ratios):.2f}-"
        f"{max(em_ratios):.2f})\n"
        f"  fit + first read of frame_relevance_ {statistics.median(relevance_ms):.2f} ms; the literal "
        f"port (dense diag) {literal * 1e3:.1f} ms; load {os.getloadavg()[0]:.2f}"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=20)
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument("--data02", type=Path, default=DATA02)
    parser.add_argument("--only-data02", action="store_true", help="skip the dust data timings")
    args = parser.parse_args()
    data02_against_the_port(args.data02, args.runs, max(args.repeat, 5))
    if args.only_data02:
        return

    demos = load_dataset().demos
    data, A, b, available = (
        np.concatenate([getattr(m, key) for m in demos]) for key in ("data", "A", "b", "available")
    )
    n, p = available.shape
    print(f"dust data: N = {n}, P = {p}, d = {data.shape[1]}, K = 6, "
          f"hidden steps x frames: {(~available).sum()}")

    for e_step in ("paper", "frames"):
        model = TPGMM(n_components=6, e_step=e_step)
        fit_s = best_of(lambda model=model: model.fit(demos), max(3, args.repeat // 4))
        per_iter = fit_s / model.n_iter_
        print(
            f"fit  e_step={e_step:6s}: {fit_s * 1e3:8.1f} ms  "
            f"({model.n_iter_} iterations, {per_iter * 1e3:.2f} ms each)"
        )

    model = TPGMM(n_components=6).fit(demos)
    task, t = demos[0].task, demos[0].data[:, 0]
    for fusion in ("components", "frames"):
        rep_s = best_of(lambda fusion=fusion: model.reproduce(t, task, fusion=fusion), args.repeat)
        print(f"reproduce T=200 fusion={fusion:10s}: {rep_s * 1e3:6.2f} ms")

    # the slow reference: one EM iteration (E-step + M-step) and one reproduction
    training = TrainingSet.from_demos(demos)
    marginal = frame_marginals(training, model.reg)
    params = (model.priors_, model.means_, model.covariances_)
    fast_iter = best_of(
        lambda: model._m_step(training, model._e_step(training, *params)[0], marginal), args.repeat
    )
    start = time.perf_counter()
    gamma, _ = reference.e_step(data, A, b, available, *params)
    reference.m_step(data, A, b, available, gamma, model.reg)
    slow_iter = time.perf_counter() - start
    print(
        f"one EM iteration: core {fast_iter * 1e3:.2f} ms, reference {slow_iter * 1e3:.0f} ms, "
        f"ratio x{slow_iter / fast_iter:.0f}"
    )
    fast_rep = best_of(lambda: model.reproduce(t, task), args.repeat)
    start = time.perf_counter()
    reference.reproduce(t, task.A, task.b, task.available, *params)
    slow_rep = time.perf_counter() - start
    print(
        f"reproduce T=200: core {fast_rep * 1e3:.2f} ms, reference {slow_rep * 1e3:.0f} ms, "
        f"ratio x{slow_rep / fast_rep:.0f}"
    )
    print("targets: reproduce T=200 < 5 ms, full fit < 500 ms")


if __name__ == "__main__":
    main()
