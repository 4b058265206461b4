"""The Session's state: every value a user's events change, declared once, held in one store.

Each piece of state is declared as a :class:`Part` beside the operations that change it (the
``STATE`` mapping of the Session's topic classes: ``frames.py`` declares the poses, ``core.py``
the time, ...). The declaration says everything the rest of the workbench needs to know about it,
so nothing else keeps a list of the state by hand:

* ``group``: which :class:`Versions` counter moves when it changes (what a view redraws on);
* ``undo``: whether :meth:`Session.undo` compares and restores it;
* ``recorded``: its key in a recording's initial state (``events.jsonl``'s header), read back by a
  replay of a session recorded mid-way; ``load`` turns the JSON back into the value;
* ``live``: whether a robot run reads it at every control step (and records when it changes).

Values are never changed in place: an operation puts a new value with :meth:`Store.set`, so a
snapshot (:meth:`Store.snapshot`) is a shallow copy that shares the values, and the undo stack and
the derived-output cache (:mod:`workbench.session.derived`) can key on them cheaply. Every
:meth:`Store.set` that changes something bumps the revision of each changed part; the cache keys an
output on the revisions of the parts its computation read.
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from typing import Any, NamedTuple

__all__ = ["GROUPS", "Part", "Store", "Versions"]


class Versions(NamedTuple):
    """Change counters, one per group of parts; an output is stale when a counter it depends on
    moved (each counter moves by one per operation that changes a part of its group)."""

    dataset: int  # the demonstrations
    model: int  # fitted model or reproduction settings (fusion, covariance)
    frames: int  # poses, observed flags, observation windows, remembered frames
    time: int
    threshold: int  # the confidence threshold and the novelty gate


GROUPS = Versions._fields


REQUIRED = object()
"""The default of a :class:`Part` whose start value the Session's constructor gives."""


def _same(value: Any) -> Any:
    return value


@dataclass(frozen=True)
class Part:
    """The declaration of one piece of Session state (see the module docstring).

    Attributes
    ----------
    help : one line: what it is
    group : the :class:`Versions` counter its changes move, or None
    undo : whether undo compares and restores it
    identity : compare by identity (large immutable objects: the model, the demonstration set)
    compared : whether a change of it alone is a change to undo (False: restored with the others,
        e.g. the BIC that belongs to the model)
    recorded : its key in a recording's initial state, or None
    load : JSON value of ``recorded`` -> the value (applied entry by entry for a mapping)
    restore : the Session method that puts a recorded value back through its own operation (a
        part whose change refits); None: ``Session.restore_state`` sets it
    live : whether a robot run reads it at every step
    default : the value a new Session starts with, for a part whose start does not depend on
        the data (an immutable value); the others are given by the Session's constructor
    """

    help: str
    group: str | None = None
    undo: bool = True
    identity: bool = False
    compared: bool = True
    recorded: str | None = None
    load: Callable[[Any], Any] = _same
    restore: str | None = None
    live: bool = False
    default: Any = REQUIRED

    def __post_init__(self) -> None:
        if self.group is not None and self.group not in GROUPS:
            raise ValueError(f"unknown group {self.group!r}; the groups are {GROUPS}")

    def loaded(self, value: Any) -> Any:
        """``value`` (JSON) as the state holds it: a mapping entry by entry."""
        if isinstance(value, Mapping):
            return {name: self.load(entry) for name, entry in value.items()}
        return self.load(value)

    def equal(self, a: Any, b: Any) -> bool:
        return a is b if self.identity else bool(a == b)


def pose_entry(value: Any) -> tuple[float, ...]:
    """A recorded pose or window (a JSON list) as the state holds it: a tuple of floats."""
    return tuple(float(v) for v in value)


class Store:
    """The current value of every declared :class:`Part`, with a revision per part.

    Parameters
    ----------
    parts : ``{name: Part}``, every piece of state
    values : the initial value of each part (those without a ``default`` need one)

    Reads (``store.poses`` or :meth:`get`) are reported to the thread's active observers (the
    derived-output cache, which so learns what each output reads).
    """

    def __init__(self, parts: Mapping[str, Part], values: Mapping[str, Any]) -> None:
        values = {**{n: p.default for n, p in parts.items() if p.default is not REQUIRED}, **values}
        missing = sorted(set(parts) - set(values))
        unknown = sorted(set(values) - set(parts))
        if missing or unknown:
            raise ValueError(f"state values missing for {missing}, undeclared {unknown}")
        shadowed = sorted(n for n in parts if hasattr(Store, n) or n == "parts" or n.startswith("_"))
        if shadowed:
            raise ValueError(f"state parts {shadowed} would hide the store's own attributes; rename them")
        object.__setattr__(self, "parts", dict(parts))
        object.__setattr__(self, "_values", dict(values))
        object.__setattr__(self, "_revisions", dict.fromkeys(parts, 0))
        object.__setattr__(self, "_versions", Versions(*[0] * len(GROUPS)))
        object.__setattr__(self, "_clock", 0)
        object.__setattr__(self, "_observers", threading.local())

    # -- reading -----------------------------------------------------------------------------------
    def get(self, name: str) -> Any:
        for seen in getattr(self._observers, "stack", ()):
            seen.add(name)
        return self._values[name]

    def report_reads(self, names: Iterable[str]) -> None:
        """Report reads of ``names`` to the active observers (a cached output read them)."""
        for seen in getattr(self._observers, "stack", ()):
            seen.update(names)

    def __getattr__(self, name: str) -> Any:
        if name in self._values:  # (found in the instance: no recursion)
            return self.get(name)
        raise AttributeError(f"the Session state has no part {name!r}")

    def __setattr__(self, name: str, value: Any) -> None:
        raise AttributeError(f"state is set with store.set({name}=...), so that its revision moves")

    def revisions(self, names: Iterable[str]) -> tuple[int, ...]:
        """The revision of each part of ``names`` (a change moves it to a new, larger number)."""
        return tuple(self._revisions[name] for name in names)

    @property
    def versions(self) -> Versions:
        return self._versions

    @property
    def clock(self) -> int:
        """The number of :meth:`set` calls that changed something (the largest revision)."""
        return self._clock

    def observe(self) -> _Observation:
        """A context in which every part read is collected (``with store.observe() as seen``)."""
        return _Observation(self._observers)

    # -- changing ----------------------------------------------------------------------------------
    def set(self, **values: Any) -> frozenset[str]:
        """Put new values; the parts whose value differs get a new revision and their groups'
        counters move by one. Returns the names of the changed parts."""
        changed = frozenset(
            name for name, value in values.items() if not self._part(name).equal(self._values[name], value)
        )
        self._values.update({name: values[name] for name in changed})
        self._mark(changed)
        return changed

    def _part(self, name: str) -> Part:
        try:
            return self.parts[name]
        except KeyError:
            raise ValueError(f"the Session state has no part {name!r}") from None

    def _mark(self, changed: Iterable[str]) -> None:
        changed = list(changed)
        if not changed:
            return
        object.__setattr__(self, "_clock", self._clock + 1)
        for name in changed:
            self._revisions[name] = self._clock
        self._move({self.parts[name].group for name in changed} - {None})

    def _move(self, groups: set) -> None:
        moved = (count + (group in groups) for group, count in zip(GROUPS, self._versions, strict=True))
        object.__setattr__(self, "_versions", Versions(*moved))

    # -- snapshots -----------------------------------------------------------------------------
    def snapshot(self) -> dict[str, Any]:
        """Every part's value now (shared, not copied: values are never changed in place)."""
        return dict(self._values)

    def undo_view(self, snapshot: Mapping[str, Any]) -> dict[str, Any]:
        """The parts of ``snapshot`` that undo restores."""
        return {name: snapshot[name] for name, part in self.parts.items() if part.undo}

    def same_for_undo(self, a: Mapping[str, Any], b: Mapping[str, Any], since: int | None = None) -> bool:
        """Whether snapshots ``a`` and ``b`` agree on every part a user's change changes; with
        ``since`` (the :attr:`clock` when ``a`` was taken, ``b`` being now), only the parts set
        since then are compared (the others are the same values)."""
        names = self.parts if since is None else [n for n, r in self._revisions.items() if r > since]
        parts = self.parts
        return all(
            parts[name].equal(a[name], b[name]) for name in names if parts[name].undo and parts[name].compared
        )

    def recorded(self) -> dict[str, Any]:
        """``{recorded key: value}`` of every recorded part (what a recording's header holds)."""
        return {part.recorded: self.get(name) for name, part in self.parts.items() if part.recorded}

    def live(self) -> dict[str, Any]:
        """``{name: value}`` of the parts a robot run reads."""
        return {name: self.get(name) for name, part in self.parts.items() if part.live}


class _Observation:
    def __init__(self, local: threading.local) -> None:
        self._local = local
        self.seen: set[str] = set()

    def __enter__(self) -> set[str]:
        stack = getattr(self._local, "stack", None)
        if stack is None:
            stack = self._local.stack = []
        stack.append(self.seen)
        return self.seen

    def __exit__(self, *exc: object) -> None:
        stack = self._local.stack
        if stack[-1] is not self.seen:  # pragma: no cover - observations always nest
            raise RuntimeError("state observations closed out of order")
        stack.pop()
