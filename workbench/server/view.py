"""The per-client view: draws one Session into one viser client and turns GUI events into
Session calls. No model logic lives here.

Responsiveness
--------------
* Transform-control drags are coalesced: each update replaces the pending one of the same frame
  (a :class:`~workbench.server.coalesce.Lane` of the process's shared scheduler), so the newest
  pose wins and a slow update never builds a backlog; the tabs' lanes take turns.
* While a frame is dragged, the flow tube is drawn coarser (``scene.DRAG_TUBE_*``: a quarter of
  the vertices) and, like the plots and the confidence readout, at most at 10 Hz
  (:mod:`workbench.server.drag_rate`); in full at once when the drag ends.
* GUI inputs call the Session at once (cheap state changes) and request a render; render
  requests are coalesced too.
* A render compares the Session's version counters with what was drawn and updates only the
  affected scene nodes and plots, in place (no node is recreated), inside ``client.atomic()``,
  then flushes: one batch per update.
* Refits and BIC model selection run on a background thread; the Session fits outside its lock,
  so dragging keeps working (with the previous model) until the new model is swapped in. The
  Model panel and the status line show the running fit's iteration and log-likelihood.
* A refused action (``ValueError`` from the Session) shows its message in the status line and as
  a notification, and the GUI is re-synchronised to the (unchanged) Session state.
"""

from __future__ import annotations

import logging
import math
import os
import threading
import time as _time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

from workbench.server import geometry, viser_speedups
from workbench.server.client_camera import ClientCamera
from workbench.server.coalesce import shared_scheduler
from workbench.server.drag_rate import DragRate
from workbench.server.page_script import page_script_html
from workbench.server.panels import Panel, panel_specs
from workbench.server.panels.confidence import ConfidencePanel
from workbench.server.panels.frames import FramesPanel
from workbench.server.panels.model import ModelPanel, bic_range_note
from workbench.server.panels.overlays import OverlaysPanel
from workbench.server.panels.playback import PLAY_LABELS, PLAY_PERIOD, UNDO_LABEL, PlaybackPanel
from workbench.server.panels.plots import PlotsPanel
from workbench.server.panels.robot import RobotPanel
from workbench.server.panels.teach import TeachPanel, default_save_path
from workbench.server.props import holds
from workbench.server.scene import FADED_OPACITY, Scene
from workbench.server.status_panel import add_status_panel, session_text
from workbench.server.view_drawing import SceneDrawing
from workbench.session import Session

__all__ = ["FADED_OPACITY", "PLAY_PERIOD", "REFUSED", "ClientView", "bic_range_note"]

log = logging.getLogger(__name__)

REFUSED = "refused: "  # status line prefix of a refused action


class ClientView(SceneDrawing):
    """The scene, GUI panels and plots of one client, bound to one Session.

    Parameters
    ----------
    client : a ``viser.ClientHandle`` (or anything with ``scene``, ``gui``, ``atomic()``,
        ``flush()``, ``add_notification()``, e.g. a ``viser.ViserServer``)
    session : the Session this client drives
    background : run refits and model selection on a background thread (default True); False
        runs them synchronously (for scripts)
    save_dir : where "Save dataset" writes (default: the current directory)

    Attributes
    ----------
    scene : :class:`~workbench.server.scene.Scene`
    playback, plots, frames, model, confidence, overlays, teach, robot : the panels (each
        module's ``PANEL``, :mod:`workbench.server.panels`); ``panels``: all, in the order shown
    """

    playback: PlaybackPanel
    frames: FramesPanel
    plots: PlotsPanel
    confidence: ConfidencePanel
    model: ModelPanel
    overlays: OverlaysPanel
    teach: TeachPanel
    robot: RobotPanel

    def __init__(
        self, client: Any, session: Session, *, background: bool = True,
        save_dir: str | os.PathLike | None = None,
    ) -> None:
        self.client = client
        self.save_dir = Path(save_dir) if save_dir is not None else Path.cwd()
        self.session = session
        self.background = background
        self.status_message = "Ready."
        self.last_refusal: str | None = None
        self._refusal_source: object | None = None
        self.render_count = 0
        self.on_rendered: list[Callable[[ClientView], None]] = []
        """Called at the end of every render, inside the batch (benchmarks add a sentinel)."""
        self.busy_buttons: list[Any] = []
        """Buttons disabled while a background job runs (panels add theirs)."""
        self._local = threading.local()
        self._render_lock = threading.RLock()
        self._worker = shared_scheduler().lane(f"workbench-view-{getattr(client, 'client_id', 0)}")
        self._background = ThreadPoolExecutor(max_workers=1, thread_name_prefix="workbench-fit")
        self._busy_jobs = 0
        self._busy_lock = threading.Lock()
        self._dragging: set[str] = set()
        self._tube_rate = DragRate()
        self._later: dict[str, float] = {}  # the later renders still wanted: key -> when
        self.frames_locked = False
        """True during a take: the frames' gizmos are away and their drags ignored."""
        self._closed = threading.Event()
        self._drawn: dict[str, Any] = {}
        self._force_sync = True
        with client.atomic():  # the client gets the whole workbench in one batch
            self.scene = Scene(client.scene, session)
            for name, gizmo in self.scene.gizmos.items():
                gizmo.on_update(self._gizmo_callback(name))
            self.status = add_status_panel(self, client.gui, self.status_message)
            self.panels: list[Panel] = []
            for spec in panel_specs():  # the Frames controls above the plots they change, ...
                self.panels.append(spec.build(self))
                setattr(self, spec.name, self.panels[-1])
            client.gui.add_html(page_script_html({"play": PLAY_LABELS, "undo": (UNDO_LABEL,)}))
        self._unsubscribe = session.subscribe(self._on_session_event)
        self.camera_framing = ClientCamera(
            getattr(client, "camera", None), lambda: self.session.task, self._closed.is_set
        )
        self.camera_framing.follow()
        self.render()

    # ------------------------------------------------------------------------------------------
    # public entry points (plain functions: the tests call them directly)
    def handle_drag(self, name: str, position, wxyz) -> None:
        """Apply a transform-control pose of frame ``name`` and redraw (synchronously).

        ``position`` (3,) and ``wxyz`` (4,) are the gizmo's pose; x and y are clamped to the
        workspace (the gizmo cannot leave it), z and the tilt are ignored (only the yaw is used);
        for a task with 3D frames z is clamped to its height range and the whole rotation is used.
        """
        self._apply_drag(name, position, wxyz)
        self.render()

    def wait_idle(self, timeout: float = 30.0) -> bool:
        """Block until pending drags, renders and background fits are done."""
        deadline = _time.monotonic() + timeout
        while _time.monotonic() < deadline:
            with self._busy_lock:
                busy = self._busy_jobs
            if busy == 0 and self._worker.wait_idle(max(0.0, deadline - _time.monotonic())):
                with self._busy_lock:
                    if self._busy_jobs == 0:
                        return True
            _time.sleep(0.005)
        return False

    def close(self) -> None:
        """Stop playback, a take, the worker and the background thread (the client is gone)."""
        self._closed.set()
        self.playback.stop()
        self.teach.close()
        self.robot.stop()
        self._unsubscribe()
        self._worker.close()
        self._background.shutdown(wait=False, cancel_futures=True)

    def save_path(self) -> Path:
        """A new path for "Save dataset" in :attr:`save_dir`."""
        return default_save_path(self.save_dir, getattr(self.client, "client_id", 0))

    @property
    def closed(self) -> bool:
        return self._closed.is_set()

    @property
    def busy(self) -> bool:
        """True while a refit or model selection runs in the background."""
        with self._busy_lock:
            return self._busy_jobs > 0

    # ------------------------------------------------------------------------------------------
    # helpers for the panels
    def guarded(self, callback: Callable[[Any], None]) -> Callable[[Any], None]:
        """Skip callbacks fired by our own GUI sync; turn refusals into a status message."""

        def wrapper(event: Any) -> None:
            if getattr(self._local, "syncing", False) or self._closed.is_set():
                return
            try:
                callback(event)
            except ValueError as error:
                self.refuse(str(error))
            except Exception as error:  # a bug must not take the client down; show it
                log.exception("GUI callback failed")
                self.refuse(f"internal error: {error!r}")

        return wrapper

    def sync(self, handle: Any, value: Any) -> None:
        """Set a GUI value without triggering our own callbacks."""
        if holds(handle, "value", value):
            return  # nothing to send (viser would find so too, at more cost)
        self._local.syncing = True
        try:
            handle.value = value
        finally:
            self._local.syncing = False

    def force_sync(self) -> None:
        """Redraw everything soon (e.g. after Reset, or to snap GUI fields back after a refusal)."""
        self._force_sync = True
        self.request_render()

    def run_background(self, message: str, job: Callable[[], Any]) -> None:
        """Run a slow Session call (refit, model selection, teaching) off the GUI threads; a
        string it returns becomes the status line. The busy buttons are disabled meanwhile."""
        with self._busy_lock:
            self._busy_jobs += 1
            for button in self.busy_buttons:
                button.disabled = True
        self.set_status(message)

        def run() -> None:
            try:
                result = job()
            except ValueError as error:
                self.refuse(str(error))
            except Exception as error:  # keep serving whatever happens
                if self._closed.is_set():  # e.g. the fit worker stopped with the server: expected
                    log.debug("background job of a closed view ended: %r", error)
                    return
                log.exception("background job failed")
                self.refuse(f"internal error: {error}")
            else:
                self.set_status(result if isinstance(result, str) else "Ready.")
            finally:
                # Buttons back and the redraw requested *before* the job stops counting as busy,
                # so that :meth:`wait_idle` never returns between the two with the result undrawn.
                with self._busy_lock:
                    if self._busy_jobs == 1 and not self._closed.is_set():
                        for button in self.busy_buttons:
                            button.disabled = False
                    self.request_render()
                    self._busy_jobs -= 1

        if self.background:
            self._background.submit(run)
        else:
            run()

    # ------------------------------------------------------------------------------------------
    # drags
    def _gizmo_callback(self, name: str) -> Callable[[Any], Any]:
        # async: viser awaits it on its event loop, in message order, so the newest pose is
        # always the last one submitted (thread-pool callbacks may run out of order). It only
        # hands the pose to the worker, never blocks the loop.
        async def on_update(event: Any) -> None:
            if self._closed.is_set() or self.frames_locked:
                return
            phase = getattr(event, "phase", "update")
            position = tuple(float(v) for v in event.target.position)
            wxyz = tuple(float(v) for v in event.target.wxyz)
            if phase == "start":
                self._dragging.add(name)
                self.scene.travel[name].start(position, geometry.wxyz_to_yaw(wxyz))
                return
            if phase == "end":  # before the end's redraw sends the next drag's limits
                self.scene.travel[name].end(position)
            self._worker.submit(("drag", name), lambda: self._apply_drag(name, position, wxyz))
            if phase == "end":
                self._worker.submit(("drag-end", name), lambda: self._end_drag(name))
            self.request_render()

        return on_update

    def _end_drag(self, name: str) -> None:
        self._dragging.discard(name)
        self._force_sync = True  # snap the gizmo to the (clamped) session pose

    def _apply_drag(self, name: str, position, wxyz) -> None:
        if self.scene.spatial:
            self._apply_spatial_drag(name, position, wxyz)
            return
        (x0, x1), (y0, y1) = self.session.task.workspace
        x = min(max(float(position[0]), x0), x1)
        y = min(max(float(position[1]), y0), y1)
        yaw = geometry.wxyz_to_yaw(wxyz)
        old_x, old_y, old_yaw = self.session.poses[name]
        if (
            abs(x - old_x) < 1e-9
            and abs(y - old_y) < 1e-9
            and abs(math.remainder(yaw - old_yaw, 2 * math.pi)) < 1e-9
        ):
            return  # e.g. the "end" of a drag repeats the last pose
        try:
            self.session.move_frame(name, x=x, y=y, yaw=yaw)
        except ValueError as error:
            self.refuse(str(error))

    def _apply_spatial_drag(self, name: str, position, wxyz) -> None:
        """A 6-DoF gizmo's pose: the position clamped to the workspace and the height range,
        the rotation as it is."""
        task = self.session.task
        (x0, x1), (y0, y1) = task.workspace
        z0, z1 = task.height_range
        xyz = [min(max(float(v), lo), hi) for v, (lo, hi) in zip(position, ((x0, x1), (y0, y1), (z0, z1)),
                                                                    strict=True)]
        q = np.asarray(wxyz, dtype=float)
        old = self.session.poses[name]
        same_rotation = abs(abs(float(np.dot(q / np.linalg.norm(q), old[3:7]))) - 1.0) < 1e-12
        if np.allclose(xyz, old[:3], rtol=0.0, atol=1e-9) and same_rotation:
            return  # e.g. the "end" of a drag repeats the last pose
        try:
            self.session.move_frame(name, x=xyz[0], y=xyz[1], z=xyz[2], quaternion=tuple(q))
        except ValueError as error:
            self.refuse(str(error))

    def reset_camera(self) -> None:
        """Put this client's camera back on the workspace (the "Reset view" button)."""
        self.camera_framing.reset()

    # ------------------------------------------------------------------------------------------
    # status
    def show_session(self, folder: Path | None) -> None:
        """Say in the status panel's Session tab where this tab's session is recorded."""
        info = getattr(self, "session_info", None)
        if info is not None:
            info.content = session_text(folder)

    def set_status(self, message: str) -> None:
        self.status_message = message
        if not self._closed.is_set():
            self.status.content = f"**Status:** {message}"

    def show_progress(self, message: str) -> None:
        """Show a running background job's progress in the status line, unless it shows a
        refusal (that stays readable until the job ends)."""
        if not self.status_message.startswith(REFUSED):
            self.set_status(message)

    def _on_session_event(self, _event: Any, _session: Session) -> None:
        """The Session accepted an operation: a refusal shown before is no longer current."""
        if self.status_message.startswith(REFUSED):
            self.set_status("Ready.")

    def refuse(self, message: str, source: object | None = None) -> None:
        """Show why the Session refused an action; the GUI goes back to the Session's state.
        ``source`` (e.g. the typed field refused) lets a later valid input there withdraw it
        (:meth:`withdraw_refusal`)."""
        self.last_refusal = message
        self._refusal_source = source
        self.set_status(f"{REFUSED}{message}")
        self._force_sync = True
        if not self._closed.is_set():
            try:
                self.client.add_notification(
                    "Refused", message, color="red", auto_close_seconds=6.0
                )
            except Exception:  # a notification must never break the view
                log.exception("notification failed")
            self.request_render()

    def withdraw_refusal(self, source: object) -> None:
        """A valid input at ``source`` replaces the refusal it caused: the status line shows
        "Ready." again, unless it shows another input's refusal (or none)."""
        if source is not None and self._refusal_source is source:
            self._refusal_source = None
            if self.status_message.startswith(REFUSED):
                self.set_status("Ready.")

    # ------------------------------------------------------------------------------------------
    # rendering
    def request_render(self) -> None:
        """Redraw soon on the view's worker (coalesced with other pending requests)."""
        self._worker.submit("render", self.render)

    def request_render_later(self, delay: float, key: str = "render-later") -> None:
        """Redraw in ``delay`` seconds (once per ``key``, however often asked meanwhile), e.g. for
        a plot that skipped a redraw to keep its rate limit: its newest data is drawn then. A
        render in between that no longer asks for ``key`` (it drew the plot) drops it, and one
        that asks for it anew moves it to the new time."""
        self._later[key] = _time.monotonic() + delay
        self._worker.submit_later(key, delay, lambda: self._render_later(key))

    def _render_later(self, key: str) -> None:
        due = self._later.get(key)
        if due is None:
            return  # drawn by a render in between
        left = due - _time.monotonic()
        if left > 1e-3:  # asked for anew, for a later time
            self._worker.submit_later(key, left, lambda: self._render_later(key))
        else:
            self.render()

    @property
    def others_waiting(self) -> bool:
        """True when other tabs' jobs wait for the shared drawing thread (see
        :attr:`workbench.server.coalesce.Lane.others_waiting`)."""
        return self._worker.others_waiting

    @property
    def dragging(self) -> bool:
        """True while a frame's gizmo is being dragged (between the drag's start and end)."""
        return bool(self._dragging)

    def render(self) -> None:
        """Bring the scene, GUI fields and plots up to date with the Session, in one batch."""
        if self._closed.is_set():
            return
        with self._render_lock:
            s = self.session
            v = s.versions
            drawn = self._drawn
            force = self._force_sync
            self._force_sync = False
            self._later.clear()  # what still waits asks again while drawing
            output_key = (v.dataset, v.model, v.frames)
            overlays = self.overlays.state
            with viser_speedups.send_batch(self.client):
                if force or drawn.get("frames") != (v.dataset, v.frames):
                    self._draw_gizmos(force)
                    drawn["frames"] = (v.dataset, v.frames)
                if drawn.get("dataset") != v.dataset:
                    self.scene.demos.points = self.scene.demo_segments(s.demoset)
                    drawn["dataset"] = v.dataset
                if drawn.get("output") != output_key or drawn.get("overlays") != overlays:
                    self._draw_outputs(overlays)
                    drawn["output"], drawn["overlays"] = output_key, overlays
                self._draw_tube(overlays[0], force)
                time_key = (output_key, v.time, v.threshold)
                if force or drawn.get("time") != time_key:
                    if not self.teach.recording:  # while teaching, the tool follows its gizmo
                        self.scene.draw_tool(s.output_at())
                    self._draw_fading(force)
                    drawn["time"] = time_key
                comparison_key = (output_key, v.threshold, self.overlays.show_reference.value)
                if force or drawn.get("comparison") != comparison_key:
                    self.scene.draw_comparison(s, bool(self.overlays.show_reference.value))
                    drawn["comparison"] = comparison_key
                for panel in self.panels:
                    panel.draw(self, force)
                self.render_count += 1
                for callback in list(self.on_rendered):
                    callback(self)
