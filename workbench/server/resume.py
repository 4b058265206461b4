"""Sessions that survive a dropped connection.

viser treats a reconnecting browser as a new client (a Wi-Fi blip, laptop sleep, a proxy timeout
or a reload all look alike), so on its own every drop would cost the tab its session. Instead:

- each tab's session has a secret token, kept in the browser's localStorage (viser's
  ``client.local_storage``) in a short list of this browser's tokens;
- when a client leaves, its Session and its recording are *parked* on a :class:`SessionShelf`
  for a grace period instead of being closed;
- a connecting client sends its list (a localStorage read): a parked session whose token is in
  it is handed back, with its state, its taught demonstrations and its recording in the same
  folder. Past the grace period the session is closed; a client that still holds its token is
  told that a new session started and may resume the old one by replaying its events.

The token is a secret (``secrets.token_urlsafe``): a client can write any value into its own
localStorage, so only one that was given the token can claim the session. localStorage is shared
by a browser's tabs; when several of them drop at once each reconnecting tab gets one of the
parked sessions, the most recently parked first, so two such tabs may swap their sessions.
"""

from __future__ import annotations

import json
import logging
import secrets
import threading
import time
from collections import OrderedDict
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

log = logging.getLogger(__name__)

STORAGE_KEY = "workbench-sessions"
"""The localStorage key of the browser's session tokens (a JSON list, newest last)."""
KEPT_TOKENS = 8
"""How many tokens a browser keeps (its tabs, and the sessions they had before)."""
READ_TIMEOUT = 10.0
"""Seconds a connecting client is given to send its tokens; past that it gets a new session."""
GRACE = 300.0
"""Default seconds a session waits for its tab to come back (``serve --resume-grace``)."""
MAX_PARKED = 32
"""The most sessions kept waiting at once; past that the longest-waiting one is closed."""


def new_token() -> str:
    """A fresh, unguessable session token."""
    return secrets.token_urlsafe(16)


def read_tokens(client: Any, timeout: float = READ_TIMEOUT) -> list[str]:
    """The session tokens the client's browser holds, oldest first; [] if it holds none, does
    not answer in ``timeout`` seconds or sends something else than a list of strings."""
    storage = getattr(client, "local_storage", None)
    if storage is None:
        return []
    try:
        text = storage.get_item(STORAGE_KEY, timeout=timeout)
    except (RuntimeError, TimeoutError) as error:
        log.info("no session tokens from client %s: %s", getattr(client, "client_id", "?"), error)
        return []
    try:
        tokens = json.loads(text) if text else []
    except (ValueError, RecursionError):
        return []
    if not isinstance(tokens, list):
        return []
    return [t for t in tokens if isinstance(t, str) and 0 < len(t) <= 64][-KEPT_TOKENS:]


def remember_token(client: Any, tokens: Sequence[str], token: str) -> list[str]:
    """Store ``token`` as the newest of the browser's tokens; returns the stored list."""
    kept = [t for t in tokens if t != token][-(KEPT_TOKENS - 1):] + [token]
    storage = getattr(client, "local_storage", None)
    if storage is not None:
        storage.set_item(STORAGE_KEY, json.dumps(kept))
    return kept


@dataclass
class Parked:
    """A session waiting for its tab: the Session, its hook (the recording), when it was parked
    and the recording's folder (None when unrecorded)."""

    token: str
    session: Any
    hook: Any
    since: float
    folder: Path | None


class SessionShelf:
    """The parked sessions of one server, each closed by ``on_expire(parked)`` once it has waited
    ``grace`` seconds (from a daemon thread) or when the shelf is closed.

    Parameters
    ----------
    grace : seconds a parked session waits; 0 closes it at once (no resuming)
    on_expire : closes a parked session's hook (stops its recording)
    limit : the most sessions parked at once
    clock : the time source (``time.monotonic``)
    """

    def __init__(self, grace: float, on_expire: Callable[[Parked], None], *, limit: int = MAX_PARKED,
                 clock: Callable[[], float] = time.monotonic) -> None:
        if not grace >= 0:
            raise ValueError(f"the resume grace period must be 0 or more seconds, got {grace}")
        self.grace, self.limit, self._clock = float(grace), int(limit), clock
        self._on_expire = on_expire
        self._parked: OrderedDict[str, Parked] = OrderedDict()
        self._ended: OrderedDict[str, Path] = OrderedDict()
        """Tokens of expired recorded sessions -> their folders (the newest 64)."""
        self._cond = threading.Condition()
        self._closed = False
        self._reaper = threading.Thread(target=self._reap, name="workbench-session-shelf", daemon=True)
        self._reaper.start()

    def park(self, token: str, session: Any, hook: Any) -> None:
        """Keep ``session`` (and ``hook``) for its tab; closes it at once with no grace period."""
        folder = getattr(hook, "folder", None)
        parked = Parked(token, session, hook, self._clock(), None if folder is None else Path(folder))
        with self._cond:
            closed = self._closed or self.grace == 0
            evicted = []
            if not closed:
                self._parked[token] = parked
                while len(self._parked) > self.limit:
                    evicted.append(self._parked.popitem(last=False)[1])
                self._cond.notify_all()
            ended = [parked] if closed else evicted
            for item in ended:
                self._ended_now(item)
        for item in ended:
            self._expire(item)

    def claim(self, tokens: Sequence[str]) -> Parked | None:
        """Take back the most recently parked session whose token is in ``tokens``."""
        wanted = set(tokens)
        with self._cond:
            for token in reversed(self._parked):
                if token in wanted:
                    return self._parked.pop(token)
        return None

    def ended_folder(self, tokens: Sequence[str]) -> Path | None:
        """The folder of the newest expired recorded session whose token is in ``tokens``."""
        with self._cond:
            for token in reversed(tokens):
                if token in self._ended:
                    return self._ended[token]
        return None

    def forget(self, folder: Path) -> None:
        """Offer the session in ``folder`` no more (it was resumed or declined)."""
        with self._cond:
            for token in [t for t, f in self._ended.items() if f == folder]:
                del self._ended[token]

    def __len__(self) -> int:
        with self._cond:
            return len(self._parked)

    def close(self) -> None:
        """Close every parked session now and stop the reaper."""
        with self._cond:
            self._closed = True
            parked = list(self._parked.values())
            self._parked.clear()
            for item in parked:
                self._ended_now(item)
            self._cond.notify_all()
        for item in parked:
            self._expire(item)
        self._reaper.join(timeout=5)

    def _reap(self) -> None:
        while True:
            with self._cond:
                if self._closed:
                    return
                now = self._clock()
                due = [p for p in self._parked.values() if now - p.since >= self.grace]
                for item in due:
                    del self._parked[item.token]
                    self._ended_now(item)
                wait = min((p.since + self.grace - now for p in self._parked.values()), default=None)
                if not due:
                    self._cond.wait(timeout=wait)
            for item in due:
                self._expire(item)

    def _expire(self, parked: Parked) -> None:
        """Close a session taken off the shelf (the caller has called :meth:`_ended_now`)."""
        try:
            self._on_expire(parked)
        except Exception:
            log.exception("closing a parked session failed")

    def _ended_now(self, parked: Parked) -> None:
        """Remember a recorded session as ended (``self._cond`` held): from the moment it leaves
        the shelf, a returning tab is offered to resume it."""
        if parked.folder is not None:
            self._ended[parked.token] = parked.folder
            while len(self._ended) > 64:
                self._ended.popitem(last=False)
