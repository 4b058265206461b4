"""Remembered frames in the Session and the robot run (issue 23): what remembering an occluded
frame changes on the bundled dust task, and what it costs.

Prints, for dust_1 seen only until t = 3 s (static: it does not move):
- the planned reproduction's largest distance from the all-seen one, remembered and dropped (the
  paper), in the task's units;
- a robot run with dust_1 occluded from 3 s to 6 s of wall time: its duration and waits, with and
  without the memory, and the wall-clock cost of the simulation (median of ``--repeat`` runs).

Run: ``python benchmarks/bench_memory_session.py [--repeat 3]``.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

from workbench.session import Session

FRAME = "dust_1"


def planned() -> None:
    seen, s = Session(), Session()
    s.set_observation_window(FRAME, 0.0, 3.0)
    s.set_remember(FRAME, True)
    base = seen.reproduction.mean[:, :3]
    remembered = np.linalg.norm(s.reproduction.mean[:, :3] - base, axis=1).max()
    dropped = np.linalg.norm(s.dropped_reproduction.mean[:, :3] - base, axis=1).max()
    print(f"plan, {FRAME} seen until 3 s: largest distance from the all-seen path "
          f"{remembered:.4f} m remembered, {dropped:.4f} m dropped (the paper)")


def runs(repeat: int) -> None:
    occlusion = {FRAME: [(3.0, 6.0)]}
    for remember in (False, True):
        s = Session()
        s.set_remember(FRAME, remember)
        times, run = [], None
        for _ in range(repeat):
            start = time.perf_counter()
            run = s.execute(occlusions=occlusion)
            times.append(time.perf_counter() - start)
        waited = sum(w1 - w0 for _, (w0, w1) in run.waits)
        print(f"robot run, {FRAME} occluded 3-6 s, {'remembered' if remember else 'dropped   '}: "
              f"{run.duration:.2f} s long, waited {waited:.2f} s, {len(run.wall_time)} control steps, "
              f"simulated in {statistics.median(times) * 1e3:.0f} ms "
              f"({statistics.median(times) / len(run.wall_time) * 1e3:.2f} ms per step)")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()
    planned()
    runs(args.repeat)


if __name__ == "__main__":
    main()
