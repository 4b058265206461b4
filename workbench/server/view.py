"""The per-client view: draws one Session into one viser client and turns GUI events into
Session calls. No model logic lives here.

Responsiveness
--------------
* Transform-control drags are coalesced: each update replaces the pending one of the same frame
  (:class:`~workbench.server.coalesce.CoalescingWorker`), so the newest pose wins and a slow
  update never builds a backlog.
* GUI inputs call the Session at once (cheap state changes) and request a render; render
  requests are coalesced too.
* A render compares the Session's version counters with what was drawn and updates only the
  affected scene nodes and plots, in place (no node is recreated), inside ``client.atomic()``,
  then flushes: one batch per update.
* Refits and BIC model selection run on a background thread; the Session fits outside its lock,
  so dragging keeps working (with the previous model) until the new model is swapped in.
* A refused action (``ValueError`` from the Session) shows its message in the status line and as
  a notification, and the GUI is re-synchronised to the (unchanged) Session state.
"""

from __future__ import annotations

import logging
import math
import threading
import time as _time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from typing import Any

import numpy as np
import viser

from workbench.server import geometry, plots
from workbench.server.coalesce import CoalescingWorker
from workbench.session import COVARIANCES, E_STEPS, FUSIONS, MAX_COMPONENTS, Session
from workbench.tasks import dust

log = logging.getLogger(__name__)

REFUSED = "refused: "  # status line prefix of a refused action
PLAY_PERIOD = 0.05  # seconds between playback steps
FADED_OPACITY = 0.35  # an unobserved frame keeps its colour, see-through, with a crisp outline
TUBE_COLOR = (120, 120, 140)
TRAJECTORY_COLOR = (30, 30, 30)
SEGMENT_COLOR = (90, 90, 90)
DEMO_COLOR = (170, 170, 170)
TABLE_COLOR = (214, 190, 150)
DUST_AXES = (0.07, 0.035)  # semi-axes of a dust area (m), the long one is its principal axis
LIFT = 0.002  # drawn shapes sit this far above the table
PLOT_PADDING = (12, 24, 0, 0)  # top, right, bottom, left (px): room for the top tick label
PLOT_LEGEND = {"live": False}  # a plain legend (no "--" values under the cursor)
OUTLINE_DASHES = 14  # dashes of an unobserved frame's outline
ROBOT_BASE = (0.05, 0.03)  # radius, height (m) of the robot base puck at the origin
GAUSSIANS_HINT = (
    "The 1-sigma ellipse (xy block of the covariance) of each of the K Gaussians of each frame, "
    "placed by the frame's current pose (paper Fig. 3). A wide ellipse is the truth, not a "
    "drawing error: in that phase of the movement the frame does not constrain the position."
)


def bic_range_note(ks: list[int], best_k: int) -> str:
    """A warning when the best ``K`` of a BIC scan lies at an end of the scanned range (the true
    minimum may lie outside it), else ``""``.

    Parameters
    ----------
    ks : the scanned K values, increasing; best_k : the K with the lowest BIC
    """
    if len(ks) < 2:
        return f"Only K = {best_k} was tried: widen the K range to compare."
    if best_k == ks[-1]:
        if ks[-1] >= MAX_COMPONENTS:
            return (
                f"The BIC is still falling at K = {best_k}, the largest K the workbench fits."
            )
        return (
            f"The BIC is still falling at K = {best_k}, the end of the range: widen the K range "
            "(raise its end) to find the minimum."
        )
    if best_k == ks[0] and ks[0] > 1:
        return (
            f"The BIC is still falling towards K = {best_k}, the start of the range: lower the "
            "range's start to find the minimum."
        )
    return ""


class ClientView:
    """The scene, GUI panels and plots of one client, bound to one Session.

    Parameters
    ----------
    client : a ``viser.ClientHandle`` (or anything with ``scene``, ``gui``, ``atomic()``,
        ``flush()``, ``add_notification()``, e.g. a ``viser.ViserServer``)
    session : the Session this client drives
    background : run refits and model selection on a background thread (default True); False
        runs them synchronously (for scripts)
    """

    def __init__(self, client: Any, session: Session, *, background: bool = True) -> None:
        self.client = client
        self.session = session
        self.background = background
        self.status_message = "Ready."
        self.last_refusal: str | None = None
        self.render_count = 0
        self.on_rendered: list[Callable[[ClientView], None]] = []
        """Called at the end of every render, inside the batch (benchmarks add a sentinel)."""
        self._local = threading.local()
        self._render_lock = threading.RLock()
        self._worker = CoalescingWorker(name=f"workbench-view-{getattr(client, 'client_id', 0)}")
        self._background = ThreadPoolExecutor(max_workers=1, thread_name_prefix="workbench-fit")
        self._busy_jobs = 0
        self._busy_lock = threading.Lock()
        self._dragging: set[str] = set()
        self._playing = threading.Event()
        self._closed = threading.Event()
        self._player: threading.Thread | None = None
        self._drawn: dict[str, Any] = {}
        self._force_sync = True
        with client.atomic():  # the client gets the whole workbench in one batch
            self._build_scene()
            self._build_gui()
        self._unsubscribe = session.subscribe(self._on_session_event)
        self.render()

    # ------------------------------------------------------------------------------------------
    # public entry points (plain functions: the tests call them directly)
    def handle_drag(self, name: str, position, wxyz) -> None:
        """Apply a transform-control pose of frame ``name`` and redraw (synchronously).

        ``position`` (3,) and ``wxyz`` (4,) are the gizmo's pose; x and y are clamped to the
        table (the gizmo cannot leave it), z and the tilt are ignored (only the yaw is used).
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
        """Stop playback, the worker and the background thread (the client is gone)."""
        self._closed.set()
        self._playing.clear()
        self._unsubscribe()
        self._worker.close()
        self._background.shutdown(wait=False, cancel_futures=True)

    @property
    def busy(self) -> bool:
        """True while a refit or model selection runs in the background."""
        with self._busy_lock:
            return self._busy_jobs > 0

    # ------------------------------------------------------------------------------------------
    # scene
    def _build_scene(self) -> None:
        scene = self.client.scene
        s = self.session
        (x0, x1), (y0, y1) = dust.TABLE_X, dust.TABLE_Y
        h = float(dust.TABLE_HEIGHT)
        self.table = scene.add_box(
            "/table", color=TABLE_COLOR, dimensions=(x1 - x0, y1 - y0, 0.02),
            position=((x0 + x1) / 2, (y0 + y1) / 2, h - 0.01), cast_shadow=False,
        )
        colors = dust.FRAME_COLORS
        radius, height = ROBOT_BASE
        self.robot = scene.add_cylinder(
            "/robot", radius=radius, height=height, color=colors["robot"],
            position=(0.0, 0.0, h + height / 2),  # viser's cylinder stands along z
        )
        scene.add_label("/robot/label", "robot", position=(0.0, 0.0, height / 2 + 0.04))
        self.gizmos: dict[str, viser.TransformControlsHandle] = {}
        self.shapes: dict[str, Any] = {}
        self.axes: dict[str, Any] = {}
        self.labels: dict[str, Any] = {}
        self.outlines: dict[str, Any] = {}
        pan = geometry.dust_pan_mesh()
        for name in s.movable_frames:
            x, y, yaw = s.poses[name]
            gizmo = scene.add_transform_controls(
                f"/frames/{name}", scale=0.14, line_width=2.0,
                active_axes=(True, True, False), disable_sliders=False,
                depth_test=False, position=(x, y, h + LIFT), wxyz=geometry.yaw_to_wxyz(yaw),
            )
            gizmo.on_update(self._gizmo_callback(name))
            self.gizmos[name] = gizmo
            if name == "dust_pan":
                shape = scene.add_mesh_simple(
                    f"/frames/{name}/shape", pan.vertices, pan.faces, color=colors[name],
                    flat_shading=True,
                )
                half = 0.16
                outline = geometry.dust_pan_footprint(z=2 * LIFT)
            else:
                vertices, faces = geometry.ellipse_disc(*DUST_AXES, z=LIFT)
                shape = scene.add_mesh_simple(
                    f"/frames/{name}/shape", vertices, faces, color=colors[name], side="double"
                )
                half = DUST_AXES[0] * 1.6
                outline = geometry.ellipse_points(*DUST_AXES, z=2 * LIFT)
            self.shapes[name] = shape
            # Shown only while the frame is not observed: a dashed outline in the frame's
            # colour, so the see-through shape stays easy to find.
            self.outlines[name] = scene.add_line_segments(
                f"/frames/{name}/not_observed_outline",
                geometry.closed_outline_segments(outline, n_dashes=OUTLINE_DASHES),
                colors=colors[name], thickness=0.004, visible=False,
            )
            self.axes[name] = scene.add_line_segments(
                f"/frames/{name}/principal_axis",
                np.array([[[-half, 0.0, 2 * LIFT], [half, 0.0, 2 * LIFT]]]),
                colors=colors[name], thickness=0.004,
            )
            self.labels[name] = scene.add_label(
                f"/frames/{name}/label", name, position=(0.0, 0.0, 0.08)
            )
        T = len(s.t)
        zeros = np.zeros((T - 1, 2, 3))
        self.trajectory = scene.add_line_segments(
            "/reproduction/trajectory", zeros, colors=TRAJECTORY_COLOR, thickness=0.004
        )
        self.segments = scene.add_line_segments(
            "/reproduction/orientation", np.zeros((len(range(0, T, 5)), 2, 3)),
            colors=SEGMENT_COLOR, thickness=0.003,
        )
        tube = s.tube
        self.tube = scene.add_mesh_simple(
            "/reproduction/tube", tube.vertices, tube.faces, color=TUBE_COLOR, opacity=0.25,
            side="double", cast_shadow=False, receive_shadow=False,
        )
        self.broom = scene.add_frame("/broom", show_axes=False)
        scene.add_box("/broom/head", color=(150, 90, 40), dimensions=(0.025, 0.12, 0.02))
        scene.add_box(
            "/broom/handle", color=(120, 80, 40), dimensions=(0.012, 0.012, 0.45),
            position=(-0.11, 0.0, 0.2), wxyz=(math.cos(-0.25), 0.0, math.sin(-0.25), 0.0),
        )
        self.demos = scene.add_line_segments(
            "/overlays/demonstrations", self._demo_segments(), colors=DEMO_COLOR,
            thickness=0.002, visible=False,
        )
        self.gaussians = {
            name: scene.add_line_segments(
                f"/overlays/gaussians/{name}", np.zeros((s.model.n_components * 32, 2, 3)),
                colors=dust.FRAME_COLORS[name], thickness=0.002, visible=False,
            )
            for name in s.frame_names
        }

    def _demo_segments(self) -> np.ndarray:
        return np.concatenate(
            [geometry.polyline_segments(demo.data[:, 1:4]) for demo in self.session.demoset.demos]
        )

    # ------------------------------------------------------------------------------------------
    # GUI
    def _build_gui(self) -> None:
        gui = self.client.gui
        s = self.session
        duration = s.duration
        self.status = gui.add_markdown(f"**Status:** {self.status_message}")
        with gui.add_folder("Playback"):
            self.time_slider = gui.add_slider(
                "Time [s]", min=0.0, max=duration, step=0.05, initial_value=s.time
            )
            self.time_slider.on_update(self._guarded(self._on_time))
            self.play_button = gui.add_button("Play", icon=viser.Icon.PLAYER_PLAY)
            self.play_button.on_click(self._guarded(self._on_play))
            self.reset_button = gui.add_button("Reset frames", icon=viser.Icon.REFRESH)
            self.reset_button.on_click(self._guarded(self._on_reset))
        rep = s.reproduction
        with gui.add_folder("Plots"):
            data, series, scales = plots.importance_plot(
                rep.t, rep.importance, s.frame_names, dust.FRAME_COLORS, s.time
            )
            self.importance_plot = gui.add_uplot(
                data, series, scales=scales, title="Frame importance", aspect=1.6,
                padding=PLOT_PADDING, legend=PLOT_LEGEND,
            )
            data, series, scales = plots.precision_plot(
                rep.t, s.log10_precision, s.confidence_gate, s.confidence_threshold, s.time
            )
            self.precision_plot = gui.add_uplot(
                data, series, scales=scales, title="log10 precision (gated steps shaded)",
                aspect=1.6, padding=PLOT_PADDING, legend=PLOT_LEGEND,
            )
        self.observed_boxes: dict[str, Any] = {}
        self.window_sliders: dict[str, Any] = {}
        self.pose_fields: dict[str, tuple[Any, Any, Any]] = {}
        (x0, x1), (y0, y1) = dust.TABLE_X, dust.TABLE_Y
        with gui.add_folder("Frames"):
            for name in s.movable_frames:
                with gui.add_folder(name, expand_by_default=name == "dust_1"):
                    box = gui.add_checkbox("observed", initial_value=s.observed[name])
                    box.on_update(self._guarded(lambda _e, n=name: self._on_observed(n)))
                    window = gui.add_multi_slider(
                        "window [s]", min=0.0, max=duration, step=0.05,
                        initial_value=s.windows[name], min_range=0.05,
                    )
                    window.on_update(self._guarded(lambda _e, n=name: self._on_window(n)))
                    x, y, yaw = s.poses[name]
                    fx = gui.add_number("x [m]", x, min=x0, max=x1, step=0.005)
                    fy = gui.add_number("y [m]", y, min=y0, max=y1, step=0.005)
                    fyaw = gui.add_number("yaw [deg]", math.degrees(yaw), min=-180.0,
                                          max=180.0, step=1.0)
                    for field, axis in ((fx, "x"), (fy, "y"), (fyaw, "yaw")):
                        field.on_update(
                            self._guarded(lambda _e, n=name, a=axis: self._on_pose_field(n, a))
                        )
                self.observed_boxes[name] = box
                self.window_sliders[name] = window
                self.pose_fields[name] = (fx, fy, fyaw)
        settings = s.settings
        with gui.add_folder("Model", expand_by_default=False):
            self.k_field = gui.add_number(
                "K", settings["n_components"], min=1, max=MAX_COMPONENTS, step=1
            )
            self.reg_field = gui.add_number("reg", settings["reg"], min=1e-8, max=1.0, step=1e-5)
            self.e_step_field = gui.add_dropdown(
                "E-step", E_STEPS, initial_value=settings["e_step"]
            )
            self.fusion_field = gui.add_dropdown(
                "fusion", FUSIONS, initial_value=settings["fusion"]
            )
            self.fusion_field.on_update(self._guarded(self._on_reproduce_setting))
            self.covariance_field = gui.add_dropdown(
                "covariance", COVARIANCES, initial_value=settings["covariance"]
            )
            self.covariance_field.on_update(self._guarded(self._on_reproduce_setting))
            self.refit_button = gui.add_button("Refit", icon=viser.Icon.REPEAT)
            self.refit_button.on_click(self._guarded(self._on_refit))
            self.fit_info = gui.add_markdown(self._fit_info())
            self.k_range = gui.add_multi_slider(
                "BIC K range", min=1, max=MAX_COMPONENTS, step=1, initial_value=(2, 10),
                min_range=1,
            )
            self.bic_button = gui.add_button("Compute BIC", icon=viser.Icon.CHART_LINE)
            self.bic_button.on_click(self._guarded(self._on_bic))
            k = settings["n_components"]
            data, series, scales = plots.bic_plot([k - 0.5, k + 0.5], [0.0, 0.0], k)
            self.bic_plot = gui.add_uplot(
                data, series, scales=scales, axes=plots.BIC_AXES,
                title="BIC (press Compute BIC)", aspect=1.6, padding=PLOT_PADDING,
                legend=PLOT_LEGEND, visible=False,
            )
            self.bic_info = gui.add_markdown("", visible=False)
        with gui.add_folder("Confidence"):
            self.threshold_field = gui.add_number(
                "gate below log10 precision", s.confidence_threshold, step=0.1
            )
            self.threshold_field.on_update(self._guarded(self._on_threshold))
            self.gate_info = gui.add_markdown("")
        with gui.add_folder("Overlays", expand_by_default=False):
            self.show_tube = gui.add_checkbox("flow tube", initial_value=True)
            self.show_segments = gui.add_checkbox("broom orientation", initial_value=True)
            self.show_demos = gui.add_checkbox("demonstrations", initial_value=False)
            self.show_gaussians = gui.add_checkbox(
                "frame Gaussians (Fig. 3)", initial_value=False, hint=GAUSSIANS_HINT
            )
            self.gaussians_info = gui.add_markdown("", visible=False)
            for box in (self.show_tube, self.show_segments, self.show_demos, self.show_gaussians):
                box.on_update(self._guarded(lambda _e: self.request_render()))
    # ------------------------------------------------------------------------------------------
    # GUI callbacks
    def _guarded(self, callback: Callable[[Any], None]) -> Callable[[Any], None]:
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

    def _on_time(self, _event: Any) -> None:
        self.session.set_time(float(self.time_slider.value))
        self.request_render()

    def _on_play(self, _event: Any) -> None:
        if self._playing.is_set():
            self._playing.clear()
        else:
            self._playing.set()
            if self._player is None or not self._player.is_alive():
                self._player = threading.Thread(
                    target=self._play_loop, name="workbench-playback", daemon=True
                )
                self._player.start()
        self._set_play_label()

    def _set_play_label(self) -> None:
        playing = self._playing.is_set()
        self.play_button.label = "Pause" if playing else "Play"
        self.play_button.icon = viser.Icon.PLAYER_PAUSE if playing else viser.Icon.PLAYER_PLAY

    def _play_loop(self) -> None:
        s = self.session
        while self._playing.is_set() and not self._closed.is_set():
            t = s.time + PLAY_PERIOD
            try:
                s.set_time(0.0 if t > s.duration + 1e-9 else min(t, s.duration))
            except ValueError as error:  # cannot happen with the clamp above; never crash
                self.refuse(str(error))
                break
            self.request_render()
            _time.sleep(PLAY_PERIOD)

    def _on_reset(self, _event: Any) -> None:
        self.session.reset()
        self._force_sync = True
        self.request_render()

    def _on_observed(self, name: str) -> None:
        self.session.set_observed(name, bool(self.observed_boxes[name].value))
        self.request_render()

    def _on_window(self, name: str) -> None:
        t0, t1 = self.window_sliders[name].value
        self.session.set_observation_window(name, float(t0), float(t1))
        self.request_render()

    def _on_pose_field(self, name: str, axis: str) -> None:
        """Move along the edited coordinate only (the others keep their exact values)."""
        fx, fy, fyaw = self.pose_fields[name]
        if axis == "x":
            self.session.move_frame(name, x=float(fx.value))
        elif axis == "y":
            self.session.move_frame(name, y=float(fy.value))
        else:
            self.session.move_frame(name, yaw=math.radians(float(fyaw.value)))
        self.request_render()

    def _on_reproduce_setting(self, _event: Any) -> None:
        self.session.refit(
            fusion=self.fusion_field.value, covariance=self.covariance_field.value
        )
        self.request_render()

    def _on_threshold(self, _event: Any) -> None:
        self.session.set_confidence_threshold(float(self.threshold_field.value))
        self.request_render()

    def _on_refit(self, _event: Any) -> None:
        # Only the fit settings: fusion and covariance apply as soon as their dropdowns change
        # (also while this fit runs), and this refit must not undo such a change when it lands.
        settings = dict(
            n_components=int(round(float(self.k_field.value))),
            reg=float(self.reg_field.value),
            e_step=self.e_step_field.value,
        )
        self._run_background(
            f"Fitting K={settings['n_components']}...", lambda: self.session.refit(**settings)
        )

    def _on_bic(self, _event: Any) -> None:
        k0, k1 = (int(v) for v in self.k_range.value)

        def job() -> str:
            selection = self.session.select_model_size(range(k0, k1 + 1))
            best = selection.best_k
            note = bic_range_note(selection.k, best)
            return (
                f"BIC computed: best K = {best} (set K = {best} and press Refit to use it)."
                + (f" {note}" if note else "")
            )

        self._run_background(f"Computing BIC for K = {k0}..{k1}...", job)

    def _run_background(self, message: str, job: Callable[[], Any]) -> None:
        """Run a slow Session call (refit, model selection) off the GUI threads; a string it
        returns becomes the status line."""
        with self._busy_lock:
            self._busy_jobs += 1
            for button in (self.refit_button, self.bic_button):
                button.disabled = True
        self.set_status(message)

        def run() -> None:
            try:
                result = job()
            except ValueError as error:
                self.refuse(str(error))
            except Exception as error:  # keep serving whatever happens
                log.exception("background job failed")
                self.refuse(f"internal error: {error}")
            else:
                self.set_status(result if isinstance(result, str) else "Ready.")
            finally:
                # Buttons back and the redraw requested *before* the job stops counting as busy,
                # so that :meth:`wait_idle` never returns between the two with the result undrawn.
                with self._busy_lock:
                    if self._busy_jobs == 1 and not self._closed.is_set():
                        for button in (self.refit_button, self.bic_button):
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
            if self._closed.is_set():
                return
            phase = getattr(event, "phase", "update")
            if phase == "start":
                self._dragging.add(name)
                return
            position = tuple(float(v) for v in event.target.position)
            wxyz = tuple(float(v) for v in event.target.wxyz)
            self._worker.submit(("drag", name), lambda: self._apply_drag(name, position, wxyz))
            if phase == "end":
                self._worker.submit(("drag-end", name), lambda: self._end_drag(name))
            self.request_render()

        return on_update

    def _end_drag(self, name: str) -> None:
        self._dragging.discard(name)
        self._force_sync = True  # snap the gizmo to the (clamped) session pose

    def _apply_drag(self, name: str, position, wxyz) -> None:
        (x0, x1), (y0, y1) = dust.TABLE_X, dust.TABLE_Y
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

    # ------------------------------------------------------------------------------------------
    # status
    def set_status(self, message: str) -> None:
        self.status_message = message
        if not self._closed.is_set():
            self.status.content = f"**Status:** {message}"

    def _on_session_event(self, _event: Any, _session: Session) -> None:
        """The Session accepted an operation: a refusal shown before is no longer current."""
        if self.status_message.startswith(REFUSED):
            self.set_status("Ready.")

    def refuse(self, message: str) -> None:
        """Show why the Session refused an action; the GUI goes back to the Session's state."""
        self.last_refusal = message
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

    # ------------------------------------------------------------------------------------------
    # rendering
    def request_render(self) -> None:
        """Redraw soon on the view's worker (coalesced with other pending requests)."""
        self._worker.submit("render", self.render)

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
            output_key = (v.dataset, v.model, v.frames)
            overlays = (
                bool(self.show_tube.value), bool(self.show_segments.value),
                bool(self.show_demos.value), bool(self.show_gaussians.value),
            )
            with self.client.atomic():
                if force or drawn.get("frames") != (v.dataset, v.frames):
                    self._draw_frames(force)
                    drawn["frames"] = (v.dataset, v.frames)
                if force or drawn.get("model") != (v.dataset, v.model):
                    self._sync_model_fields()
                    drawn["model"] = (v.dataset, v.model)
                selection = s.model_selection
                if drawn.get("selection", None) is not selection:
                    self._draw_bic(selection)
                    drawn["selection"] = selection
                if drawn.get("dataset") != v.dataset:
                    self.demos.points = self._demo_segments()
                    drawn["dataset"] = v.dataset
                if drawn.get("output") != output_key or drawn.get("overlays") != overlays:
                    self._draw_outputs(overlays)
                    drawn["output"], drawn["overlays"] = output_key, overlays
                time_key = (output_key, v.time, v.threshold)
                if force or drawn.get("time") != time_key:
                    self._draw_time(force)
                    drawn["time"] = time_key
                self.render_count += 1
                for callback in list(self.on_rendered):
                    callback(self)
            self.client.flush()

    def _sync(self, handle: Any, value: Any) -> None:
        """Set a GUI value without triggering our own callbacks."""
        self._local.syncing = True
        try:
            handle.value = value
        finally:
            self._local.syncing = False

    def _draw_frames(self, force: bool) -> None:
        """Gizmos and GUI fields of the frames whose state changed (all of them if ``force``)."""
        s = self.session
        poses, observed, windows = s.poses, s.observed, s.windows
        h = float(dust.TABLE_HEIGHT)
        drawn = self._drawn.setdefault("frame_state", {})
        for name in s.movable_frames:
            dragging = name in self._dragging
            key = (poses[name], observed[name], windows[name], dragging)
            if not force and drawn.get(name) == key:
                continue
            drawn[name] = key
            x, y, yaw = poses[name]
            if not dragging:  # never fight the user's hand: the gizmo is synced at drag end
                gizmo = self.gizmos[name]
                gizmo.position = (x, y, h + LIFT)
                gizmo.wxyz = geometry.yaw_to_wxyz(yaw)
            fx, fy, fyaw = self.pose_fields[name]
            self._sync(fx, round(x, 4))
            self._sync(fy, round(y, 4))
            self._sync(fyaw, round(math.degrees(yaw), 3))
            self._sync(self.observed_boxes[name], observed[name])
            self._sync(self.window_sliders[name], tuple(windows[name]))

    def _draw_fading(self, force: bool) -> None:
        """Fade each frame that is not observed at the current time."""
        s = self.session
        drawn = self._drawn.setdefault("seen", {})
        for name in s.movable_frames:
            seen = s.is_observed_at(name)
            if not force and drawn.get(name) == seen:
                continue
            drawn[name] = seen
            color = dust.FRAME_COLORS[name]
            shape = self.shapes[name]
            shape.color = color  # the frame keeps its colour: see-through, outlined, labelled
            shape.opacity = None if seen else FADED_OPACITY
            self.outlines[name].visible = not seen
            self.axes[name].colors = np.array(
                color if seen else geometry.faded(color, 0.5), np.uint8
            )
            self.labels[name].text = name if seen else f"{name} (not observed)"

    def _sync_model_fields(self) -> None:
        settings = self.session.settings
        self._sync(self.k_field, settings["n_components"])
        self._sync(self.reg_field, settings["reg"])
        self._sync(self.e_step_field, settings["e_step"])
        self._sync(self.fusion_field, settings["fusion"])
        self._sync(self.covariance_field, settings["covariance"])
        self._sync(self.threshold_field, self.session.confidence_threshold)
        self.fit_info.content = self._fit_info()

    def _draw_bic(self, selection: Any) -> None:
        if selection is None:
            self.bic_plot.visible = False
            self.bic_info.visible = False
            return
        data, series, scales = plots.bic_plot(selection.k, selection.bic, selection.best_k)
        self.bic_plot.series = series
        self.bic_plot.scales = scales
        self.bic_plot.data = data
        self.bic_plot.title = f"BIC, best K = {selection.best_k}"
        self.bic_plot.visible = True
        note = bic_range_note(selection.k, selection.best_k)
        self.bic_info.content = f"**{note}**" if note else (
            f"The BIC is lowest at K = {selection.best_k}, inside the range "
            f"{selection.k[0]}..{selection.k[-1]}."
        )
        self.bic_info.visible = True

    def _fit_info(self) -> str:
        s = self.session
        with s.lock:  # the model and its BIC of the same fit
            model, bic = s.model, s.bic
        return (
            f"K = {model.n_components}, {model.n_iter_} EM iterations "
            f"({'converged' if model.converged_ else 'not converged'}), "
            f"log-likelihood {model.log_likelihood_:.3f} per point, "
            f"BIC {bic:,.0f} (lower is better)"
        )

    def _draw_outputs(self, overlays: tuple[bool, bool, bool, bool]) -> None:
        s = self.session
        show_tube, show_segments, show_demos, show_gaussians = overlays
        rep = s.reproduction
        self.trajectory.points = geometry.polyline_segments(rep.mean[:, :3])
        self.segments.visible = show_segments
        if show_segments:
            self.segments.points = geometry.orientation_segments(rep.mean)
        self.tube.visible = show_tube
        if show_tube:
            tube = s.tube
            if self.tube.faces.shape != tube.faces.shape:
                self.tube.faces = tube.faces
            self.tube.vertices = tube.vertices
        self.demos.visible = show_demos
        for handle in self.gaussians.values():
            handle.visible = show_gaussians
        self.gaussians_info.visible = show_gaussians
        if show_gaussians:
            widest = {}
            for name, g in s.frame_gaussians.items():
                xy = g.covariances[:, :2, :2]
                self.gaussians[name].points = geometry.ellipse_outline(
                    g.means[:, :3], xy, n_sigma=1.0
                )
                widest[name] = float(geometry.sigma_semi_axes(xy)[:, 1].max())
            self.gaussians_info.content = (
                "1-sigma ellipses (xy). Widest semi-axis: "
                + ", ".join(f"{name} {r * 100:.0f} cm" for name, r in widest.items())
                + ". A wide ellipse: that frame does not constrain that phase."
            )

    def _draw_time(self, force: bool) -> None:
        s = self.session
        rep = s.reproduction
        x, y, z, angle = s.output_at()
        self.broom.position = (x, y, z)
        self.broom.wxyz = geometry.yaw_to_wxyz(angle)
        self._sync(self.time_slider, round(s.time, 4))
        self._draw_fading(force)
        gate = s.confidence_gate
        self.importance_plot.data = plots.importance_plot(
            rep.t, rep.importance, s.frame_names, dust.FRAME_COLORS, s.time
        )[0]
        self.precision_plot.data = plots.precision_plot(
            rep.t, s.log10_precision, gate, s.confidence_threshold, s.time
        )[0]
        self._sync(self.threshold_field, s.confidence_threshold)
        dt = float(np.mean(np.diff(rep.t))) if len(rep.t) > 1 else 0.0
        self.gate_info.content = (
            f"{int(gate.sum())} of {len(gate)} steps gated ({gate.sum() * dt:.1f} s): "
            "the robot should wait there."
            if gate.any() else "No step gated: the reproduction is confident throughout."
        )
