"""Executors for model-selection sweeps: ``local``, ``processes[:N]`` or ``dask://HOST:PORT``.

Dask is optional (``pip install -e ".[cluster]"``) and imported only for a ``dask://`` address.
The model layer (:func:`workbench.model.cross_validate`) takes the executor this module opens;
how the demonstrations reach it once is in :mod:`workbench.model.channels`.
"""

from __future__ import annotations

import multiprocessing
import os
import sys
from concurrent.futures import Executor, ProcessPoolExecutor
from typing import Any

__all__ = [
    "BLAS_THREAD_VARIABLES", "WORKER_ENV", "WORKER_MALLOC", "WORKER_QUIET", "SweepExecutor",
    "dask_address",
    "open_sweep_executor",
]

INSTALL = 'pip install -e ".[cluster]" (or pip install "distributed>=2024.1")'


def _how_to_start(address: str) -> str:
    host, _, port = address[len("tcp://"):].rpartition(":")
    return (
        f"start one with `dask scheduler --host {host} --port {port}` and its workers with "
        f"`{WORKER_ENV} dask worker {address} --nworkers 2 --nthreads 1`"
    )

DEFAULT_TIMEOUT = 10.0
"""Seconds to wait for a Dask scheduler to answer (and for its first worker)."""
BLAS_THREAD_VARIABLES = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")
"""Set to 1 for the worker processes of ``processes:N``, as dask's nanny does for its workers:
N processes of one BLAS thread each share the cores instead of oversubscribing them."""
WORKER_MALLOC = {"MALLOC_TRIM_THRESHOLD_": "134217728", "MALLOC_MMAP_THRESHOLD_": "33554432"}
"""The glibc settings to start Dask workers with for this numpy work (128 MiB, 32 MiB). Dask's
nanny starts its workers with ``MALLOC_TRIM_THRESHOLD_=65536`` (unless the environment sets it),
which switches off glibc's adaptive mmap threshold: every numpy temporary above 128 KiB is then a
fresh ``mmap`` whose pages fault in again, and the heap is trimmed after each large free. An EM
fit at 100k points then takes ~2.5x the CPU with the mmap threshold unset, ~1.3x with it set;
with both it runs as in an ordinary process."""
WORKER_QUIET = {
    "DASK_DISTRIBUTED__WORKER__PROFILE__ENABLED": "False",
    "DASK_DISTRIBUTED__ADMIN__TICK__INTERVAL": "1s",
    "DASK_DISTRIBUTED__ADMIN__SYSTEM_MONITOR__INTERVAL": "5s",
    "DASK_DISTRIBUTED__WORKER__MEMORY__MONITOR_INTERVAL": "5s",
}
"""Dask worker settings that leave the interpreter lock to the fits: no statistical profiler,
and the event loop's tick and monitors at 1-5 s instead of 20-500 ms. Each wakes the worker's event
loop thread, which then competes with the fit's numpy calls for the lock (a sweep at 100k points:
108 -> 100 s on the 2-core machine, ``benchmarks/bench_select.py``)."""
WORKER_ENV = " ".join(f"{name}={value}" for name, value in {**WORKER_MALLOC, **WORKER_QUIET}.items())
"""``WORKER_MALLOC`` and ``WORKER_QUIET`` as a shell prefix of ``dask worker``."""


class SweepExecutor:
    """An executor opened from a spec, with its label; ``close()`` (or ``with``) releases it.

    Attributes
    ----------
    executor : the ``concurrent.futures.Executor``, or None for ``local`` (in-process)
    label : the spec as given, e.g. ``"processes:2"``, ``"dask://127.0.0.1:8786"``
    """

    def __init__(self, executor: Executor | None, label: str, closers: tuple = ()) -> None:
        self.executor, self.label, self._closers = executor, label, closers

    def close(self) -> None:
        closers, self._closers = self._closers, ()
        for close in closers:
            close()

    def __enter__(self) -> SweepExecutor:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()


def dask_address(spec: str) -> str:
    """``"dask://HOST:PORT"`` as the scheduler address ``"tcp://HOST:PORT"``."""
    rest = spec[len("dask://"):]
    host, sep, port = rest.rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise ValueError(f"--executor {spec}: expected dask://HOST:PORT, e.g. dask://127.0.0.1:8786")
    return f"tcp://{host}:{int(port)}"


def open_sweep_executor(spec: str, timeout: float = DEFAULT_TIMEOUT) -> SweepExecutor:
    """Open ``local``, ``processes`` / ``processes:N`` or ``dask://HOST:PORT``.

    Raises ``ValueError`` saying what to do for a bad spec, a missing ``distributed``, an
    unreachable scheduler or one without workers.
    """
    if spec == "local":
        return SweepExecutor(None, spec)
    if spec == "processes" or spec.startswith("processes:"):
        return _process_pool(spec)
    if spec.startswith("dask://"):
        return _dask(spec, timeout)
    raise ValueError(f"--executor {spec!r}: give local, processes[:N] or dask://HOST:PORT")


def _process_pool(spec: str) -> SweepExecutor:
    count = spec.partition(":")[2]
    if count and not count.isdigit():
        raise ValueError(f"--executor {spec}: N of processes:N must be a whole number, e.g. processes:2")
    workers = int(count) if count else (os.cpu_count() or 1)
    if not 1 <= workers <= 256:
        raise ValueError(f"--executor {spec}: N must be between 1 and 256, got {workers}")
    saved = {name: os.environ.get(name) for name in BLAS_THREAD_VARIABLES}
    for name in BLAS_THREAD_VARIABLES:
        os.environ.setdefault(name, "1")  # the workers (spawned later) inherit it; this process keeps its own

    def restore() -> None:
        for name, value in saved.items():
            if value is None:
                os.environ.pop(name, None)
            else:
                os.environ[name] = value

    pool = ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn"))
    return SweepExecutor(pool, f"processes:{workers}", (pool.shutdown, restore))


def _dask(spec: str, timeout: float) -> SweepExecutor:
    address = dask_address(spec)
    try:
        import distributed
    except ImportError:
        raise ValueError(f"--executor {spec}: dask.distributed is not installed; {INSTALL}") from None
    try:
        client = distributed.Client(address, timeout=f"{float(timeout)}s")
    except (OSError, TimeoutError) as error:
        raise ValueError(
            f"--executor {spec}: no Dask scheduler answers at {address} ({error}); {_how_to_start(address)}"
        ) from None
    try:
        client.wait_for_workers(1, timeout=float(timeout))
    except (OSError, TimeoutError):
        client.close()
        raise ValueError(
            f"--executor {spec}: the scheduler at {address} has no workers; start them with "
            f"`{WORKER_ENV} dask worker {address} --nworkers 2 --nthreads 1`"
        ) from None
    _check_worker_malloc(client)
    return SweepExecutor(client.get_executor(), spec, (client.close,))


def _malloc_settings() -> dict[str, str | None]:
    return {name: os.environ.get(name) for name in WORKER_MALLOC}


def _check_worker_malloc(client: Any) -> None:
    """Note (one line on stderr) when a worker runs with other glibc settings than
    :data:`WORKER_MALLOC` (e.g. dask's defaults): the sweep then runs up to ~2.5x slower."""
    if any(settings != WORKER_MALLOC for settings in client.run(_malloc_settings).values()):
        print(
            "workbench: note: the Dask workers run with glibc's malloc set as dask's nanny sets it, "
            f"which makes numpy's large temporaries slow (up to ~2.5x); start them with `{WORKER_ENV} "
            "dask worker ...`",
            file=sys.stderr,
        )
