"""The model and its training set in a Session: settings, (re)fits, datasets, model size.

* :meth:`ModellingMixin.refit` (alias :meth:`ModellingMixin.fit`) changes the model settings and
  refits only when a fit setting changed; the EM runs outside the session lock, on the fit
  executor when there is one, and fitted models are shared through ``MODEL_CACHE``.
* :meth:`ModellingMixin.load_demonstrations` replaces the training set by a dataset (and its
  task) and refits; :meth:`ModellingMixin.select_model_size` scans ``K`` by BIC and
  :meth:`ModellingMixin.cross_validate_model_size` by held-out demonstrations, without changing
  the model.
"""

from __future__ import annotations

import logging
import os
from collections.abc import Callable, Iterable, Mapping
from concurrent.futures import BrokenExecutor
from typing import Any

from workbench.session.checks import (
    FIT_SETTINGS,
    MAX_COMPONENTS,
    check_settings,
    integer,
    number,
)
from workbench.session.fitting import (
    MODEL_CACHE,
    FittedModel,
    _cross_validate_models,
    _fit_model,
    _select_models,
    demoset_key,
    fit_key,
    load_demoset,
)
from workbench.session.journal import operation
from workbench.session.memory import position_data_dims, training_demos
from workbench.session.progress import ProgressCallback, guarded, submit_fit
from workbench.session.state import Part
from workbench.tasks.demoset import DemoSet

__all__ = ["ModellingMixin"]

log = logging.getLogger(__name__)


class ModellingMixin:
    """Settings, fits and datasets."""

    STATE = {
        "demoset": Part("the training set (dataset and taught demonstrations) with its task",
                        group="dataset", identity=True),
        "loaded_demoset": Part("the training set as loaded", identity=True),
        "dataset_path": Part("the loaded dataset's path (None: the bundled one)"),
        "time_scale": Part("the factor applied to a .mat dataset's time"),
        "settings": Part("the model settings", group="model"),
        "model": Part("the fitted model", group="model", identity=True),
        "bic": Part("the model's BIC on the training set", compared=False),
        "model_selection": Part("the last select_model_size result", identity=True, compared=False,
                                default=None),
        "cross_validation": Part("the last cross_validate_model_size table", identity=True,
                                 compared=False, default=None),
    }

    sweep_executor = None
    """Where :meth:`cross_validate_model_size` sends its fits: any ``concurrent.futures.Executor``
    (e.g. a ``dask.distributed`` client's, ``serve --executor dask://HOST:PORT``), or None to run
    the whole sweep as one job on the fit executor (or in the calling thread without one)."""

    # -- operations -----------------------------------------------------------------------------
    @operation(undoes="the model settings", text=lambda a: (
        f"model refitted ({', '.join(f'{k}={v}' for k, v in a.items())})" if a else "model refitted"))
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
        with self.lock:
            if fit_key({**self.state.settings, **changes}) == fit_key(self.state.settings):
                self._apply_settings(changes, None)  # nothing to fit: never wait for a fit
                return
        with self.fit_lock:
            with self.lock:
                new = {**self.state.settings, **changes}
                demoset, key = self.state.demoset, self.dataset_key
                needs_fit = fit_key(new) != fit_key(self.state.settings)
            fitted = self.fit_model(demoset, new, progress=progress, key=key) if needs_fit else None
            with self.lock:
                if self.state.demoset is not demoset:
                    raise ValueError(
                        "the demonstrations changed while the model was being fitted; refit again"
                    )
                self._apply_settings(changes, fitted)

    def _apply_settings(self, changes: Mapping[str, Any], fitted: FittedModel | None) -> None:
        """Apply validated setting ``changes`` (and the model fitted for them) and emit the
        event; hold :attr:`lock`. The fit settings only change under :attr:`fit_lock`, so the
        current settings merged with ``changes`` are the ones ``fitted`` was fitted for, and the
        reproduction settings changed during the fit are kept unless ``changes`` names them."""
        new = {**self.state.settings, **changes}
        model = {} if fitted is None else {"model": fitted.model, "bic": fitted.bic}
        self.state.set(settings=new, **model)
        self.emit("refit", dict(new))

    def fit(self, **settings: Any) -> None:
        """Alias of :meth:`refit`: change settings and refit if needed."""
        self.refit(**settings)

    @operation(undoes="the dataset load", text=lambda a: f"demonstrations loaded from {a.get('path')}")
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
        with self.fit_lock:
            path, demoset = load_demoset(path, time_scale)
            with self.lock:
                settings = dict(self.state.settings)
            fitted = self.fit_model(demoset, settings, progress=progress)
            with self.lock:
                same_task = demoset.task == self.task
                self.state.set(dataset_path=path, time_scale=time_scale, loaded_demoset=demoset,
                               **self.dataset_state(demoset, fitted))
                if not same_task:
                    self.state.set(**self.interactive_defaults(demoset.task))
                    self.state.set(threshold=self.default_confidence_threshold, threshold_set_by_user=False)
                args = {"path": path} if time_scale == 1.0 else {"path": path, "time_scale": time_scale}
                self.emit("load_demonstrations", args)

    @operation(text=lambda a: f"model size chosen by BIC among K = {_span(a)}")
    def select_model_size(self, k_range: Iterable[int], progress: ProgressCallback | None = None):
        """BIC of a TP-GMM for each ``K`` in ``k_range`` (current reg, e_step); returns the
        ``ModelSelection`` (``.k``, ``.bic``, ``.best_k``). Does not change the current model;
        the fitted models are cached, so a following ``refit(n_components=best_k)`` is instant.

        ``progress`` is called as in :meth:`refit`, with the scan's ``k_range`` in every
        message, and once more with the ``bic`` of each ``K`` when it is fitted."""
        ks = _k_values(k_range)
        with self.lock:
            settings, demoset, key = dict(self.state.settings), self.state.demoset, self.dataset_key
        kwargs = {k: settings[k] for k in ("reg", "e_step", "random_state")}
        selection = self.run_fit(_select_models, demoset.demos, ks, progress=progress, **kwargs)
        if self.use_cache:
            for k, model, bic in zip(selection.k, selection.models, selection.bic, strict=True):
                MODEL_CACHE.put(
                    (key, *fit_key({**settings, "n_components": k})), FittedModel(model, float(bic))
                )
        with self.lock:
            if self.state.demoset is not demoset:
                raise ValueError("the demonstrations changed during model selection; run it again")
            self.state.set(model_selection=selection)
            self.emit("select_model_size", {"k_range": ks})
        return selection

    @property
    def model_selection(self):
        """The last :meth:`select_model_size` result (``ModelSelection``) or None."""
        return self.state.model_selection

    @property
    def cross_validation(self):
        """The last :meth:`cross_validate_model_size` table (``CrossValidation``) or None."""
        return self.state.cross_validation

    @operation(text=lambda a: "model size cross-validated among K = {}, {}".format(_span(a), (
        "leaving one demonstration out" if a.get("folds", "loo") == "loo" else f"over {a['folds']} folds")))
    def cross_validate_model_size(
        self, k_range: Iterable[int], folds: str | int = "loo", progress: ProgressCallback | None = None
    ):
        """Cross-validate a TP-GMM for each ``K`` in ``k_range`` over held-out demonstrations
        (current reg, e_step; :func:`workbench.model.cross_validate`); returns the
        ``CrossValidation`` table (``.rows``, ``.best_k``), also kept as ``cross_validation``.
        Does not change the current model.

        ``folds`` is ``"loo"`` or a number of folds. The fits run on :attr:`sweep_executor` when
        it is set, else as one job on the fit executor (or here). ``progress`` is called with a
        :class:`~workbench.session.progress.SweepProgress` after each fit."""
        ks = _k_values(k_range)
        if not (folds == "loo" or (isinstance(folds, int) and not isinstance(folds, bool))):
            raise ValueError(f'folds must be "loo" or a number of folds, got {folds!r}')
        with self.lock:
            settings, demoset = dict(self.state.settings), self.state.demoset
        kwargs = {k: settings[k] for k in ("reg", "e_step", "random_state")}
        if self.sweep_executor is not None:
            table = _cross_validate_models(
                demoset.demos, ks, folds, progress=guarded(progress), executor=self.sweep_executor, **kwargs
            )
        else:
            table = self.run_fit(
                _cross_validate_models, demoset.demos, ks, folds, progress=progress, **kwargs
            )
        with self.lock:
            if self.state.demoset is not demoset:
                raise ValueError("the demonstrations changed during cross-validation; run it again")
            self.state.set(cross_validation=table)
            self.emit("cross_validate_model_size", {"k_range": ks, "folds": folds})
        return table

    # -- fits ---------------------------------------------------------------------------------
    @staticmethod
    def dataset_state(demoset: DemoSet, fitted: FittedModel, training: list | None = None) -> dict:
        """The state's parts for a new training set (with its task) and the model fitted on it;
        ``training`` its record (default: every demonstration of the loaded dataset)."""
        if training is None:
            training = [{"dataset": m} for m in range(demoset.n_demos)]
        return {"demoset": demoset, "model": fitted.model, "bic": fitted.bic, "training": training,
                "model_selection": None, "cross_validation": None}

    def swap_demoset(
        self, demoset: DemoSet, event: str, args: dict, training: list[dict],
        progress: ProgressCallback | None = None,
    ) -> None:
        """Fit ``demoset`` (outside the session lock; hold :attr:`fit_lock`), install it with its
        ``training`` record and emit ``event``."""
        with self.lock:
            settings = dict(self.state.settings)
        fitted = self.fit_model(demoset, settings, progress=progress)
        with self.lock:
            self.state.set(**self.dataset_state(demoset, fitted, training))
            self.emit(event, args)

    def fit_model(
        self, demoset: DemoSet, settings: Mapping[str, Any], fill: bool | None = None,
        progress: ProgressCallback | None = None, key: str | None = None,
    ) -> FittedModel:
        """The fitted model of ``settings`` and its BIC (from the cache when it has them), on the
        demonstrations with their gaps filled when ``fill`` (default: the session's switch,
        :meth:`~workbench.session.memory.MemoryMixin.set_fill_gaps`). ``key``: the set's
        content digest when the caller has it (the current set's, :attr:`dataset_key`, is kept;
        hashing a large set again for every refit is what it saves)."""
        fill = bool(self.state.fill_training if fill is None else fill)
        digest = demoset_key(demoset) if key is None else key
        key = (digest, *fit_key(settings), *(("fill_gaps",) if fill else ()))
        fitted = MODEL_CACHE.get(key) if self.use_cache else None
        if fitted is None:
            demos = training_demos(demoset.demos, fill, position_data_dims(demoset.task))
            fit_settings = {k: settings[k] for k in FIT_SETTINGS}
            fitted = self.run_fit(_fit_model, demos, fit_settings, progress=progress)
            self.stats["fits"] += 1  # only fits that really ran (not cache hits)
            if self.use_cache:
                MODEL_CACHE.put(key, fitted)
        return fitted

    def run_fit(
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


def _span(args: Mapping) -> str:
    ks = list(args.get("k_range", ()))
    return f"{ks[0]}..{ks[-1]}" if ks else "?"


def _k_values(k_range: Iterable[int]) -> list[int]:
    """The distinct K of ``k_range``, sorted, each between 1 and ``MAX_COMPONENTS``."""
    if isinstance(k_range, str | bytes) or not isinstance(k_range, Iterable):
        raise ValueError(f"k_range must be a sequence of integers, got {k_range!r}")
    ks = sorted({integer(k, "each K of k_range") for k in k_range})
    if not ks:
        raise ValueError("k_range is empty; give e.g. range(2, 11)")
    if ks[0] < 1 or ks[-1] > MAX_COMPONENTS:
        raise ValueError(f"every K of k_range must be between 1 and {MAX_COMPONENTS}, got {ks}")
    return ks
