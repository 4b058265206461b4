"""The Session: the state of one user of the workbench, every change as an event.

A :class:`Session` holds a demonstration set with its task description, a fitted TP-GMM and its
settings, the pose of each task frame, whether (and when) each frame is observed, the playback
time and the confidence threshold. Every accepted operation appends an :class:`Event` and notifies
the subscribers *after* the state changed; a refused one raises ``ValueError``, changes nothing
and emits nothing. Outputs (:mod:`workbench.session.outputs`) are recomputed lazily, only when
something they read changed (:mod:`workbench.session.derived`): moving a frame recomputes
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

The state is explicit: every value the events change is a declared
:class:`~workbench.session.state.Part` (each topic class below declares its own in ``STATE``), held
in one :class:`~workbench.session.state.Store` (:attr:`Session.state`). The recording's snapshot,
undo and the robot run read those declarations; the outputs are cached on the parts they read
(:mod:`workbench.session.derived`); every operation is registered by its mark
(:func:`~workbench.session.journal.operation`). The operations are grouped by topic: the frames in
:mod:`workbench.session.frames`, the model in :mod:`workbench.session.modelling`, the outputs in
:mod:`workbench.session.outputs`, teaching in :mod:`workbench.session.teaching`, robot runs in
:mod:`workbench.session.robot`, playback in :mod:`workbench.session.playing`, the novelty in
:mod:`workbench.session.novelty`, the comparison in :mod:`workbench.session.comparison`, memory in
:mod:`workbench.session.memory` and undo in :mod:`workbench.session.undoing`. They share no
private attribute: they read and set :attr:`Session.state` and call each other's public methods.
"""

from __future__ import annotations

import os
import threading
from collections.abc import Callable, Mapping
from concurrent.futures import Executor
from typing import Any

import numpy as np

from workbench.model import TPGMM
from workbench.model.settings import default
from workbench.session.candidates import CandidatesMixin
from workbench.session.checks import check_settings, number
from workbench.session.checks import flag as check_flag
from workbench.session.comparison import ComparisonMixin
from workbench.session.derived import Derived
from workbench.session.fitting import demoset_key, load_demoset, reproduction_grid
from workbench.session.frames import FramesMixin
from workbench.session.journal import OPERATIONS, Event, Journal, operation
from workbench.session.memory import MemoryMixin
from workbench.session.modelling import ModellingMixin
from workbench.session.novelty import NoveltyMixin
from workbench.session.outputs import OutputsMixin, default_threshold
from workbench.session.playing import PlaybackMixin
from workbench.session.robot import ExecutionMixin
from workbench.session.state import Part, Store, Versions
from workbench.session.teaching import TeachingMixin
from workbench.session.undoing import UndoHistory, UndoMixin
from workbench.tasks.demoset import DemoSet
from workbench.tasks.task import Task

__all__ = ["OPERATIONS", "Event", "Session"]


class Session(
    FramesMixin, ModellingMixin, OutputsMixin, TeachingMixin, ExecutionMixin, PlaybackMixin, NoveltyMixin,
    CandidatesMixin, ComparisonMixin, UndoMixin, MemoryMixin,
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

    STATE = {
        "time": Part("the playback time (s)", group="time", compared=False, recorded="time", load=float),
        "threshold": Part("the confidence threshold on log10 |Sigma_hat^-1|", group="threshold",
                          recorded="confidence_threshold", load=float, live=True),
        "threshold_set_by_user": Part("whether the user set the threshold (Reset keeps it)",
                                      group="threshold", recorded="threshold_set_by_user", load=bool),
    }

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
        self.lock = threading.RLock()
        """The session's re-entrant lock: hold it to read several properties consistently or to
        subscribe without missing an event (e.g. the recorder writing its header)."""
        self.fit_lock = threading.Lock()
        """Held while a fit for a change of the model runs (one such change at a time)."""
        self.use_cache = use_cache
        self.stats = {"fits": 0, "reproductions": 0, "tubes": 0, "gates": 0, "gaussians": 0}
        """How often each output was (re)computed; for tests and benchmarks."""
        time_scale = number(time_scale, "time_scale")
        path, demoset = load_demoset(dataset, time_scale)
        if n_components is None:
            n_components = demoset.task.default_n_components
        settings = check_settings(dict(
            n_components=n_components, reg=reg, e_step=e_step, fusion=fusion,
            covariance=covariance, random_state=random_state,
        ))
        fitted = self.fit_model(demoset, settings, fill=False)
        threshold = default_threshold(
            demoset.task, reproduction_grid(demoset), demoset.reference_yaws(), fitted.model, settings
        )
        self.state = Store(self._declared_parts(), {
            **self.dataset_state(demoset, fitted), "settings": settings, "dataset_path": path,
            "time_scale": time_scale, "loaded_demoset": demoset, **self.interactive_defaults(demoset.task),
            "threshold": threshold, "threshold_set_by_user": False,
        })
        """The state (:class:`~workbench.session.state.Store`): read ``session.state.poses``;
        only the operations set it."""
        self.outputs = Derived(self.state, self.lock)
        """The cache of everything computed from the state (:mod:`workbench.session.derived`)."""
        self.history = UndoHistory(self.state)
        self.journal = Journal(before_notify=self.history.track)

    @classmethod
    def _declared_parts(cls) -> dict[str, Part]:
        """Every topic class's ``STATE``, with each part's default where it has one."""
        parts: dict[str, Part] = {}
        for klass in reversed(cls.__mro__):
            for name, part in vars(klass).get("STATE", {}).items():
                if name in parts:
                    raise ValueError(f"state part {name!r} is declared twice ({klass.__name__})")
                parts[name] = part
        return parts

    # -- state (read-only views) ------------------------------------------------------------
    @property
    def task(self) -> Task:
        """The task description of the current dataset (frames, workspace, time axis, drawing)."""
        return self.state.demoset.task

    @property
    def frame_names(self) -> tuple[str, ...]:
        return self.task.frame_names

    @property
    def movable_frames(self) -> tuple[str, ...]:
        """The frames the user may move and hide (all but the task's fixed frames)."""
        return self.task.movable_frames

    @property
    def time(self) -> float:
        return self.state.time

    @property
    def t(self) -> np.ndarray:
        """The reproduction time grid, ``(T,)`` (the first demonstration's time column)."""
        return self.grid.copy()

    @property
    def grid(self) -> np.ndarray:
        """:attr:`t`, read-only and shared (no copy)."""
        return self.outputs.get("grid", lambda: reproduction_grid(self.state.demoset))

    @property
    def reference_yaws(self) -> dict[str, float]:
        """Each frame's heading branch in the training data (``DemoSet.reference_yaws``)."""
        return self.outputs.get("reference_yaws", lambda: dict(self.state.demoset.reference_yaws()))

    @property
    def dataset_key(self) -> str:
        """A digest of the training set's content (the fitted-model cache's key)."""
        return self.outputs.get("dataset_key", lambda: demoset_key(self.state.demoset))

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
        return self.state.time_scale

    @property
    def settings(self) -> dict[str, Any]:
        with self.lock:
            return dict(self.state.settings)

    @property
    def model(self) -> TPGMM:
        """The fitted model (read only; never mutate it, it may be shared)."""
        return self.state.model

    @property
    def bic(self) -> float:
        """BIC of the current model on the current demonstrations (``model.bic(demos)``; lower
        is better), computed once when the model was fitted."""
        return self.state.bic

    @property
    def confidence_threshold(self) -> float:
        """Threshold on ``log10 |Sigma_hat^-1|``; steps below it are gated."""
        return self.state.threshold

    @property
    def threshold_set_by_user(self) -> bool:
        """Whether :attr:`confidence_threshold` is one the user set (Reset keeps it), not a
        default (of this model or of the one before a refit)."""
        return self.state.threshold_set_by_user

    @property
    def dataset_path(self) -> str | None:
        return self.state.dataset_path

    @property
    def demoset(self) -> DemoSet:
        """The training set (dataset and taught demonstrations) with its task."""
        return self.state.demoset

    @property
    def loaded_demoset(self) -> DemoSet:
        """The training set as loaded from the dataset, before any demonstration was taught or
        removed (what the recorder hashes to check a replay's dataset)."""
        return self.state.loaded_demoset

    @property
    def events(self) -> list[Event]:
        with self.lock:
            return self.journal.events

    @property
    def versions(self) -> Versions:
        """The change counters of the state's groups (what a view redraws on)."""
        return self.state.versions

    # -- subscription and replay ------------------------------------------------------------------
    def subscribe(self, callback: Callable[[Event, Session], Any]) -> Callable[[], None]:
        """Call ``callback(event, session)`` after each accepted operation; returns unsubscribe."""
        with self.lock:
            unsubscribe = self.journal.subscribe(callback)

        def locked() -> None:
            with self.lock:
                unsubscribe()

        return locked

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

    def emit(self, name: str, args: dict) -> Event:
        """Record the accepted operation ``name`` (state already changed; hold :attr:`lock`)."""
        return self.journal.emit(self, name, args)

    # -- operations -----------------------------------------------------------------------------
    @operation(text=lambda a: f"time slider at {float(a['t']):.2f} s")
    def set_time(self, t: float) -> None:
        """Set the playback time (``t_start <= t <= t_end`` of the task's time axis); while
        playing, playback goes on from there."""
        with self.lock:
            t = self.checked_time(t)
            self.state.set(time=t)
            self.emit("set_time", {"t": t})

    @operation(undoes="the threshold",
               text=lambda a: f"confidence threshold log10 |Σ⁻¹| = {float(a['log10_value']):.2f}")
    def set_confidence_threshold(self, log10_value: float) -> None:
        """Gate the steps where ``log10 |Sigma_hat^-1| < log10_value``."""
        with self.lock:
            value = number(log10_value, "confidence threshold (log10 precision)")
            self.state.set(threshold=value, threshold_set_by_user=True)
            self.emit("set_confidence_threshold", {"log10_value": value})

    @operation(undoes="the reset",
               text=lambda a: "reset: default poses, all frames observed, the model refitted")
    def reset(self, all: bool = False) -> None:  # noqa: A002 -- the event's own word
        """Restore the frames (default poses, all observed, full windows, none remembered) and the
        time to the start; the dataset, the model settings and "fill gaps before training" are kept.

        The confidence threshold is kept when the user set it (:meth:`set_confidence_threshold`)
        and ``all`` is False; otherwise (``all=True``, "Reset all", or never set) it becomes
        :attr:`default_confidence_threshold` of the current model. The event's args say which:
        ``{"all": all}``.
        """
        every = check_flag(all, "all")
        with self.lock:
            self.state.set(**self.interactive_defaults(self.task))
            if every or not self.state.threshold_set_by_user:
                self.state.set(threshold=self.default_confidence_threshold, threshold_set_by_user=False)
            self.emit("reset", {"all": every})

    @operation(text=lambda a: f"recorded state put back ({', '.join(a['state'])})")
    def restore_state(self, state: Mapping[str, Any]) -> None:
        """Put back recorded state (``events.jsonl``'s ``initial_state`` keys, see
        :meth:`recorded_state`) whose parts change no model: the frames, time, threshold and
        the other options. A replay of a session recorded mid-way starts with it; the parts
        declared with their own ``restore`` operation (the demonstrations, "fill gaps") are put
        back before, through it (``workbench.recording.replay`` and ``continue_session``)."""
        if not isinstance(state, Mapping):
            raise ValueError(f"restore_state needs a mapping of recorded state, got {state!r}")
        parts = {p.recorded: (name, p) for name, p in self.state.parts.items() if p.recorded}
        unknown = sorted(set(state) - set(parts))
        if unknown:
            raise ValueError(f"restore_state: unknown recorded state {unknown}; known: {sorted(parts)}")
        own = sorted(key for key in state if parts[key][1].restore is not None)
        if own:
            raise ValueError(f"restore_state does not put back {own}: they refit; restore them through "
                             f"{sorted({parts[key][1].restore for key in own})} first")
        with self.lock:
            values = {parts[key][0]: parts[key][1].loaded(value) for key, value in state.items()}
            merged = {n: {**self.state.get(n), **v} if isinstance(v, dict) else v for n, v in values.items()}
            self.state.set(**merged)
            self.emit("restore_state", {"state": dict(state)})

    def recorded_state(self) -> dict[str, Any]:
        """``{key: value}`` of every recorded part (a recording's ``initial_state``)."""
        with self.lock:
            return self.state.recorded()

    # -- internals ------------------------------------------------------------------------------
    def interactive_defaults(self, task: Task) -> dict[str, Any]:
        """The frames and time a new session (and Reset) starts with, for ``task``."""
        return {**self.default_frames(task), "time": float(task.time_range[0])}

    def __repr__(self) -> str:
        return (
            f"Session(dataset={self.state.dataset_path!r}, settings={self.state.settings}, "
            f"events={len(self.journal)})"
        )
