"""Model selection by BIC, as for a GMM (the paper, section II)."""

from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass

import numpy as np

from workbench.model.data import Demonstration


@dataclass(frozen=True)
class ModelSelection:
    """BIC of each fitted ``K``; ``best_k`` minimises it."""

    k: list[int]
    bic: list[float]
    models: list  # the fitted TPGMM of each K

    @property
    def best_index(self) -> int:
        return int(np.argmin(self.bic))

    @property
    def best_k(self) -> int:
        return self.k[self.best_index]

    @property
    def best_model(self):
        return self.models[self.best_index]


def select_n_components(
    demos: Sequence[Demonstration],
    k_range: Iterable[int],
    progress: Callable[[int, float], None] | None = None,
    fit_progress: Callable[[int, int, float], None] | None = None,
    **tpgmm_kwargs,
) -> ModelSelection:
    """Fit a TPGMM for each ``K`` in ``k_range`` and report its BIC on the training data.

    ``progress(k, bic)`` is called after each fit and ``fit_progress(k, iteration,
    log_likelihood)`` after each EM iteration of each fit (see ``TPGMM.fit``), for a progress
    display.
    """
    from workbench.model.tpgmm import TPGMM

    ks = sorted({int(k) for k in k_range})
    if not ks:
        raise ValueError("k_range is empty; give at least one number of components, e.g. range(2, 10)")
    if ks[0] < 1:
        raise ValueError(f"numbers of components must be >= 1, got {ks[0]}")
    models, bics = [], []
    for k in ks:
        report = None
        if fit_progress is not None:

            def report(iteration: int, log_likelihood: float, k: int = k) -> None:
                fit_progress(k, iteration, log_likelihood)

        model = TPGMM(n_components=k, **tpgmm_kwargs).fit(demos, progress=report)
        models.append(model)
        bics.append(model.bic(demos))
        if progress is not None:
            progress(k, bics[-1])
    return ModelSelection(ks, bics, models)
