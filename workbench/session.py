"""Headless Session: the state of one user of the workbench, every change as an event.

A :class:`Session` holds a demonstration set, a fitted TP-GMM and its settings, the pose of each
task frame on the table, whether (and when) each frame is observed, the playback time and the
confidence threshold. Every accepted operation appends an :class:`Event` and notifies the
subscribers *after* the state changed; a refused one raises ``ValueError``, changes nothing and
emits nothing. Outputs (:attr:`Session.reproduction`, :attr:`Session.tube`,
:attr:`Session.confidence_gate`, :attr:`Session.frame_gaussians`) are recomputed lazily, only
when something they depend on changed (caches keyed on version counters): moving a frame
recomputes the reproduction but never refits; only a change of a model setting refits.

Availability (the paper's ``V_n``): frame ``j`` is observed at step ``n`` when its "observed"
flag is set **and** ``t0 <= t_n <= t1`` for its observation window ``(t0, t1)`` -- a closed
interval, so the default window ``(0, DURATION)`` covers every step including the last. The robot
frame is always observed, fixed at the origin, and cannot be moved or hidden (it guarantees that
every step has at least one observed frame).

No viser and no rerun here: the server (``workbench.server``) draws a Session and the recorder
(``workbench.recording``) logs its events.
"""

from __future__ import annotations

import logging
import math
import os
import threading
import time as _time
from collections import OrderedDict
from collections.abc import Callable, Iterable, Mapping
from concurrent.futures import BrokenExecutor, Executor
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import numpy as np
import trimesh

from workbench.model import TPGMM, Reproduction, select_n_components
from workbench.model.reproduction import COVARIANCES, FUSIONS
from workbench.model.tpgmm import E_STEPS
from workbench.tasks import dust
from workbench.tube import flow_tube

__all__ = [
    "COVARIANCES",
    "E_STEPS",
    "FUSIONS",
    "MAX_COMPONENTS",
    "Event",
    "FittedModel",
    "FrameGaussians",
    "Session",
    "Versions",
    "flow_tube",
]

log = logging.getLogger(__name__)

MAX_COMPONENTS = 20
"""Largest number of Gaussian components a Session accepts."""
MAX_REG = 1.0
"""Largest regularisation a Session accepts (``reg * I`` in squared metres/radians)."""

FIT_SETTINGS = ("n_components", "reg", "e_step", "random_state")
"""Settings that change the fitted model (changing one refits)."""
REPRODUCE_SETTINGS = ("fusion", "covariance")
"""Settings that only change the reproduction (changing one never refits)."""
SETTINGS = FIT_SETTINGS + REPRODUCE_SETTINGS

ROBOT = "robot"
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


class Versions(NamedTuple):
    """Version counters; an output is stale when a counter it depends on moved."""

    dataset: int
    model: int  # fitted model or reproduction settings (fusion, covariance)
    frames: int  # poses, observed flags, observation windows
    time: int
    threshold: int


@dataclass(frozen=True)
class FrameGaussians:
    """The model's Gaussians of one frame mapped to the table (Fig. 3 style), outputs only.

    Attributes
    ----------
    means : (K, D) array, ``A Z^mu + b`` output block (x, y, z, angle)
    covariances : (K, D, D) array, ``A Z^Sigma A^T`` output block
    """

    means: np.ndarray
    covariances: np.ndarray


# --------------------------------------------------------------------------------------------
# Argument validation


def _number(value: Any, what: str) -> float:
    """A finite float, or ``ValueError`` saying what is wrong."""
    if isinstance(value, bool) or not isinstance(value, int | float | np.integer | np.floating):
        raise ValueError(f"{what} must be a number, got {value!r}")
    value = float(value)
    if not math.isfinite(value):
        raise ValueError(f"{what} must be a finite number, got {value!r}")
    return value


def _flag(value: Any, what: str) -> bool:
    if not isinstance(value, bool | np.bool_):
        raise ValueError(f"{what} must be True or False, got {value!r}")
    return bool(value)


def _integer(value: Any, what: str) -> int:
    if isinstance(value, bool):
        raise ValueError(f"{what} must be an integer, got {value!r}")
    if isinstance(value, float | np.floating) and float(value).is_integer():
        value = int(value)
    if not isinstance(value, int | np.integer):
        raise ValueError(f"{what} must be an integer, got {value!r}")
    return int(value)


def _wrap_angle(angle: float) -> float:
    """``angle`` wrapped to ``[-pi, pi)`` (unchanged, bit for bit, when already inside)."""
    if -math.pi <= angle < math.pi:
        return float(angle)
    return float((angle + math.pi) % (2.0 * math.pi) - math.pi)


def _check_settings(settings: Mapping[str, Any]) -> dict:
    """Validated copy of model ``settings`` (a full or partial dict of :data:`SETTINGS`)."""
    unknown = sorted(set(settings) - set(SETTINGS))
    if unknown:
        raise ValueError(f"unknown model setting(s) {unknown}; known settings are {list(SETTINGS)}")
    out: dict[str, Any] = {}
    for key, value in settings.items():
        if key == "n_components":
            k = _integer(value, "n_components (K)")
            if not 1 <= k <= MAX_COMPONENTS:
                raise ValueError(
                    f"n_components (K) must be between 1 and {MAX_COMPONENTS}, got {k}"
                )
            out[key] = k
        elif key == "reg":
            reg = _number(value, "reg")
            if not 0.0 < reg <= MAX_REG:
                raise ValueError(f"reg must be in (0, {MAX_REG}], got {reg!r}; e.g. 1e-4")
            out[key] = reg
        elif key == "e_step":
            if value not in E_STEPS:
                raise ValueError(f"e_step must be one of {E_STEPS}, got {value!r}")
            out[key] = str(value)
        elif key == "fusion":
            if value not in FUSIONS:
                raise ValueError(f"fusion must be one of {FUSIONS}, got {value!r}")
            out[key] = str(value)
        elif key == "covariance":
            if value not in COVARIANCES:
                raise ValueError(f"covariance must be one of {COVARIANCES}, got {value!r}")
            out[key] = str(value)
        elif key == "random_state":
            out[key] = None if value is None else _integer(value, "random_state")
    return out


# --------------------------------------------------------------------------------------------
# Fitted-model cache, shared by all sessions of the process (a fitted TPGMM is never mutated)


class FittedModel(NamedTuple):
    """A fitted model and its BIC on the training demonstrations (computed once, at fit time)."""

    model: TPGMM
    bic: float


class _ModelCache:
    """Small thread-safe LRU of fitted models (with their BIC) keyed on (dataset key, fit
    settings)."""

    def __init__(self, size: int = 16) -> None:
        self._size = size
        self._items: OrderedDict[tuple, FittedModel] = OrderedDict()
        self._lock = threading.Lock()

    def get(self, key: tuple) -> FittedModel | None:
        with self._lock:
            fitted = self._items.get(key)
            if fitted is not None:
                self._items.move_to_end(key)
            return fitted

    def put(self, key: tuple, fitted: FittedModel) -> None:
        with self._lock:
            self._items[key] = fitted
            self._items.move_to_end(key)
            while len(self._items) > self._size:
                self._items.popitem(last=False)

    def clear(self) -> None:
        with self._lock:
            self._items.clear()


MODEL_CACHE = _ModelCache()
"""Process-wide cache: a second browser tab opens instantly instead of refitting."""


def _dataset_key(path: str | None) -> tuple:
    if path is None:
        return ("bundled",)
    stat = os.stat(path)
    return (os.path.abspath(path), stat.st_mtime_ns, stat.st_size)


def _fit_key(settings: Mapping[str, Any]) -> tuple:
    return tuple(settings[k] for k in FIT_SETTINGS)


def _load(path: str | os.PathLike | None):
    """Load a demonstration set, turning I/O errors into ``ValueError``; check the frames."""
    from workbench import io

    if path is not None:
        path = os.fspath(path)
        if not os.path.isfile(path):
            raise ValueError(f"no demonstration file at {path!r}; give the path of a dataset .npz")
    try:
        demoset = io.load_dataset(path)
    except (OSError, KeyError) as error:
        raise ValueError(f"cannot read demonstrations from {path!r}: {error}") from error
    names = tuple(demoset.frame_names)
    if names != tuple(dust.FRAME_NAMES):
        raise ValueError(
            f"the workbench needs the dust-sweeping frames {tuple(dust.FRAME_NAMES)}, "
            f"but {path!r} has frames {names}"
        )
    if not demoset.demos:
        raise ValueError(f"{path!r} holds no demonstrations")
    return path, demoset


def _fit_model(demos: list, settings: Mapping[str, Any]) -> FittedModel:
    """Fit a TPGMM and compute its BIC on ``demos`` (module level so that a process pool can
    run it)."""
    model = TPGMM(**settings).fit(demos)
    return FittedModel(model, float(model.bic(demos)))


# --------------------------------------------------------------------------------------------
# Session


class Session:
    """The state of one user: dataset, model, frames, time; outputs computed on demand.

    Parameters
    ----------
    dataset : path of a dataset ``.npz`` (see ``workbench.io``) or None for the bundled dust data
    n_components, reg, e_step : model settings (changing one refits)
    fusion, covariance : reproduction settings (changing one recomputes, never refits)
    random_state : passed to the model
    use_cache : reuse fitted models across sessions of this process (default True)
    fit_executor : optional ``concurrent.futures.Executor`` that runs the EM fits (e.g. a
        one-process ``ProcessPoolExecutor``, so a refit does not compete with the GUI for the
        GIL); None fits in the calling thread. Also settable later as ``session.fit_executor``.

    The model is fitted on construction. All public methods are thread-safe; a refit runs its EM
    outside the session lock, so other operations keep working (with the previous model) while
    it runs.
    """

    def __init__(
        self,
        dataset: str | os.PathLike | None = None,
        n_components: int = 6,
        reg: float = 1e-4,
        e_step: str = "paper",
        fusion: str = "components",
        covariance: str = "paper",
        random_state: int | None = 0,
        *,
        use_cache: bool = True,
        fit_executor: Executor | None = None,
    ) -> None:
        self.fit_executor = fit_executor
        self._lock = threading.RLock()
        self._fit_lock = threading.Lock()
        self._use_cache = use_cache
        self._settings = _check_settings(
            dict(
                n_components=n_components,
                reg=reg,
                e_step=e_step,
                fusion=fusion,
                covariance=covariance,
                random_state=random_state,
            )
        )
        self._dataset_path, self._demoset = _load(dataset)
        self._dataset_key = _dataset_key(self._dataset_path)
        self._reference_yaws = dict(self._demoset.reference_yaws())
        self._t = np.asarray(self._demoset.demos[0].data[:, 0], dtype=float)
        self.stats = {"fits": 0, "reproductions": 0, "tubes": 0, "gates": 0, "gaussians": 0}
        """How often each output was (re)computed; for tests and benchmarks."""
        self._model, self._bic = self._fit(self._demoset, self._dataset_key, self._settings)
        self._events: list[Event] = []
        self._subscribers: list[Callable[[Event, Session], Any]] = []
        self._versions = Versions(0, 0, 0, 0, 0)
        self._cache: dict[str, tuple[tuple, Any]] = {}
        self.model_selection = None
        """The last :meth:`select_model_size` result (``ModelSelection``) or None."""
        self._set_interactive_defaults()
        self._threshold = self.default_confidence_threshold

    # -- state (read-only views) ------------------------------------------------------------
    @property
    def frame_names(self) -> tuple[str, ...]:
        return tuple(dust.FRAME_NAMES)

    @property
    def movable_frames(self) -> tuple[str, ...]:
        """The frames the user may move and hide (all but the robot)."""
        return tuple(n for n in dust.FRAME_NAMES if n != ROBOT)

    @property
    def poses(self) -> dict[str, tuple[float, float, float]]:
        """``{name: (x, y, yaw)}`` in metres and radians, yaw in ``[-pi, pi)``."""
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
    def duration(self) -> float:
        return float(dust.DURATION)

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
    def default_confidence_threshold(self) -> float:
        """The threshold :meth:`reset` restores (and a new Session starts with): one decade below
        the least precise step of the *current* model with every frame at its default pose and
        observed throughout, rounded down to a tenth -- nothing is gated until information goes
        missing.

        It is derived from the current dataset, model and reproduction settings only (not from
        the construction-time model, not from the frames' current poses), so replaying a
        session's events -- even of a session recorded mid-way, after refits -- restores the
        same value at every ``reset``. Cached until the dataset or model changes.
        """
        with self._lock:
            key = (self._versions.dataset, self._versions.model)
            cached = self._cache.get("default_threshold")
            if cached is not None and cached[0] == key:
                return cached[1]
            if self._is_default_state():
                log10 = self.log10_precision  # the (cached) reproduction is the default one
            else:
                poses = self._default_frames()[0]
                available = np.ones((len(self._t), len(self.frame_names)), dtype=bool)
                task = dust.task_parameters(
                    poses, self._t, available=dict(zip(self.frame_names, available.T, strict=True)),
                    reference_yaws=self._reference_yaws,
                )
                rep = self._model.reproduce(
                    self._t, task, fusion=self._settings["fusion"],
                    covariance=self._settings["covariance"],
                )
                log10 = rep.log_precision / math.log(10.0)
            value = math.floor((float(np.min(log10)) - 1.0) * 10.0) / 10.0
            self._cache["default_threshold"] = (key, value)
            return value

    @property
    def dataset_path(self) -> str | None:
        return self._dataset_path

    @property
    def demoset(self):
        return self._demoset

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
            return self._availability()

    def is_observed_at(self, name: str, t: float | None = None) -> bool:
        """Whether frame ``name`` is observed at time ``t`` (default: the playback time)."""
        with self._lock:
            self._check_frame(name, movable=False)
            t = self._time if t is None else _number(t, "t")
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
        """Move a frame on the table; omitted coordinates keep their value.

        ``x`` and ``y`` must lie within ``dust.TABLE_X`` and ``dust.TABLE_Y``; ``yaw`` (radians)
        is wrapped to ``[-pi, pi)``.
        """
        with self._lock:
            self._check_frame(name)
            if x is None and y is None and yaw is None:
                raise ValueError(f"move_frame({name!r}) needs at least one of x, y, yaw")
            old_x, old_y, old_yaw = self._poses[name]
            new_x = old_x if x is None else _number(x, "x")
            new_y = old_y if y is None else _number(y, "y")
            new_yaw = old_yaw if yaw is None else _wrap_angle(_number(yaw, "yaw"))
            (x_min, x_max), (y_min, y_max) = dust.TABLE_X, dust.TABLE_Y
            if not (x_min <= new_x <= x_max and y_min <= new_y <= y_max):
                raise ValueError(
                    f"pose ({new_x:.3f}, {new_y:.3f}) of {name!r} is off the table; "
                    f"x must be in [{x_min}, {x_max}] m and y in [{y_min}, {y_max}] m"
                )
            self._poses[name] = (new_x, new_y, new_yaw)
            self._bump(frames=True)
            self._emit("move_frame", {"name": name, "x": new_x, "y": new_y, "yaw": new_yaw})

    def set_observed(self, name: str, flag: bool) -> None:
        """Show (True) or hide (False) a frame from the model (the paper's missing frame)."""
        with self._lock:
            self._check_frame(name)
            flag = _flag(flag, "flag")
            self._observed[name] = flag
            self._bump(frames=True)
            self._emit("set_observed", {"name": name, "flag": flag})

    def set_observation_window(self, name: str, t0: float, t1: float) -> None:
        """Observe frame ``name`` only for ``t0 <= t <= t1`` (seconds, ``0 <= t0 < t1 <= DURATION``)."""
        with self._lock:
            self._check_frame(name)
            t0, t1 = _number(t0, "t0"), _number(t1, "t1")
            duration = self.duration
            if not 0.0 <= t0 < t1 <= duration:
                raise ValueError(
                    f"observation window ({t0}, {t1}) of {name!r} is invalid; "
                    f"need 0 <= t0 < t1 <= {duration} s"
                )
            self._windows[name] = (t0, t1)
            self._bump(frames=True)
            self._emit("set_observation_window", {"name": name, "t0": t0, "t1": t1})

    def set_time(self, t: float) -> None:
        """Set the playback time (seconds, ``0 <= t <= DURATION``)."""
        with self._lock:
            t = _number(t, "t")
            if not 0.0 <= t <= self.duration:
                raise ValueError(f"time {t} s is outside the movement; need 0 <= t <= {self.duration}")
            self._time = t
            self._bump(time=True)
            self._emit("set_time", {"t": t})

    def set_confidence_threshold(self, log10_value: float) -> None:
        """Gate the steps where ``log10 |Sigma_hat^-1| < log10_value``."""
        with self._lock:
            value = _number(log10_value, "confidence threshold (log10 precision)")
            self._threshold = value
            self._bump(threshold=True)
            self._emit("set_confidence_threshold", {"log10_value": value})

    def refit(self, **settings: Any) -> None:
        """Change model settings (any of :data:`SETTINGS`) and refit if a fit setting changed.

        ``n_components``, ``reg``, ``e_step``, ``random_state`` refit (the EM runs outside the
        session lock, so other operations stay responsive); ``fusion`` and ``covariance`` only
        recompute the reproduction, at once, even while another refit's EM runs (it then lands
        with the reproduction settings changed meanwhile). Fitting is deterministic, so settings
        equal to the current ones reuse the current model. The event's args are the full
        settings afterwards.
        """
        changes = _check_settings(settings)
        with self._lock:
            if _fit_key({**self._settings, **changes}) == _fit_key(self._settings):
                self._apply_settings(changes, None)  # nothing to fit: never wait for a fit
                return
        with self._fit_lock:
            with self._lock:
                new = {**self._settings, **changes}
                dataset_version = self._versions.dataset
                demoset, key = self._demoset, self._dataset_key
                needs_fit = _fit_key(new) != _fit_key(self._settings)
            fitted = self._fit(demoset, key, new) if needs_fit else None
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
        """Alias of :meth:`refit` (issue 3 names both): change settings and refit if needed."""
        self.refit(**settings)

    def reset(self) -> None:
        """Restore the frames (default poses, all observed, full windows), time 0 and the default
        confidence threshold. The dataset and model settings are kept."""
        with self._lock:
            self._set_interactive_defaults()
            self._threshold = self.default_confidence_threshold
            self._bump(frames=True, time=True, threshold=True)
            self._emit("reset", {})

    def load_demonstrations(self, path: str | os.PathLike) -> None:
        """Replace the demonstrations by the dataset at ``path`` and refit with the current settings."""
        if path is None:
            raise ValueError("load_demonstrations needs a path to a dataset .npz")
        with self._fit_lock:
            path, demoset = _load(path)
            key = _dataset_key(path)
            with self._lock:
                settings = dict(self._settings)
            model, bic = self._fit(demoset, key, settings)
            with self._lock:
                self._dataset_path, self._demoset, self._dataset_key = path, demoset, key
                self._reference_yaws = dict(demoset.reference_yaws())
                self._t = np.asarray(demoset.demos[0].data[:, 0], dtype=float)
                self._model, self._bic = model, bic
                self.model_selection = None
                self._bump(dataset=True, model=True)
                self._emit("load_demonstrations", {"path": path})

    def select_model_size(self, k_range: Iterable[int]):
        """BIC of a TP-GMM for each ``K`` in ``k_range`` (current reg, e_step); returns the
        ``ModelSelection`` (``.k``, ``.bic``, ``.best_k``). Does not change the current model;
        the fitted models are cached, so a following ``refit(n_components=best_k)`` is instant."""
        if isinstance(k_range, str | bytes) or not isinstance(k_range, Iterable):
            raise ValueError(f"k_range must be a sequence of integers, got {k_range!r}")
        ks = sorted({_integer(k, "each K of k_range") for k in k_range})
        if not ks:
            raise ValueError("k_range is empty; give e.g. range(2, 11)")
        if ks[0] < 1 or ks[-1] > MAX_COMPONENTS:
            raise ValueError(f"every K of k_range must be between 1 and {MAX_COMPONENTS}, got {ks}")
        with self._lock:
            settings = dict(self._settings)
            demoset, key, dataset_version = self._demoset, self._dataset_key, self._versions.dataset
        kwargs = {k: settings[k] for k in ("reg", "e_step", "random_state")}
        selection = self._run(select_n_components, demoset.demos, ks, **kwargs)
        if self._use_cache:
            for k, model, bic in zip(selection.k, selection.models, selection.bic, strict=True):
                MODEL_CACHE.put(
                    (key, *_fit_key({**settings, "n_components": k})),
                    FittedModel(model, float(bic)),
                )
        with self._lock:
            if self._versions.dataset != dataset_version:
                raise ValueError("the demonstrations changed during model selection; run it again")
            self.model_selection = selection
            self._emit("select_model_size", {"k_range": ks})
        return selection

    # -- outputs --------------------------------------------------------------------------------
    @property
    def reproduction(self) -> Reproduction:
        """The GMR reproduction for the current frames and settings (cached)."""
        with self._lock:
            key = self._output_key()
            cached = self._cache.get("reproduction")
            if cached is not None and cached[0] == key:
                return cached[1]
            task = self._task(self._t, self._availability())
            rep = self._model.reproduce(
                self._t,
                task,
                fusion=self._settings["fusion"],
                covariance=self._settings["covariance"],
            )
            self.stats["reproductions"] += 1
            self._cache["reproduction"] = (key, rep)
            return rep

    @property
    def tube(self) -> trimesh.Trimesh:
        """Flow tube of the reproduction: 1-sigma position covariance ellipses along the mean."""
        with self._lock:
            key = self._output_key()
            cached = self._cache.get("tube")
            if cached is not None and cached[0] == key:
                return cached[1]
            rep = self.reproduction
            mesh = flow_tube(rep.mean[:, :3], rep.covariance[:, :3, :3])
            self.stats["tubes"] += 1
            self._cache["tube"] = (key, mesh)
            return mesh

    @property
    def log10_precision(self) -> np.ndarray:
        """``log10 |Sigma_hat_n^-1|``, ``(T,)``."""
        return self.reproduction.log_precision / math.log(10.0)

    @property
    def confidence_gate(self) -> np.ndarray:
        """``(T,)`` bool: steps whose ``log10`` precision is below the confidence threshold,
        where a robot should wait (e.g. for an occluded frame to reappear)."""
        with self._lock:
            key = (*self._output_key(), self._versions.threshold)
            cached = self._cache.get("gate")
            if cached is not None and cached[0] == key:
                return cached[1].copy()
            gate = self.log10_precision < self._threshold
            self.stats["gates"] += 1
            self._cache["gate"] = (key, gate)
            return gate.copy()

    @property
    def frame_gaussians(self) -> dict[str, FrameGaussians]:
        """Each frame's Gaussians mapped to the table by its current pose (Fig. 3), cached."""
        with self._lock:
            key = self._output_key()
            cached = self._cache.get("gaussians")
            if cached is not None and cached[0] == key:
                return cached[1]
            model = self._model
            frames = self._task(self._t[:1])
            out = {}
            for j, name in enumerate(self.frame_names):
                A, b = frames.A[0, j], frames.b[0, j]
                means = model.means_[j] @ A.T + b  # (K, d)
                covs = A @ model.covariances_[j] @ A.T
                out[name] = FrameGaussians(means[:, 1:].copy(), covs[:, 1:, 1:].copy())
            self.stats["gaussians"] += 1
            self._cache["gaussians"] = (key, out)
            return out

    def output_at(self, t: float | None = None) -> np.ndarray:
        """The reproduced output ``(x, y, z, angle)`` at time ``t`` (default: playback time), ``(D,)``."""
        t = self._time if t is None else _number(t, "t")
        rep = self.reproduction
        return np.array([np.interp(t, rep.t, rep.mean[:, i]) for i in range(rep.mean.shape[1])])

    # -- internals ------------------------------------------------------------------------------
    def _default_frames(self) -> tuple[dict, dict, dict]:
        """Default ``(poses, observed, windows)`` of the frames."""
        poses = dust.default_poses()
        return (
            {
                n: (float(poses[n][0]), float(poses[n][1]), _wrap_angle(float(poses[n][2])))
                for n in self.frame_names
            },
            {n: True for n in self.frame_names},
            {n: (0.0, self.duration) for n in self.frame_names},
        )

    def _is_default_state(self) -> bool:
        return (self._poses, self._observed, self._windows) == self._default_frames()

    def _set_interactive_defaults(self) -> None:
        self._poses, self._observed, self._windows = self._default_frames()
        self._time = 0.0

    def _check_frame(self, name: Any, movable: bool = True) -> None:
        if name not in self.frame_names:
            raise ValueError(f"unknown frame {name!r}; the frames are {list(self.frame_names)}")
        if movable and name == ROBOT:
            raise ValueError(
                "the robot frame is fixed at the origin and always observed; "
                f"move or hide one of {list(self.movable_frames)}"
            )

    def _availability(self) -> np.ndarray:
        t = self._t[:, None]
        t0 = np.array([self._windows[n][0] for n in self.frame_names])
        t1 = np.array([self._windows[n][1] for n in self.frame_names])
        flags = np.array([self._observed[n] for n in self.frame_names])
        available = flags & (t >= t0) & (t <= t1)
        available[:, self.frame_names.index(ROBOT)] = True
        return available

    def _task(self, t: np.ndarray, available: np.ndarray | None = None):
        """Task parameters of the current poses (angle branch nearest the training data)."""
        flags = None if available is None else dict(zip(self.frame_names, available.T, strict=True))
        return dust.task_parameters(self._poses, t, available=flags, reference_yaws=self._reference_yaws)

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

    def _fit(self, demoset, dataset_key: tuple, settings: Mapping[str, Any]) -> FittedModel:
        """The fitted model of ``settings`` and its BIC (from the cache when it has them)."""
        key = (dataset_key, *_fit_key(settings))
        fitted = MODEL_CACHE.get(key) if self._use_cache else None
        if fitted is None:
            fitted = self._run(_fit_model, demoset.demos, {k: settings[k] for k in FIT_SETTINGS})
            self.stats["fits"] += 1  # only fits that really ran (not cache hits)
            if self._use_cache:
                MODEL_CACHE.put(key, fitted)
        return fitted

    def _run(self, function: Callable, *args: Any, **kwargs: Any) -> Any:
        """Run a fit on the fit executor if there is one (falling back to this thread if the
        executor is gone), else here."""
        executor = self.fit_executor
        if executor is not None:
            try:
                future = executor.submit(function, *args, **kwargs)
            except RuntimeError:  # shut down or broken: fit here instead
                log.warning("fit executor unavailable; fitting in the calling thread")
            else:
                try:
                    return future.result()
                except BrokenExecutor:
                    log.warning("fit executor broke; fitting in the calling thread")
        return function(*args, **kwargs)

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
