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
"""

from __future__ import annotations

import logging
import os
import threading
import time as _time
from collections.abc import Callable, Iterable, Mapping
from concurrent.futures import BrokenExecutor, Executor
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from workbench.model import TPGMM
from workbench.session.checks import (
    FIT_SETTINGS,
    MAX_COMPONENTS,
    REPRODUCE_SETTINGS,
    check_settings,
    integer,
    number,
    wrap_angle,
)
from workbench.session.checks import flag as check_flag
from workbench.session.comparison import ComparisonMixin
from workbench.session.fitting import (
    MODEL_CACHE,
    FittedModel,
    _fit_model,
    _select_models,
    demoset_key,
    fit_key,
    load_demoset,
)
from workbench.session.novelty import NoveltyMixin
from workbench.session.outputs import OutputsMixin, Versions
from workbench.session.playing import PlaybackMixin
from workbench.session.progress import ProgressCallback, guarded, submit_fit
from workbench.session.robot import ExecutionMixin
from workbench.session.teaching import TeachingMixin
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
    "set_confidence_threshold",
    "add_demonstration",
    "remove_demonstration",
    "start_robot",
    "stop_robot",
    "play",
    "pause",
    "set_novelty_gate",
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


class Session(OutputsMixin, TeachingMixin, ExecutionMixin, PlaybackMixin, NoveltyMixin, ComparisonMixin):
    """The state of one user: dataset and task, model, frames, time; outputs computed on demand.

    Parameters
    ----------
    dataset : path of a dataset ``.npz`` (see ``workbench.io``) or a pbdlib-matlab ``.mat``, or
        None for the bundled dust data
    n_components : K; None takes the task's default (6 for the dust task)
    reg, e_step : model settings (changing one refits)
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
        reg: float = 1e-4,
        e_step: str = "paper",
        fusion: str = "components",
        covariance: str = "paper",
        random_state: int | None = 0,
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
    def poses(self) -> dict[str, tuple[float, float, float]]:
        """``{name: (x, y, yaw)}`` in the task's units, yaw in ``[-pi, pi)``."""
        with self._lock:
            return dict(self._poses)

    @property
    def observed(self) -> dict[str, bool]:
        with self._lock:
            return dict(self._observed)

    @property
    def windows(self) -> dict[str, tuple[float, float]]:
        """``{name: (t0, t1)}``: a frame is observed where ``t0 <= t <= t1`` (and its flag is set)."""
        with self._lock:
            return dict(self._windows)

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

    def availability(self) -> np.ndarray:
        """``(T, P)`` bool: where each frame is observed (flag and window)."""
        with self._lock:
            return self._availability().copy()

    def is_observed_at(self, name: str, t: float | None = None) -> bool:
        """Whether frame ``name`` is observed at time ``t`` (default: the playback time)."""
        with self._lock:
            self._check_frame(name, movable=False)
            if name not in self.movable_frames:
                return True
            t = self._time if t is None else number(t, "t")
            t0, t1 = self._windows[name]
            return bool(self._observed[name] and t0 <= t <= t1)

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
    def move_frame(
        self, name: str, x: float | None = None, y: float | None = None, yaw: float | None = None
    ) -> None:
        """Move a frame in the workspace; omitted coordinates keep their value.

        ``x`` and ``y`` must lie within the task's workspace (the dust task's table); ``yaw``
        (radians) is wrapped to ``[-pi, pi)``.
        """
        with self._lock:
            self._check_frame(name)
            if x is None and y is None and yaw is None:
                raise ValueError(f"move_frame({name!r}) needs at least one of x, y, yaw")
            old_x, old_y, old_yaw = self._poses[name]
            new_x = old_x if x is None else number(x, "x")
            new_y = old_y if y is None else number(y, "y")
            new_yaw = old_yaw if yaw is None else wrap_angle(number(yaw, "yaw"))
            if not self.task.in_workspace(new_x, new_y):
                (x_min, x_max), (y_min, y_max) = self.task.workspace
                where = "off the table" if self.task.has_table else "outside the workspace"
                unit = self.task.output_units[self.task.position_dims[0]]
                unit = f" {unit}" if unit else ""
                raise ValueError(
                    f"pose ({new_x:.3f}, {new_y:.3f}) of {name!r} is {where}; "
                    f"x must be in [{x_min:g}, {x_max:g}]{unit} and y in [{y_min:g}, {y_max:g}]{unit}"
                )
            self._poses[name] = (new_x, new_y, new_yaw)
            self._bump(frames=True)
            self._emit("move_frame", {"name": name, "x": new_x, "y": new_y, "yaw": new_yaw})

    def set_observed(self, name: str, flag: bool) -> None:
        """Show (True) or hide (False) a frame from the model (the paper's missing frame)."""
        with self._lock:
            self._check_frame(name)
            value = check_flag(flag, "flag")
            self._check_some_frame_observed({**self._observed, name: value}, self._windows, name)
            self._observed[name] = value
            self._bump(frames=True)
            self._emit("set_observed", {"name": name, "flag": value})

    def set_observation_window(self, name: str, t0: float, t1: float) -> None:
        """Observe frame ``name`` only for ``t0 <= t <= t1`` (``t_start <= t0 < t1 <= t_end``)."""
        with self._lock:
            self._check_frame(name)
            t0, t1 = number(t0, "t0"), number(t1, "t1")
            start, end = self.time_range
            if not start <= t0 < t1 <= end:
                raise ValueError(
                    f"observation window ({t0}, {t1}) of {name!r} is invalid; "
                    f"need {start:g} <= t0 < t1 <= {end:g} s"
                )
            self._check_some_frame_observed(self._observed, {**self._windows, name: (t0, t1)}, name)
            self._windows[name] = (t0, t1)
            self._bump(frames=True)
            self._emit("set_observation_window", {"name": name, "t0": t0, "t1": t1})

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

    def refit(self, progress: ProgressCallback | None = None, **settings: Any) -> None:
        """Change model settings (any of :data:`SETTINGS`) and refit if a fit setting changed.

        ``n_components``, ``reg``, ``e_step``, ``random_state`` refit (the EM runs outside the
        session lock, so other operations stay responsive); ``fusion`` and ``covariance`` only
        recompute the reproduction, at once, even while another refit's EM runs (it then lands
        with the reproduction settings changed meanwhile). Fitting is deterministic, so settings
        equal to the current ones reuse the current model. The event's args are the full
        settings afterwards.

        ``progress``, if given, is called with a :class:`~workbench.session.progress.FitProgress`
        (``K``, iteration, log-likelihood) after every EM iteration of the fit, also when it runs
        on the fit executor's worker process; every call is made before ``refit`` returns. A
        model from the cache (or no fit at all) reports nothing. Progress is not an event.
        """
        changes = check_settings(settings)
        with self._lock:
            if fit_key({**self._settings, **changes}) == fit_key(self._settings):
                self._apply_settings(changes, None)  # nothing to fit: never wait for a fit
                return
        with self._fit_lock:
            with self._lock:
                new = {**self._settings, **changes}
                dataset_version = self._versions.dataset
                demoset, key = self._demoset, self._dataset_key
                needs_fit = fit_key(new) != fit_key(self._settings)
            fitted = self._fit(demoset, key, new, progress) if needs_fit else None
            with self._lock:
                if self._versions.dataset != dataset_version:
                    raise ValueError(
                        "the demonstrations changed while the model was being fitted; refit again"
                    )
                self._apply_settings(changes, fitted)

    def _apply_settings(self, changes: Mapping[str, Any], fitted: FittedModel | None) -> None:
        """Apply validated setting ``changes`` (and the model fitted for them) and emit the
        event; hold ``self._lock``. The fit settings only change under ``_fit_lock``, so the
        current settings merged with ``changes`` are the ones ``fitted`` was fitted for, and the
        reproduction settings changed during the fit are kept unless ``changes`` names them."""
        new = {**self._settings, **changes}
        if fitted is not None:
            self._model, self._bic = fitted
        reproduce_changed = any(new[k] != self._settings[k] for k in REPRODUCE_SETTINGS)
        self._settings = new
        if fitted is not None or reproduce_changed:
            self._bump(model=True)
        self._emit("refit", dict(new))

    def fit(self, **settings: Any) -> None:
        """Alias of :meth:`refit`: change settings and refit if needed."""
        self.refit(**settings)

    def reset(self, all: bool = False) -> None:  # noqa: A002 -- the event's own word
        """Restore the frames (default poses, all observed, full windows) and the time to the
        start; the dataset and model settings are kept.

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

    def load_demonstrations(
        self, path: str | os.PathLike, time_scale: float = 1.0,
        progress: ProgressCallback | None = None,
    ) -> None:
        """Replace the demonstrations by the dataset at ``path`` and refit with the current
        settings (``progress`` as in :meth:`refit`). A dataset of another task (other frames)
        restores that task's default frames, time and threshold."""
        if path is None:
            raise ValueError("load_demonstrations needs a path to a dataset .npz or a pbdlib .mat")
        time_scale = number(time_scale, "time_scale")
        with self._fit_lock:
            path, demoset = load_demoset(path, time_scale)
            key = demoset_key(demoset)
            with self._lock:
                settings = dict(self._settings)
            fitted = self._fit(demoset, key, settings, progress)
            with self._lock:
                same_task = demoset.task == self.task
                self._dataset_path, self._time_scale = path, time_scale
                self._loaded_demoset = demoset
                self._set_demoset(demoset, fitted)
                self.model_selection = None
                self._bump(dataset=True, model=True)
                if not same_task:
                    self._set_interactive_defaults()
                    self._bump(frames=True, time=True, threshold=True)
                    self._threshold = self.default_confidence_threshold
                    self._threshold_set_by_user = False
                args = {"path": path} if time_scale == 1.0 else {"path": path, "time_scale": time_scale}
                self._emit("load_demonstrations", args)

    def select_model_size(self, k_range: Iterable[int], progress: ProgressCallback | None = None):
        """BIC of a TP-GMM for each ``K`` in ``k_range`` (current reg, e_step); returns the
        ``ModelSelection`` (``.k``, ``.bic``, ``.best_k``). Does not change the current model;
        the fitted models are cached, so a following ``refit(n_components=best_k)`` is instant.

        ``progress`` is called as in :meth:`refit`, with the scan's ``k_range`` in every
        message, and once more with the ``bic`` of each ``K`` when it is fitted."""
        if isinstance(k_range, str | bytes) or not isinstance(k_range, Iterable):
            raise ValueError(f"k_range must be a sequence of integers, got {k_range!r}")
        ks = sorted({integer(k, "each K of k_range") for k in k_range})
        if not ks:
            raise ValueError("k_range is empty; give e.g. range(2, 11)")
        if ks[0] < 1 or ks[-1] > MAX_COMPONENTS:
            raise ValueError(f"every K of k_range must be between 1 and {MAX_COMPONENTS}, got {ks}")
        with self._lock:
            settings = dict(self._settings)
            demoset, key, dataset_version = self._demoset, self._dataset_key, self._versions.dataset
        kwargs = {k: settings[k] for k in ("reg", "e_step", "random_state")}
        selection = self._run(_select_models, demoset.demos, ks, progress=progress, **kwargs)
        if self._use_cache:
            for k, model, bic in zip(selection.k, selection.models, selection.bic, strict=True):
                MODEL_CACHE.put(
                    (key, *fit_key({**settings, "n_components": k})), FittedModel(model, float(bic))
                )
        with self._lock:
            if self._versions.dataset != dataset_version:
                raise ValueError("the demonstrations changed during model selection; run it again")
            self.model_selection = selection
            self._emit("select_model_size", {"k_range": ks})
        return selection

    # -- internals ------------------------------------------------------------------------------
    def _set_demoset(self, demoset: DemoSet, fitted: FittedModel) -> None:
        """Install a demonstration set (with its task) and the model fitted on it."""
        self._demoset = demoset
        self._dataset_key = demoset_key(demoset)
        self._reference_yaws = dict(demoset.reference_yaws())
        self._t = np.asarray(demoset.demos[0].data[:, 0], dtype=float)
        if len(self._t) != demoset.task.n_steps or self._t[0] != demoset.task.time_range[0]:
            self._t = demoset.task.times()
        self._model, self._bic = fitted
        self._training = [{"dataset": m} for m in range(demoset.n_demos)]

    def _swap_demoset(
        self, demoset: DemoSet, event: str, args: dict, training: list[dict],
        progress: ProgressCallback | None = None,
    ) -> None:
        """Fit ``demoset`` (outside the session lock; hold ``_fit_lock``), install it with its
        ``training`` record and emit."""
        with self._lock:
            settings = dict(self._settings)
        fitted = self._fit(demoset, demoset_key(demoset), settings, progress)
        with self._lock:
            self._set_demoset(demoset, fitted)
            self._training = training
            self.model_selection = None
            self._bump(dataset=True, model=True)
            self._emit(event, args)

    def _default_frames(self) -> tuple[dict, dict, dict]:
        """Default ``(poses, observed, windows)`` of the frames."""
        task = self.task
        poses = task.default_poses
        return (
            {
                n: (float(poses[n][0]), float(poses[n][1]), wrap_angle(float(poses[n][2])))
                for n in task.frame_names
            },
            {n: True for n in task.frame_names},
            {n: tuple(float(v) for v in task.time_range) for n in task.frame_names},
        )

    def _is_default_state(self) -> bool:
        return (self._poses, self._observed, self._windows) == self._default_frames()

    def _set_interactive_defaults(self) -> None:
        self._poses, self._observed, self._windows = self._default_frames()
        self._time = float(self.time_range[0])

    def _check_frame(self, name: Any, movable: bool = True) -> None:
        if name not in self.frame_names:
            raise ValueError(f"unknown frame {name!r}; the frames are {list(self.frame_names)}")
        if movable and name not in self.movable_frames:
            raise ValueError(
                f"the {name} frame is fixed and always observed; "
                f"move or hide one of {list(self.movable_frames)}"
            )

    def _availability_of(
        self, observed: Mapping[str, Any], windows: Mapping, t: np.ndarray | None = None
    ) -> np.ndarray:
        """``(T, P)`` availability at times ``t`` (default: the reproduction grid): each frame's
        flag (a bool, or one per time) within its window; fixed frames always observed."""
        t = self._t if t is None else t
        names = self.frame_names
        t0 = np.array([windows[n][0] for n in names])
        t1 = np.array([windows[n][1] for n in names])
        flags = np.stack(
            [np.broadcast_to(np.asarray(observed[n], dtype=bool), t.shape) for n in names], axis=1
        )
        available = flags & (t[:, None] >= t0) & (t[:, None] <= t1)
        for name in self.task.fixed_frames:
            available[:, names.index(name)] = True
        return available

    def _availability(self) -> np.ndarray:
        """The current ``(T, P)`` availability, read-only, computed once per frames version (a
        drag reads it for the reproduction, the novelty, the comparison and the plots)."""
        v = self._versions

        def compute() -> np.ndarray:
            available = self._availability_of(self._observed, self._windows)
            available.setflags(write=False)
            return available

        return self._cached("availability", (v.dataset, v.frames), compute)

    def _check_some_frame_observed(self, observed: Mapping, windows: Mapping, name: str) -> None:
        """Refuse a change that would leave a step with no observed frame."""
        seen = self._availability_of(observed, windows).any(axis=1)
        if not seen.all():
            t = self._t[~seen]
            raise ValueError(
                f"hiding {name!r} there would leave no observed frame at t = {t[0]:g}..{t[-1]:g}; the "
                "model needs at least one observed frame at every step (observe another frame first)"
            )

    def _task_parameters(self, t: np.ndarray, available: np.ndarray | None = None):
        """Task parameters of the current poses (angle branch nearest the training data)."""
        flags = None if available is None else dict(zip(self.frame_names, available.T, strict=True))
        return self.task.task_parameters(self._poses, t, available=flags, reference_yaws=self._reference_yaws)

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

    def _fit(
        self, demoset: DemoSet, dataset_key: str, settings: Mapping[str, Any],
        progress: ProgressCallback | None = None,
    ) -> FittedModel:
        """The fitted model of ``settings`` and its BIC (from the cache when it has them)."""
        key = (dataset_key, *fit_key(settings))
        fitted = MODEL_CACHE.get(key) if self._use_cache else None
        if fitted is None:
            fitted = self._run(
                _fit_model, demoset.demos, {k: settings[k] for k in FIT_SETTINGS}, progress=progress
            )
            self.stats["fits"] += 1  # only fits that really ran (not cache hits)
            if self._use_cache:
                MODEL_CACHE.put(key, fitted)
        return fitted

    def _run(
        self, function: Callable, *args: Any, progress: ProgressCallback | None = None, **kwargs: Any
    ) -> Any:
        """Run a fit on the fit executor if there is one (falling back to this thread if the
        executor is gone), else here; ``function`` takes the (guarded) ``progress`` callback."""
        progress = guarded(progress)
        executor = self.fit_executor
        if executor is not None:
            try:
                job = submit_fit(executor, function, args, kwargs, progress)
            except RuntimeError:  # shut down or broken: fit here instead
                log.warning("fit executor unavailable; fitting in the calling thread")
            else:
                try:
                    return job.result()
                except BrokenExecutor:
                    log.warning("fit executor broke; fitting in the calling thread")
        return function(*args, progress=progress, **kwargs)

    def _emit(self, name: str, args: dict) -> None:
        """Record an accepted operation and notify the subscribers (state already changed)."""
        event = Event(len(self._events), _time.time(), name, args)
        self._events.append(event)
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

