"""Remembered frames (issue 23) on the two-frame planar problem: the movement starts along a curve
fixed in frame 1 (the start frame) and ends along a curve fixed in frame 2; 8 training
demonstrations, K = 5, held-out scenes (seeded).

``python benchmarks/memory_cases.py [--seeds 5] [--held 5]`` prints the held-out RMSE of
- every frame seen (the reference, about 0.13);
- (a) frame 1 seen at reproduction only while t < 0.2: dropped (the paper) and remembered
  (``fill_gaps(task, online=True)``, static and constant velocity);
- (b) trained on demonstrations where frame 1 is hidden for 0.2 <= t < 0.9: dropped (the paper)
  and filled before training (``fill_gaps(demo)``, offline).
Done when (a) and (b) remembered are within 20 % of the all-seen RMSE.
"""

from __future__ import annotations

import argparse
import sys
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from _two_frames import START, true_movement, two_frame_demos, with_availability  # noqa: E402

from workbench.model import TPGMM, fill_gaps  # noqa: E402


def _fit(demos) -> TPGMM:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return TPGMM(n_components=5).fit(demos)


def _rmse(rep, truth) -> float:
    return float(np.sqrt(((rep.mean - truth) ** 2).sum(1).mean()))


def _start_hidden(demos, low: float, high: float = np.inf):
    masks = []
    for demo in demos:
        mask = demo.available.copy()
        t = demo.data[:, 0]
        mask[(t >= low) & (t < high), START] = False
        masks.append(mask)
    return with_availability(demos, masks)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=5, help="training sets")
    parser.add_argument("--held", type=int, default=5, help="held-out scenes per training set")
    args = parser.parse_args()
    rows: dict[str, list[float]] = {}

    def add(name: str, value: float) -> None:
        rows.setdefault(name, []).append(value)

    for seed in range(args.seeds):
        demos = two_frame_demos(seed, n_demos=8)
        complete = _fit(demos)
        partial = _start_hidden(demos, 0.2, 0.9)
        dropped = _fit(partial)
        filled = _fit([fill_gaps(demo) for demo in partial])
        for held in two_frame_demos(1000 + seed, n_demos=args.held):
            t = held.data[:, 0]
            truth = true_movement(t, held.A[0], held.b[0])
            add("all seen", _rmse(complete.reproduce(t, held.task), truth))
            late = _start_hidden([held], 0.2)[0].task
            add("(a) frame 1 seen t < 0.2, dropped (paper)", _rmse(complete.reproduce(t, late), truth))
            for motion in ("static", "constant_velocity"):
                remembered = fill_gaps(late, motion=motion, online=True, times=t)
                add(f"(a) ... remembered, {motion}", _rmse(complete.reproduce(t, remembered), truth))
            add("(b) trained with frame 1 hidden 0.2-0.9, dropped (paper)",
                _rmse(dropped.reproduce(t, held.task), truth))
            add("(b) ... filled before training (static)", _rmse(filled.reproduce(t, held.task), truth))
    base = float(np.mean(rows["all seen"]))
    print(f"two-frame planar problem: 8 demos, K = 5, {args.seeds} training sets x {args.held} "
          "held-out scenes")
    for name, values in rows.items():
        mean = float(np.mean(values))
        print(f"  {name:58s} RMSE {mean:.3f}  ({mean / base:.2f} x all seen)")


if __name__ == "__main__":
    main()
