"""Fit-time checks that turn a model that cannot be learned into a ``ValueError`` saying why."""

from __future__ import annotations

import numpy as np

from workbench.model.evidence import FramePrior
from workbench.model.gaussian import CovarianceError


def empty_time_bins(distinct_times: np.ndarray, n_components: int) -> int:
    """Number of the equal time intervals of the initialisation (``edges[i] <= t < edges[i+1]``,
    points at ``t_max`` left out) that hold no time stamp; ``distinct_times`` sorted."""
    edges = np.linspace(distinct_times[0], distinct_times[-1], n_components + 1)
    bins = np.searchsorted(edges, distinct_times, side="right") - 1
    counts = np.bincount(bins[bins < n_components], minlength=n_components)
    return int(np.sum(counts == 0))


def check_time_bins(time: np.ndarray, n_components: int, distinct: np.ndarray | None = None) -> None:
    """Raise if ``n_components`` leaves a time bin of the initialisation empty (a component that
    cannot be initialised), naming the largest number of components that works. ``distinct``:
    ``np.unique(time)`` when known."""
    if n_components > time.size:
        raise ValueError(
            f"n_components={n_components} is more than the {time.size} data points; use fewer components"
        )
    distinct = np.unique(time) if distinct is None else distinct
    if distinct.size < 2:
        raise ValueError("all time stamps are equal; the time-based initialisation needs a time range")
    empty = empty_time_bins(distinct, n_components)
    if empty:
        usable = next(k for k in range(n_components - 1, 0, -1) if empty_time_bins(distinct, k) == 0)
        raise ValueError(
            f"n_components={n_components} leaves {empty} of the equal time intervals of the "
            f"initialisation without data (the data has {distinct.size} distinct time stamps); "
            f"the largest usable n_components is {usable}"
        )


def check_spread(prior: FramePrior, reg_mode: str) -> None:
    """``reg_mode="relative"`` scales ``reg`` by the data's spread: it must not be 0."""
    if reg_mode == "absolute":
        return
    spread = np.diagonal(prior.scale, axis1=-2, axis2=-1)
    first = 0 if reg_mode == "relative_time" else 1
    flat = np.argwhere(~(spread[:, first:] > 0.0))
    if flat.size:
        j, k = flat[0]
        raise ValueError(
            f'reg_mode="{reg_mode}" scales reg by the data\'s spread, but the data does not vary along '
            f'local coordinate {k + first} of frame {j}; use reg_mode="absolute"'
        )


# A local covariance whose smallest eigenvalue is below this fraction of its largest is degenerate.
DEGENERATE = 1e-12


def singular_fit_error(
    covariances: np.ndarray, reg_diagonal: np.ndarray, reg_mode: str, n_components: int, iteration: int
) -> CovarianceError:
    """The error for a fit whose local covariances ``(P, K, d, d)`` became singular: which
    component, frame and local coordinate collapsed, and what would help there.

    A component that collapsed in time (all its weight on one time stamp) is helped by fewer
    components or a regularised time; a coordinate left without regularisation by ``reg = 0`` by
    a positive ``reg``; a degenerate spatial direction by a larger ``reg``.
    """
    cov = np.where(np.isfinite(covariances), covariances, 0.0)
    values, vectors = np.linalg.eigh(cov)  # ascending
    ratio = values[..., 0] / np.maximum(np.abs(values[..., -1]), np.finfo(float).tiny)
    j, i = np.unravel_index(int(np.argmin(ratio)), ratio.shape)
    k = int(np.argmax(np.abs(vectors[j, i, :, 0])))
    where = f"at EM iteration {iteration} the local covariance of component {i} in frame {j} is singular"
    if k == 0:
        fewer = max(n_components // 2, 1)
        help_ = (
            f"it has no spread in time (its weight sits on a single time stamp); use fewer "
            f"components (e.g. n_components={fewer}) or "
            + ('a reg > 0' if reg_mode != "relative" else 'reg_mode="relative_time" with reg > 0')
            + ', or reg_mode="relative", which keeps time to one sampling step'
        )
    elif reg_diagonal[j, k] <= 0.0:
        help_ = f"local coordinate {k} has no regularisation (reg = 0); use a reg > 0 (e.g. 1e-4)"
    else:
        help_ = (
            f"the data does not vary along local coordinate {k} there (repeated or collinear points); "
            f"raise reg (now {reg_diagonal[j, k]:.3g} on that coordinate) towards the data's variance "
            'along it, or use reg_mode="relative"'
        )
    return CovarianceError(f"{where}: {help_}")
