"""Recording a live Session: the :class:`Recorder` and the open recorders, by folder and session.

:func:`record` starts one (a new folder under the sessions directory), :func:`stop_recording`
closes it (footer, finished rrd); recorders still open are closed cleanly at interpreter exit.
"""

from __future__ import annotations

import atexit
import errno
import logging
import os
import queue
import shutil
import threading
import time as _time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from workbench.recording.catalog import new_folder
from workbench.recording.events import EVENTS_FILE, EventFile, event_line, footer, header
from workbench.recording.log_thread import WAITED_RECENTLY, shared_log_thread
from workbench.recording.rerun_log import FULL_INTERVAL, RRD_FILE, RerunLogger
from workbench.recording.scene_spec import scene_spec
from workbench.recording.snapshot import Snapshot, SnapshotTaker

log = logging.getLogger(__name__)

MAX_BACKLOG = 256
"""Snapshots the background rerun logger may fall behind by before an event waits for it."""
SETTLE_DELAY = 0.3
"""Seconds without a new event after which the logger writes the full outputs it skipped during a
drag (see :mod:`workbench.recording.rerun_log`)."""
STUCK_AFTER = 15.0
"""Seconds an event waits for a full queue before the rerun side counts as stuck (and stops)."""
DISK_RESERVE = 1024 * 1024
"""Bytes of free disk below which the rerun recording stops (``events.jsonl`` goes on); a disk
smaller than 16 MiB keeps a sixteenth of its size."""
_SETTLE = object()
"""Queue marker: log the skipped full outputs now (:meth:`Recorder.wait`)."""


def failure_message(error: BaseException, folder: Path | None = None, what: str = "recording") -> str:
    """What the user is told when writing stops: ``"recording stopped: disk full"``.

    rerun's file writer reports only that its thread stopped, so without an ``errno`` the
    ``folder`` is looked at: no space left, or not writable.
    """
    text = str(error)
    code = getattr(error, "errno", None)
    if code is None and folder is not None:
        code = _folder_trouble(folder)
    if code == errno.ENOSPC or "No space left" in text:
        reason = "disk full"
    elif code in (errno.EACCES, errno.EPERM, errno.EROFS) or "ermission denied" in text:
        reason = "the sessions folder is not writable"
    elif code == errno.EFBIG or "File too large" in text:
        reason = "file size limit reached"
    else:
        first = text.splitlines()[0] if text else ""
        reason = f"{type(error).__name__}: {first}" if first else type(error).__name__
    return f"{what} stopped: {reason}"


def _folder_trouble(folder: Path) -> int | None:
    """``errno.ENOSPC`` if ``folder``'s disk is (nearly) full, ``errno.EACCES`` if it is not
    writable, else None."""
    try:
        if shutil.disk_usage(folder).free < 64 * 1024:
            return errno.ENOSPC
    except OSError:
        pass
    if not os.access(folder, os.W_OK):
        return errno.EACCES
    return None


class Recorder:
    """Records one Session into a folder; see :mod:`workbench.recording` for the format.

    Parameters
    ----------
    session : Session
    folder : Path
        New folder (must not exist yet) to hold ``events.jsonl`` and ``session.rrd``.
    rrd : bool
        Write ``session.rrd`` too.
    threaded : bool
        Log to rerun in the background, on the thread shared by the process's recordings
        (:mod:`workbench.recording.log_thread`; the calling thread only writes the event line and
        takes a :class:`Snapshot`).
    full_interval : float
        Seconds of event time between two full-detail logs during a drag (see
        :mod:`workbench.recording.rerun_log`); ``math.inf``: only at the end of each drag.
    wait_turn : callable or None
        Called by the logging thread (``threaded``) before each batch of snapshots it logs, e.g.
        to wait (briefly: it must return within a fraction of a second) until the server has
        no redraw to do; the batch then holds whatever came meanwhile.

    Notes
    -----
    If writing ``events.jsonl`` fails (a full disk, a folder made read-only), recording stops:
    what was written stays, the Session goes on, and :attr:`failure` says why (one warning line
    in the log; :meth:`set_failure_callback` tells the user).
    If the rerun side fails (taking a snapshot, logging, flushing or finishing ``session.rrd``,
    e.g. a full disk), :attr:`rrd_error` is set, no more snapshots are taken or queued and every
    event is still written to ``events.jsonl``; :meth:`wait` and :meth:`close` never block on the
    dead rerun side, and the footer records the error (``rrd_error``).
    """

    def __init__(self, session: Any, folder: Path, *, rrd: bool = True, threaded: bool = True,
                 full_interval: float = FULL_INTERVAL,
                 wait_turn: Callable[[], object] | None = None):
        self.session = session
        self.folder = Path(folder)
        self.session_id = self.folder.name.rsplit("-", 1)[-1]
        self.folder.mkdir(parents=False, exist_ok=False)
        self._lock = threading.Lock()
        self._closed = False
        self._n_events = 0
        self._last_seq: int | None = None
        self._snapshots = SnapshotTaker()
        self._queue: queue.Queue | None = None
        self._finished = threading.Event()  # the logging thread took the closing None
        self._logged_at = _time.monotonic()  # when the logging thread last took a batch
        self._log_thread = shared_log_thread() if rrd and threaded else None
        self._error: BaseException | None = None
        self._events_error: OSError | None = None
        self.failure: str | None = None
        """Why recording (``events.jsonl``, or only ``session.rrd``) stopped, for the user."""
        self._reported: set[str] = set()
        self._on_failure: Any = None
        self._wait_turn = wait_turn
        self.events = EventFile(self.folder / EVENTS_FILE)
        self.logger = (
            RerunLogger(self.folder / RRD_FILE, self.session_id, yield_gil=threaded,
                        spec=scene_spec(session), full_interval=full_interval)
            if rrd
            else None
        )
        if self.logger is not None and self._log_thread is not None:
            self._queue = queue.Queue(maxsize=MAX_BACKLOG)
            self._log_thread.add(self)
        # Header, initial snapshot and subscription under the session's lock: no event can slip
        # in between (the Session notifies subscribers while holding it).
        with session.lock:
            started = _time.time()
            self.events.write(header(session, self.session_id, started, RRD_FILE if rrd else None))
            if self.logger is not None:
                self._submit(self._snapshots.take(-1, started, "record", {}, session))
            self._unsubscribe = session.subscribe(self._on_event)

    # events -------------------------------------------------------------
    def _on_event(self, event: Any, session: Any) -> None:
        with self._lock:
            if self._closed or self._events_error is not None:
                return
            line = event_line(event, session)
            try:
                self.events.write(line)
            except OSError as error:  # disk full, folder read-only: stop, keep what was written
                self._events_error = error
                self._report(error, "recording")
                return
            self._n_events += 1
            self._last_seq = line["seq"]
            if self.logger is not None and self._error is None:
                try:
                    snap = self._snapshots.take(event.seq, event.time, event.name, event.args, session)
                except Exception as error:  # the rerun side only: events.jsonl goes on
                    self._rrd_failed(error)
                    return
                self._submit(snap)

    def set_failure_callback(self, callback: Any) -> None:
        """Call ``callback(message)`` once when recording stops on an error (at once if it has
        already stopped), e.g. to show "recording stopped: disk full" to the user."""
        self._on_failure = callback
        if self.failure is not None:
            callback(self.failure)

    def _report(self, error: BaseException, what: str) -> None:
        """Tell the log (one line, no traceback) and the user why ``what`` stopped, once each:
        ``"recording"`` (events.jsonl) or ``"rerun recording"`` (only session.rrd)."""
        if what in self._reported or "recording" in self._reported:
            return
        self._reported.add(what)
        message = failure_message(error, self.folder, what)
        if what != "recording":
            message += " (events.jsonl goes on; `workbench replay --rrd` rebuilds it)"
        self.failure = message
        log.warning("%s (%s): %s", message, self.folder, error)
        if self._on_failure is not None:
            try:
                self._on_failure(message)
            except Exception as callback_error:  # the user's display must not stop the session
                log.warning("could not show %r: %s", message, callback_error)

    def _rrd_failed(self, error: BaseException) -> None:
        if self._error is None:
            self._error = error
            self._report(error, "rerun recording")

    @property
    def rrd_error(self) -> BaseException | None:
        """The error that stopped the rerun side, or None.

        Once set, snapshots are no longer taken or queued (``session.rrd`` ends there; replay
        regenerates it) while every event is still written to ``events.jsonl``; the footer
        records it as ``rrd_error``.
        """
        return self._error

    def _submit(self, snap: Snapshot) -> None:
        if self._error is not None:
            return
        if self._queue is None:
            try:
                self.logger.log(snap)
                self.logger.flush()
            except Exception as error:  # keep recording events; report at close
                self._rrd_failed(error)
        elif not self._put(snap):
            self._rrd_failed(RuntimeError("the rerun logger stopped or is stuck; session.rrd ends "
                                          "here"))

    def _put(self, item: Snapshot | object | None) -> bool:
        """Queue ``item`` for the worker; False (not queued) if the worker thread is gone or has
        not taken anything for :data:`STUCK_AFTER` seconds (a rerun writer hung on a broken
        disk must not freeze the session)."""
        assert self._queue is not None and self._log_thread is not None
        deadline = _time.monotonic() + STUCK_AFTER
        while True:
            try:
                self._queue.put(item, timeout=0.5)
                if not isinstance(item, Snapshot):  # a close or a wait: at once; snapshots: polled
                    self._log_thread.wake()
                return True
            except queue.Full:
                if not self._logging() or _time.monotonic() > deadline:
                    return False

    def _logging(self) -> bool:
        """Whether the logging thread still serves this recorder."""
        return self._log_thread is not None and self._log_thread.alive and not self._finished.is_set()

    def due(self, now: float) -> float | None:
        """For the logging thread: seconds until this recorder has something to log (0: queued
        snapshots; :data:`SETTLE_DELAY` after the last batch of a drag, its skipped full
        outputs); None if nothing waits."""
        assert self._queue is not None and self.logger is not None
        if self._finished.is_set():
            return None
        if self._queue.qsize():
            return 0.0
        if self._error is None and self.logger.pending:
            return self._logged_at + SETTLE_DELAY - now
        return None

    def serve(self) -> bool:
        """For the logging thread: log the queued snapshots as one batch (one flush), or the
        skipped full outputs of a drag that stopped; True once the closing None was taken. After
        an error nothing is logged any more, but the queue is still drained, so a producer never
        blocks."""
        assert self._queue is not None and self.logger is not None
        batch = self._drain([])
        if not batch:
            self._logged_at = _time.monotonic()
            self._log_batch([_SETTLE])
            return False
        thread = self._log_thread
        waited = thread is not None and _time.monotonic() - thread.waited_at < WAITED_RECENTLY
        if self._wait_turn is not None and batch[0] is not None and not waited:
            try:
                self._wait_turn()
            except Exception:  # a broken wait must not stop the recording: log at once
                log.exception("recording: wait_turn failed; logging without waiting")
                self._wait_turn = None
            if thread is not None:
                thread.waited_at = _time.monotonic()
            self._drain(batch)  # and what came meanwhile
        try:
            self._log_batch(batch)
        finally:
            self._logged_at = _time.monotonic()
            for _ in batch:
                self._queue.task_done()
        if any(item is None for item in batch):
            self._finished.set()
            return True
        return False

    def _drain(self, batch: list) -> list:
        """``batch`` with every queued item appended, up to the closing None."""
        assert self._queue is not None
        while not (batch and batch[-1] is None):
            try:
                batch.append(self._queue.get_nowait())
            except queue.Empty:
                break
        return batch

    def _log_batch(self, batch: list) -> None:
        try:
            if self._error is None:
                for item in batch:
                    if item is _SETTLE:
                        self.logger.settle()
                    elif item is not None:
                        self.logger.log(item)
                self.logger.flush(wait=True if _SETTLE in batch else None)
                self._check_room()
        except Exception as error:  # keep recording events; report at close
            self._rrd_failed(error)

    def _check_room(self) -> None:
        """Stop ``session.rrd`` while :data:`DISK_RESERVE` is still free: rerun's writer thread
        fails silently on a full disk and says so only much later, so the user would read
        "Ready." for many more events; the reserve keeps ``events.jsonl`` going meanwhile."""
        try:
            usage = shutil.disk_usage(self.folder)
        except OSError:
            return
        reserve = min(DISK_RESERVE, usage.total // 16)  # (a small disk keeps a sixteenth)
        if usage.free < reserve:
            raise OSError(errno.ENOSPC, f"No space left on device (less than {reserve} bytes "
                          f"free under {self.folder})")

    def wait(self) -> None:
        """Block until every submitted event has been logged to rerun at full detail and
        flushed (or dropped after an error of the rerun side); returns at once if the worker
        thread is gone."""
        if self._queue is None:
            return
        if self._error is None and not self._put(_SETTLE):
            return
        done = self._queue.all_tasks_done
        deadline = _time.monotonic() + 4 * STUCK_AFTER  # a stuck writer must not hang the caller
        with done:
            while (self._queue.unfinished_tasks and self._logging()
                   and _time.monotonic() < deadline):
                done.wait(timeout=0.5)

    @property
    def n_events(self) -> int:
        return self._n_events

    def close(self) -> None:
        """Stop recording: unsubscribe, finish the rrd, append the footer. Idempotent."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
        self._unsubscribe()
        stuck = False
        if self._queue is not None:
            if self._put(None):
                self._finished.wait(timeout=STUCK_AFTER)
            stuck = not self._finished.is_set()
            if stuck:
                self._rrd_failed(RuntimeError("the rerun logger is stuck; session.rrd ends here"))
        if self.logger is not None and not stuck:
            try:
                if self._error is None:
                    self.logger.close()
                else:  # the file is broken: finish what can be, quietly
                    self.logger.abandon()
            except Exception as error:  # a broken rrd must not cost the footer
                self._rrd_failed(error)
        try:
            if self._events_error is None:
                self.events.write(footer(self._n_events, self._last_seq, self._error))
            self.events.close()
        except OSError as error:  # the disk filled up at the very end: the events stay
            self._events_error = error
            self._report(error, "recording")
        with _RECORDERS_LOCK:
            _RECORDERS.pop(self.folder.resolve(), None)

    def __enter__(self) -> Recorder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


_RECORDERS: dict[Path, Recorder] = {}
_RECORDERS_LOCK = threading.Lock()


def record(
    session: Any, sessions_dir: str | os.PathLike = "sessions", rrd: bool = True,
    *, threaded: bool = True, full_interval: float = FULL_INTERVAL,
    wait_turn: Callable[[], object] | None = None,
) -> Path:
    """Record ``session`` from now on into a new folder under ``sessions_dir``.

    Parameters
    ----------
    session : Session
    sessions_dir : path
        Parent directory (created if missing); each call makes its own
        ``<UTC YYYYmmddTHHMMSSZ>-<8 hex>`` folder, so concurrent sessions never share files.
    rrd : bool
        Also write ``session.rrd`` (rerun) as the session goes.
    threaded : bool
        Log to rerun off the calling thread (default).
    full_interval, wait_turn :
        See :class:`Recorder`.

    Returns
    -------
    Path
        The session folder. Stop with :func:`stop_recording` (folder or session); open recorders
        are closed cleanly at interpreter exit.
    """
    folder = new_folder(Path(sessions_dir))
    recorder = Recorder(session, folder, rrd=rrd, threaded=threaded,  # mkdir: fails if taken
                        full_interval=full_interval, wait_turn=wait_turn)
    with _RECORDERS_LOCK:
        _RECORDERS[folder.resolve()] = recorder
    return folder


def recorder_for(target: Any) -> Recorder | None:
    """The open :class:`Recorder` of a session folder or of a Session, or None."""
    with _RECORDERS_LOCK:
        if isinstance(target, (str, os.PathLike)):
            return _RECORDERS.get(Path(target).resolve())
        for recorder in _RECORDERS.values():
            if recorder.session is target:
                return recorder
    return None


def stop_recording(target: Any) -> None:
    """Close the recorder of a session folder or of a Session (footer, finished rrd)."""
    recorder = recorder_for(target)
    if recorder is not None:
        recorder.close()


def wait_recording(target: Any) -> None:
    """Block until the rerun log of a folder's or Session's recorder has caught up."""
    recorder = recorder_for(target)
    if recorder is not None:
        recorder.wait()


@atexit.register
def _close_all() -> None:
    for recorder in list(_RECORDERS.values()):
        try:
            recorder.close()
        except Exception:  # pragma: no cover - best effort at exit
            pass
