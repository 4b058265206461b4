"""Running a server process on one CPU: ``workbench serve --cpu K``, which ``--workers N`` gives
worker ``i`` (the ``i``-th CPU this process may use) when there are at least ``N`` of them.

Why: a worker's drawing thread, its event loop and its recording's logging thread take turns
under one interpreter lock, and a drag's redraw is a few hundred small numpy calls whose cost is
mostly that of bringing their code and data into the cache. Left to the kernel, those threads
and the other workers' move between the cores, and each redraw starts on a cold one. Measured with
``benchmarks/bench_tabs.py --workers 2`` on a 2-core machine (eight recorded tabs at 20 Hz):
p95 drag-to-redraw x3.2-4.7 that of a lone tab with the workers unpinned, x2.4-2.7 pinned.

A fit runs in its own process (the server's fit worker), which is given back every CPU the
server could use before it was pinned, so a long fit is not squeezed onto the drawing's core.
Threads that exist before the pin (e.g. numpy's BLAS threads) keep their CPUs; every thread
started after it (viser's, the recorder's, rerun's) inherits the one CPU.

On a platform without ``os.sched_setaffinity`` (macOS, Windows) nothing is pinned.
"""

from __future__ import annotations

import os

__all__ = ["pin", "restore", "unpinned", "usable_cpus", "worker_cpus"]

_UNPINNED: frozenset[int] | None = None


def usable_cpus() -> list[int] | None:
    """The CPUs this process may run on, in order, or None where that cannot be known or set."""
    if not hasattr(os, "sched_getaffinity") or not hasattr(os, "sched_setaffinity"):
        return None
    return sorted(os.sched_getaffinity(0))


def worker_cpus(n_workers: int) -> list[int | None]:
    """The CPU of each of ``n_workers`` workers: the usable CPUs in order when there are at least
    ``n_workers`` of them, else None for every worker (more workers than CPUs: the kernel places
    them, as pinning two workers to one CPU would only make them wait for each other)."""
    cpus = usable_cpus()
    if cpus is None or len(cpus) < n_workers:
        return [None] * n_workers
    return list(cpus[:n_workers])


def pin(cpu: int) -> None:
    """Run this process's current thread, and every thread it starts from now on, on ``cpu``.

    Raises
    ------
    ValueError
        if ``cpu`` is not one this process may use, or the platform cannot pin.
    """
    global _UNPINNED
    cpus = usable_cpus()
    if cpus is None:
        raise ValueError("--cpu needs Linux (os.sched_setaffinity); leave it out on this platform")
    if cpu not in cpus:
        raise ValueError(f"--cpu {cpu}: this process may use CPUs {cpus}; pick one of them")
    if _UNPINNED is None:
        _UNPINNED = frozenset(cpus)
    os.sched_setaffinity(0, {cpu})


def unpinned() -> frozenset[int] | None:
    """The CPUs this process could use before :func:`pin`, or None if it was not pinned."""
    return _UNPINNED


def restore(cpus: frozenset[int] | None) -> None:
    """Run the current thread on ``cpus`` again (the fit worker: those of its unpinned server);
    None leaves it as it is."""
    if cpus:
        os.sched_setaffinity(0, set(cpus))
