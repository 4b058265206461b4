"""Timings of the numerical core on the bundled dust data (N = 1200, K = 6, P = 4, D = 4).

Prints the fit time, the reproduce time for T = 200, and the same work done by the slow
loop-by-loop reference (``workbench.model.reference``) as ratios. Not a test: run it by hand,
``python benchmarks/bench_model.py [--repeat 20]``.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from workbench.io import load_dataset
from workbench.model import TPGMM, reference
from workbench.model.tpgmm import TrainingSet, frame_marginals


def best_of(fn, repeat: int) -> float:
    """Fastest wall time of ``repeat`` calls, in seconds."""
    times = []
    for _ in range(repeat):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return min(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=20)
    args = parser.parse_args()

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
