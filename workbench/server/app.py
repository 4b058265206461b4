"""The viser app: one :class:`~workbench.server.view.ClientView` (and one Session) per client."""

from __future__ import annotations

import contextlib
import ipaddress
import logging
import multiprocessing
import os
import signal
import threading
import time
import warnings
from collections.abc import Callable, Iterator
from concurrent.futures import Executor
from pathlib import Path
from typing import Any

import viser

from workbench.model.exceptions import ConvergenceWarning
from workbench.server import affinity, resume, viser_speedups
from workbench.server.guard import ClientInputGuard
from workbench.server.scene import CAMERA_FOV, camera_for
from workbench.server.view import ClientView
from workbench.session import Session
from workbench.session.progress import ProgressProcessPool
from workbench.tasks.task import Task

log = logging.getLogger(__name__)

SessionFactory = Callable[[], Session]
SessionHook = Callable[[Session], Any]
Continuer = Callable[[Session, Path], int]


def is_loopback(host: str) -> bool:
    """Whether ``host`` only accepts connections from this machine."""
    if host in ("localhost", "ip6-localhost"):
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def _ignore_sigint(cpus: frozenset[int] | None = None) -> None:
    """Fit-worker initializer: ignore SIGINT. Ctrl-C in a terminal signals the whole process
    group; the server shuts the worker down itself, so the worker must not die on its own
    (printing a ``KeyboardInterrupt`` traceback). ``cpus``: those of a server pinned to one CPU
    before it was (:mod:`workbench.server.affinity`), so that a fit may use all of them.

    A fit that stops at ``max_iter`` is not told on the server's stderr either: the Model panel's
    readout of that fit says "not converged" to the user who asked for it.
    """
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    warnings.simplefilter("ignore", ConvergenceWarning)
    affinity.restore(cpus)


def quiet_closed_connection_warnings() -> None:
    """Do not print viser's warning about an update queued for a client that has just gone.

    A tab may close while its view is being built or redrawn (a reload, a closed window); the
    view stops when viser reports the disconnect, and whatever it queued meanwhile is dropped.
    That is expected in a server and says nothing to its operator.
    """
    warnings.filterwarnings("ignore", message=r"Queued a .* on a closed connection", category=UserWarning)


@contextlib.contextmanager
def _sigint_ignored() -> Iterator[None]:
    """Ignore SIGINT in this process while starting the fit worker (main thread only).

    A spawned Python keeps an ignored SIGINT ignored, so the worker is immune to Ctrl-C from its
    very first instruction, before :func:`_ignore_sigint` runs. Elsewhere than the main thread
    (signal handlers cannot be set there) this does nothing and the initializer alone applies.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.getsignal(signal.SIGINT)
    if previous is None:  # a handler installed outside Python: leave it alone
        yield
        return
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)


def _warm_up() -> bool:
    """Import the model in the fit worker process."""
    import workbench.model  # noqa: F401

    return True


def configure_stage(server: viser.ViserServer, task: Task | None = None) -> None:
    """What every client shares: +z up, cheap lighting (no environment map, no shadows: software
    WebGL renders each frame about twice as fast), the control panel docked on the right so that
    it never covers the scene, and, given a task, the initial camera (:func:`frame_camera`)."""
    server.scene.set_up_direction("+z")
    if task is not None:
        frame_camera(server, task)
    server.scene.configure_environment_map(None)
    server.scene.configure_default_lights(enabled=True, cast_shadow=False)
    server.scene.add_light_hemisphere(
        "/lights/hemisphere", sky_color=(255, 255, 255), ground_color=(110, 100, 90),
        intensity=1.6,
    )
    server.gui.configure_theme(control_width="large", show_share_button=False)
    server.gui.main_panel.dock_right()


def frame_camera(server: viser.ViserServer, task: Task) -> None:
    """Point the initial camera at the task's workspace (see :func:`~workbench.server.scene.camera_for`).
    A client whose camera is still the default one moves there too."""
    look_at, position = camera_for(task)
    camera = server.initial_camera
    camera.look_at = look_at
    camera.position = position
    camera.up = (0.0, 0.0, 1.0)
    camera.fov = CAMERA_FOV


class WorkbenchApp:
    """Serve the workbench on a viser server: each connecting client gets its own Session.

    Parameters
    ----------
    server : the ``viser.ViserServer``
    make_session : builds the Session of a new client (e.g. ``lambda: Session(dataset)``)
    on_session : called with each new Session before the client sees it (e.g. to record it);
        if it returns an object with a ``close()`` method, that is called when the client leaves
    background : run refits in a background thread (see :class:`ClientView`)
    task : the task every client's session has, to frame the initial camera on its workspace
        before anyone connects; None frames it on the first session's task when it is built
    save_dir : where a client's "Save dataset" writes when its session is not recorded (the
        folder of a recorded session otherwise; default the current directory)
    fit_in_subprocess : run the EM of refits and model selection in one worker process shared
        by all clients, so a refit never competes with dragging for the GIL (``workbench serve``
        does this); sessions that already have a ``fit_executor`` keep theirs. The worker is
        started with the "spawn" method, which re-imports the main module: only enable it from
        a program whose main module is import-safe (``if __name__ == "__main__":``).
    sweep_executor : where each session's cross-validation sends its fits (e.g. a Dask client's
        executor, ``workbench serve --executor dask://HOST:PORT``); None runs a sweep as one job
        on the fit worker. Sessions that already have one keep theirs; the caller closes it.
    resume_grace : seconds a client's session waits for it after its connection dropped (a
        reconnect or a reload within that time gets it back; :mod:`workbench.server.resume`);
        0 closes a session as soon as its client leaves
    continue_from : ``continue_from(session, folder)`` brings a fresh session to the end of the
        recorded session in ``folder`` (``workbench.recording.continue_session``); given, a
        client whose session waited past the grace period is offered to resume it that way
    """

    def __init__(
        self,
        server: viser.ViserServer,
        make_session: SessionFactory = Session,
        on_session: SessionHook | None = None,
        *,
        background: bool = True,
        fit_in_subprocess: bool = False,
        task: Task | None = None,
        save_dir: str | os.PathLike | None = None,
        sweep_executor: Executor | None = None,
        resume_grace: float = resume.GRACE,
        continue_from: Continuer | None = None,
    ) -> None:
        viser_speedups.install()
        self.sweep_executor = sweep_executor
        self.shelf = resume.SessionShelf(resume_grace, on_expire=lambda parked: _close_hook(parked.hook))
        """Sessions whose client dropped, waiting for it to come back."""
        self.continue_from = continue_from
        self.server = server
        self.guard = ClientInputGuard(server)
        """Malformed client input is ignored with one warning line per kind, not a traceback."""
        self._camera_framed = task is not None
        self.save_dir = save_dir
        self.fit_executor: Executor | None = None
        if fit_in_subprocess:
            with _sigint_ignored():  # the worker starts ignoring SIGINT (no startup window)
                # Its workers report each EM iteration back (the Model panel shows it).
                self.fit_executor = ProgressProcessPool(
                    max_workers=1, mp_context=multiprocessing.get_context("spawn"),
                    initializer=_ignore_sigint, initargs=(affinity.unpinned(),),
                )
                # Start the worker (imports) before it is needed; submit spawns it right here.
                self.fit_executor.submit(_warm_up)
        self.make_session = make_session
        self.on_session = on_session
        self.background = background
        self.views: dict[int, ClientView] = {}
        self._hooks: dict[int, Any] = {}
        self._tokens: dict[int, str] = {}
        self._gone: set[int] = set()
        """Clients that disconnected before their view was stored (guarded by ``_lock``)."""
        self._lock = threading.Condition()
        configure_stage(server, task)
        server.on_client_connect(self._connect)
        server.on_client_disconnect(self._disconnect)

    def _connect(self, client: viser.ClientHandle) -> None:
        # viser runs connect and disconnect callbacks on its thread pool: a tab closed while its
        # session is being built gets its _disconnect *during* this call (it finds no view and
        # marks the id gone), so check for that before storing the view.
        client_id = client.client_id
        tokens = resume.read_tokens(client)
        parked = self.shelf.claim(tokens)
        hook = None
        try:
            if parked is not None:
                session, hook, token = parked.session, parked.hook, parked.token
            else:
                session, hook, token = self._new_session()
            resume.remember_token(client, tokens, token)
            with self._lock:
                frame, self._camera_framed = not self._camera_framed, True
            if frame:
                frame_camera(self.server, session.task)
            # "Save dataset" writes into the session's recording folder when there is one.
            save_dir = getattr(hook, "folder", None) or self.save_dir
            view = ClientView(client, session, background=self.background, save_dir=save_dir)
        except Exception as error:
            _close_hook(hook)  # e.g. stop a recorder started for a view that never opened
            with self._lock:
                gone = client_id in self._gone
                self._gone.discard(client_id)
            log.exception("could not open a session for client %s", client_id)
            if not gone:
                client.add_notification("Workbench error", f"could not open a session: {error}",
                                        color="red")
            return
        # What the tab is told comes before the view is published (to wait_for_views, tests).
        view.show_session(getattr(hook, "folder", None))
        _show_hook_failures(hook, view)
        if parked is not None:
            view.set_status("Reconnected: this tab's session goes on where it was.")
        elif self.continue_from is not None:
            ended = self.shelf.ended_folder(tokens)
            if ended is not None:
                _offer_resume(view, ended, self.shelf, self.continue_from)
        with self._lock:
            gone = client_id in self._gone
            self._gone.discard(client_id)
            if not gone:
                self.views[client_id] = view
                self._hooks[client_id] = hook
                self._tokens[client_id] = token
                self._lock.notify_all()
        if gone:  # the client left while its session was being built
            view.close()
            if parked is not None:  # a session with a past waits again for its tab
                self.shelf.park(token, session, hook)
            else:
                _close_hook(hook)

    def _new_session(self) -> tuple[Session, Any, str]:
        session = self.make_session()
        if getattr(session, "fit_executor", None) is None:
            session.fit_executor = self.fit_executor
        if getattr(session, "sweep_executor", None) is None:
            session.sweep_executor = self.sweep_executor
        hook = self.on_session(session) if self.on_session is not None else None
        return session, hook, resume.new_token()

    def _disconnect(self, client: viser.ClientHandle) -> None:
        with self._lock:
            view = self.views.pop(client.client_id, None)
            hook = self._hooks.pop(client.client_id, None)
            token = self._tokens.pop(client.client_id, None)
            if view is None:  # its _connect is still building (or failed): tell it
                self._gone.add(client.client_id)
        if view is not None:
            view.close()
            if token is None:
                _close_hook(hook)
            else:
                self.shelf.park(token, view.session, hook)  # (closed at once with no grace)

    def wait_for_views(self, n: int, timeout: float = 30.0) -> list[ClientView]:
        """Block until ``n`` clients have their view; returns the views in connection order."""
        deadline = time.monotonic() + timeout
        with self._lock:
            while len(self.views) < n:
                left = deadline - time.monotonic()
                if left <= 0 or not self._lock.wait(left):
                    raise TimeoutError(f"{len(self.views)} of {n} client views after {timeout} s")
            return [self.views[k] for k in sorted(self.views)]

    def close(self) -> None:
        """Close every view (the server itself is stopped by its owner)."""
        with self._lock:
            views = list(self.views.values())
            hooks = list(self._hooks.values())
            self.views.clear()
            self._hooks.clear()
            self._tokens.clear()
            self._gone.clear()
        for view in views:
            view.close()
        self.shelf.close()
        self.guard.close()
        if self.fit_executor is not None:
            _stop_fit_executor(self.fit_executor)
        for hook in hooks:
            _close_hook(hook)


def _stop_fit_executor(executor: Executor) -> None:
    """Stop the fit worker now (a running fit is abandoned) and join the executor's threads.

    ``shutdown(wait=False)`` alone leaves the executor's wake-up pipe to the interpreter's exit,
    which may find it closed ("Exception ignored ... Bad file descriptor" on stderr).
    """
    executor.shutdown(wait=False, cancel_futures=True)
    for process in list((getattr(executor, "_processes", None) or {}).values()):
        process.terminate()
    executor.shutdown(wait=True)


def _offer_resume(view: ClientView, folder: Path, shelf: resume.SessionShelf,
                  continue_from: Continuer) -> None:
    """Tell a client that its previous session ended while it was away, and offer to bring it
    back by replaying its events into the new session."""
    gui = view.client.gui
    view.set_status("A new session started: the previous one waited for this tab and ended.")
    with gui.add_modal("Your previous session ended") as modal:
        gui.add_markdown(
            f"This tab was away longer than {shelf.grace:.0f} s, so a new session started. "
            f"Resume the previous one (`{folder.name}`)? Its events are replayed here."
        )
        again = gui.add_button("Resume the previous session")
        fresh = gui.add_button("Start a new session")

    @again.on_click
    def _(_event: Any) -> None:
        modal.close()
        shelf.forget(folder)
        try:
            count = continue_from(view.session, folder)
        except ValueError as error:
            view.refuse(f"could not resume {folder.name}: {error}")
            return
        view.force_sync()
        view.request_render()
        view.set_status(f"Resumed the previous session: {count} events replayed.")

    @fresh.on_click
    def _(_event: Any) -> None:
        modal.close()
        shelf.forget(folder)


def _show_hook_failures(hook: object, view: ClientView) -> None:
    """If the session hook reports failures (a recorder: "recording stopped: disk full", or
    ``hook.failure``, "recording off: ..." when it could not start), show them in the view's
    status line and as a notification; the session goes on."""
    def show(message: str) -> None:
        view.set_status(message)
        view.client.add_notification("Recording", message, color="yellow")

    failure = getattr(hook, "failure", None)  # the recording never started
    if isinstance(failure, str):
        show(failure)
    set_callback = getattr(hook, "set_failure_callback", None)
    if callable(set_callback):
        set_callback(show)


def _close_hook(hook: object) -> None:
    """Close a session hook (e.g. a recorder) if it has ``close``; a failure is logged, not raised,
    so that one broken recorder cannot stop the server from closing the others."""
    close = getattr(hook, "close", None)
    if callable(close):
        try:
            close()
        except Exception:
            log.exception("closing the session hook failed")
