"""Smooth motion primitives for simulated demonstrations: minimum-jerk submovements, smooth noise."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np


def minimum_jerk(tau: np.ndarray) -> np.ndarray:
    """Minimum-jerk position profile ``10 tau^3 - 15 tau^4 + 6 tau^5`` on ``tau`` clipped to [0, 1].

    Parameters
    ----------
    tau : (T,) array
        Normalised time of a rest-to-rest segment.

    Returns
    -------
    (T,) array rising smoothly from 0 to 1 with zero velocity and acceleration at both ends.
    """
    tau = np.clip(np.asarray(tau, dtype=float), 0.0, 1.0)
    return tau**3 * (10.0 + tau * (-15.0 + 6.0 * tau))


def submovements(
    t: np.ndarray, start: Sequence[float] | np.ndarray, moves: Sequence[tuple[float, float, np.ndarray]]
) -> np.ndarray:
    """Superposed minimum-jerk submovements (Flash and Hogan): ``start + sum_k s_k(t) delta_k``.

    Overlapping submovements blend into one smooth, human-like movement without stops.

    Parameters
    ----------
    t : (T,) array
        Times at which to evaluate.
    start : (C,) array
        Value before the first submovement.
    moves : sequence of (t0, t1, delta)
        Each adds ``delta (C,)`` with a minimum-jerk profile between ``t0 < t1``.

    Returns
    -------
    (T, C) array, C2-continuous in time; equal to ``start + sum delta`` after the last ``t1``.
    """
    t = np.asarray(t, dtype=float)
    out = np.tile(np.asarray(start, dtype=float), (len(t), 1))
    for t0, t1, delta in moves:
        if not t1 > t0:
            raise ValueError(f"submovement: need t0 < t1, got ({t0}, {t1})")
        out += minimum_jerk((t - t0) / (t1 - t0))[:, None] * np.asarray(delta, dtype=float)
    return out


def smooth_noise(
    rng: np.random.Generator, n_steps: int, n_channels: int, scale: Sequence[float], width: float
) -> np.ndarray:
    """Low-frequency Gaussian noise: white noise smoothed by a Gaussian kernel, per-channel std ``scale``.

    Parameters
    ----------
    rng : numpy Generator
    n_steps, n_channels : int
    scale : (C,) sequence
        Standard deviation of each channel.
    width : float
        Kernel standard deviation in time steps.

    Returns
    -------
    (n_steps, n_channels) array.
    """
    half = int(np.ceil(4 * width))
    kernel = np.exp(-0.5 * (np.arange(-half, half + 1) / width) ** 2)
    kernel /= np.sqrt(np.sum(kernel**2))  # unit variance after filtering
    white = rng.standard_normal((n_steps + 2 * half, n_channels))
    smooth = np.stack([np.convolve(white[:, c], kernel, mode="valid") for c in range(n_channels)], axis=1)
    return smooth * np.asarray(scale, dtype=float)
