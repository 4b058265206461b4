"""Playback as two recorded operations, ``play`` and ``pause``, instead of one event per tick.

A player (the viser view's playback thread) calls :meth:`PlaybackMixin.play` once, then moves
the time with :meth:`PlaybackMixin.advance` -- which changes the state and the time version but
emits **no** event -- and finally :meth:`PlaybackMixin.pause` with the time it stopped at. The
event log therefore holds ``play {"t": start}`` and ``pause {"t": stop}``; replaying it sets the
time to the start, then to the time at pause, so the state after every recorded event is the
live one. The times shown in between are not recorded (they are not a user's decision).
"""

from __future__ import annotations

from workbench.session.checks import number
from workbench.session.journal import operation
from workbench.session.state import Part

__all__ = ["PlaybackMixin"]


class PlaybackMixin:
    """``play`` / ``advance`` / ``pause`` (the time itself is the core's)."""

    STATE = {"playing": Part("whether playback runs", group="time", undo=False, default=False)}

    @property
    def playing(self) -> bool:
        """Whether playback runs (between a :meth:`play` and its :meth:`pause`)."""
        return self.state.playing

    @operation(text=lambda a: "playback started")
    def play(self, t: float | None = None) -> None:
        """Start playback at time ``t`` (default: the current time); event ``play {"t": t}``.

        Refused when already playing (pause first).
        """
        with self.lock:
            if self.state.playing:
                raise ValueError("playback is already running; pause it first")
            t = self.checked_time(self.state.time if t is None else t)
            self.state.set(playing=True, time=t)
            self.emit("play", {"t": t})

    def advance(self, t: float) -> None:
        """Move the playback time while playing, **without** an event (a tick of the player).

        Refused when not playing: outside playback use :meth:`set_time`, which is recorded.
        """
        with self.lock:
            if not self.state.playing:
                raise ValueError("advance moves the time only while playing; use set_time instead")
            self.state.set(time=self.checked_time(t))

    @operation(text=lambda a: f"playback paused at {float(a['t']):.2f} s" if "t" in a else "playback paused")
    def pause(self, t: float | None = None) -> None:
        """Stop playback at time ``t`` (default: the current time); event ``pause {"t": t}``.

        Refused when not playing.
        """
        with self.lock:
            if not self.state.playing:
                raise ValueError("playback is not running; nothing to pause")
            t = self.checked_time(self.state.time if t is None else t)
            self.state.set(playing=False, time=t)
            self.emit("pause", {"t": t})

    def checked_time(self, t: object) -> float:
        """``t`` as a float within the task's time range, or ``ValueError``."""
        t = number(t, "t")
        start, end = self.time_range
        if not start <= t <= end:
            raise ValueError(f"time {t} s is outside the movement; need {start:g} <= t <= {end:g}")
        return t
