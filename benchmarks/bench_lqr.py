"""Cost of ``workbench.model.lqr_tracking`` (backward Riccati recursion and the roll-out).

Times T = 1000, D = 4 (the target: under 20 ms) on a synthetic reproduction, and the dust task's
own reproduction (T = 200, D = 4). Not a test: ``python benchmarks/bench_lqr.py [--repeat 20]``.
"""

from __future__ import annotations

import argparse
import time
from types import SimpleNamespace

import numpy as np

from workbench.model import lqr_tracking


def best_of(fn, repeat: int) -> float:
    """Fastest wall time of ``repeat`` calls (s)."""
    best = float("inf")
    for _ in range(repeat):
        start = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - start)
    return best


def synthetic(n_steps: int, d: int) -> SimpleNamespace:
    """A wandering mean with covariances whose variances span four decades."""
    rng = np.random.default_rng(0)
    mean = np.cumsum(rng.normal(scale=0.01, size=(n_steps, d)), axis=0)
    q, _ = np.linalg.qr(rng.normal(size=(n_steps, d, d)))
    variances = 10.0 ** rng.uniform(-5.0, -1.0, size=(n_steps, d))
    return SimpleNamespace(mean=mean, covariance=q @ (variances[..., None] * np.swapaxes(q, -1, -2)))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=20)
    parser.add_argument("--dt", type=float, default=0.01, help="control step (s)")
    args = parser.parse_args()
    for n_steps, d in ((1000, 4), (1000, 2), (200, 4)):
        rep = synthetic(n_steps, d)
        seconds = best_of(lambda r=rep: lqr_tracking(r, dt=args.dt), args.repeat)
        print(f"lqr_tracking T = {n_steps:4d}, D = {d}: {seconds * 1e3:6.2f} ms "
              f"({seconds / n_steps * 1e6:.1f} us per step; best of {args.repeat})")
    from workbench.session import Session

    dust = Session().reproduction
    seconds = best_of(lambda: lqr_tracking(dust, dt=0.05), args.repeat)
    print(f"lqr_tracking of the dust reproduction (T = {len(dust.mean)}, D = {dust.mean.shape[1]}): "
          f"{seconds * 1e3:.2f} ms")


if __name__ == "__main__":
    main()
