"""Undo: take back the last change of a Session, itself recorded as an ``undo`` event.

Every accepted operation leaves the Session in a new state; the state *before* each change the
user makes (a frame moved, hidden or windowed, a setting, the threshold, Reset, the novelty gate,
a demonstration taught or removed, a dataset loaded) is kept on a stack, at most
:data:`MAX_UNDO` deep. :meth:`UndoMixin.undo` puts the top one back and emits
``undo {"undoes": name}``. An operation that changed nothing (a drag that ends where it started,
Reset at the defaults, a refit with the same settings) leaves nothing to undo; neither do the
time, playback, robot runs and the BIC or cross-validation scans, which change no setting.

Replay stays exact: a replay applies the same operations in the same order, so it builds the
same stack and each ``undo`` takes back the same change (``undoes`` names it and a replay that
finds another change on top refuses, naming both). The state is restored as it was, the fitted
model included (nothing is refitted), so undoing a refit or a taught demonstration is instant.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

__all__ = ["MAX_UNDO", "UNDOABLE", "UndoMixin"]

MAX_UNDO = 100
"""How many changes can be undone in a row (the oldest are forgotten)."""

UNDOABLE = frozenset({
    "move_frame", "set_observed", "set_observation_window", "refit", "reset", "load_demonstrations",
    "set_confidence_threshold", "add_demonstration", "remove_demonstration", "set_novelty_gate",
    "set_remember", "set_fill_gaps",
})
"""The operations :meth:`UndoMixin.undo` can take back."""

_RESTORES_TIME = frozenset({"reset", "load_demonstrations"})
"""Undoing these puts the time back too (they moved it to the start)."""


@dataclass(frozen=True, eq=False)
class _State:
    """What the user's changes change; the demonstration set and the model by identity (they
    are never mutated, so the same object is the same content)."""

    poses: dict
    observed: dict
    windows: dict
    threshold: float
    threshold_set_by_user: bool
    settings: dict
    novelty_gate: bool
    time: float
    model: Any
    bic: float
    demoset: Any
    dataset_key: str
    reference_yaws: dict
    t: Any
    training: list
    dataset_path: Any
    time_scale: float
    loaded_demoset: Any
    model_selection: Any
    cross_validation: Any
    remember: dict
    fill_training: bool

    def same_as(self, other: _State) -> bool:
        """True when ``other`` holds the same user-visible state (the time and the BIC and
        cross-validation tables aside)."""
        return (
            self.poses == other.poses and self.observed == other.observed
            and self.windows == other.windows and self.threshold == other.threshold
            and self.threshold_set_by_user == other.threshold_set_by_user
            and self.settings == other.settings and self.novelty_gate == other.novelty_gate
            and self.model is other.model and self.demoset is other.demoset
            and self.training == other.training and self.dataset_path == other.dataset_path
            and self.time_scale == other.time_scale
            and self.remember == other.remember and self.fill_training == other.fill_training
        )


class UndoMixin:
    """:meth:`undo`; the state lives in :class:`workbench.session.core.Session`."""

    @property
    def can_undo(self) -> bool:
        """Whether there is a change to undo."""
        return bool(self._undo_stack)

    @property
    def undoable(self) -> str | None:
        """The name of the event :meth:`undo` would take back, or None."""
        with self._lock:
            return self._undo_stack[-1][0] if self._undo_stack else None

    def undo(self, undoes: str | None = None) -> str:
        """Take back the last change (see :data:`UNDOABLE`); returns the undone event's name.

        ``undoes``, if given (a replay gives the recorded one), must name that event. The
        frames, settings, threshold, novelty gate, demonstrations and model become what they
        were before it; the time stays (but for undoing Reset or a dataset load, which had moved
        it). Refused (``ValueError``) when there is nothing to undo, or when it would change
        the model's settings or demonstrations while a fit runs.
        """
        with self._lock:
            if not self._undo_stack:
                raise ValueError("nothing to undo: no change since the session started (or every "
                                 f"change is undone already; at most {MAX_UNDO} are kept)")
            name, state = self._undo_stack[-1]
            if undoes is not None and undoes != name:
                raise ValueError(f"undo of {undoes!r} asked, but the last change is {name!r}")
            fit_changes = (state.demoset is not self._demoset or state.settings != self._settings
                           or state.fill_training != self._fill_training)
            if fit_changes and not self._fit_lock.acquire(blocking=False):
                raise ValueError("a fit is running; undo once it has finished")
            try:
                self._undo_stack.pop()
                self._restore(state, restore_time=name in _RESTORES_TIME)
            finally:
                if fit_changes:
                    self._fit_lock.release()
            self._emit("undo", {"undoes": name})
            return name

    # -- internals (hold the lock) -------------------------------------------------------------
    def _undo_state(self) -> _State:
        return _State(
            dict(self._poses), dict(self._observed), dict(self._windows), self._threshold,
            self._threshold_set_by_user, dict(self._settings), self._novelty_gate, self._time,
            self._model, self._bic, self._demoset, self._dataset_key, self._reference_yaws,
            self._t, list(self._training), self._dataset_path, self._time_scale,
            self._loaded_demoset, self.model_selection, getattr(self, "cross_validation", None),
            dict(self._remember), self._fill_training,
        )

    def _track_undo(self, name: str) -> None:
        """After event ``name``: keep the state before it if it was a change to undo."""
        state = self._undo_state()
        before = self._undo_last
        if name in UNDOABLE and before is not None and not before.same_as(state):
            self._undo_stack.append((name, before))
            del self._undo_stack[:-MAX_UNDO]
        self._undo_last = state

    def _restore(self, state: _State, restore_time: bool) -> None:
        dataset = state.demoset is not self._demoset
        model = (dataset or state.model is not self._model or state.settings != self._settings
                 or state.fill_training != self._fill_training)
        self._poses, self._observed = dict(state.poses), dict(state.observed)
        self._windows = dict(state.windows)
        self._threshold, self._threshold_set_by_user = state.threshold, state.threshold_set_by_user
        self._settings, self._novelty_gate = dict(state.settings), state.novelty_gate
        self._model, self._bic = state.model, state.bic
        self._demoset, self._dataset_key = state.demoset, state.dataset_key
        self._reference_yaws, self._t, self._training = state.reference_yaws, state.t, list(state.training)
        self._dataset_path, self._time_scale = state.dataset_path, state.time_scale
        self._loaded_demoset = state.loaded_demoset
        self.model_selection, self.cross_validation = state.model_selection, state.cross_validation
        self._remember, self._fill_training = dict(state.remember), state.fill_training
        t0, t1 = self.time_range
        if restore_time or not t0 <= self._time <= t1:
            self._time = state.time if t0 <= state.time <= t1 else float(t0)
        self._bump(dataset=dataset, model=model, frames=True, time=True, threshold=True)
