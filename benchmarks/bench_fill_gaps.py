"""Cost of ``workbench.model.fill_gaps`` for N = 100k steps and P = 6 frames (target: < 100 ms).

``python benchmarks/bench_fill_gaps.py [--steps N] [--frames P] [--repeat R]`` prints, for each
motion, offline and online, the median wall time of ``R`` runs (default 3) with their spread, the
median CPU time of the process (steadier than the wall time when other jobs load the machine) and
the load average. Frames 1.. move smoothly and are occluded in
random gaps (about a third of the time, gaps of 5 to 500 steps); frame 0 is always seen.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

import numpy as np

from workbench.model import TaskParameters, fill_gaps


def occluded_task(n_steps: int, n_frames: int, seed: int = 0) -> tuple[TaskParameters, np.ndarray]:
    """Frames on ``[t, x, y]`` moving along slow curves, with random occlusions."""
    rng = np.random.default_rng(seed)
    t = np.linspace(0.0, n_steps / 100.0, n_steps)  # 100 Hz
    b = np.zeros((n_steps, n_frames, 3))
    phase = rng.uniform(0, 2 * np.pi, size=(n_frames, 2))
    b[..., 1:] = np.sin(0.3 * t[:, None, None] + phase) + 0.001 * rng.normal(size=(n_steps, n_frames, 2))
    available = np.ones((n_steps, n_frames), dtype=bool)
    for j in range(1, n_frames):
        n = 0
        while n < n_steps:
            n += int(rng.integers(10, 1000))
            length = int(rng.integers(5, 500))
            available[n : n + length, j] = False
            n += length
    A = np.broadcast_to(np.eye(3), (n_frames, 3, 3))
    return TaskParameters(A, b, available, n_steps=n_steps), t


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=100_000)
    parser.add_argument("--frames", type=int, default=6)
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()
    task, t = occluded_task(args.steps, args.frames)
    hidden = ~task.available
    print(f"fill_gaps: N = {args.steps} steps, P = {args.frames} frames, "
          f"{hidden.sum()} unobserved frame-steps ({hidden.mean():.0%})")
    fill_gaps(task, times=t)  # warm up
    for motion in ("static", "constant_velocity"):
        for online in (False, True):
            wall, cpu = [], []
            for _ in range(args.repeat):
                start, start_cpu = time.perf_counter(), time.process_time()
                filled = fill_gaps(task, motion=motion, online=online, times=t)
                wall.append(1e3 * (time.perf_counter() - start))
                cpu.append(1e3 * (time.process_time() - start_cpu))
            print(
                f"  {motion:18s} {'online ' if online else 'offline'}  {statistics.median(wall):7.1f} ms "
                f"(median of {args.repeat}, {min(wall):.1f}-{max(wall):.1f}; CPU "
                f"{statistics.median(cpu):.1f} ms; {int(filled.available.sum() - task.available.sum())} "
                f"filled; load {os.getloadavg()[0]:.1f})"
            )

if __name__ == "__main__":
    main()
