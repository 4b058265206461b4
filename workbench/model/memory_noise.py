"""The noise levels of remembered frames (``memory.fill_gaps``): given, or estimated from the
sightings, with floors so that an unseen frame's uncertainty always grows.

The floors are relative to the scene: ``scale`` is the root-mean-square distance of the seen frame
origins (and of a demonstration's points) from their mean, ``duration`` the time spanned. A floor
lets a frame unseen for the whole duration drift by ``NOISE_FLOOR * scale`` (one standard
deviation): a static frame, whose sightings show no motion at all, is still remembered with an
uncertainty that grows slowly.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

NOISE_FLOOR = 0.05
"""The drift (one sd, in units of the scene's scale) of a frame unseen for the whole duration."""


@dataclass(frozen=True)
class Noise:
    """Per-frame noise levels ``(P,)``: ``process`` (static: diffusion, units^2 / time;
    constant velocity: acceleration spectral density, units^2 / time^3), ``measurement`` (variance
    of a sighting), ``velocity`` (prior variance of the velocity at a frame's first sighting)."""

    process: np.ndarray
    measurement: np.ndarray
    velocity: np.ndarray


def noise_levels(
    motion: str,
    t: np.ndarray,
    positions: np.ndarray,
    available: np.ndarray,
    data: np.ndarray | None,
    process_noise,
    measurement_noise,
    velocity_noise,
) -> Noise:
    """The noise of each frame: the values given (float or ``(P,)``, >= 0), else estimated.

    Defaults (``D`` position axes, sightings at consecutive steps only):
    - static ``q``: the random walk's estimate ``mean |p_{n+1} - p_n|^2 / (D dt)``, at least
      ``(NOISE_FLOOR scale)^2 / duration``;
    - constant velocity ``q`` and ``r``: the method of moments on the second differences ``e`` of
      three consecutive sightings at the median step ``h``: ``E[e_n^2] = 2/3 q h^3 + 6 r`` and
      ``E[e_n e_{n+1}] = 1/6 q h^3 - 4 r``, so ``q h^3 = 3 (4 g0 + 6 g1) / 11`` and
      ``r = (g0 - 2/3 q h^3) / 6``, each clipped at 0; ``q`` at least
      ``3 (NOISE_FLOOR scale)^2 / duration^3`` (an exactly known state drifts ``NOISE_FLOOR
      scale`` over the duration);
    - velocity prior variance: ``mean |(p_{n+1} - p_n) / dt|^2 / D``, at least
      ``(NOISE_FLOOR scale / duration)^2``.
    """
    P = available.shape[1]
    if motion == "static" and (measurement_noise is not None or velocity_noise is not None):
        raise ValueError(
            'measurement_noise and velocity_noise are for motion="constant_velocity"; '
            'motion="static" takes its sightings as exact'
        )
    given = {
        name: _given(value, name, P)
        for name, value in (
            ("process_noise", process_noise),
            ("measurement_noise", measurement_noise),
            ("velocity_noise", velocity_noise),
        )
    }
    wanted = ("process_noise",) if motion == "static" else tuple(given)
    if all(given[name] is not None for name in wanted):  # nothing to estimate
        if motion == "static":
            return Noise(given["process_noise"], np.zeros(P), np.zeros(P))
        return Noise(given["process_noise"], given["measurement_noise"], given["velocity_noise"] ** 2)
    scale, duration = _scale(positions, available, data), max(float(t[-1] - t[0]), 1e-300)
    steps = _consecutive_steps(t, positions, available)
    floor = (NOISE_FLOOR * scale) ** 2
    if motion == "static":
        q = np.maximum(steps.diffusion, floor / duration)
        return Noise(_or(given["process_noise"], q), np.zeros(P), np.zeros(P))
    q, r = _second_difference_moments(t, positions, available)
    q = np.maximum(q, 3.0 * floor / duration**3)
    velocity = np.maximum(steps.squared_speed, floor / duration**2)
    velocity_given = given["velocity_noise"]
    return Noise(
        _or(given["process_noise"], q),
        _or(given["measurement_noise"], r),
        _or(None if velocity_given is None else velocity_given**2, velocity),
    )


def _given(value, name: str, n_frames: int) -> np.ndarray | None:
    """A noise level given as a float or ``(P,)``, checked finite and >= 0; None stays None."""
    if value is None:
        return None
    array = np.asarray(value, dtype=float)
    if array.ndim == 0:
        array = np.full(n_frames, float(array))
    if array.shape != (n_frames,):
        raise ValueError(f"{name} must be a float or one per frame, shape ({n_frames},), got {array.shape}")
    if not np.all(np.isfinite(array)) or np.any(array < 0):
        raise ValueError(f"{name} must be finite and >= 0 (a variance), got {value!r}")
    return array


def _mean_square(x: np.ndarray) -> np.ndarray:
    """``(x ** 2).mean(-1)`` for a short last axis, by columns (numpy reduces a short last axis slowly)."""
    total = x[..., 0] ** 2
    for k in range(1, x.shape[-1]):
        total += x[..., k] ** 2
    return total / x.shape[-1]


def _mean_product(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """``(x * y).mean(-1)`` by columns."""
    total = x[..., 0] * y[..., 0]
    for k in range(1, x.shape[-1]):
        total += x[..., k] * y[..., k]
    return total / x.shape[-1]


def _or(given: np.ndarray | None, estimate: np.ndarray) -> np.ndarray:
    return estimate if given is None else given


def _scale(positions: np.ndarray, available: np.ndarray, data: np.ndarray | None) -> float:
    """The root-mean-square distance of the seen origins (and data points) from their mean; 1 if 0.
    By masked sums over ``(N, P)``, without gathering the seen positions."""
    D = positions.shape[-1]
    weight = available.astype(float)
    count = weight.sum()
    total = np.einsum("np,npd->d", weight, positions)
    square = np.einsum("np,np->", weight, _mean_square(positions)) * D
    if data is not None:
        points = data[:, 1:]
        count, total, square = count + len(points), total + points.sum(0), square + (points**2).sum()
    if count < 2:
        return 1.0
    mean = total / count
    spread = float(np.sqrt(max(square / count - mean @ mean, 0.0)))
    return spread if spread > 1e-12 * (1.0 + float(np.sqrt(mean @ mean))) else 1.0


@dataclass(frozen=True)
class _Steps:
    """Per frame ``(P,)``, means over consecutive sightings (0 where there are none):
    ``squared_speed`` of ``|dp / dt|^2 / D``, ``diffusion`` of ``|dp|^2 / (D dt)``."""

    squared_speed: np.ndarray
    diffusion: np.ndarray


def _consecutive_steps(t: np.ndarray, positions: np.ndarray, available: np.ndarray) -> _Steps:
    both = available[1:] & available[:-1]  # (N - 1, P)
    dt = np.diff(t)[:, None]
    squared_step = _mean_square(np.diff(positions, axis=0))  # (N - 1, P)
    safe = np.maximum(both.sum(0), 1)
    return _Steps(
        squared_speed=np.where(both, squared_step / dt**2, 0.0).sum(0) / safe,
        diffusion=np.where(both, squared_step / dt, 0.0).sum(0) / safe,
    )


def _second_difference_moments(
    t: np.ndarray, positions: np.ndarray, available: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """``q`` and ``r`` per frame ``(P,)`` from the second differences of consecutive sightings
    (0 for a frame with too few of them; the floors then apply)."""
    P = available.shape[1]
    if len(t) < 4:
        return np.zeros(P), np.zeros(P)
    h = float(np.median(np.diff(t)))
    triple = available[2:] & available[1:-1] & available[:-2]  # (N - 2, P)
    second = positions[2:] - 2.0 * positions[1:-1] + positions[:-2]  # (N - 2, P, D)
    square = _mean_square(second)
    lagged = _mean_product(second[1:], second[:-1])
    pair = triple[1:] & triple[:-1]
    g0 = np.where(triple, square, 0.0).sum(0) / np.maximum(triple.sum(0), 1)
    g1 = np.where(pair, lagged, 0.0).sum(0) / np.maximum(pair.sum(0), 1)
    qh3 = np.maximum(3.0 * (4.0 * g0 + 6.0 * g1) / 11.0, 0.0)
    r = np.maximum((g0 - 2.0 / 3.0 * qh3) / 6.0, 0.0)
    enough = pair.sum(0) >= 2
    return np.where(enough, qh3 / h**3, 0.0), np.where(enough, r, 0.0)
