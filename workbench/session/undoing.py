"""Undo: take back the last change of a Session, itself recorded as an ``undo`` event.

Every accepted operation leaves the Session in a new state; the state *before* each change the
user makes (an operation marked with the words of what undoing it takes back,
:func:`~workbench.session.journal.operation`) is kept on a stack, at most :data:`MAX_UNDO` deep.
:meth:`UndoMixin.undo` puts the top one back and emits ``undo {"undoes": name}``. An operation
that changed nothing (a drag that ends where it started, Reset at the defaults, a refit with the
same settings) leaves nothing to undo; neither do the time, playback, robot runs and the BIC or
cross-validation scans, which change no setting.

What is kept and compared is the state's declaration (:class:`~workbench.session.state.Part`:
``undo`` and ``compared``), so a new part of the state is undone without a word here.

Replay stays exact: a replay applies the same operations in the same order, so it builds the
same stack and each ``undo`` takes back the same change (``undoes`` names it and a replay that
finds another change on top refuses, naming both). The state is restored as it was, the fitted
model included (nothing is refitted), so undoing a refit or a taught demonstration is instant.
"""

from __future__ import annotations

from typing import Any

from workbench.session.journal import UNDOABLE, operation
from workbench.session.state import Store

__all__ = ["MAX_UNDO", "UNDOABLE", "UndoHistory", "UndoMixin"]

MAX_UNDO = 100
"""How many changes can be undone in a row (the oldest are forgotten)."""

_RESTORES_TIME = frozenset({"reset", "load_demonstrations"})
"""Undoing these puts the time back too (they moved it to the start)."""

_FIT_PARTS = ("demoset", "settings", "fill_training")
"""Parts whose change means another model (undo refuses to change them while a fit runs)."""


class UndoHistory:
    """The states before each undoable change of a :class:`~workbench.session.state.Store`."""

    def __init__(self, store: Store) -> None:
        self._store = store
        self._stack: list[tuple[str, dict[str, Any]]] = []
        self._last = store.snapshot()
        self._last_clock = store.clock  # (the parts set since are the only ones to compare)

    def track(self, name: str) -> None:
        """After event ``name``: keep the state before it if it was a change to undo."""
        store = self._store
        now = store.snapshot()
        if name in UNDOABLE and not store.same_for_undo(self._last, now, since=self._last_clock):
            self._stack.append((name, self._last))
            del self._stack[:-MAX_UNDO]
        self._last, self._last_clock = now, store.clock

    def top(self) -> tuple[str, dict[str, Any]] | None:
        return self._stack[-1] if self._stack else None

    def pop(self) -> None:
        self._stack.pop()


class UndoMixin:
    """:meth:`undo` over the Session's :class:`UndoHistory` (``session.history``)."""

    @property
    def can_undo(self) -> bool:
        """Whether there is a change to undo."""
        return self.history.top() is not None

    @property
    def undoable(self) -> str | None:
        """The name of the event :meth:`undo` would take back, or None."""
        with self.lock:
            top = self.history.top()
            return None if top is None else top[0]

    @operation(text=lambda a: f"the last change ({a['undoes']}) undone")
    def undo(self, undoes: str | None = None) -> str:
        """Take back the last change (see :data:`UNDOABLE`); returns the undone event's name.

        ``undoes``, if given (a replay gives the recorded one), must name that event. The
        frames, settings, threshold, novelty gate, demonstrations and model become what they
        were before it; the time stays (but for undoing Reset or a dataset load, which had moved
        it). Refused (``ValueError``) when there is nothing to undo, or when it would change
        the model's settings or demonstrations while a fit runs.
        """
        with self.lock:
            top = self.history.top()
            if top is None:
                raise ValueError("nothing to undo: no change since the session started (or every "
                                 f"change is undone already; at most {MAX_UNDO} are kept)")
            name, before = top
            if undoes is not None and undoes != name:
                raise ValueError(f"undo of {undoes!r} asked, but the last change is {name!r}")
            parts = self.state.parts
            fit_changes = not all(parts[p].equal(before[p], self.state.get(p)) for p in _FIT_PARTS)
            if fit_changes and not self.fit_lock.acquire(blocking=False):
                raise ValueError("a fit is running; undo once it has finished")
            try:
                self.history.pop()
                self._restore(before, restore_time=name in _RESTORES_TIME)
            finally:
                if fit_changes:
                    self.fit_lock.release()
            self.emit("undo", {"undoes": name})
            return name

    def _restore(self, before: dict[str, Any], restore_time: bool) -> None:
        values = self.state.undo_view(before)
        then = values.pop("time")
        self.state.set(**values)
        t0, t1 = self.time_range
        if restore_time or not t0 <= self.state.time <= t1:
            self.state.set(time=then if t0 <= then <= t1 else float(t0))
