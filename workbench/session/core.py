"""The Session: the state of one user of the workbench, every change as an event.

A :class:`Session` holds a demonstration set with its task description, a fitted TP-GMM and its
settings, the pose of each task frame, whether (and when) each frame is observed, the playback
time and the confidence threshold. Every accepted operation appends an :class:`Event` and notifies
the subscribers *after* the state changed; a refused one raises ``ValueError``, changes nothing
and emits nothing. Outputs (:mod:`workbench.session.outputs`) are recomputed lazily, only when
something they depend on changed (caches keyed on version counters): moving a frame recomputes
the reproduction but never refits; only a change of a model setting or of the demonstrations
(:mod:`workbench.session.teaching`) refits.

Availability (the paper's ``V_n``): frame ``j`` is observed at step ``n`` when its "observed"
flag is set **and** ``t0 <= t_n <= t1`` for its observation window ``(t0, t1)`` -- a closed
interval, so the default window (the task's time range) covers every step including the last.
Fixed frames (the dust task's robot) are always observed and cannot be moved or hidden; hiding a
frame so that some step has no observed frame at all is refused (the model needs one).

Everything task-specific (frame names, workspace, time axis, default poses) comes from
:attr:`Session.task`, the dataset's task description; no task module is imported here. No viser
and no rerun either: the server (``workbench.server``) draws a Session and the recorder
(``workbench.recording``) logs its events.

This module holds the state itself (:class:`Session`), the event log and its dispatch; the
operations on it live in mixins: the frames (poses, observed flags, windows, availability) in
:mod:`workbench.session.frames`, the model settings, fits and datasets in
:mod:`workbench.session.modelling`, the outputs in :mod:`workbench.session.outputs`, teaching in
:mod:`workbench.session.teaching`, robot runs in :mod:`workbench.session.robot`, playback in
:mod:`workbench.session.playing`, the novelty in :mod:`workbench.session.novelty`, the
comparison in :mod:`workbench.session.comparison` and undo in :mod:`workbench.session.undoing`.
"""

from __future__ import annotations

import logging
import os
import threading
import time as _time
from collections.abc import Callable, Mapping
from concurrent.futures import Executor
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from workbench.model import TPGMM
from workbench.model.settings import default
from workbench.session.candidates import CandidatesMixin
from workbench.session.checks import check_settings, number
from workbench.session.checks import flag as check_flag
from workbench.session.comparison import ComparisonMixin
from workbench.session.fitting import demoset_key, load_demoset
from workbench.session.frames import FramesMixin
from workbench.session.memory import MemoryMixin
from workbench.session.modelling import ModellingMixin
from workbench.session.novelty import NoveltyMixin
from workbench.session.outputs import OutputsMixin, Versions
from workbench.session.playing import PlaybackMixin
from workbench.session.robot import ExecutionMixin
from workbench.session.teaching import TeachingMixin
from workbench.session.undoing import UndoMixin
from workbench.tasks.demoset import DemoSet
from workbench.tasks.task import Task

__all__ = ["OPERATIONS", "Event", "Session"]

log = logging.getLogger(__name__)

OPERATIONS = (
    "move_frame",
    "set_observed",
    "set_observation_window",
    "set_time",
    "refit",
    "reset",
    "load_demonstrations",
    "select_model_size",
    "cross_validate_model_size",
    "set_confidence_threshold",
    "add_demonstration",
    "remove_demonstration",
    "start_robot",
    "stop_robot",
    "play",
    "pause",
    "set_novelty_gate",
    "undo",
    "set_remember",
    "set_fill_gaps",
)
"""Names of the operations :meth:`Session.apply` dispatches (the event names)."""


@dataclass(frozen=True)
class Event:
    """One accepted operation.

    Attributes
    ----------
    seq : int, 0, 1, 2, ... per Session
    time : float, unix wall time when the operation was accepted
    name : str, the operation (method) name, one of :data:`OPERATIONS`
    args : dict, JSON-serialisable keyword arguments; ``session.apply(name, args)`` repeats it
    """

    seq: int
    time: float
    name: str
    args: dict = field(default_factory=dict)


class Session(
    FramesMixin, ModellingMixin, OutputsMixin, TeachingMixin, ExecutionMixin, PlaybackMixin, NoveltyMixin,
    CandidatesMixin,
    ComparisonMixin,
    UndoMixin,
    MemoryMixin,
):
    """The state of one user: dataset and task, model, frames, time; outputs computed on demand.

    Parameters
    ----------
    dataset : path of a dataset ``.npz`` (see ``workbench.io``) or a pbdlib-matlab ``.mat``, or
        None for the bundled dust data
    n_components : K; None takes the task's default (``task.default_n_components``)
    reg, e_step : model settings (changing one refits); every default is the setting's spec
        (:data:`workbench.model.settings.SETTINGS`)
    fusion, covariance : reproduction settings (changing one recomputes, never refits)
    random_state : passed to the model
    time_scale : multiplies the time of a ``.mat`` import (pbdlib's demo_TPGMR01 uses 0.1)
    use_cache : reuse fitted models across sessions of this process (default True)
    fit_executor : optional ``concurrent.futures.Executor`` that runs the EM fits (e.g. a
        one-process ``ProcessPoolExecutor``, so a refit does not compete with the GUI for the
        GIL); None fits in the calling thread. Also settable later as ``session.fit_executor``.
        The progress of a fit (``refit(progress=...)``) comes back from a process pool only if
        it is a :class:`~workbench.session.progress.ProgressProcessPool`.

    The model is fitted on construction. All public methods are thread-safe; a refit runs its EM
    outside the session lock, so other operations keep working (with the previous model) while
    it runs.
    """

    def __init__(
        self,
        dataset: str | os.PathLike | None = None,
        n_components: int | None = None,
        reg: float = default("reg"),
        e_step: str = default("e_step"),
        fusion: str = default("fusion"),
        covariance: str = default("covariance"),
        random_state: int | None = default("random_state"),
        time_scale: float = 1.0,
        *,
        use_cache: bool = True,
        fit_executor: Executor | None = None,
    ) -> None:
        self.fit_executor = fit_executor
        self._lock = threading.RLock()
        self._fit_lock = threading.Lock()
        self._use_cache = use_cache
        self._time_scale = number(time_scale, "time_scale")
        path, demoset = load_demoset(dataset, self._time_scale)
        if n_components is None:
            n_components = demoset.task.default_n_components
        self._settings = check_settings(
            dict(
                n_components=n_components, reg=reg, e_step=e_step, fusion=fusion,
                covariance=covariance, random_state=random_state,
            )
        )
        self._fill_training = False  # "fill gaps before training" (memory.py), off: the paper
        self.stats = {"fits": 0, "reproductions": 0, "tubes": 0, "gates": 0, "gaussians": 0}
        """How often each output was (re)computed; for tests and benchmarks."""
        self._dataset_path, self._loaded_demoset = path, demoset
        self._set_demoset(demoset, self._fit(demoset, demoset_key(demoset), self._settings))
        self._events: list[Event] = []
        self._subscribers: list[Callable[[Event, Session], Any]] = []
        self._versions = Versions(0, 0, 0, 0, 0)
        self._cache: dict[str, tuple[tuple, Any]] = {}
        self.model_selection = None
        """The last :meth:`select_model_size` result (``ModelSelection``) or None."""
        self._playing = False
        self._novelty_gate = False
        self._set_interactive_defaults()
        self._threshold = self.default_confidence_threshold
        self._threshold_set_by_user = False
        self._undo_stack: list = []
        self._undo_last = self._undo_state()

    # -- state (read-only views) ------------------------------------------------------------
    @property
    def task(self) -> Task:
        """The task description of the current dataset (frames, workspace, time axis, drawing)."""
        return self._demoset.task

    @property
    def frame_names(self) -> tuple[str, ...]:
        return self.task.frame_names

    @property
    def movable_frames(self) -> tuple[str, ...]:
        """The frames the user may move and hide (all but the task's fixed frames)."""
        return self.task.movable_frames

    @property
    def time(self) -> float:
        return self._time

    @property
    def t(self) -> np.ndarray:
        """The reproduction time grid, ``(T,)`` (the first demonstration's time column)."""
        return self._t.copy()

    @property
    def time_range(self) -> tuple[float, float]:
        """``(t_start, t_end)`` of the time axis (the task's)."""
        return self.task.time_range

    @property
    def duration(self) -> float:
        return self.task.duration

    @property
    def time_scale(self) -> float:
        """The factor applied to the time of a ``.mat`` dataset (1 otherwise)."""
        return self._time_scale

    @property
    def settings(self) -> dict[str, Any]:
        with self._lock:
            return dict(self._settings)

    @property
    def model(self) -> TPGMM:
        """The fitted model (read only; never mutate it, it may be shared)."""
        return self._model

    @property
    def bic(self) -> float:
        """BIC of the current model on the current demonstrations (``model.bic(demos)``; lower
        is better), computed once when the model was fitted."""
        with self._lock:
            return self._bic

    @property
    def confidence_threshold(self) -> float:
        """Threshold on ``log10 |Sigma_hat^-1|``; steps below it are gated."""
        return self._threshold

    @property
    def threshold_set_by_user(self) -> bool:
        """Whether :attr:`confidence_threshold` is one the user set (Reset keeps it), not a
        default (of this model or of the one before a refit)."""
        return self._threshold_set_by_user

    @property
    def dataset_path(self) -> str | None:
        return self._dataset_path

    @property
    def demoset(self) -> DemoSet:
        """The training set (dataset and taught demonstrations) with its task."""
        return self._demoset

    @property
    def loaded_demoset(self) -> DemoSet:
        """The training set as loaded from the dataset, before any demonstration was taught or
        removed (what the recorder hashes to check a replay's dataset)."""
        return self._loaded_demoset

    @property
    def events(self) -> list[Event]:
        with self._lock:
            return list(self._events)

    @property
    def lock(self) -> threading.RLock:
        """The session's re-entrant lock: hold it to read several properties consistently or to
        subscribe without missing an event (e.g. the recorder writing its header)."""
        return self._lock

    @property
    def versions(self) -> Versions:
        return self._versions

    # -- subscription -------------------------------------------------------------------------
    def subscribe(self, callback: Callable[[Event, Session], Any]) -> Callable[[], None]:
        """Call ``callback(event, session)`` after each accepted operation; returns unsubscribe."""
        if not callable(callback):
            raise ValueError(f"subscribe needs a callable, got {callback!r}")
        with self._lock:
            self._subscribers.append(callback)

        def unsubscribe() -> None:
            with self._lock:
                if callback in self._subscribers:
                    self._subscribers.remove(callback)

        return unsubscribe

    def apply(self, name: str, args: Mapping[str, Any] | None = None) -> Any:
        """Repeat an operation from its event ``name`` and ``args`` (used by replay)."""
        if name not in OPERATIONS:
            raise ValueError(f"unknown operation {name!r}; known operations are {list(OPERATIONS)}")
        if args is None:
            args = {}
        if not isinstance(args, Mapping):
            raise ValueError(
                f"bad arguments for {name}: {args!r}; give a mapping of keyword arguments, "
                f"e.g. {{'t': 1.0}}"
            )
        args = dict(args)
        try:
            return getattr(self, name)(**args)
        except TypeError as error:
            raise ValueError(f"bad arguments for {name}: {args!r} ({error})") from error

    # -- operations -----------------------------------------------------------------------------
    def set_time(self, t: float) -> None:
        """Set the playback time (``t_start <= t <= t_end`` of the task's time axis); while
        playing, playback goes on from there."""
        with self._lock:
            self._time = self._checked_time(t)
            t = self._time
            self._bump(time=True)
            self._emit("set_time", {"t": t})

    def set_confidence_threshold(self, log10_value: float) -> None:
        """Gate the steps where ``log10 |Sigma_hat^-1| < log10_value``."""
        with self._lock:
            value = number(log10_value, "confidence threshold (log10 precision)")
            self._threshold = value
            self._threshold_set_by_user = True
            self._bump(threshold=True)
            self._emit("set_confidence_threshold", {"log10_value": value})

    def reset(self, all: bool = False) -> None:  # noqa: A002 -- the event's own word
        """Restore the frames (default poses, all observed, full windows, none remembered) and the
        time to the start; the dataset, the model settings and "fill gaps before training" are kept.

        The confidence threshold is kept when the user set it (:meth:`set_confidence_threshold`)
        and ``all`` is False; otherwise (``all=True``, "Reset all", or never set) it becomes
        :attr:`default_confidence_threshold` of the current model. The event's args say which:
        ``{"all": all}``.
        """
        every = check_flag(all, "all")
        with self._lock:
            self._set_interactive_defaults()
            # Bump before reading the default threshold: it reuses the cached reproduction when
            # the frames are at their defaults, and that cache must not be the pre-reset one.
            self._bump(frames=True, time=True, threshold=True)
            if every or not self._threshold_set_by_user:
                self._threshold = self.default_confidence_threshold
                self._threshold_set_by_user = False
            self._emit("reset", {"all": every})

    # -- internals ------------------------------------------------------------------------------
    def _set_interactive_defaults(self) -> None:
        self._poses, self._observed, self._windows = self._default_frames()
        self._remember = {name: False for name in self.movable_frames}
        self._time = float(self.time_range[0])

    def _output_key(self) -> tuple:
        v = self._versions
        return (v.dataset, v.model, v.frames)

    def _bump(
        self,
        dataset: bool = False,
        model: bool = False,
        frames: bool = False,
        time: bool = False,
        threshold: bool = False,
    ) -> None:
        v = self._versions
        self._versions = Versions(
            v.dataset + dataset, v.model + model, v.frames + frames, v.time + time,
            v.threshold + threshold,
        )

    def _emit(self, name: str, args: dict) -> None:
        """Record an accepted operation and notify the subscribers (state already changed)."""
        event = Event(len(self._events), _time.time(), name, args)
        self._events.append(event)
        self._track_undo(name)
        for callback in list(self._subscribers):
            try:
                callback(event, self)
            except Exception:  # a broken subscriber must not break the session
                log.exception("session subscriber %r failed on %s", callback, name)

    def __repr__(self) -> str:
        return (
            f"Session(dataset={self._dataset_path!r}, settings={self._settings}, "
            f"events={len(self._events)})"
        )

