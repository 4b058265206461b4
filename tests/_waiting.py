"""Waiting in tests for what another thread does (a render, a fit's progress): polled, with a
generous timeout that only a failing test ever reaches (no timing is asserted)."""

from __future__ import annotations

import time
from collections.abc import Callable


def wait_until(predicate: Callable[[], object], timeout: float = 60.0) -> bool:
    """Whether ``predicate()`` holds within ``timeout`` seconds (polled every 10 ms)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.01)
    return bool(predicate())
