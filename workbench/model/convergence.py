"""When EM stops, and whether it converged (notes/MODEL.md, "Convergence").

``"settled"`` (default): the fit has converged at iteration ``k`` when the log-likelihood has
stayed inside a band of width ``tol`` over the last ``SETTLE_WINDOW`` changes,
``max(LL_{k-W..k}) - min(LL_{k-W..k}) < tol``. A single small change is not enough (a turning
point of a slow oscillation has one), and a decrease counts like an increase: the paper's E-step
(eq 3) is not monotone, so a drop means that the fit is still moving, not that it is done.

``"pbdlib"``: pbdlib-matlab's ``EM_tensorGMM`` rule, stop when ``LL_k - LL_{k-1} < tol`` (also on a
drop of any size). It is kept to reproduce pbdlib's runs iteration for iteration; ``converged_``
still reports whether the log-likelihood had settled when it stopped.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from workbench.model.settings import STOPPING_RULES  # noqa: F401 (re-exported)

SETTLE_WINDOW = 5
"""Changes of the log-likelihood that must all lie in one band of width ``tol`` to call it settled."""


def unsettled_spread(history: Sequence[float]) -> float:
    """Width ``max - min`` of the last ``SETTLE_WINDOW + 1`` log-likelihoods (inf when fewer)."""
    if len(history) < SETTLE_WINDOW + 1:
        return float("inf")
    window = np.asarray(history[-(SETTLE_WINDOW + 1):], dtype=float)
    return float(window.max() - window.min())


def is_settled(history: Sequence[float], tol: float) -> bool:
    """Whether the log-likelihood ``history`` (``LL_1..LL_k``) has settled to ``tol``."""
    return unsettled_spread(history) < tol


def should_stop(history: Sequence[float], tol: float, min_iter: int, rule: str) -> bool:
    """Whether EM stops after iteration ``k = len(history)`` (never while ``k <= min_iter``)."""
    k = len(history)
    if k <= max(min_iter, 1):
        return False
    if rule == "pbdlib":
        return history[-1] - history[-2] < tol
    return is_settled(history, tol)


def unsettled_message(history: Sequence[float], tol: float, max_iter: int, min_iter: int, rule: str) -> str:
    """The ``ConvergenceWarning`` text: where EM stopped and how far from settled it was."""
    k = len(history)
    spread = unsettled_spread(history)
    if not np.isfinite(spread):
        far = f"only {k} log-likelihoods, fewer than the {SETTLE_WINDOW + 1} needed to judge"
    else:
        far = (
            f"over its last {SETTLE_WINDOW} iterations the log-likelihood per point moved by "
            f"{spread:.3g}" + (f" ({spread / tol:.3g} x tol)" if tol > 0 else " (tol=0 is never met)")
            + f", the last change {history[-1] - history[-2]:+.3g}"
        )
    if rule == "pbdlib" and k < max_iter:
        where = (
            f"EM stopped by pbdlib's rule (LL_k - LL_(k-1) < tol) at iteration {k} before the "
            f"log-likelihood settled (tol={tol:g})"
        )
        fix = 'use stopping="settled" for a converged fit'
    else:
        where = f"EM did not converge in {max_iter} iterations (tol={tol:g}, min_iter={min_iter})"
        fix = f"raise max_iter (to more than min_iter + {SETTLE_WINDOW}), or raise tol"
    return f"{where}: {far}; {fix}"
