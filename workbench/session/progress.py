"""Progress of running fits: what a fit reports, and how it travels back from a worker process.

A Session fit (:meth:`Session.refit <workbench.session.modelling.ModellingMixin.refit>`,
:meth:`~workbench.session.modelling.ModellingMixin.select_model_size`) calls its ``progress``
callback with a :class:`FitProgress` after every EM iteration (and, in a BIC scan, after each
``K``). Progress is for display only: it is not an event, never recorded and never replayed.

Fits in the calling thread or on a thread pool call the callback directly. A fit on a process
pool cannot call a closure of this process, so :class:`ProgressProcessPool` gives each of its
workers, when it starts, the writing end of one pipe; a job submitted with :func:`submit_fit`
carries only a route number, its worker writes ``(route, message)`` pairs, and a reader thread
here (:class:`ProgressRelay`) calls the callback opened for that route. A job's last message is
a done mark, written before its result is returned, so when :meth:`FitJob.result` returns every
message of the fit has been delivered: no progress arrives after the fit has landed.
"""

from __future__ import annotations

import itertools
import logging
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import BrokenExecutor, CancelledError, Executor, Future, ProcessPoolExecutor
from dataclasses import dataclass
from multiprocessing.context import BaseContext
from typing import Any

from workbench.lifeline import exit_with_parent

__all__ = [
    "FitJob", "FitProgress", "ProgressCallback", "ProgressProcessPool", "ProgressRelay", "SweepProgress",
    "submit_fit",
]

log = logging.getLogger(__name__)

DONE_WAIT = 10.0
"""Seconds a finished job waits for its done mark (it is already in the pipe; only a worker
killed mid-write could keep it away)."""
POLL_PERIOD = 0.25
"""Seconds between the relay thread's checks whether it should stop."""


@dataclass(frozen=True)
class FitProgress:
    """One step of a running fit, for a progress display.

    Attributes
    ----------
    n_components : int, the ``K`` being fitted
    iteration : int, EM iterations done in that fit (from 1)
    log_likelihood : float, mean log-likelihood per point after that iteration's E-step
    k_range : tuple of int, the ``K`` values of a BIC scan, increasing; ``()`` for a single fit
    bic : float or None, the BIC of ``n_components`` once a scan has fitted it (``iteration``
        and ``log_likelihood`` are then those of its last iteration), else None
    """

    n_components: int
    iteration: int
    log_likelihood: float
    k_range: tuple[int, ...] = ()
    bic: float | None = None

    def describe(self) -> str:
        """One line for a status display, e.g. ``"Fitting K = 6: iteration 12, log-likelihood
        -3.412 per point"`` or ``"Computing BIC: K = 4 of 2..10 done (BIC -1,234)"``."""
        fit = f"iteration {self.iteration}, log-likelihood {self.log_likelihood:.3f} per point"
        if not self.k_range:
            return f"Fitting K = {self.n_components}: {fit}"
        scan = f"Computing BIC: K = {self.n_components} of {self.k_range[0]}..{self.k_range[-1]}"
        if self.bic is None:
            return f"{scan}, {fit}"
        return f"{scan} done (BIC {self.bic:,.0f})"


@dataclass(frozen=True)
class SweepProgress:
    """Fits done in a cross-validation sweep (one message after each fit; see
    :meth:`~workbench.session.modelling.ModellingMixin.cross_validate_model_size`).

    Attributes
    ----------
    done, total : int, fits done and in all (every K times the folds plus one, on all data)
    k_range : tuple of int, the ``K`` values compared
    """

    done: int
    total: int
    k_range: tuple[int, ...]
    bic = None  # as FitProgress: a display throttles messages without a BIC

    def describe(self) -> str:
        """E.g. ``"Cross-validating K = 2..8: 12 of 49 fits done"``."""
        return (f"Cross-validating K = {self.k_range[0]}..{self.k_range[-1]}: {self.done} of "
                f"{self.total} fits done")


ProgressCallback = Callable[[FitProgress | SweepProgress], Any]


def guarded(callback: ProgressCallback | None) -> ProgressCallback | None:
    """``callback`` with its exceptions logged instead of raised: a broken progress display must
    not abort the fit it shows."""
    if callback is None:
        return None

    def call(message: FitProgress) -> None:
        try:
            callback(message)
        except Exception:
            log.exception("fit progress callback %r failed", callback)

    return call


class ProgressRelay:
    """Messages from fit worker processes to callbacks in this process, by route.

    Parameters
    ----------
    context : the multiprocessing context of the pool (its pipe and lock must be of the same
        start method as the workers)
    """

    def __init__(self, context: BaseContext) -> None:
        self.reader, self.writer = context.Pipe(duplex=False)
        self.write_lock = context.Lock()
        """Workers hold it while writing one message (several workers share the pipe)."""
        self._lock = threading.Lock()
        self._routes: dict[int, tuple[ProgressCallback, threading.Event]] = {}
        self._numbers = itertools.count(1)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._read, name="workbench-fit-progress", daemon=True)
        self._thread.start()

    def open(self, callback: ProgressCallback) -> int:
        """A new route whose messages go to ``callback`` (called on the relay thread)."""
        with self._lock:
            route = next(self._numbers)
            self._routes[route] = (callback, threading.Event())
        return route

    def finish(self, route: int, wait: bool = True) -> None:
        """Close ``route``; with ``wait``, first wait until its done mark has been read (all its
        messages delivered)."""
        with self._lock:
            entry = self._routes.get(route)
        if entry is not None and wait:
            deadline = time.monotonic() + DONE_WAIT
            while not entry[1].wait(POLL_PERIOD) and not self._stop.is_set():
                if time.monotonic() > deadline:
                    log.warning("fit progress: route %d never finished; its last messages are "
                                "dropped", route)
                    break
        with self._lock:
            self._routes.pop(route, None)

    def close(self) -> None:
        """Stop the reader thread and close this process's ends of the pipe."""
        self._stop.set()
        if self._thread is not threading.current_thread():
            self._thread.join(2 * POLL_PERIOD + 1.0)
        if not self._thread.is_alive():  # never close a pipe a live reader may be reading
            self.reader.close()
        self.writer.close()

    def _read(self) -> None:
        while not self._stop.is_set():
            try:
                if not self.reader.poll(POLL_PERIOD):
                    continue
                route, message = self.reader.recv()
            except (EOFError, OSError):
                return
            except Exception:  # e.g. a message a worker killed mid-write left unreadable
                log.exception("fit progress: unreadable message dropped")
                continue
            with self._lock:
                entry = self._routes.get(route)
            if entry is None:
                continue
            callback, done = entry
            if message is None:
                done.set()
                continue
            try:
                callback(message)
            except Exception:
                log.exception("fit progress callback %r failed", callback)


class ProgressProcessPool(ProcessPoolExecutor):
    """A ``ProcessPoolExecutor`` whose workers can report the progress of their fits.

    Takes the arguments of ``ProcessPoolExecutor``; ``initializer(*initargs)`` still runs in each
    worker. :attr:`progress_relay` carries the messages; it stops when the pool is shut down with
    ``wait=True``.
    """

    def __init__(
        self,
        max_workers: int | None = None,
        mp_context: BaseContext | None = None,
        initializer: Callable[..., Any] | None = None,
        initargs: tuple = (),
    ) -> None:
        import multiprocessing

        context = mp_context if mp_context is not None else multiprocessing.get_context("spawn")
        self.progress_relay = ProgressRelay(context)
        relay = self.progress_relay
        super().__init__(
            max_workers=max_workers, mp_context=context, initializer=_start_worker,
            initargs=(relay.writer, relay.write_lock, initializer, tuple(initargs)),
        )

    def shutdown(self, wait: bool = True, *, cancel_futures: bool = False) -> None:
        super().shutdown(wait=wait, cancel_futures=cancel_futures)
        if wait:
            self.progress_relay.close()


class FitJob:
    """A fit submitted with :func:`submit_fit`; :meth:`result` returns once the fit and all of
    its progress messages are through."""

    def __init__(self, future: Future, relay: ProgressRelay | None = None, route: int = 0) -> None:
        self.future = future
        self._relay, self._route = relay, route

    def result(self) -> Any:
        """The fit's result (its exception re-raised); ``BrokenExecutor`` if the worker died."""
        if self._relay is None:
            return self.future.result()
        try:
            result = self.future.result()
        except (BrokenExecutor, CancelledError):
            self._relay.finish(self._route, wait=False)  # no done mark: the job never ended
            raise
        except BaseException:
            self._relay.finish(self._route)
            raise
        self._relay.finish(self._route)
        return result


def submit_fit(
    executor: Executor,
    function: Callable[..., Any],
    args: Sequence[Any],
    kwargs: Mapping[str, Any],
    progress: ProgressCallback | None,
) -> FitJob:
    """Submit ``function(*args, progress=..., **kwargs)`` to ``executor`` so that its progress
    reaches ``progress`` in this process.

    A :class:`ProgressProcessPool` relays it; any other process pool cannot (its jobs then run
    with ``progress=None``); thread executors call ``progress`` directly. Raises what
    ``executor.submit`` raises (``RuntimeError`` when it is shut down).
    """
    relay = getattr(executor, "progress_relay", None)
    if progress is not None and isinstance(relay, ProgressRelay):
        route = relay.open(progress)
        try:
            future = executor.submit(_run_routed, route, function, tuple(args), dict(kwargs))
        except BaseException:
            relay.finish(route, wait=False)
            raise
        return FitJob(future, relay, route)
    if isinstance(executor, ProcessPoolExecutor):
        progress = None  # a closure cannot cross to another process
    return FitJob(executor.submit(function, *args, progress=progress, **kwargs))


# -- in the worker process ------------------------------------------------------------------------

_channel: tuple[Any, Any] | None = None
"""``(pipe writer, write lock)`` of this worker process, set by :func:`_start_worker`."""


def _start_worker(writer: Any, lock: Any, initializer: Callable[..., Any] | None, initargs: tuple) -> None:
    global _channel
    _channel = (writer, lock)
    exit_with_parent()  # a server killed with -9 leaves no fit worker behind
    if initializer is not None:
        initializer(*initargs)


def _send(route: int, message: FitProgress | None) -> None:
    """Send one message to the server's relay; once the relay is gone (the server is shutting
    down and closed its end) nobody is left to show progress to, so the fit goes on silently."""
    global _channel
    if _channel is None:
        return
    writer, lock = _channel
    with lock:
        try:
            writer.send((route, message))
        except OSError:  # BrokenPipeError and the like: the reading end was closed
            _channel = None


class _RouteReporter:
    """The progress callback of a routed job in the worker: each message goes into the pipe."""

    def __init__(self, route: int) -> None:
        self.route = route

    def __call__(self, message: FitProgress) -> None:
        _send(self.route, message)


def _run_routed(route: int, function: Callable[..., Any], args: tuple, kwargs: dict) -> Any:
    """Run a fit in the worker with its progress sent on ``route``, then the done mark."""
    try:
        return function(*args, progress=_RouteReporter(route), **kwargs)
    finally:
        _send(route, None)
