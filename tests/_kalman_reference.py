"""A slow, loop-by-loop Kalman filter and RTS smoother for the memory tests (``fill_gaps``).

Written from the textbook equations on the full state ``s = (p_1..p_D, v_1..v_D)`` with dense
``F = [[I, h I], [0, I]]``, ``Q = q [[h^3/3 I, h^2/2 I], [h^2/2 I, h I]]``, ``H = [I, 0]``: one step at
a time over every step (predict everywhere, update where the frame is seen), then the smoother
backward over every step. Nothing is batched and nothing is shared with the code under test.
"""

from __future__ import annotations

import numpy as np


def _matrices(h: float, q: float, D: int) -> tuple[np.ndarray, np.ndarray]:
    eye = np.eye(D)
    F = np.block([[eye, h * eye], [0 * eye, eye]])
    Q = q * np.block([[h**3 / 3 * eye, h**2 / 2 * eye], [h**2 / 2 * eye, h * eye]])
    return F, Q


def kalman(t, y, seen, q: float, r: float, velocity: float, smooth: bool):
    """Filter (and smooth) one frame: ``t (N,)``, ``y (N, D)``, ``seen (N,)`` bool.

    Starts at the first sighting with ``p = y`` (covariance ``r I``), ``v = 0`` (``velocity I``).
    Returns the position mean ``(N, D)`` and per-axis variance ``(N,)`` at every step from the first
    sighting on (NaN before it).
    """
    N, D = y.shape
    H = np.hstack([np.eye(D), np.zeros((D, D))])
    first = int(np.flatnonzero(seen)[0])
    means, covs, pred_means, pred_covs = {}, {}, {}, {}
    m = np.concatenate([y[first], np.zeros(D)])
    P = np.diag(np.r_[np.full(D, r), np.full(D, velocity)])
    means[first], covs[first] = m, P
    for n in range(first + 1, N):
        F, Q = _matrices(t[n] - t[n - 1], q, D)
        m, P = F @ m, F @ P @ F.T + Q
        pred_means[n], pred_covs[n] = m, P
        if seen[n]:
            S = H @ P @ H.T + r * np.eye(D)
            K = P @ H.T @ np.linalg.pinv(S)
            m = m + K @ (y[n] - H @ m)
            P = (np.eye(2 * D) - K @ H) @ P
        means[n], covs[n] = m, P
    if smooth:
        for n in range(N - 2, first - 1, -1):
            F, _ = _matrices(t[n + 1] - t[n], q, D)
            G = covs[n] @ F.T @ np.linalg.pinv(pred_covs[n + 1])
            means[n] = means[n] + G @ (means[n + 1] - pred_means[n + 1])
            covs[n] = covs[n] + G @ (covs[n + 1] - pred_covs[n + 1]) @ G.T
    mean = np.full((N, D), np.nan)
    variance = np.full(N, np.nan)
    for n in range(first, N):
        mean[n] = means[n][:D]
        variance[n] = covs[n][0, 0]
    return mean, variance


def remembered(t, y, seen, q: float, r: float, velocity: float, online: bool):
    """What ``fill_gaps(motion="constant_velocity", history=None)`` should give for one frame at
    its unseen steps: online the filter; offline the smoother, and before the first sighting the
    filter run on the time-reversed sequence. ``(N, D)`` means and ``(N,)`` variances (NaN where
    nothing is filled)."""
    mean, variance = kalman(t, y, seen, q, r, velocity, smooth=not online)
    if not online:
        back_mean, back_var = kalman(-t[::-1], y[::-1], seen[::-1], q, r, velocity, smooth=False)
        before = np.arange(len(t)) < np.flatnonzero(seen)[0]
        mean[before], variance[before] = back_mean[::-1][before], back_var[::-1][before]
    return mean, variance
