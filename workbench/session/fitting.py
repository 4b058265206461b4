"""Loading a Session's demonstrations and fitting its models (with a process-wide cache)."""

from __future__ import annotations

import os
import threading
from collections import OrderedDict
from collections.abc import Mapping, Sequence
from typing import Any, NamedTuple

import numpy as np

from workbench.model import TPGMM, CrossValidation, ModelSelection, cross_validate, select_n_components
from workbench.session.checks import FIT_SETTINGS
from workbench.session.progress import FitProgress, ProgressCallback, SweepProgress
from workbench.tasks.demoset import DemoSet
from workbench.tasks.planar import with_task

__all__ = ["MODEL_CACHE", "FittedModel", "demoset_key", "fit_key", "load_demoset", "reproduction_grid"]


class FittedModel(NamedTuple):
    """A fitted model and its BIC on the training demonstrations (computed once, at fit time)."""

    model: TPGMM
    bic: float


class ModelCache:
    """Small thread-safe LRU of fitted models (with their BIC) keyed on (dataset key, fit
    settings). A fitted TPGMM is never mutated, so sessions may share one."""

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


MODEL_CACHE = ModelCache()
"""Process-wide cache: a second browser tab opens instantly instead of refitting."""


def demoset_key(demoset: DemoSet) -> str:
    """A digest of what a fit depends on: frame names and every demonstration's arrays. Keyed on
    content (not on a file), so a set with a taught demonstration has its own cache entries."""
    return demoset.content_sha256()


def reproduction_grid(demoset: DemoSet) -> np.ndarray:
    """The reproduction time grid ``(T,)`` of a set, read-only: its first demonstration's time
    column, or the task's grid when that does not span the task's steps."""
    t = np.asarray(demoset.demos[0].data[:, 0], dtype=float)
    if len(t) != demoset.task.n_steps or t[0] != demoset.task.time_range[0]:
        t = demoset.task.times()
    t = np.array(t)
    t.setflags(write=False)
    return t


def fit_key(settings: Mapping[str, Any]) -> tuple:
    return tuple(settings[k] for k in FIT_SETTINGS)


def load_demoset(path: str | os.PathLike | None, time_scale: float = 1.0) -> tuple[str | None, DemoSet]:
    """Load a demonstration set with its task (stored or inferred), as ``(path, demoset)``.

    ``.npz`` (+ ``.json``) files of the project and pbdlib-matlab ``.mat`` files are read;
    ``time_scale`` multiplies the time of a ``.mat`` import. I/O errors and data that cannot be read
    as a task become ``ValueError`` naming the file.
    """
    from workbench import io

    if path is not None:
        path = os.fspath(path)
        if not os.path.isfile(path):
            raise ValueError(
                f"no demonstration file at {path!r}; give the path of a dataset .npz or a pbdlib .mat"
            )
    try:
        demoset = io.load_dataset(path, time_scale=time_scale)
    except (OSError, KeyError) as error:
        raise ValueError(f"cannot read demonstrations from {path!r}: {error}") from error
    if not demoset.demos:
        raise ValueError(f"{path!r} holds no demonstrations")
    try:
        return path, with_task(demoset)
    except ValueError as error:
        raise ValueError(f"{path or 'the bundled dataset'}: not a planar task: {error}") from None


def _fit_model(
    demos: list, settings: Mapping[str, Any], progress: ProgressCallback | None = None
) -> FittedModel:
    """Fit a TPGMM and compute its BIC on ``demos`` (module level so that a process pool can
    run it); ``progress`` gets a :class:`FitProgress` after every EM iteration."""
    k = int(settings["n_components"])
    report = None
    if progress is not None:

        def report(iteration: int, log_likelihood: float) -> None:
            progress(FitProgress(k, iteration, float(log_likelihood)))

    model = TPGMM(**settings).fit(demos, progress=report)
    return FittedModel(model, float(model.bic(demos)))


def _select_models(
    demos: list, ks: Sequence[int], progress: ProgressCallback | None = None, **settings: Any
) -> ModelSelection:
    """:func:`~workbench.model.select_n_components` over ``ks`` (increasing); ``progress`` gets a
    :class:`FitProgress` after every EM iteration of every ``K`` and, with its BIC, after each
    ``K`` (module level so that a process pool can run it)."""
    k_range = tuple(int(k) for k in ks)
    if progress is None:
        return select_n_components(demos, k_range, **settings)
    last: dict[int, FitProgress] = {}

    def iteration(k: int, number: int, log_likelihood: float) -> None:
        last[k] = FitProgress(k, number, float(log_likelihood), k_range)
        progress(last[k])

    def fitted(k: int, bic: float) -> None:
        step = last[k]
        progress(FitProgress(k, step.iteration, step.log_likelihood, k_range, float(bic)))

    return select_n_components(demos, k_range, progress=fitted, fit_progress=iteration, **settings)


def _cross_validate_models(
    demos: list, ks: Sequence[int], folds: str | int, progress: ProgressCallback | None = None,
    executor: Any = None, **settings: Any,
) -> CrossValidation:
    """:func:`~workbench.model.cross_validate` over ``ks``; ``progress`` gets a
    :class:`SweepProgress` after each fit (module level so that a process pool can run it)."""
    k_range = tuple(int(k) for k in ks)
    report = None
    if progress is not None:

        def report(done: int, total: int) -> None:
            progress(SweepProgress(done, total, k_range))

    return cross_validate(demos, k_range, folds=folds, executor=executor, progress=report, **settings)
