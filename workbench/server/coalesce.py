"""Coalesced jobs: drag events never queue up a backlog, and many tabs take turns.

Each browser tab (view) submits its jobs (a drag, a redraw) to its own :class:`Lane`. A job
submitted under a key that is still pending in the lane replaces the pending one (the newest pose
wins). The lanes of a process share one :class:`CoalescingScheduler`, whose thread runs the lanes
in turn, each lane's whole batch at a time.

Why one shared thread instead of one per tab: the drawing is Python under one interpreter lock, so
eight threads that each redraw their own tab do not run in parallel; they hand the lock to one
another every switch interval and each redraw takes eight times as long, while the event loop
that receives the drags (and sends the redraws) waits its turn behind all of them. One thread
that serves the tabs in turn gives the event loop the lock between jobs and answers the tabs
round-robin, so under load every tab is answered within one round of the others' batches.

A job may also be submitted for later (:meth:`Lane.submit_later`): the scheduler's threads wait
for its due time and then submit it as above (e.g. a plot that waits out its rate limit).
"""

from __future__ import annotations

import heapq
import itertools
import logging
import threading
import time
from collections import OrderedDict, deque
from collections.abc import Callable, Hashable

log = logging.getLogger(__name__)

__all__ = ["CoalescingScheduler", "Lane", "shared_scheduler"]


class Lane:
    """One view's queue of coalesced jobs on a :class:`CoalescingScheduler`.

    Jobs of one lane run one at a time, in submission order of their latest submission; a lane
    never runs on two threads at once. Exceptions are logged, never raised into the scheduler.
    """

    def __init__(self, scheduler: CoalescingScheduler, name: str) -> None:
        self.name = name
        self._scheduler = scheduler
        self._pending: OrderedDict[Hashable, Callable[[], object]] = OrderedDict()
        self._busy = False
        self._queued = False  # waiting in the scheduler's ready queue
        self._closed = False
        self._runner: threading.Thread | None = None
        self._later: set[Hashable] = set()  # keys of jobs waiting for their due time
        self.replaced = 0
        """How many pending jobs were dropped because a newer one came under the same key."""

    def submit(self, key: Hashable, job: Callable[[], object]) -> None:
        with self._scheduler.condition:
            if self._closed:
                return
            if self._pending.pop(key, None) is not None:
                self.replaced += 1
            self._pending[key] = job
            self._scheduler.ready(self)

    def submit_later(self, key: Hashable, delay: float, job: Callable[[], object]) -> None:
        """Submit ``job`` under ``key`` in ``delay`` seconds, unless a job under ``key`` is already
        waiting for its time (that one stays: it comes first). Counts as pending for
        :meth:`wait_idle`."""
        with self._scheduler.condition:
            if self._closed or key in self._later:
                return
            self._later.add(key)
            self._scheduler.at(time.monotonic() + max(0.0, delay), self, key, job)

    @property
    def others_waiting(self) -> bool:
        """True when another lane is ready and waits for its turn (the server is busy with other
        tabs): work that can wait a little, such as a plot, gives them the turn first."""
        with self._scheduler.condition:
            return any(lane is not self for lane in self._scheduler._ready)

    def wait_idle(self, timeout: float = 10.0) -> bool:
        """Block until nothing of this lane is pending, waiting for its time or running; False
        on timeout."""
        if threading.current_thread() is self._runner:
            raise RuntimeError(f"{self.name}: wait_idle from one of its own jobs would never return")
        with self._scheduler.condition:
            return self._scheduler.condition.wait_for(
                lambda: not self._pending and not self._busy and not self._later, timeout
            )

    def close(self, timeout: float = 5.0) -> None:
        """Drop the pending jobs and refuse new ones; wait (up to ``timeout``) for a running one."""
        with self._scheduler.condition:
            self._closed = True
            self._pending.clear()
            self._later.clear()
            if threading.current_thread() is not self._runner:
                self._scheduler.condition.wait_for(lambda: not self._busy, timeout)


class CoalescingScheduler:
    """Threads that run the ready lanes in turn (see the module docstring).

    Parameters
    ----------
    threads : how many lanes may run at once (jobs are Python under one interpreter lock, so
        more threads do not add speed; a second one only keeps the others going while a job
        waits, e.g. on a Session lock)
    name : the threads' name prefix
    """

    def __init__(self, threads: int = 1, name: str = "workbench-draw") -> None:
        if threads < 1:
            raise ValueError(f"a scheduler needs at least one thread, got {threads}")
        self.condition = threading.Condition()
        self._ready: deque[Lane] = deque()
        self._running = 0  # lanes whose jobs are running now
        self._timed: list[tuple[float, int, Lane, Hashable, Callable[[], object]]] = []  # a heap
        self._order = itertools.count()
        self._threads = [
            threading.Thread(target=self._run, name=f"{name}-{i}", daemon=True)
            for i in range(threads)
        ]
        for thread in self._threads:
            thread.start()

    def lane(self, name: str = "lane") -> Lane:
        """A new lane (one per view)."""
        return Lane(self, name)

    def ready(self, lane: Lane) -> None:
        """Queue ``lane`` for a turn unless it is queued or running; hold :attr:`condition`."""
        if not lane._queued and not lane._busy:
            lane._queued = True
            self._ready.append(lane)
            # all: ``wait_idle`` callers share the condition, and one of them must not take
            # the wake-up meant for an idle worker thread
            self.condition.notify_all()

    def at(self, due: float, lane: Lane, key: Hashable, job: Callable[[], object]) -> None:
        """Submit ``job`` to ``lane`` under ``key`` at ``due`` (``time.monotonic()``); hold
        :attr:`condition` (see :meth:`Lane.submit_later`)."""
        heapq.heappush(self._timed, (due, next(self._order), lane, key, job))
        # A thread of ours asking (a job scheduling its follow-up) looks at the timed jobs when
        # it is done; the others wait with a timeout and need waking only for an earlier job.
        alone = len(self._threads) == 1 and threading.current_thread() is self._threads[0]
        if not alone and self._timed[0][0] == due:
            self.condition.notify_all()

    def _release_due(self) -> float | None:
        """Submit the timed jobs that are due; seconds until the next one (None: none waits).
        Hold :attr:`condition`."""
        now = time.monotonic()
        while self._timed and self._timed[0][0] <= now:
            _, _, lane, key, job = heapq.heappop(self._timed)
            if lane._closed or key not in lane._later:
                continue
            lane._later.discard(key)
            if self._pending_replaced(lane, key, job):
                lane.replaced += 1
            self.ready(lane)
        return self._timed[0][0] - now if self._timed else None

    @staticmethod
    def _pending_replaced(lane: Lane, key: Hashable, job: Callable[[], object]) -> bool:
        replaced = lane._pending.pop(key, None) is not None
        lane._pending[key] = job
        return replaced

    def wait_quiet(self, timeout: float) -> bool:
        """Block until no lane is ready or running (no view has anything to draw), at most
        ``timeout`` seconds; True if it is quiet.

        For background work that can wait a little, such as the rerun logging of a recording:
        run between the redraws instead of taking the interpreter lock from them (a thread that
        wants the lock gets it from a running one within the switch interval, 5 ms, so a
        concurrent logger delays every redraw it overlaps).
        """
        with self.condition:
            return self.condition.wait_for(lambda: not self._ready and not self._running, timeout)

    def _next(self) -> tuple[Lane, list[Callable[[], object]]]:
        with self.condition:
            while True:
                wait = self._release_due()
                if not self._ready:
                    self.condition.wait(wait)
                    continue
                lane = self._ready.popleft()
                lane._queued = False
                if lane._pending:
                    jobs = list(lane._pending.values())
                    lane._pending.clear()
                    lane._busy = True
                    lane._runner = threading.current_thread()
                    self._running += 1
                    return lane, jobs

    def _run(self) -> None:
        while True:
            lane, jobs = self._next()
            for job in jobs:
                try:
                    job()
                except Exception:
                    log.exception("%s: workbench job failed", lane.name)
            with self.condition:
                self._running -= 1
                lane._busy = False
                lane._runner = None
                if lane._pending and not lane._closed:
                    self.ready(lane)  # to the back of the queue: the other tabs go first
                self.condition.notify_all()
            time.sleep(0)  # hand the interpreter lock to the event loop: it sends this batch now


_shared: CoalescingScheduler | None = None
_shared_lock = threading.Lock()


def shared_scheduler() -> CoalescingScheduler:
    """The process's scheduler for the views' jobs (started on first use)."""
    global _shared
    with _shared_lock:
        if _shared is None:
            _shared = CoalescingScheduler()
        return _shared

