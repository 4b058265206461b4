"""Malformed client input is ignored quietly: one short warning line per kind (rate-limited), a
notification to the client if it is still connected, never a traceback per message.

Where viser 1.1.1 fails on such input, and what the guard does instead:

* **Decoding** (``Message.deserialize``, called by each connection's consumer task): a string
  where the message declares a float raises, the connection handler dies and ``websockets``
  logs "connection handler failed" with a traceback; a list of the wrong length only warns
  (``warnings.warn``, once per distinct value) and reaches the handlers as it is. The guard's
  decode hook checks each message's shape first (:func:`~workbench.server.validate.message_problem`)
  and hands viser a :class:`Rejected` message instead, which only the guard handles.
* **GUI updates** (``GuiApi._handle_gui_updates``): the value is cast to the type of the
  current one in an event-loop task, so ``float("abc")`` or ``float(None)`` raise there (asyncio
  logs a traceback) while ``float(nan)`` and ``bool("x")`` pass silently into the callbacks. The
  decode hook checks the value against the input it targets
  (:func:`~workbench.server.validate.gui_update_problem`) and sends the client the server's value
  back, so that its widget shows what the Session uses.
* **Transform-control updates**: NaN or infinite positions and rotations reach the callbacks;
  the shape check wants finite numbers and :func:`~workbench.server.validate.rotation_problem` a
  unit quaternion.
* **Anything left** (a failing viser handler, a connection killed by a text frame): the event
  loop's exception handler and a filter on the ``websockets.server`` logger print one line per
  kind; the traceback is logged at DEBUG level only.

The decode hook replaces ``viser._messages.Message.deserialize`` in memory (viser offers no
hook of its own; its files stay untouched). It is installed once per process and serves every
guarded server; a server without a guard ignores :class:`Rejected` messages.
"""

from __future__ import annotations

import asyncio
import dataclasses
import logging
import threading
import time
import weakref
from collections import Counter
from collections.abc import Callable, Hashable
from typing import Any

import msgspec.msgpack
import viser
import viser._messages as viser_messages
import viser.infra

from workbench.server import validate

log = logging.getLogger(__name__)

LOG_WINDOW = 60.0
"""Seconds during which further rejections of a kind are counted instead of logged."""
NOTICE_WINDOW = 5.0
"""Seconds between two notifications of the same kind to the same client."""
WHAT = {
    "GuiUpdateMessage": "GUI value",
    "TransformControlsUpdateMessage": "gizmo pose",
}
"""How a notification names the input of a message type (others: "message")."""
UNDECODABLE = "undecodable"
"""The kind of a frame that is no viser message (not msgpack, not a map, an unknown type)."""


@dataclasses.dataclass(frozen=True)
class Rejected:
    """What the decode hook hands viser instead of a malformed message.

    Attributes
    ----------
    kind : the message type name (``"GuiUpdateMessage"``), or :data:`UNDECODABLE`
    reason : why, short and readable (``"'x [m]': not a number: 'abc'"``)
    uuid : the GUI input a rejected value was meant for, else None
    """

    kind: str
    reason: str
    uuid: str | None = None


class OncePerWindow:
    """Admits one report per kind per ``window`` seconds and counts the others.

    Parameters
    ----------
    window : seconds; clock : a monotonic clock (seconds)
    """

    def __init__(self, window: float, clock: Callable[[], float] = time.monotonic) -> None:
        self.window = window
        self.clock = clock
        self._last: dict[Hashable, float] = {}
        self._suppressed: Counter[Hashable] = Counter()
        self._lock = threading.Lock()

    def admit(self, kind: Hashable) -> int | None:
        """None if ``kind`` was admitted less than ``window`` ago (the report is counted), else
        the number of reports of ``kind`` suppressed since the last admitted one."""
        now = self.clock()
        with self._lock:
            last = self._last.get(kind)
            if last is not None and now - last < self.window:
                self._suppressed[kind] += 1
                return None
            self._last[kind] = now
            return self._suppressed.pop(kind, 0)

    def drain(self) -> dict[Hashable, int]:
        """The suppressed counts not reported yet, per kind (and forget them)."""
        with self._lock:
            pending = dict(self._suppressed)
            self._suppressed.clear()
            return pending


class ClientInputGuard:
    """Guards one viser server against malformed client input (see the module docstring).

    Parameters
    ----------
    server : the ``viser.ViserServer``
    log_window, notice_window : rate limits (s) of log lines per kind and of notifications per
        kind and client

    Attributes
    ----------
    rejected : ``Counter`` of the rejected messages per kind (and of failures, see
        :meth:`report`)
    """

    def __init__(
        self, server: viser.ViserServer, *, log_window: float = LOG_WINDOW,
        notice_window: float = NOTICE_WINDOW,
    ) -> None:
        self.server = server
        self.rejected: Counter[str] = Counter()
        self._log_limit = OncePerWindow(log_window)
        self._notice_limit = OncePerWindow(notice_window)
        _install_decode_hook()
        _GUARDS.add(self)
        # Private viser hook (1): viser has no public API to handle a message type of one's own;
        # upstream, a ``ViserServer.register_handler`` (or a decode hook, see (4)) would remove it.
        server._websock_server.register_handler(Rejected, self._on_rejected)
        server.get_event_loop().set_exception_handler(self._on_loop_exception)
        self._filter = _ConnectionFailures(self)
        logging.getLogger("websockets.server").addFilter(self._filter)

    def close(self) -> None:
        """Log what was suppressed since the last warning of each kind, and stop guarding."""
        for kind, count in self._log_limit.drain().items():
            log.warning("workbench: %d more %s since the last warning", count, kind)
        logging.getLogger("websockets.server").removeFilter(self._filter)
        _GUARDS.discard(self)

    def report(self, kind: str, line: str) -> None:
        """Count one failure of ``kind`` and log ``line`` unless ``kind`` was logged less than
        ``log_window`` seconds ago."""
        self.rejected[kind] += 1
        suppressed = self._log_limit.admit(kind)
        if suppressed is None:
            return
        window = f"{self._log_limit.window:.0f} s"
        more = (
            f" ({suppressed} more since the last warning)" if suppressed
            else f" (more within {window} are counted, not shown)"
        )
        log.warning("workbench: %s%s", line, more)

    def gui_state(self, uuid: object) -> Any:
        """viser's state of the GUI input ``uuid`` (of the server or any client), or None."""
        if not isinstance(uuid, str):
            return None
        apis = [self.server.gui, *(c.gui for c in self.server.get_clients().values())]
        for api in apis:
            # Private viser hook (2): the GUI input of a uuid and its state; upstream, a public
            # ``GuiApi.get_handle(uuid)`` with the handle's value and props would remove it.
            handle = api._gui_input_handle_from_uuid.get(uuid)
            if handle is not None:
                return handle._impl
        return None

    def _on_rejected(self, client_id: int, rejected: Rejected) -> None:
        if rejected.kind == UNDECODABLE:
            kind, what = "undecodable messages", "an undecodable message"
        else:
            kind, what = f"malformed {rejected.kind} messages", f"a malformed {rejected.kind}"
        self.report(kind, f"ignored {what} from client {client_id}: {rejected.reason}")
        client = self.server.get_clients().get(client_id)
        if client is None:  # gone meanwhile: nobody to tell
            return
        if rejected.uuid is not None:
            state = self.gui_state(rejected.uuid)
            if state is not None and not state.removed:
                # Private viser hook (3): resend the server's value to the client whose widget
                # shows a rejected one (assigning an unchanged value sends nothing); upstream, a
                # ``GuiInputHandle.resync()`` would remove it.
                state.gui_api._websock_interface.queue_message(
                    viser_messages.GuiUpdateMessage(rejected.uuid, {"value": state.value})
                )
        if self._notice_limit.admit((client_id, rejected.kind)) is not None:
            what = WHAT.get(rejected.kind, "message")
            client.add_notification(
                "Input ignored", f"The workbench ignored a malformed {what}: {rejected.reason}.",
                color="yellow", auto_close_seconds=6.0,
            )

    def _on_loop_exception(self, loop: asyncio.AbstractEventLoop, context: dict) -> None:
        error = context.get("exception")
        if error is None:
            loop.default_exception_handler(context)
            return
        name = type(error).__name__
        self.report(f"viser handler failures ({name})", f"a viser message handler failed: {name}: {error}")
        log.debug("%s", context.get("message"), exc_info=error)


class _ConnectionFailures(logging.Filter):
    """Turns websockets' "connection handler failed" traceback into one guard report."""

    def __init__(self, guard: ClientInputGuard) -> None:
        super().__init__()
        self.guard = guard

    def filter(self, record: logging.LogRecord) -> bool:
        if record.exc_info is None or record.getMessage() != "connection handler failed":
            return True
        error = record.exc_info[1]
        name = type(error).__name__
        why = f"{name}: {error}" if str(error) else name
        self.guard.report(
            f"failed connections ({name})", f"closed a client connection that failed: {why}"
        )
        log.debug("connection handler failed", exc_info=record.exc_info)
        return False


_GUARDS: weakref.WeakSet[ClientInputGuard] = weakref.WeakSet()
_viser_decode = viser.infra.Message.deserialize.__func__


def _install_decode_hook() -> None:
    """Put :func:`_guarded_decode` in front of viser's decoder (once per process).

    Private viser hook (4): ``viser._messages.Message.deserialize`` is replaced in memory;
    upstream, a validation hook on incoming messages (or viser rejecting malformed ones itself)
    would remove it."""
    current = viser_messages.Message.__dict__.get("deserialize")
    if getattr(current, "__func__", None) is not _guarded_decode:
        viser_messages.Message.deserialize = classmethod(_guarded_decode)


def _guarded_decode(cls: type, raw: bytes) -> object:
    """viser's ``Message.deserialize``, or a :class:`Rejected` for a malformed message."""
    try:
        mapping = msgspec.msgpack.decode(raw)
    except Exception as error:
        return Rejected(UNDECODABLE, f"not msgpack ({error})")
    rejected = _check(mapping)
    if rejected is not None:
        return rejected
    try:
        return _viser_decode(cls, raw)
    except Exception as error:  # a shape the checks do not know yet
        return Rejected(str(mapping.get("type")), f"{type(error).__name__}: {error}")


def _check(mapping: Any) -> Rejected | None:
    problem = validate.message_problem(mapping)
    if problem is not None:
        # Kinds are viser's message types or "undecodable", never a name the client made up
        # (which would open a new kind, and a new log line, per message).
        known = validate.message_type_of(mapping) is not None
        return Rejected(mapping["type"] if known else UNDECODABLE, problem)
    kind = mapping["type"]
    if kind == "TransformControlsUpdateMessage":
        problem = validate.rotation_problem(mapping["wxyz"])
        return None if problem is None else Rejected(kind, f"{mapping['name']}: {problem}")
    if kind == "GuiUpdateMessage":
        uuid = mapping["uuid"]
        state = next((s for g in list(_GUARDS) if (s := g.gui_state(uuid)) is not None), None)
        if state is None:  # not an input viser knows: its handler ignores the message
            return None
        problem = validate.gui_update_problem(state, mapping["updates"])
        if problem is not None:
            label = getattr(state.props, "label", None) or uuid
            return Rejected(kind, f"{label!r}: {problem}", uuid=uuid)
    return None
