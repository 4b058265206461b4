"""What a Session computes from its state, cached on exactly what each computation read.

:meth:`Derived.get` runs a computation while the :class:`~workbench.session.state.Store` collects
the parts it reads (also through other derived outputs it asks for), and keeps the result with the
revisions of those parts. The next call returns the kept result while none of them has changed:
moving a frame recomputes the reproduction (it reads the poses) but not the novelty ranges of the
demonstrations (they read only the demonstration set). Nobody lists an output's dependencies by
hand, so an output cannot go stale because a list was forgotten.
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Hashable
from typing import Any

from workbench.session.state import Store

__all__ = ["Derived"]


class Derived:
    """One slot per output name: ``[extra key, parts read, their revisions, value, clock]``, the
    clock being the store's (:attr:`Store.clock`) when the revisions were last found current.

    ``lock`` (the Session's, re-entrant) is held around each :meth:`get`: a computation sees one
    state.
    """

    def __init__(self, store: Store, lock: threading.RLock) -> None:
        self._store = store
        self._lock = lock
        self._slots: dict[str, list] = {}

    def get(self, name: str, compute: Callable[[], Any], key: Hashable = ()) -> Any:
        """The value of output ``name`` (computed by ``compute()`` if anything it read changed
        since, or ``key`` (its other arguments) differs)."""
        with self._lock:
            return self._get(name, compute, key)

    def _get(self, name: str, compute: Callable[[], Any], key: Hashable) -> Any:
        store = self._store
        slot = self._slots.get(name)
        if slot is not None and slot[0] == key:
            clock = store.clock
            # nothing at all changed since the revisions were found current, or none of these
            if slot[4] == clock or store.revisions(slot[1]) == slot[2]:
                slot[4] = clock
                store.report_reads(slot[1])  # an enclosing computation reads these through this output
                return slot[3]
        with store.observe() as seen:
            value = compute()
        reads = tuple(sorted(seen))
        self._slots[name] = [key, reads, store.revisions(reads), value, store.clock]
        return value

    def reads(self, name: str) -> tuple[str, ...]:
        """The parts output ``name`` read when it was last computed (empty if never)."""
        slot = self._slots.get(name)
        return () if slot is None else slot[1]
