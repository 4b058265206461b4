"""Playback panel: the time slider (with its number box), Play/Pause (recorded as the Session's
``play`` and ``pause`` events, not one event per tick), Undo (the Session's last change), Reset
frames, Reset all and Reset view; a click on the path (its flow tube) in the 3D scene sets the
time to the nearest step. Space and Ctrl+Z press Play/Pause and Undo
(:mod:`workbench.server.page_script`).

The buttons carry no tooltips (a tooltip over a column of buttons covers its neighbours); one
note under them says what the resets keep and which keys do what."""

from __future__ import annotations

import threading
import time as _time
from typing import Any

import viser

from workbench.server.panels import Drawn, PanelSpec
from workbench.server.path_click import nearest_step
from workbench.server.props import assign
from workbench.session import OPERATIONS

PLAY_PERIOD = 0.05  # seconds between playback steps
PLAY_SECONDS = 10.0  # wall seconds to play the whole time range (the dust task plays in real time)
PLAY_LABELS = ("Play", "Pause")
UNDO_LABEL = "Undo"
BUTTONS_NOTE = (
    "*Reset frames*: default poses, all frames observed, time to the start (a threshold "
    "you set is kept); *Reset all* also the threshold; *Reset view* the camera. "
    "Keys: **Space** plays or pauses, **Ctrl+Z** undoes the last change."
)
UNDONE = {name: op.undoes for name, op in OPERATIONS.items() if op.undoes is not None}
"""What an undo of each event took back, for the status line."""


class PlaybackPanel:
    """Time slider over the task's time range, Play/Pause (a player thread moving the
    Session's time with ``advance``), the resets."""

    def __init__(self, view: Any) -> None:
        gui, s = view.client.gui, view.session
        t0, t1 = s.time_range
        self.view = view
        self._drawn = Drawn()
        self._lock = threading.Lock()
        self._player: threading.Thread | None = None
        with gui.add_folder("Playback"):
            self.time_slider = gui.add_slider(
                "Time [s]", min=t0, max=t1, step=_step(t1 - t0), initial_value=s.time
            )
            self.time_slider.on_update(view.guarded(self._on_time))
            self.play_button = gui.add_button(PLAY_LABELS[0], icon=viser.Icon.PLAYER_PLAY)
            self.play_button.on_click(view.guarded(self._on_play))
            self.undo_button = gui.add_button(UNDO_LABEL, icon=viser.Icon.ARROW_BACK_UP,
                                              disabled=not s.can_undo)
            self.undo_button.on_click(view.guarded(lambda _e: self.undo()))
            self.reset_button = gui.add_button("Reset frames", icon=viser.Icon.REFRESH)
            self.reset_button.on_click(view.guarded(lambda _e: self._reset(every=False)))
            self.reset_all_button = gui.add_button("Reset all", icon=viser.Icon.RESTORE)
            self.reset_all_button.on_click(view.guarded(lambda _e: self._reset(every=True)))
            self.reset_view_button = gui.add_button("Reset view", icon=viser.Icon.CAMERA)
            self.reset_view_button.on_click(view.guarded(lambda _e: view.reset_camera()))
            self.buttons_note = gui.add_markdown(BUTTONS_NOTE)
        view.scene.tube.on_click(view.guarded(self._on_path_click))  # a click on the path

    @property
    def playing(self) -> bool:
        return self.view.session.playing

    def stop(self) -> None:
        """Pause playback (recorded with the time it stopped at), e.g. when the tab closes."""
        with self._lock:
            if self.view.session.playing:
                self.view.session.pause()

    def draw(self, view: Any, force: bool) -> None:
        s = view.session
        if self._drawn.changed("time", s.time, force):
            view.sync(self.time_slider, round(s.time, 4))
        if self._drawn.changed("playing", s.playing, force):
            self._show_playing(s.playing)
        assign(self.undo_button, disabled=not s.can_undo)

    def _on_time(self, _event: Any) -> None:
        self._set_time(float(self.time_slider.value))

    def _on_path_click(self, event: Any) -> None:
        """Set the time to the step of the trajectory nearest the clicked ray."""
        view = self.view
        points = view.scene.positions(view.session.reproduction.mean)
        step = nearest_step(points, event.ray_origin, event.ray_direction)
        self._set_time(float(view.session.t[step]))

    def _set_time(self, t: float) -> None:
        self.view.session.set_time(t)
        self.view.request_render()

    def _on_play(self, _event: Any) -> None:
        s = self.view.session
        with self._lock:
            if s.playing:
                s.pause()
            else:
                s.play()
                if self._player is None or not self._player.is_alive():
                    self._player = threading.Thread(
                        target=self._play_loop, name="workbench-playback", daemon=True
                    )
                    self._player.start()
            self._show_playing(s.playing)
        self.view.request_render()

    def _show_playing(self, playing: bool) -> None:
        self.play_button.label = "Pause" if playing else "Play"
        self.play_button.icon = viser.Icon.PLAYER_PAUSE if playing else viser.Icon.PLAYER_PLAY

    def _play_loop(self) -> None:
        view, s = self.view, self.view.session
        t0, t1 = s.time_range
        step = PLAY_PERIOD * (t1 - t0) / PLAY_SECONDS
        while not view.closed:
            with self._lock:
                if not s.playing:
                    break
                t = s.time + step
                try:
                    s.advance(t0 if t > t1 + 1e-9 else min(t, t1))  # not an event: a tick
                except ValueError as error:  # cannot happen with the clamp above; never crash
                    view.refuse(str(error))
                    break
            view.request_render()
            _time.sleep(PLAY_PERIOD)

    def undo(self) -> None:
        """Take back the Session's last change (refused during a take: Stop it first)."""
        if self.view.teach.recording:
            raise ValueError("a take is being recorded; press Stop (or Discard) before Undo")
        name = self.view.session.undo()
        self.view.set_status(f"Undone: {UNDONE.get(name, name)}.")
        self.view.force_sync()

    def _reset(self, every: bool) -> None:
        self.view.session.reset(all=every)
        self.view.set_status(
            "Reset all: frames, time and the gate threshold restored." if every
            else "Reset frames: poses, windows and time restored; the threshold is kept."
        )
        self.view.force_sync()


def _step(span: float) -> float:
    """A slider step: 1/200 of the time range, two significant digits (0.05 s for 10 s)."""
    return float(f"{span / 200:.2g}")


PANEL = PanelSpec("playback", 10, PlaybackPanel)
