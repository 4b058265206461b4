"""Robot panel: "Run robot" plays a simulated execution live, in wall-clock time, with the
controller chosen (the LQR whose stiffness follows the GMR precision, or the spring-damper);
"Push robot" kicks the robot during the run.

The run (:class:`workbench.session.robot.LiveRun`) is stepped on a thread, one control step per
``dt`` of wall-clock time, reading the Session as it is at that moment: unticking a frame's
"observed" occludes it from then on, ticking it again ends the occlusion, moving a frame changes
the reference. The tool moves as the simulated robot, its executed path is drawn beside the
reference, coloured by the stiffness ``log10 |Kp|`` at each step (dark: stiff, light:
compliant), with the previous run's path in grey beside it (push an LQR run, then a
spring-damper run, and compare how each returns), the status line says which frame it waits for
and the confidence against the threshold, and two plots show the phase and the confidence over
wall time with the waiting intervals shaded. The run, its pushes included, is recorded as
``start_robot`` / ``stop_robot`` events.
"""

from __future__ import annotations

import logging
import threading
import time as _time
from typing import Any

import numpy as np
import viser

from workbench.server import geometry
from workbench.server.geometry import css
from workbench.server.panels import Drawn, PanelSpec
from workbench.server.plots import GATE_COLOR, MARKER_COLOR, with_marker
from workbench.session.execution import (
    CONTROLLERS,
    DEFAULT_CONTROL_COST,
    DEFAULT_OMEGA,
    SETTLE_FRACTION,
    Execution,
)
from workbench.session.robot import LiveRun

log = logging.getLogger(__name__)

CONTROL_STEP = 0.05
"""Control step of a live run (s of wall time)."""
TOOL_PERIOD = 0.1
"""Seconds between two sends of the running robot's pose (10 Hz: smooth to the eye, and half the
redraws a browser without a GPU must make at the control rate)."""
RUN_REDRAW_PERIOD = 0.25
"""Seconds between two sends of a running run's path, plots and readout (the tool moves every
step). Each send carries the whole path and plots: at every step, a software-rendered browser
spent its time drawing them and the user's clicks waited behind (seconds, or for ever)."""
PATH_COLOR = (30, 110, 230)
COMPLIANT_COLOR = (190, 215, 250)
"""The path's colour where the robot is least stiff in its run (``PATH_COLOR`` where most)."""
PREVIOUS_COLOR = (150, 150, 150)
PUSH_SPEED = 0.5
"""A push's velocity kick, in the demonstrations' extent (of the position outputs) per second."""
PHASE_TITLE = "Robot: phase over wall time (waiting shaded)"
CONFIDENCE_TITLE = "Robot: log10 precision at the next step"
PLOT_PADDING = (12, 24, 0, 0)
PLOT_LEGEND = {"live": False}
PHASE_AXES = ({"label": "wall time [s]"}, {"label": "phase [s]"})
CONFIDENCE_AXES = ({"label": "wall time [s]"}, {"label": "log10 precision (eq. 7)"})


class RobotPanel:
    """Run robot / Stop, the run's status and plots; the executed path in the scene."""

    def __init__(self, view: Any) -> None:
        gui = view.client.gui
        self.view = view
        self._drawn = Drawn()
        self._lock = threading.Lock()  # guards self.run between the run thread and draws
        self._starting = threading.Lock()  # one run at a time, even on a double click
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.run: LiveRun | None = None
        self._sent_at = -float("inf")  # when the running run's path and plots were last sent
        self._tool_at = -float("inf")  # when the running robot's pose was last sent
        self._status_at = -float("inf")  # when the running robot's status was last shown
        self.status_text = "Robot: idle."
        with gui.add_folder("Robot"):
            self.run_button = gui.add_button("Run robot", icon=viser.Icon.PLAYER_PLAY)
            self.run_button.on_click(view.guarded(self._on_run))
            self.stop_button = gui.add_button("Stop robot", icon=viser.Icon.PLAYER_STOP, disabled=True)
            self.stop_button.on_click(view.guarded(lambda _e: self.stop()))
            self.controller = gui.add_dropdown("Controller", CONTROLLERS, initial_value="lqr")
            self.push_button = gui.add_button("Push robot", icon=viser.Icon.HAND_FINGER, disabled=True)
            self.push_button.on_click(view.guarded(lambda _e: self.push()))
            self.info = gui.add_markdown(self.status_text)
            phase, confidence = run_plots(_placeholder(view.session), view.session.task.time_range)
            self.phase_plot = gui.add_uplot(
                phase[0], phase[1], scales=phase[2], axes=PHASE_AXES, title=PHASE_TITLE, aspect=1.6,
                padding=PLOT_PADDING, legend=PLOT_LEGEND, visible=False,
            )
            self.confidence_plot = gui.add_uplot(
                confidence[0], confidence[1], scales=confidence[2], axes=CONFIDENCE_AXES,
                title=CONFIDENCE_TITLE,
                aspect=1.6, padding=PLOT_PADDING, legend=PLOT_LEGEND, visible=False,
            )
        self.path = view.scene.api.add_line_segments(
            "/robot/path", np.zeros((1, 2, 3)), colors=PATH_COLOR, thickness=0.006, visible=False
        )
        self.previous_path = view.scene.api.add_line_segments(
            "/robot/previous_path", np.zeros((1, 2, 3)), colors=PREVIOUS_COLOR, thickness=0.004,
            visible=False,
        )

    @property
    def running(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    def stop(self) -> None:
        """End the run (it records its last sample and the stop event); wait for its thread."""
        self._stop.set()
        thread = self._thread
        if thread is not None and thread is not threading.current_thread():
            thread.join(timeout=5.0)

    def _on_run(self, _event: Any) -> None:
        if self.view.teach.recording:
            raise ValueError("Run robot waits for the take: press Stop first")
        with self._starting:
            if self.running:
                return
            s = self.view.session
            model_key = (s.versions.dataset, s.versions.model)
            controller = str(self.controller.value)
            # a ValueError (refused) starts nothing
            run = LiveRun(s, CONTROL_STEP, DEFAULT_OMEGA, controller=controller)
            s.start_robot(
                dt=CONTROL_STEP, omega=DEFAULT_OMEGA, controller=controller,
                control_cost=DEFAULT_CONTROL_COST,
            )
            with self._lock:
                if self.path.visible:  # the last run's path stays, in grey, to compare with
                    self.previous_path.points = self.path.points
                    self.previous_path.visible = True
                self.run = run
            self._stop.clear()
            self.run_button.disabled, self.stop_button.disabled = True, False
            self.push_button.disabled = False
            self._thread = threading.Thread(
                target=self._loop, args=(run, model_key), name="workbench-robot", daemon=True
            )
            self._thread.start()

    def _loop(self, run: LiveRun, model_key: tuple[int, int]) -> None:
        """One control step per ``dt`` of wall-clock time until the run ends or is stopped (or
        the model it follows, ``model_key`` = dataset and model versions, changes)."""
        view, s = self.view, self.view.session
        tick = _time.monotonic()
        try:
            while True:
                if (s.versions.dataset, s.versions.model) != model_key:
                    # the run's record could not be rebuilt with another model: not recorded
                    with self._lock:
                        run.stepper.abort()
                    self._set_status(run, "the model changed; the run is not recorded")
                    return
                closed = view.closed
                with self._lock:
                    going = run.step(end=self._stop.is_set() or closed)
                self._set_status(run, None)
                if closed:
                    break
                view.request_render()
                if not going:
                    break
                tick += run.stepper.dt
                self._stop.wait(max(0.0, tick - _time.monotonic()))
            s.stop_robot(**run.record())
        except ValueError as error:
            view.refuse(str(error))
        except Exception as error:  # never take the client down
            log.exception("robot run failed")
            view.refuse(f"internal error: {error!r}")
        finally:
            if not view.closed:
                self.run_button.disabled, self.stop_button.disabled = False, True
                self.push_button.disabled = True
                view.request_render()

    def push(self, direction: np.ndarray | None = None) -> None:
        """Kick the running robot: ``PUSH_SPEED`` times the demonstrations' extent per second,
        across its motion in the first two position outputs (``direction (D,)`` instead if given)."""
        s = self.view.session
        with self._lock:
            run = self.run
            if run is None or run.finished:
                return
            velocity = run.stepper.velocity
            if direction is None:
                direction = push_direction(velocity, list(s.task.position_dims))
            extent = float(np.mean(s.settle_tolerance()[list(s.task.position_dims)])) / SETTLE_FRACTION
            run.push(PUSH_SPEED * extent * np.asarray(direction, dtype=float))

    def _set_status(self, run: LiveRun, reason: str | None) -> None:
        status = run.status()
        if reason:
            status = f"{status} ({reason})"
        if status == self.status_text:
            return
        now = _time.monotonic()
        # While running, the phase changes every step: say so at the redraw rate; anything else
        # (waiting, done, a reason) at once.
        if (status.startswith("Robot: running") and self.status_text.startswith("Robot: running")
                and now - self._status_at < RUN_REDRAW_PERIOD):
            return
        self.status_text, self._status_at = status, now
        self.view.set_status(status)

    def draw(self, view: Any, force: bool) -> None:
        with self._lock:
            run = self.run
            if run is None:
                return
            result = run.result()
            finished = run.finished
        if len(result.wall_time) == 0:
            return
        now = _time.monotonic()
        last = finished and self._drawn.changed("tool-at-end", id(run), False)
        if force or last or (not finished and now - self._tool_at >= TOOL_PERIOD):
            view.scene.draw_tool(result.position[-1])
            self._tool_at = now
        if not (finished or force) and now - self._sent_at < RUN_REDRAW_PERIOD:
            return
        if not self._drawn.changed("run", (id(run), len(result.wall_time), finished), force):
            return
        self._sent_at = now
        self.info.content = self.status_text
        positions = view.scene.positions(result.position)
        if len(positions) >= 2:
            segments = geometry.polyline_segments(positions)
            self.path.points = segments
            self.path.colors = stiffness_colors(result.log_det_stiffness[:-1])
            self.path.visible = True
        phase, confidence = run_plots(result, view.session.task.time_range)
        self.phase_plot.data, self.confidence_plot.data = phase[0], confidence[0]
        self.phase_plot.visible = self.confidence_plot.visible = True


def run_plots(run: Execution, time_range: tuple[float, float]) -> tuple[tuple, tuple]:
    """uPlot ``(data, series, scales)`` of the phase and of the confidence over wall time, the
    waiting samples shaded and the current sample marked."""
    wall = run.wall_time if len(run.wall_time) > 1 else np.array([0.0, run.dt])
    pad = len(wall) - len(run.wall_time)
    phase = np.concatenate([run.phase, run.phase[-1:]] if pad else [run.phase])
    waiting = np.concatenate([run.waiting, run.waiting[-1:]] if pad else [run.waiting]).astype(float)
    floor = run.threshold - 3.0  # a frameless step (-inf) is drawn at the bottom
    confidence = np.concatenate([run.confidence, run.confidence[-1:]] if pad else [run.confidence])
    confidence = np.where(np.isfinite(confidence), confidence, floor)
    now = float(wall[-1])
    phase_data = with_marker(wall, [phase, waiting], now)
    confidence_data = with_marker(
        wall, [confidence, np.full(len(wall), run.threshold), waiting], now
    )
    waiting_series = {
        "label": "waiting", "stroke": css(GATE_COLOR, 0.0), "fill": css(GATE_COLOR, 0.18),
        "scale": "marker", "points": {"show": False},
    }
    marker = {"label": "now", "stroke": css(MARKER_COLOR), "width": 2, "scale": "marker",
              "points": {"show": False}}
    phase_series = (
        {"label": "wall time [s]"},
        {"label": "phase [s]", "stroke": css(PATH_COLOR), "width": 2, "points": {"show": False}},
        waiting_series, marker,
    )
    confidence_series = (
        {"label": "wall time [s]"},
        {"label": "log10 precision", "stroke": css((0, 0, 0)), "width": 2, "points": {"show": False}},
        {"label": "threshold", "stroke": css(GATE_COLOR), "width": 1, "dash": (6.0, 4.0),
         "points": {"show": False}},
        waiting_series, marker,
    )
    t0, t1 = time_range
    scales = {"x": {"time": False}, "marker": {"range": (0.0, 1.0)}}
    phase_scales = {**scales, "y": {"range": (float(t0), float(t1))}}
    return (phase_data, phase_series, phase_scales), (confidence_data, confidence_series, scales)


def _placeholder(session: Any) -> Execution:
    """A one-sample run at the start (the plots' shape before the first run; they are hidden)."""
    zeros = np.zeros((1, len(session.task.output_names)))
    return Execution(
        wall_time=np.zeros(1), phase=np.array([session.task.time_range[0]]), position=zeros,
        velocity=zeros, reference=zeros, confidence=np.array([session.confidence_threshold]),
        waiting=np.zeros(1, dtype=bool), completed=False, waits=[],
        threshold=session.confidence_threshold, dt=CONTROL_STEP, omega=DEFAULT_OMEGA,
    )


def push_direction(velocity: np.ndarray, dims: list[int]) -> np.ndarray:
    """A unit ``(D,)`` direction across the motion in the first two of ``dims`` (along the first
    of them when the robot is at rest)."""
    out = np.zeros(len(velocity))
    planar = velocity[dims[:2]]
    speed = float(np.linalg.norm(planar))
    if len(dims) < 2 or speed < 1e-9:
        out[dims[0]] = 1.0
        return out
    out[dims[0]], out[dims[1]] = -planar[1] / speed, planar[0] / speed
    return out


def stiffness_colors(log10_kp: np.ndarray) -> np.ndarray:
    """``(N, 2, 3)`` uint8 colours of the path's segments: ``PATH_COLOR`` where the stiffness is
    highest in the run, ``COMPLIANT_COLOR`` where lowest (one colour when it does not vary)."""
    values = np.where(np.isfinite(log10_kp), log10_kp, np.nan)
    if not np.isfinite(values).any():
        values = np.zeros(len(log10_kp))
    low, high = np.nanmin(values), np.nanmax(values)
    if high - low < 1e-9:
        share = np.zeros(len(values))
    else:
        share = (np.nan_to_num(values, nan=low) - low) / (high - low)
    stiff, soft = np.array(PATH_COLOR, dtype=float), np.array(COMPLIANT_COLOR, dtype=float)
    colors = (soft + share[:, None] * (stiff - soft)).round().astype(np.uint8)
    return np.repeat(colors[:, None, :], 2, axis=1)


PANEL = PanelSpec("robot", 80, RobotPanel)
