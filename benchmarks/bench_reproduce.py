"""CPU time of one ``TPGMM.reproduce`` on the dust task: what a drag of a frame in the browser costs.

Three cases, each the dust task's fitted model (``K = 6``, ``P = 4``, ``d = 5``) on its ``T = 200``
time grid, ``fusion="components"``, ``covariance="paper"``, conditioned on time:

- *static*: the current poses, every frame observed (one run of equal frames: the drag case);
- *partly observed*: the same poses with one frame unobserved for the middle third of the time
  and another for the last quarter (several runs of equal frames);
- *tracked*: a new pose at every step (tracker noise of 2 mm and 0.01 rad on every frame's pose,
  as ``bench_tracked.py`` builds it), every frame observed.

Each figure is the median over ``--rounds`` rounds of the CPU time (``time.process_time``) per
call of ``--calls`` calls; the spread (min-max of the rounds) and the load average are printed
beside it. The machine is shared: compare figures measured at a similar load.

Run: ``python benchmarks/bench_reproduce.py [--rounds 7] [--calls 200]``.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

import numpy as np

from workbench.model import TaskParameters
from workbench.session import Session

POSITION_NOISE = 0.002  # metres
YAW_NOISE = 0.01  # radians


def partly_observed(session: Session) -> TaskParameters:
    """The current poses with frame 1 unseen for the middle third, frame 2 for the last quarter."""
    grid = session.grid
    available = np.ones((len(grid), len(session.frame_names)), dtype=bool)
    n = len(grid)
    available[n // 3 : 2 * n // 3, 1] = False
    available[3 * n // 4 :, 2] = False
    return session.task_parameters(grid, available)


def tracked(session: Session, seed: int = 0) -> TaskParameters:
    """The current poses with tracker noise at every step: every step its own frames."""
    static = session.task_parameters(session.grid)
    rng = np.random.default_rng(seed)
    n, p, d, _ = static.A.shape
    A = np.array(np.broadcast_to(static.A, (n, p, d, d)))
    b = np.array(np.broadcast_to(static.b, (n, p, d)))
    yaw = rng.normal(size=(n, p)) * YAW_NOISE
    c, s = np.cos(yaw), np.sin(yaw)
    turn = np.broadcast_to(np.eye(d), (n, p, d, d)).copy()  # a small turn about z of x, y
    turn[..., 1, 1], turn[..., 1, 2], turn[..., 2, 1], turn[..., 2, 2] = c, -s, s, c
    A = turn @ A
    b[..., 1:3] += rng.normal(size=(n, p, 2)) * POSITION_NOISE
    return TaskParameters(A, b, static.available.copy())


def cpu_per_call(call, rounds: int, calls: int) -> tuple[float, float, float]:
    """Median, min and max over ``rounds`` of the CPU seconds per call of ``calls`` calls."""
    call()  # warm caches kept between reproductions, as a drag has them after its first step
    per_round = []
    for _ in range(rounds):
        start = time.process_time()
        for _ in range(calls):
            call()
        per_round.append((time.process_time() - start) / calls)
    return statistics.median(per_round), min(per_round), max(per_round)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=7)
    parser.add_argument("--calls", type=int, default=200)
    args = parser.parse_args()
    session = Session()
    model, grid = session.model, session.grid
    cases = {
        "static (the drag)": session.task_parameters(grid),
        "partly observed": partly_observed(session),
        "tracked": tracked(session),
    }
    k, p, d = model.means_.shape[1], model.n_frames_, model.n_features_
    print(f"TPGMM.reproduce on the dust task: K = {k}, P = {p}, d = {d}, T = {len(grid)}, "
          f"fusion='components', covariance='paper', input time")
    print(f"load average before: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    for name, task in cases.items():
        median, low, high = cpu_per_call(lambda task=task: model.reproduce(grid, task), args.rounds,
                                         args.calls if name != "tracked" else max(1, args.calls // 4))
        print(f"  {name:20s} {median * 1e3:7.3f} ms CPU per call (rounds {low * 1e3:.3f}-{high * 1e3:.3f})")
    print(f"load average after: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")


if __name__ == "__main__":
    main()
