"""Model selection by cross-validation over held-out demonstrations, on any executor.

For every setting ``(K, reg)`` and every fold, a TPGMM is fitted on the other demonstrations and
scored on the held-out ones:

* ``heldout_loglik``: their mean log-likelihood per point (``TPGMM.score`` of the held-out
  demonstrations together);
* ``rmse``: the root mean squared error, over all their points and output coordinates, of the
  reproduction from their own task parameters and availability
  (``model.reproduce(t, demo.task).mean`` against ``demo.data[:, 1:]``).

One more fit per setting, on all demonstrations, gives its BIC. The table has, per setting, the
mean and the standard deviation (``ddof=1``) over the folds and the BIC; the best setting has the
highest mean held-out log-likelihood.

Every fit is deterministic (the paper's time-based initialisation; folds drawn from ``seed``) and
results are gathered by task, not by completion, so the table is identical bit for bit whatever
the executor; how the demonstrations reach it is in :mod:`workbench.model.channels`.
"""

from __future__ import annotations

import math
import queue
import threading
import time
import warnings
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import Executor
from dataclasses import dataclass, field

import numpy as np

from workbench.model.channels import TrainingData, as_executor, describe_executor, open_channel, worker_name
from workbench.model.checks import check_time_bins
from workbench.model.data import Demonstration
from workbench.model.tpgmm import TPGMM

__all__ = ["CrossValidation", "CrossValidationRow", "FoldScore", "FoldTask", "cross_validate", "make_folds"]

ALL_DATA = -1
"""The ``fold`` of the fit on all demonstrations (the one whose BIC the table reports)."""

ProgressCallback = Callable[[int, int], object]
"""``progress(done, total)``: fits done so far and in all, called in the calling thread."""


def make_folds(n_demos: int, folds: str | int = "loo", seed: int = 0) -> tuple[tuple[int, ...], ...]:
    """The held-out demonstrations of each fold: disjoint, sorted, covering ``0..n_demos-1``.

    ``"loo"``: one fold per demonstration, in order. An int ``k``: the demonstrations shuffled
    with ``numpy.random.default_rng(seed)`` and split into ``k`` folds of sizes differing by at
    most one (``numpy.array_split``).
    """
    if n_demos < 2:
        raise ValueError(
            f"cross-validation needs at least 2 demonstrations (one to hold out), got {n_demos}"
        )
    if isinstance(folds, str):
        if folds != "loo":
            raise ValueError(f'folds must be "loo" or a number of folds, got {folds!r}')
        return tuple((m,) for m in range(n_demos))
    if isinstance(folds, bool) or not isinstance(folds, int | np.integer):
        raise ValueError(f'folds must be "loo" or a number of folds, got {folds!r}')
    if not 2 <= folds <= n_demos:
        raise ValueError(
            f"folds={folds}: need 2 to {n_demos} folds for {n_demos} demonstrations "
            '(each fold holds out at least one); use fewer folds or "loo"'
        )
    order = np.random.default_rng(seed).permutation(n_demos)
    return tuple(tuple(sorted(int(m) for m in part)) for part in np.array_split(order, int(folds)))


@dataclass(frozen=True)
class FoldTask:
    """One fit of a sweep: ``K``, ``reg`` and the demonstrations it holds out."""

    index: int
    n_components: int
    reg: float
    fold: int  # ALL_DATA for the fit on every demonstration
    held_out: tuple[int, ...]
    fit_kwargs: dict = field(default_factory=dict)


@dataclass(frozen=True)
class FoldScore:
    """What one fit gave. ``heldout_loglik`` and ``rmse`` are None for the fit on all data, whose
    ``bic`` is set (None for the folds). ``warnings`` are those of the fit and its scoring, as
    ``"Category: message"``; ``worker`` (``"host:pid"``) and ``seconds`` say where and how long it
    ran. These three take no part in comparisons (``warnings.catch_warnings`` is process-wide, so
    on a thread pool a fit may record a neighbour's warning; processes and Dask keep them apart).
    """

    n_components: int
    reg: float
    fold: int
    held_out: tuple[int, ...]
    heldout_loglik: float | None
    rmse: float | None
    bic: float | None
    n_iter: int
    converged: bool
    warnings: tuple[str, ...] = field(compare=False)
    worker: str = field(compare=False)
    seconds: float = field(compare=False)


def heldout_scores(model: TPGMM, held_out: Sequence[Demonstration]) -> tuple[float, float]:
    """Mean log-likelihood per point of ``held_out`` and the RMSE of their reproductions."""
    loglik = model.score(list(held_out))
    squared, count = 0.0, 0
    for demo in held_out:
        error = model.reproduce(demo.data[:, 0], demo.task).mean - demo.data[:, 1:]
        squared += float(np.sum(error * error))
        count += error.size
    return float(loglik), math.sqrt(squared / count)


# warnings.catch_warnings swaps process-wide state: folds run on threads of one process would
# record each other's warnings (a fold that does not converge would tell it in another's row).
_RECORDING = threading.Lock()


def run_task(data: TrainingData, task: FoldTask) -> FoldScore:
    """Fit ``task`` on the demonstrations it keeps and score it (a module-level function, so that
    worker processes can run it); warnings of the fit and the scoring are recorded, not shown."""
    start = time.perf_counter()
    held = set(task.held_out)
    train = [demo for m, demo in enumerate(data.demos) if m not in held]
    with _RECORDING, warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        model = TPGMM(n_components=task.n_components, reg=task.reg, **task.fit_kwargs).fit(train)
        loglik = rmse = bic = None
        if task.fold == ALL_DATA:
            bic = model.bic(train)
        else:
            loglik, rmse = heldout_scores(model, [data.demos[m] for m in task.held_out])
    for value, what in ((loglik, "held-out log-likelihood"), (rmse, "reproduction RMSE"), (bic, "BIC")):
        if value is not None and not np.isfinite(value):
            raise ValueError(
                f"K = {task.n_components}, reg = {task.reg:g}, fold {task.fold}: the {what} is not "
                "finite; raise reg"
            )
    return FoldScore(
        task.n_components, task.reg, task.fold, task.held_out, loglik, rmse, bic,
        int(model.n_iter_), bool(model.converged_),
        tuple(f"{w.category.__name__}: {w.message}" for w in caught),
        worker_name(), time.perf_counter() - start,
    )


@dataclass(frozen=True)
class CrossValidationRow:
    """One setting: means and standard deviations (``ddof=1``) over the folds, BIC on all data."""

    n_components: int
    reg: float
    heldout_loglik: float
    heldout_loglik_sd: float
    rmse: float
    rmse_sd: float
    bic: float
    n_folds: int


def _row(scores: Sequence[FoldScore]) -> CrossValidationRow:
    folds = [s for s in scores if s.fold != ALL_DATA]
    (whole,) = [s for s in scores if s.fold == ALL_DATA]
    loglik = np.array([s.heldout_loglik for s in folds])
    rmse = np.array([s.rmse for s in folds])
    return CrossValidationRow(
        whole.n_components, whole.reg, float(loglik.mean()), float(loglik.std(ddof=1)),
        float(rmse.mean()), float(rmse.std(ddof=1)), float(whole.bic), len(folds),
    )


@dataclass(frozen=True)
class CrossValidation:
    """The table of a sweep: ``rows`` by ``K`` then ``reg``; ``scores`` holds every fit (per
    setting its folds in order, then the fit on all data); ``folds`` the held-out
    demonstrations of each fold; ``executor`` what ran it (not compared)."""

    rows: tuple[CrossValidationRow, ...]
    folds: tuple[tuple[int, ...], ...]
    scores: tuple[FoldScore, ...]
    executor: str = field(default="in-process", compare=False)

    @property
    def best_index(self) -> int:
        """The row with the highest mean held-out log-likelihood (the first of equal ones)."""
        return int(np.argmax([row.heldout_loglik for row in self.rows]))

    @property
    def best(self) -> CrossValidationRow:
        return self.rows[self.best_index]

    @property
    def best_k(self) -> int:
        return self.best.n_components

    def column(self, name: str) -> np.ndarray:
        """One column of the rows as an array, e.g. ``column("heldout_loglik")``."""
        return np.array([getattr(row, name) for row in self.rows])

    @property
    def workers(self) -> tuple[str, ...]:
        """The distinct ``"host:pid"`` that ran the fits, sorted."""
        return tuple(sorted({s.worker for s in self.scores}))

    @property
    def warnings(self) -> tuple[str, ...]:
        """Every warning of every fit, with its ``K``, ``reg`` and fold."""
        return tuple(
            f"K = {s.n_components}, reg = {s.reg:g}, "
            f"{'all data' if s.fold == ALL_DATA else f'fold {s.fold}'}: {w}"
            for s in self.scores for w in s.warnings
        )

    def to_dict(self) -> dict:
        """The JSON form: ``{"results": [...], "best": K, "best_reg": reg, "executor": ...}``."""
        keys = ("n_components", "reg", "heldout_loglik", "heldout_loglik_sd", "rmse", "rmse_sd", "bic",
                "n_folds")
        return {
            "results": [{key: getattr(row, key) for key in keys} for row in self.rows],
            "best": self.best_k,
            "best_reg": self.best.reg,
            "folds": [list(fold) for fold in self.folds],
            "executor": self.executor,
            "workers": list(self.workers),
            "warnings": list(self.warnings),
        }


# -- the sweep ------------------------------------------------------------------------------------


def _integers(values: int | Iterable[int], what: str) -> list[int]:
    items = [values] if isinstance(values, int | np.integer) else values
    if isinstance(items, str | bytes) or not isinstance(items, Iterable):
        raise ValueError(f"{what} must be an integer or a sequence of them, got {values!r}")
    items = list(items)
    for k in items:
        if isinstance(k, bool) or not isinstance(k, int | np.integer) or k < 1:
            raise ValueError(f"{what} must be positive integers, got {k!r}")
    if not items:
        raise ValueError(f"{what} is empty; give e.g. range(2, 9)")
    return sorted({int(k) for k in items})


def _regs(reg: float | Iterable[float] | None) -> list[float]:
    if reg is None:
        return [float(TPGMM().reg)]
    items = [reg] if isinstance(reg, int | float | np.integer | np.floating) else reg
    if isinstance(items, str | bytes) or not isinstance(items, Iterable):
        raise ValueError(f"reg must be a number or a sequence of numbers, got {reg!r}")
    values = []
    for r in items:
        if isinstance(r, bool) or not isinstance(r, int | float | np.integer | np.floating) or not (
            np.isfinite(r) and r >= 0
        ):
            raise ValueError(f"reg must be finite numbers >= 0, got {r!r}")
        values.append(float(r))
    if not values:
        raise ValueError("reg is empty; give a number or leave it out")
    return sorted(set(values))


def _check_fit_kwargs(fit_kwargs: dict, k: int, reg: float) -> None:
    """Refuse what ``TPGMM`` would refuse, before any fit is sent anywhere."""
    for name in ("n_components", "reg"):
        if name in fit_kwargs:
            raise ValueError(f"give {name} as cross_validate's own argument, not among the fit settings")
    try:
        TPGMM(n_components=k, reg=reg, **fit_kwargs)._check_params()
    except TypeError as error:
        raise ValueError(f"unknown fit setting: {error}") from None


def _check_training_sets(demos: Sequence[Demonstration], folds, largest_k: int) -> None:
    """Every fold's training set (and all the data) must admit the largest ``K``."""
    for fold, held_out in [*enumerate(folds), (ALL_DATA, ())]:
        keep = [demo.data[:, 0] for m, demo in enumerate(demos) if m not in held_out]
        try:
            check_time_bins(np.concatenate(keep), largest_k)
        except ValueError as error:
            where = "all the demonstrations" if fold == ALL_DATA else (
                f"the training set of fold {fold} (holding out demonstration"
                f"{'s' if len(held_out) > 1 else ''} {', '.join(map(str, held_out))})"
            )
            raise ValueError(f"K = {largest_k} cannot be fitted on {where}: {error}") from None


def _tasks(ks, regs, folds, fit_kwargs) -> list[FoldTask]:
    tasks = []
    for k in ks:
        for reg in regs:
            for fold, held_out in [*enumerate(folds), (ALL_DATA, ())]:
                tasks.append(FoldTask(len(tasks), k, reg, fold, held_out, dict(fit_kwargs)))
    return tasks


def cross_validate(
    demos: Sequence[Demonstration],
    n_components: int | Iterable[int],
    *,
    folds: str | int = "loo",
    reg: float | Iterable[float] | None = None,
    executor: Executor | None = None,
    seed: int = 0,
    progress: ProgressCallback | None = None,
    **fit_kwargs,
) -> CrossValidation:
    """Cross-validate TPGMMs over held-out demonstrations for every ``K`` (and ``reg``).

    Parameters
    ----------
    demos : sequence of Demonstration (at least 2), all with the same frames and dimension
    n_components : K or the K values to compare
    folds : ``"loo"`` (leave one demonstration out) or a number of folds (shuffled by ``seed``)
    reg : a value or the values of ``TPGMM(reg=...)`` to compare (default: TPGMM's)
    executor : None (in this process), any ``concurrent.futures.Executor`` (e.g. a
        ``ProcessPoolExecutor``), or a ``dask.distributed`` ``Client`` / ``Client.get_executor()``;
        the demonstrations are sent to it once (:mod:`workbench.model.channels`)
    seed : seeds the k-fold split (``"loo"`` uses none)
    progress : ``progress(done, total)`` after each fit, in the calling thread
    **fit_kwargs : other ``TPGMM`` settings (``e_step``, ``max_iter``, ``tol``, ``reg_mode``, ...)

    Returns
    -------
    CrossValidation: one row per ``(K, reg)``, ``best`` by held-out log-likelihood.
    """
    demos = list(demos)
    for m, demo in enumerate(demos):
        if not isinstance(demo, Demonstration):
            raise ValueError(f"item {m} is a {type(demo).__name__}, not a Demonstration")
    shapes = {(demo.n_frames, demo.dim) for demo in demos}
    if len(shapes) > 1:
        raise ValueError(f"demonstrations disagree on (frames, dimension): {sorted(shapes)}")
    ks, regs = _integers(n_components, "n_components"), _regs(reg)
    _check_fit_kwargs(fit_kwargs, ks[-1], regs[0])
    fold_list = make_folds(len(demos), folds, seed)
    _check_training_sets(demos, fold_list, ks[-1])
    executor = as_executor(executor)
    tasks = _tasks(ks, regs, fold_list, fit_kwargs)
    data = TrainingData(demos)
    if executor is None:
        scores = _run_here(data, tasks, progress)
    else:
        scores = _run_on(executor, data, tasks, progress)
    per_setting = len(fold_list) + 1
    rows = tuple(_row(scores[i:i + per_setting]) for i in range(0, len(scores), per_setting))
    return CrossValidation(rows, fold_list, tuple(scores), describe_executor(executor))


def _run_here(data: TrainingData, tasks: list[FoldTask], progress: ProgressCallback | None) -> list:
    scores = []
    for task in tasks:
        scores.append(run_task(data, task))
        if progress is not None:
            progress(len(scores), len(tasks))
    return scores


def _cost(task: FoldTask, data: TrainingData) -> int:
    """A fit's rough cost (``K`` times its training points): the largest are sent first, so that
    no long fit starts last and keeps one worker busy alone at the end."""
    held = set(task.held_out)
    return task.n_components * sum(d.n_steps for m, d in enumerate(data.demos) if m not in held)


def _run_on(executor: Executor, data: TrainingData, tasks: list[FoldTask], progress) -> list:
    """Send every task through one channel, the costliest first, no more at once than the
    executor runs (so each free worker takes the next: a dask scheduler would otherwise share out
    tasks of unknown length up front); gather the scores by task index."""
    channel = open_channel(executor, data)
    done: queue.SimpleQueue[int] = queue.SimpleQueue()
    futures = {}
    waiting = iter(sorted(tasks, key=lambda t: (-_cost(t, data), t.index)))

    def submit_next() -> None:
        task = next(waiting, None)
        if task is not None:
            future = channel.submit(run_task, task)
            future.add_done_callback(lambda _f, i=task.index: done.put(i))
            futures[task.index] = future

    try:
        for _ in range(min(channel.parallelism() or len(tasks), len(tasks))):
            submit_next()
        scores: list[FoldScore | None] = [None] * len(tasks)
        for count in range(1, len(tasks) + 1):
            index = done.get()
            scores[index] = futures[index].result()  # a fit's error is raised here
            submit_next()
            if progress is not None:
                progress(count, len(tasks))
        return scores
    finally:
        for future in futures.values():
            future.cancel()
        channel.close()
