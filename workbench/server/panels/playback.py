"""Playback panel: the time slider, Play/Pause and Reset frames."""

from __future__ import annotations

import threading
import time as _time
from typing import Any

import viser

from workbench.server.panels import Drawn

PLAY_PERIOD = 0.05  # seconds between playback steps
PLAY_SECONDS = 10.0  # wall seconds to play the whole time range (the dust task plays in real time)


class PlaybackPanel:
    """Time slider over the task's time range, Play/Pause (a player thread) and Reset frames."""

    def __init__(self, view: Any) -> None:
        gui, s = view.client.gui, view.session
        t0, t1 = s.time_range
        self.view = view
        self._drawn = Drawn()
        self._playing = threading.Event()
        self._player: threading.Thread | None = None
        with gui.add_folder("Playback"):
            self.time_slider = gui.add_slider(
                "Time [s]", min=t0, max=t1, step=_step(t1 - t0), initial_value=s.time
            )
            self.time_slider.on_update(view.guarded(self._on_time))
            self.play_button = gui.add_button("Play", icon=viser.Icon.PLAYER_PLAY)
            self.play_button.on_click(view.guarded(self._on_play))
            self.reset_button = gui.add_button("Reset frames", icon=viser.Icon.REFRESH)
            self.reset_button.on_click(view.guarded(self._on_reset))

    @property
    def playing(self) -> bool:
        return self._playing.is_set()

    def stop(self) -> None:
        self._playing.clear()

    def draw(self, view: Any, force: bool) -> None:
        s = view.session
        if self._drawn.changed("time", s.time, force):
            view.sync(self.time_slider, round(s.time, 4))

    def _on_time(self, _event: Any) -> None:
        self.view.session.set_time(float(self.time_slider.value))
        self.view.request_render()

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
        view, s = self.view, self.view.session
        t0, t1 = s.time_range
        step = PLAY_PERIOD * (t1 - t0) / PLAY_SECONDS
        while self._playing.is_set() and not view.closed:
            t = s.time + step
            try:
                s.set_time(t0 if t > t1 + 1e-9 else min(t, t1))
            except ValueError as error:  # cannot happen with the clamp above; never crash
                view.refuse(str(error))
                break
            view.request_render()
            _time.sleep(PLAY_PERIOD)

    def _on_reset(self, _event: Any) -> None:
        self.view.session.reset()
        self.view.force_sync()


def _step(span: float) -> float:
    """A slider step: 1/200 of the time range, two significant digits (0.05 s for 10 s)."""
    return float(f"{span / 200:.2g}")
