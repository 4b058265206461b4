"""A Session's operations and its journal of events.

An operation is a Session method marked with :func:`operation`; the mark registers it in
:data:`OPERATIONS` with what the rest of the workbench needs to know of it: whether undo can take
it back (and the words for that) and, optionally, the words of its log line. Replay
(``Session.apply``), the recording's event check, undo and the log view all read the registry,
so adding an event is one marked method and nothing else.

The :class:`Journal` appends each accepted operation as an :class:`Event` and notifies the
subscribers after the state changed.
"""

from __future__ import annotations

import logging
import time as _time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

__all__ = ["OPERATIONS", "UNDOABLE", "Event", "Journal", "Operation", "operation"]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Operation:
    """A registered Session operation.

    Attributes
    ----------
    name : the method name, which is the event name
    undoes : what undoing it takes back, in words (``"the frame's move"``), or None when undo
        does not take it back (the time, playback, robot runs, scans that change no setting)
    text : ``args -> str``, its log line in words, or None (the log then shows its args)
    """

    name: str
    undoes: str | None = None
    text: Callable[[Mapping], str] | None = None


OPERATIONS: dict[str, Operation] = {}
"""Every operation, by name, in the order they were declared."""


def operation(undoes: str | None = None, text: Callable[[Mapping], str] | None = None) -> Callable:
    """Mark a Session method as an operation (see :class:`Operation` for the arguments)."""

    def register(method: Callable) -> Callable:
        OPERATIONS[method.__name__] = Operation(method.__name__, undoes, text)
        return method

    return register


class _Undoable:
    """The names of the operations undo takes back (a live view of :data:`OPERATIONS`)."""

    def __contains__(self, name: object) -> bool:
        op = OPERATIONS.get(name)  # type: ignore[arg-type]
        return op is not None and op.undoes is not None

    def __iter__(self):
        return iter([name for name, op in OPERATIONS.items() if op.undoes is not None])

    def __len__(self) -> int:
        return len(list(iter(self)))


UNDOABLE = _Undoable()
"""The operations undo can take back."""


@dataclass(frozen=True)
class Event:
    """One accepted operation.

    Attributes
    ----------
    seq : int, 0, 1, 2, ... per Session
    time : float, unix wall time when the operation was accepted
    name : str, the operation (method) name, one of :data:`OPERATIONS`
    args : dict, JSON-serialisable keyword arguments; ``session.apply(name, args)`` repeats it
    """

    seq: int
    time: float
    name: str
    args: dict = field(default_factory=dict)


class Journal:
    """The events of one Session and its subscribers.

    Parameters
    ----------
    before_notify : called with each event's name after it is appended and before the
        subscribers hear of it (the undo history keeps the state before the change there)
    """

    def __init__(self, before_notify: Callable[[str], Any]) -> None:
        self._events: list[Event] = []
        self._subscribers: list[Callable[[Event, Any], Any]] = []
        self._before_notify = before_notify

    @property
    def events(self) -> list[Event]:
        return list(self._events)

    def __len__(self) -> int:
        return len(self._events)

    def subscribe(self, callback: Callable[[Event, Any], Any]) -> Callable[[], None]:
        if not callable(callback):
            raise ValueError(f"subscribe needs a callable, got {callback!r}")
        self._subscribers.append(callback)

        def unsubscribe() -> None:
            if callback in self._subscribers:
                self._subscribers.remove(callback)

        return unsubscribe

    def emit(self, session: Any, name: str, args: dict) -> Event:
        """Record an accepted operation and notify the subscribers (state already changed)."""
        if name not in OPERATIONS:
            raise ValueError(f"{name!r} is not a registered operation; mark its method with @operation")
        event = Event(len(self._events), _time.time(), name, args)
        self._events.append(event)
        self._before_notify(name)
        for callback in list(self._subscribers):
            try:
                callback(event, session)
            except Exception:  # a broken subscriber must not break the session
                log.exception("session subscriber %r failed on %s", callback, name)
        return event
