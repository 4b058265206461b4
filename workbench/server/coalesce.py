"""A worker thread that runs the newest job per key: drag events never queue up a backlog."""

from __future__ import annotations

import logging
import threading
from collections import OrderedDict
from collections.abc import Callable, Hashable

log = logging.getLogger(__name__)


class CoalescingWorker:
    """Runs submitted jobs on one thread; a job submitted under a key that is still pending
    replaces the pending one (the newest pose wins) and moves to the end of the queue.

    Jobs run in submission order of their latest submission. Exceptions are logged, never
    raised into the worker loop.
    """

    def __init__(self, name: str = "coalescing-worker") -> None:
        self._pending: OrderedDict[Hashable, Callable[[], object]] = OrderedDict()
        self._cond = threading.Condition()
        self._busy = False
        self._closed = False
        self.replaced = 0
        """How many pending jobs were dropped because a newer one came under the same key."""
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)
        self._thread.start()

    def submit(self, key: Hashable, job: Callable[[], object]) -> None:
        with self._cond:
            if self._closed:
                return
            if self._pending.pop(key, None) is not None:
                self.replaced += 1
            self._pending[key] = job
            self._cond.notify_all()

    def wait_idle(self, timeout: float = 10.0) -> bool:
        """Block until nothing is pending or running; False on timeout."""
        with self._cond:
            return self._cond.wait_for(lambda: not self._pending and not self._busy, timeout)

    def close(self, timeout: float = 5.0) -> None:
        with self._cond:
            self._closed = True
            self._pending.clear()
            self._cond.notify_all()
        if threading.current_thread() is not self._thread:
            self._thread.join(timeout)

    def _run(self) -> None:
        while True:
            with self._cond:
                self._cond.wait_for(lambda: self._pending or self._closed)
                if self._closed:
                    self._busy = False
                    self._cond.notify_all()
                    return
                jobs = list(self._pending.values())
                self._pending.clear()
                self._busy = True
            for job in jobs:
                try:
                    job()
                except Exception:
                    log.exception("workbench job failed")
            with self._cond:
                self._busy = False
                self._cond.notify_all()
