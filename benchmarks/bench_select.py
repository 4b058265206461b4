"""Cross-validated model selection on a 100k-point tracked set: in-process, 2 local worker
processes, and a Dask cluster of 2 worker processes (``dask scheduler`` + ``dask worker``).

The set is ``bench_tracked.make_demos``: planar frames (``d = 5``) with tracker noise at every step
(a new frame pose at every one of the N steps) and every non-robot frame unseen at a random 20% of
the steps; default 10 demonstrations x 10,000 steps, P = 3. The sweep is ``cross_validate`` over
K = 2..4 with 4 folds (3 x (4 + 1) = 15 fits), the paper E-step.

BLAS threads: every process of the comparison runs numpy's BLAS with one thread (this script sets
``OMP_NUM_THREADS`` / ``OPENBLAS_NUM_THREADS`` / ``MKL_NUM_THREADS`` to 1 before numpy is imported;
its child processes, the pool's workers and the Dask processes, inherit it; Dask's nanny sets the
same for its workers anyway), so that N processes use N cores and the in-process run does not get
a second core through BLAS alone. ``--blas-threads 0`` leaves the environment as it is.

The Dask workers are started with glibc's trim and mmap thresholds set
(``workbench.cluster.WORKER_MALLOC``: dask's nanny fixes the trim threshold at 64 KiB, which
otherwise makes every large numpy temporary a fresh mmap); ``--only ...,dask-default-malloc``
adds a run with dask's settings.

Prints one line per executor: wall time, speed-up over in-process, whether the table is the same
bit for bit as the in-process one, and the worker processes that ran the fits; and the load
average around each run (the machine may be shared; a busy machine lowers the speed-up).

Run: ``python benchmarks/bench_select.py [--demos 10] [--steps 10000] [--frames 3] [--k 2:4]
[--cv 4] [--only local,processes,dask]``. Target (2-core machine): Dask with 2 workers >= 1.6x
faster than in-process.
"""

from __future__ import annotations

import argparse
import os
import sys

if __name__ == "__main__":
    _threads = next((a.split("=", 1)[1] for a in sys.argv if a.startswith("--blas-threads=")), "1")
    if _threads != "0":
        for _name in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
            os.environ[_name] = _threads

import subprocess  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from concurrent.futures import ProcessPoolExecutor  # noqa: E402
from multiprocessing import get_context  # noqa: E402
from pathlib import Path  # noqa: E402

from bench_tracked import make_demos  # noqa: E402

from workbench.cluster import WORKER_MALLOC, WORKER_QUIET  # noqa: E402
from workbench.model import cross_validate  # noqa: E402


def timed(demos, ks, folds, executor) -> tuple[object, float, tuple[float, float]]:
    """The table, its wall time and the 1-minute load average before and after."""
    load = os.getloadavg()[0]
    start = time.perf_counter()
    table = cross_validate(demos, ks, folds=folds, executor=executor)
    return table, time.perf_counter() - start, (load, os.getloadavg()[0])


def dask_cluster(folder: Path, n_workers: int, default_malloc: bool) -> tuple[list[subprocess.Popen], str]:
    """``dask scheduler`` and ``dask worker --nworkers N --nthreads 1`` on 127.0.0.1."""
    scheduler_file = folder / "scheduler.json"
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(sys.path), **WORKER_QUIET}
    if not default_malloc:  # see workbench.cluster.WORKER_MALLOC
        env.update(WORKER_MALLOC)
    scheduler = subprocess.Popen(
        [sys.executable, "-m", "dask", "scheduler", "--host", "127.0.0.1", "--port", "0",
         "--no-dashboard", "--scheduler-file", str(scheduler_file)],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env,
    )
    deadline = time.monotonic() + 60
    while not scheduler_file.exists() and time.monotonic() < deadline:
        time.sleep(0.2)
    worker = subprocess.Popen(
        [sys.executable, "-m", "dask", "worker", "--scheduler-file", str(scheduler_file),
         "--nworkers", str(n_workers), "--nthreads", "1", "--host", "127.0.0.1", "--no-dashboard"],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env,
    )
    return [worker, scheduler], str(scheduler_file)


def run_dask(demos, ks, folds, n_workers: int, default_malloc: bool):
    import distributed

    with tempfile.TemporaryDirectory() as folder:
        processes, scheduler_file = dask_cluster(Path(folder), n_workers, default_malloc)
        try:
            with distributed.Client(scheduler_file=scheduler_file, timeout="60s") as client:
                client.wait_for_workers(n_workers, timeout=120)
                print(f"  dask scheduler {client.scheduler.address}, {n_workers} workers", flush=True)
                return timed(demos, ks, folds, client.get_executor())
        finally:
            for process in processes:
                process.terminate()
                process.wait(30)


def report(name: str, table, seconds: float, load, reference) -> None:
    base_table, base_seconds = reference
    same = "reference" if table is base_table else ("yes" if table == base_table else "NO")
    speed = base_seconds / seconds
    print(f"{name:<22} {seconds:9.1f} {speed:9.2f}x   {same:<10} {len(table.workers)} "
          f"({', '.join(table.workers)})   load {load[0]:.1f} -> {load[1]:.1f}", flush=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--demos", type=int, default=10)
    parser.add_argument("--steps", type=int, default=10_000)
    parser.add_argument("--frames", type=int, default=3)
    parser.add_argument("--k", default="2:4")
    parser.add_argument("--cv", type=int, default=4)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--only", default="local,processes,dask")
    parser.add_argument("--blas-threads", default="1", help="BLAS threads per process (0: as set)")
    args = parser.parse_args()
    first, _, last = args.k.partition(":")
    ks = list(range(int(first), int(last or first) + 1))
    demos = make_demos(args.demos, args.steps, args.frames, tracked=True)
    n_fits = len(ks) * (args.cv + 1)
    print(f"set: {args.demos} demos x {args.steps} steps = {args.demos * args.steps} points, "
          f"P = {args.frames} tracked frames (a new pose every step, 20% unseen), d = 5; "
          f"K = {ks[0]}..{ks[-1]}, {args.cv} folds: {n_fits} fits; BLAS threads per process: "
          f"{os.environ.get('OPENBLAS_NUM_THREADS', 'default')}; {os.cpu_count()} CPUs", flush=True)
    print(f"{'executor':<22} {'wall [s]':>9} {'speed-up':>10}   {'same':<10} workers", flush=True)
    only = set(args.only.split(","))
    table, seconds, load = timed(demos, ks, args.cv, None)
    reference = (table, seconds)
    report("in-process", table, seconds, load, reference)
    if "processes" in only:
        with ProcessPoolExecutor(args.workers, mp_context=get_context("spawn")) as pool:
            report(f"processes:{args.workers}", *timed(demos, ks, args.cv, pool), reference)
    if "dask" in only:
        table = run_dask(demos, ks, args.cv, args.workers, False)
        report(f"dask ({args.workers} workers)", *table, reference)
    if "dask-default-malloc" in only:
        report("dask, dask's malloc", *run_dask(demos, ks, args.cv, args.workers, True), reference)
    best = reference[0].best
    print(f"best K = {best.n_components} (held-out log-likelihood {best.heldout_loglik:.4f} per point)")


if __name__ == "__main__":
    main()
