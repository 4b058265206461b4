"""Playback panel: the time slider (with its number box), Play/Pause (recorded as the Session's
``play`` and ``pause`` events, not one event per tick), Reset frames, Reset all and Reset view;
a click on the path (its flow tube) in the 3D scene sets the time to the nearest step."""

from __future__ import annotations

import threading
import time as _time
from typing import Any

import viser

from workbench.server.panels import Drawn
from workbench.server.path_click import nearest_step

PLAY_PERIOD = 0.05  # seconds between playback steps
PLAY_SECONDS = 10.0  # wall seconds to play the whole time range (the dust task plays in real time)
RESET_HINT = (
    "Frames back to their default poses, all observed throughout, time to the start. A threshold "
    "you set is kept."
)
RESET_ALL_HINT = "Like Reset frames, and the gate threshold back to its default."
RESET_VIEW_HINT = "Put the camera back where it started (the whole workspace in view)."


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
            self.play_button = gui.add_button("Play", icon=viser.Icon.PLAYER_PLAY)
            self.play_button.on_click(view.guarded(self._on_play))
            self.reset_button = gui.add_button("Reset frames", icon=viser.Icon.REFRESH,
                                               hint=RESET_HINT)
            self.reset_button.on_click(view.guarded(lambda _e: self._reset(every=False)))
            self.reset_all_button = gui.add_button("Reset all", icon=viser.Icon.RESTORE,
                                                   hint=RESET_ALL_HINT)
            self.reset_all_button.on_click(view.guarded(lambda _e: self._reset(every=True)))
            self.reset_view_button = gui.add_button("Reset view", icon=viser.Icon.CAMERA,
                                                    hint=RESET_VIEW_HINT)
            self.reset_view_button.on_click(view.guarded(lambda _e: view.reset_camera()))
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
