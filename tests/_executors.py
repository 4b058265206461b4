"""A fit executor that holds jobs until the test releases them (deterministic "refit in progress")."""

from __future__ import annotations

import threading
from concurrent.futures import ThreadPoolExecutor


class HeldExecutor(ThreadPoolExecutor):
    """A real one-thread fit executor that, after :meth:`hold`, keeps each job waiting until
    :meth:`release`: a fit "in progress" for exactly as long as a test needs, with no timing."""

    def __init__(self) -> None:
        super().__init__(max_workers=1)
        self.started = threading.Event()
        """Set when a held job is running (and waiting for :meth:`release`)."""
        self._holding = False
        self._release = threading.Event()

    def hold(self) -> None:
        self._holding = True
        self._release.clear()
        self.started.clear()

    def release(self) -> None:
        self._holding = False
        self._release.set()

    def submit(self, fn, /, *args, **kwargs):
        if not self._holding:
            return super().submit(fn, *args, **kwargs)

        def held():
            self.started.set()
            if not self._release.wait(120):
                raise TimeoutError("the test never released the held fit")
            return fn(*args, **kwargs)

        return super().submit(held)
