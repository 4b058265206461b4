"""Tracked frames against constant ones, and N = 10k against N = 100k points, side by side.

Synthetic planar frames (``d = 5``, ``A = blockdiag(1, R_z(yaw), 1)``, ``b = [0, x, y, z, yaw]``),
paper E-step. *Constant*: each demonstration's frames are fixed and always observed. *Tracked*: the
same poses with tracker noise at every step (2 mm, 0.01 rad) and every non-robot frame unseen at a
random 20% of the steps (the robot frame is always seen).

Prints, in one run:
- one EM iteration (E-step + M-step at the initial parameters), 20 demos x 1000 steps, P = 4, K = 6;
- a T = 1000 reproduction (``fusion="components"``);
- one EM iteration at N = 10k and N = 100k (P = 6, K = 10, tracked) and the peak memory of a
  whole fit (``--fit-iter`` EM iterations) at each N.

Each memory case runs in a fresh child process (``python bench_tracked.py --child ...``) that builds
its data, fits, and reports its own peak resident set size (``resource.getrusage(RUSAGE_SELF)
.ru_maxrss``: everything the process held at its peak, interpreter, numpy and the data included);
the child's baseline RSS just before the fit is printed beside it.

Times are the best of ``--repeat`` calls, as wall time and as CPU time of the process (on a busy
machine the wall time includes waiting for a core; the CPU time is then the figure to compare).

Run: ``python benchmarks/bench_tracked.py [--repeat 5] [--fit-iter 5] [--only ratio|scaling]``.
Targets (2-core machine): tracked / constant EM iteration <= 3 (goal 1.5), reproduction <= 5
(goal 2); a fit at N = 100k under 1.5 GB (goal 500 MB); N = 100k iteration <= 12x N = 10k.
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import time
import warnings
from pathlib import Path

import numpy as np

from workbench.model import TPGMM, Demonstration, TaskParameters
from workbench.model.tpgmm import TrainingSet, frame_marginals

DIM = 5
POSITION_NOISE = 0.002  # metres, tracker noise at every step
YAW_NOISE = 0.01  # radians
UNSEEN_FRACTION = 0.2


def planar_frames(poses: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``A (..., 5, 5)`` and ``b (..., 5)`` of planar poses ``(..., 3)`` = ``(x, y, yaw)``."""
    x, y, yaw = np.moveaxis(poses, -1, 0)
    A = np.broadcast_to(np.eye(DIM), (*poses.shape[:-1], DIM, DIM)).copy()
    A[..., 1, 1], A[..., 1, 2] = np.cos(yaw), -np.sin(yaw)
    A[..., 2, 1], A[..., 2, 2] = np.sin(yaw), np.cos(yaw)
    b = np.stack([np.zeros_like(x), x, y, np.zeros_like(x), yaw], axis=-1)
    return A, b


def make_task(
    rng: np.random.Generator, n_steps: int, n_frames: int, tracked: bool
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Frames of one demonstration: ``A (T, P, 5, 5)``, ``b (T, P, 5)``, ``available (T, P)`` and
    the noiseless poses ``(P, 3)``; frame 0 is the robot (identity, always seen)."""
    poses = np.column_stack(
        [rng.uniform(0.3, 0.9, n_frames), rng.uniform(-0.5, 0.5, n_frames), rng.uniform(-1, 1, n_frames)]
    )
    poses[0] = 0.0
    per_step = np.broadcast_to(poses, (n_steps, n_frames, 3)).copy()
    available = np.ones((n_steps, n_frames), dtype=bool)
    if tracked:
        noise = rng.normal(size=(n_steps, n_frames - 1, 3)) * [POSITION_NOISE, POSITION_NOISE, YAW_NOISE]
        per_step[:, 1:] += noise
        available[:, 1:] = rng.random((n_steps, n_frames - 1)) >= UNSEEN_FRACTION
    A, b = planar_frames(per_step)
    return A, b, available, poses


def make_demos(
    n_demos: int, n_steps: int, n_frames: int, tracked: bool, seed: int = 0
) -> list[Demonstration]:
    """Demonstrations that visit each non-robot frame in turn (smooth, with a little noise)."""
    rng = np.random.default_rng(seed)
    t = np.linspace(0.0, 10.0, n_steps)
    demos = []
    for _ in range(n_demos):
        A, b, available, poses = make_task(rng, n_steps, n_frames, tracked)
        phase = np.clip(t / 10.0 * (n_frames - 1), 0, n_frames - 1.001)
        j, frac = np.floor(phase).astype(int), (phase % 1.0)[:, None]
        path = (1 - frac) * poses[j, :2] + frac * poses[np.minimum(j + 1, n_frames - 1), :2]
        z = 0.1 + 0.05 * np.cos(2 * np.pi * phase)
        angle = (1 - frac[:, 0]) * poses[j, 2] + frac[:, 0] * poses[np.minimum(j + 1, n_frames - 1), 2]
        noise = 0.003 * rng.normal(size=(n_steps, DIM)) * [0, 1, 1, 1, 1]
        data = np.column_stack([t, path, z, angle]) + noise
        demos.append(Demonstration(data, A, b, available))
    return demos


def best_of(fn, repeat: int) -> tuple[float, float]:
    """Fastest wall time and fastest CPU time (this process, all threads) of ``repeat`` calls, s.

    On a busy machine the wall time of the best call still includes waiting for a core; the CPU
    time does not (it is the better figure there, for single-threaded work).
    """
    walls, cpus = [], []
    for _ in range(repeat):
        start, start_cpu = time.perf_counter(), time.process_time()
        fn()
        walls.append(time.perf_counter() - start)
        cpus.append(time.process_time() - start_cpu)
    return min(walls), min(cpus)


def em_iteration_seconds(model: TPGMM, demos: list[Demonstration], repeat: int) -> tuple[float, float]:
    """One E-step + M-step at the initial parameters (the same work as one iteration of fit)."""
    model._check_params()
    training = TrainingSet.from_demos(demos)
    marginal = frame_marginals(training, model.reg)
    priors, means, covs, _ = model._initialise(training, marginal)
    params = priors, means, covs
    return best_of(lambda: model._m_step(training, model._e_step(training, *params)[0], marginal), repeat)


def fitted(demos: list[Demonstration], k: int, max_iter: int) -> TPGMM:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return TPGMM(n_components=k, max_iter=max_iter, min_iter=max_iter).fit(demos)


def side_by_side(repeat: int) -> None:
    n_demos, n_steps, n_frames, k = 20, 1000, 4, 6
    print(
        f"tracked vs constant: {n_demos} demos x {n_steps} steps, P = {n_frames}, K = {k}, d = {DIM}, "
        "paper E-step"
    )
    em, rep = {}, {}
    for tracked in (False, True):
        demos = make_demos(n_demos, n_steps, n_frames, tracked)
        em[tracked] = em_iteration_seconds(TPGMM(n_components=k), demos, repeat)
        model = fitted(demos, k, max_iter=10)
        rng = np.random.default_rng(1)
        A, b, available, _ = make_task(rng, 1000, n_frames, tracked)
        task, t = TaskParameters(A, b, available), np.linspace(0.0, 10.0, 1000)
        rep[tracked] = best_of(lambda model=model, task=task, t=t: model.reproduce(t, task), repeat)
    print(f"{'':24s}{'constant':>18s}{'tracked':>18s}{'ratio':>8s}   (wall / CPU, best of {repeat})")
    for name, values in (("one EM iteration", em), ("reproduce T = 1000", rep)):
        (wall_c, cpu_c), (wall_t, cpu_t) = values[False], values[True]
        print(
            f"  {name:22s}{wall_c * 1e3:8.1f} /{cpu_c * 1e3:6.1f} ms"
            f"{wall_t * 1e3:8.1f} /{cpu_t * 1e3:6.1f} ms"
            f"  {wall_t / wall_c:5.2f}x / {cpu_t / cpu_c:4.2f}x"
        )


def child(n_points: int, mode: str, fit_iter: int, repeat: int) -> None:
    """One memory/scaling case on N points of tracked data (P = 6, K = 10); prints JSON.

    ``mode="iteration"`` times one EM iteration; ``mode="fit"`` runs a fit of ``fit_iter``
    iterations and reports the peak RSS of this process and its RSS before the fit.
    """
    demos = make_demos(n_points // 1000, 1000, 6, tracked=True)
    if mode == "iteration":
        wall, cpu = em_iteration_seconds(TPGMM(n_components=10), demos, repeat)
        print(json.dumps({"iteration": wall, "iteration_cpu": cpu}))
        return
    before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss  # kB on Linux
    start = time.perf_counter()
    fitted(demos, 10, fit_iter)
    fit_s = time.perf_counter() - start
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    print(json.dumps({"fit": fit_s, "baseline_kb": before, "peak_kb": peak}))


def run_child(n_points: int, mode: str, fit_iter: int, repeat: int) -> dict:
    command = [sys.executable, str(Path(__file__).resolve()), "--child", str(n_points), "--mode", mode,
               "--fit-iter", str(fit_iter), "--repeat", str(repeat)]
    out = subprocess.run(command, check=True, capture_output=True, text=True).stdout
    return json.loads(out.strip().splitlines()[-1])


def scaling(fit_iter: int, repeat: int) -> None:
    print(f"\nN = 10k vs 100k: tracked, P = 6, K = 10, d = {DIM}; fit = {fit_iter} EM iterations; "
          "peak RSS of a fresh child process per fit")
    results = {}
    for n_points in (10_000, 100_000):
        results[n_points] = run_child(n_points, "iteration", fit_iter, repeat if n_points <= 10_000 else 2)
        results[n_points].update(run_child(n_points, "fit", fit_iter, 1))
    for n_points, r in results.items():
        print(
            f"  N = {n_points:>7d}: one EM iteration {r['iteration'] * 1e3:7.0f} ms "
            f"(CPU {r['iteration_cpu'] * 1e3:5.0f} ms), "
            f"fit {r['fit']:6.2f} s, peak RSS {r['peak_kb'] / 1024:6.0f} MB "
            f"(data and interpreter before the fit: {r['baseline_kb'] / 1024:.0f} MB)"
        )
    ratio = results[100_000]["iteration"] / results[10_000]["iteration"]
    ratio_cpu = results[100_000]["iteration_cpu"] / results[10_000]["iteration_cpu"]
    print(f"  iteration time ratio N = 100k / 10k: {ratio:.1f}x wall, {ratio_cpu:.1f}x CPU")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--fit-iter", type=int, default=5, help="EM iterations of the memory fits")
    parser.add_argument("--child", type=int, metavar="N", help=argparse.SUPPRESS)
    parser.add_argument("--mode", choices=("iteration", "fit"), help=argparse.SUPPRESS)
    parser.add_argument("--only", choices=("ratio", "scaling"), help="run one of the two parts")
    args = parser.parse_args()
    if args.child is not None:
        child(args.child, args.mode, args.fit_iter, args.repeat)
        return
    if args.only != "scaling":
        side_by_side(args.repeat)
    if args.only != "ratio":
        scaling(args.fit_iter, args.repeat)


if __name__ == "__main__":
    main()
