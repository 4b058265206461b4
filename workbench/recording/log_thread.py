"""One thread that logs the snapshots of every live recording to rerun, the recordings in turn.

A server records each tab's session; one logging thread per recording would make that many
threads wake at every event and compete for the interpreter lock with the redraws. Instead each
threaded :class:`~workbench.recording.recorder.Recorder` queues its snapshots and the process's
:class:`LogThread` serves the recorders round-robin: a recorder with queued snapshots logs them
as one batch (one flush), and one whose drag stopped a moment ago logs its skipped full outputs.
"""

from __future__ import annotations

import logging
import threading
import time
from typing import Protocol

log = logging.getLogger(__name__)

__all__ = ["POLL", "WAITED_RECENTLY", "LogThread", "Served", "shared_log_thread"]

POLL = 0.1
"""Seconds between two looks of the thread at its recorders' queues: a snapshot queued during a
drag does not wake it (waking it would switch threads under the interpreter lock at every drag,
while its logging waits for a moment without redraws anyway); a close or a wait does."""
WAITED_RECENTLY = 0.05
"""Seconds after one recorder waited its turn in which the next ones log without waiting: one
wait per round of the recorders, not one per recorder (eight tabs would wait eight times)."""


class Served(Protocol):
    """What the thread needs of a recorder."""

    def due(self, now: float) -> float | None:
        """Seconds until the recorder has something to log (0: now; None: nothing waits)."""

    def serve(self) -> bool:
        """Log what is due (may block briefly); True once the recorder is finished."""


class LogThread:
    """Serves the :class:`Served` recorders added to it on one daemon thread (started on the
    first :meth:`add`), each in turn; an exception of one is logged and never stops the others."""

    def __init__(self, name: str = "rerun-log") -> None:
        self.name = name
        self._condition = threading.Condition()
        self._served: list[Served] = []
        self._thread: threading.Thread | None = None
        self.waited_at = -float("inf")
        """``time.monotonic()`` when a recorder last waited its turn (``wait_turn``) on this
        thread: the recorders served right after it need not wait again (:data:`WAITED_RECENTLY`)."""

    def add(self, recorder: Served) -> None:
        with self._condition:
            self._served.append(recorder)
            if self._thread is None or not self._thread.is_alive():
                self._thread = threading.Thread(target=self._run, name=self.name, daemon=True)
                self._thread.start()
            self._condition.notify_all()

    def wake(self) -> None:
        """Look at the recorders now (something urgent was queued: a close, a wait); what is
        queued otherwise is seen within :data:`POLL` seconds."""
        with self._condition:
            self._condition.notify_all()

    @property
    def alive(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    def _ready(self) -> list[Served]:
        """Block until some recorder has something due; those recorders, in order."""
        with self._condition:
            while True:
                now = time.monotonic()
                waits = [(recorder, recorder.due(now)) for recorder in self._served]
                ready = [recorder for recorder, wait in waits if wait is not None and wait <= 0]
                if ready:
                    return ready
                pending = [wait for _, wait in waits if wait is not None]
                self._condition.wait(min([*pending, POLL]) if self._served else None)

    def _run(self) -> None:
        while True:
            for recorder in self._ready():
                try:
                    finished = recorder.serve()
                except Exception:  # a recorder's bug must not stop the others' logging
                    log.exception("recording: logging a batch failed")
                    finished = False
                if finished:
                    with self._condition:
                        self._served.remove(recorder)


_shared: LogThread | None = None
_shared_lock = threading.Lock()


def shared_log_thread() -> LogThread:
    """The process's logging thread for the live recordings."""
    global _shared
    with _shared_lock:
        if _shared is None:
            _shared = LogThread()
        return _shared
