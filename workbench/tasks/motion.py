"""Smooth motion primitives for simulated demonstrations: minimum-jerk keyframes and smooth noise."""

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


def keyframe_trajectory(
    t: np.ndarray, times: Sequence[float], values: Sequence[float] | np.ndarray
) -> np.ndarray:
    """Rest-to-rest minimum-jerk segments through keyframes, constant before the first and after the last.

    Parameters
    ----------
    t : (T,) array
        Times at which to evaluate.
    times : (K,) increasing sequence
        Keyframe times.
    values : (K,) or (K, C) array
        Keyframe values (``C`` channels).

    Returns
    -------
    (T,) or (T, C) array, C2-continuous in time.
    """
    t = np.asarray(t, dtype=float)
    times = np.asarray(times, dtype=float)
    values = np.asarray(values, dtype=float)
    if times.ndim != 1 or len(times) < 1 or values.shape[0] != len(times):
        raise ValueError(f"keyframes: {len(times)} times but values of shape {values.shape}")
    if np.any(np.diff(times) < 0):
        raise ValueError("keyframes: times must be non-decreasing")
    flat = values.reshape(len(times), -1)
    out = np.repeat(flat[:1], len(t), axis=0)
    for k in range(len(times) - 1):
        t0, t1 = times[k], times[k + 1]
        if t1 <= t0:
            continue
        s = minimum_jerk((t - t0) / (t1 - t0))[:, None]
        inside = t >= t0
        out[inside] = (flat[k] + s * (flat[k + 1] - flat[k]))[inside]
    return out.reshape((len(t), *values.shape[1:]))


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
