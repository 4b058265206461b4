"""The reproduction's time weights from the frames' evidence (``fusion="frames"``).

Time is never transformed by a frame (``A``'s time row is ``e_0``, ``b_0 = 0``; ``fusion="frames"``
checks it), so the time marginal of component ``i`` is the same quantity in every frame; frame
``j``'s estimate of it comes from the points it saw, and carries their evidence. The time weights
of a step combine the frames' own time responsibilities ``h_{n,i,j}`` by that evidence:

    h_{n,i} = c_{n,i} / sum_k c_{n,k},   c_{n,i} = sum_{j in V_n} tau_ij h_{n,i,j} / sum_{j in V_n} tau_ij,

with ``tau_ij = n_ij s_ij``: the weight ``n_ij`` of the points frame ``j`` saw of component ``i``
times the share ``s_ij`` its Gaussian keeps after the low-evidence widening (the information
the widened Gaussian actually carries). Where every frame has the same ``tau`` for each
component (every frame observed in every demonstration) this is the plain mean over the
available frames, computed as before (bit for bit). notes/MODEL.md gives the reasons.
"""

from __future__ import annotations

import numpy as np


def time_trust(evidence: np.ndarray | None, share: np.ndarray | None) -> np.ndarray | None:
    """``tau (P, K) = n_ij s_ij`` from the point evidence ``(P, K)`` and the share ``(P, K)``
    (floored at the smallest positive float); None when the model does not know its evidence."""
    if evidence is None:
        return None
    trust = np.asarray(evidence, dtype=float)
    if share is not None:
        trust = trust * share
    return np.maximum(trust, np.finfo(float).tiny)


def combined_time_weights(
    h: np.ndarray, available: np.ndarray, trust: np.ndarray | None
) -> tuple[np.ndarray, bool]:
    """The time weights ``(T, K)`` of each step from the frames' own ``h (T, P, K)``, combined
    by the evidence ``trust (P, K)`` over the available frames ``(T, P)`` (module docstring), and
    whether they were pooled by it (then every frame's GMR uses them).

    With no ``trust``, or one equal across the frames for every component, the plain mean over
    the available frames, and False: every frame then saw the same points of each component,
    so its own ``h`` is the same time marginal (up to rounding) and stays as it was."""
    used = available.astype(float)
    if trust is None or np.all(trust == trust[:1]):
        return np.einsum("np,npk->nk", used, h) / used.sum(1, keepdims=True), False
    weight = used[:, :, None] * trust[None]  # (T, P, K)
    pooled = (weight * h).sum(1) / weight.sum(1)
    return pooled / pooled.sum(1, keepdims=True), True
