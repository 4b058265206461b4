"""Cost of a simulated robot run (``Session.execute``) per control step, on the bundled dust data.

A control step evaluates the GMR at one phase under the current availability (the Gaussian
products are cached per availability pattern) and moves the robot: the LQR (planned once over the
remaining movement, again when what is seen changes) or the spring-damper. For scale it also
times what a naive step would cost: a full reproduction over the task's time grid. Not a test:
run it by hand, ``python benchmarks/bench_execute.py [--repeat 10]``.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from workbench.session import Session


def best_of(fn, repeat: int) -> tuple[float, object]:
    """Fastest wall time of ``repeat`` calls (s) and the last result."""
    best, result = float("inf"), None
    for _ in range(repeat):
        start = time.perf_counter()
        result = fn()
        best = min(best, time.perf_counter() - start)
    return best, result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=10)
    parser.add_argument("--dt", type=float, default=0.05, help="control step (s)")
    args = parser.parse_args()

    session = Session()
    frame = session.movable_frames[-2]
    cases = {
        "free run": None,
        f"{frame} occluded 1-6 s": {frame: [(1.0, 6.0)]},
        f"{frame} occluded from 1 s on": {frame: [(1.0, float("inf"))]},
    }
    print(f"dust task: K = {session.settings['n_components']}, P = {len(session.frame_names)}, "
          f"D = {len(session.task.output_names)}, dt = {args.dt} s")
    for fusion, controller in (("components", "lqr"), ("components", "spring_damper"), ("frames", "lqr")):
        session.refit(fusion=fusion)
        for label, occlusions in cases.items():
            seconds, run = best_of(
                lambda o=occlusions, c=controller: session.execute(o, dt=args.dt, controller=c), args.repeat
            )
            steps = len(run.wall_time)
            print(
                f"  {controller:13s} fusion={fusion:10s} {label:28s}: {steps:4d} steps, "
                f"{seconds * 1e3:7.1f} ms, "
                f"{seconds / steps * 1e6:6.1f} us per control step "
                f"({'completed' if run.completed else 'stopped'} at {run.duration:.2f} s)"
            )
    session.refit(fusion="components")
    t = session.t
    task = session.task_parameters(t, session.availability())
    full, _ = best_of(lambda: session.model.reproduce(t, task), args.repeat * 5)
    print(f"  for scale: one full reproduction (T = {len(t)}) costs {full * 1e6:.0f} us")
    gmr = session.reference_field()
    seen = np.ones(len(session.frame_names), dtype=bool)
    one, _ = best_of(lambda: [gmr.evaluate(2.5, seen) for _ in range(1000)], args.repeat)
    print(f"  one cached GMR evaluation at a single phase: {one * 1e3:.1f} us")
    free = session.execute(dt=args.dt, controller="spring_damper")
    task = session.task_parameters(free.phase)
    reference = session.model.reproduce(free.phase, task).mean
    dims = list(session.task.position_dims)
    error = np.linalg.norm(free.position[:, dims] - reference[:, dims], axis=1)
    speed = np.linalg.norm(np.diff(reference[:, dims], axis=0), axis=1) / args.dt
    print(
        f"spring-damper free run vs the reproduction at the same phase: position error max "
        f"{error.max() * 100:.1f} cm "
        f"(at phase {free.phase[np.argmax(error)]:.2f} s), median {np.median(error) * 100:.2f} cm, "
        f"at the end {error[-1] * 1000:.2f} mm; reference speed max {speed.max():.2f} m/s, "
        f"median {np.median(speed):.2f} m/s (lag 2 u / omega, omega = {free.omega:g} rad/s)"
    )


if __name__ == "__main__":
    main()
