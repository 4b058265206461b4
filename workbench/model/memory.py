"""Remembered frames (issue 23): an estimated pose, with an uncertainty, where a frame is not seen.

``fill_gaps`` gives every unobserved step of a frame between (offline) or after (online) its
sightings an estimated pose, marks the frame observed there and returns the covariance of the
estimated origin position as ``pose_covariance (N, P, d, d)`` (zero where the frame is seen). The
model then uses the frame with that uncertainty (``A Sigma A^T + pose_covariance``), so a frame
remembered badly fades out smoothly. Everything is closed form or batched over frames and gaps;
the constant-velocity filter lives in ``memory_kalman.py``, the default noise levels in
``memory_noise.py``.

How a frame moves while it is not seen (``motion``):

- ``"static"``: the origin is a random walk of diffusion ``q`` (``process_noise``, units^2
  per unit time) seen exactly at its sightings. Online (after the last sighting, or with
  ``online=True``) the pose is held, variance ``q (t - t_a)``; offline between sightings
  ``t_a < t < t_c`` it is interpolated linearly, variance ``q (t - t_a)(t_c - t) / (t_c -
  t_a)`` (the Brownian bridge: largest mid-gap); before the first sighting (offline) it is
  held from it, variance ``q (t_c - t)``.
- ``"constant_velocity"``: position and velocity per frame, white acceleration of spectral
  density ``q`` (``process_noise``, units^2 per time^3), sightings with noise variance
  ``r`` (``measurement_noise``). Online: the Kalman filter's prediction from the sightings
  so far; offline: the Rauch-Tung-Striebel smoother over the sightings on both sides (see
  ``memory_kalman.constant_velocity``).

The rotation (``A``) is held from the nearest sighting (online: the last) and never estimated:
the model can carry an uncertain origin as an added covariance in global coordinates, but an
uncertain rotation turns the frame's whole Gaussian, so its global law is not Gaussian and grows
with the distance from the origin; and ``A`` may scale or shear, which has no velocity model.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from workbench.model.data import Demonstration, TaskParameters, _read_only
from workbench.model.memory_kalman import HISTORY, constant_velocity
from workbench.model.memory_noise import Noise, noise_levels

MOTIONS = ("static", "constant_velocity")


@dataclass(frozen=True)
class Gaps:
    """The unobserved steps that get a pose, in frame-major order (frame, then step).

    Attributes
    ----------
    step, frame : (M,) int arrays, the filled ``(n, j)``
    before, after : (M,) int arrays, the last sighting before (``-1``: none) and the first after
        (``N``: none, or online) each filled step
    gap : (M,) int array, the gap of each filled step (a run of consecutive filled steps)
    first : (G,) int array, the first filled step (index into the ``M``) of each gap
    """

    step: np.ndarray
    frame: np.ndarray
    before: np.ndarray
    after: np.ndarray
    gap: np.ndarray
    first: np.ndarray


def fill_gaps(
    x: TaskParameters | Demonstration,
    *,
    motion: str = "static",
    online: bool = False,
    times: np.ndarray | None = None,
    process_noise: float | np.ndarray | None = None,
    measurement_noise: float | np.ndarray | None = None,
    velocity_noise: float | np.ndarray | None = None,
    max_gap: float | None = None,
    history: int | None = HISTORY,
    position_dims: Sequence[int] | None = None,
) -> TaskParameters | Demonstration:
    """Estimated poses where frames are not seen, with the covariance of each estimate.

    Parameters
    ----------
    x : TaskParameters or Demonstration, frames ``A (N, P, d, d)``, ``b (N, P, d)``, ``available``
    motion : ``"static"`` or ``"constant_velocity"``, how a frame moves while it is not seen (the
        module docstring gives both models)
    online : bool, use only the past: a gap is estimated from the sightings before it, and a frame
        not seen yet stays unobserved (nothing is made up). Offline also fills the steps before a
        frame's first sighting. A frame never seen stays unobserved either way. The default noise
        levels are estimated from every sighting in ``x``: give them for a result that is causal
        step by step (a robot run passes only what it has seen so far, so it is causal anyway).
    times : (N,) array, strictly increasing; default the time column of a Demonstration, the step
        index for TaskParameters (then the noise levels are per step)
    process_noise, measurement_noise, velocity_noise : float or (P,) array, >= 0; default estimated
        from the frame's sightings, with floors, as documented in ``memory_noise.noise_levels``.
        ``measurement_noise`` and ``velocity_noise`` (the prior standard deviation of a frame's
        velocity at its first sighting) are for ``"constant_velocity"`` only.
    max_gap : float or None, the longest time a frame may go unseen and be filled (from its last
        sighting to its next one, or to the end / from the start at an edge); a longer gap is a
        ValueError. None: no limit inside the sequence, since the uncertainty already makes a
        long-forgotten frame fade out.
    history : int or None, the sightings on each side of a gap the constant-velocity filter uses
        (None: all of them)
    position_dims : the data dimensions of ``b`` (time is 0) of the frame origin's position
        (default: all but time); only they are estimated and get a variance, the others (a heading
        offset) are held from the nearest sighting, as ``A`` is (no variance in position units).

    Returns
    -------
    The same type as ``x``: ``A`` and ``b`` with the estimated poses where filled, ``available``
    True there, and ``pose_covariance (N, P, d, d)``: ``var * I`` on the position block of each
    filled step (``var`` the estimate's variance per axis, the same on every axis since the noise is
    isotropic), zero where the frame is seen or left unobserved.
    """
    _check_arguments(x, motion, history)
    dims = _position_dims(position_dims, x.b.shape[-1])
    t = _times(x, times)
    gaps = find_gaps(x.available, online)
    _check_gap_lengths(t, gaps, max_gap)
    noises = (process_noise, measurement_noise, velocity_noise)
    mean, variance = _estimate(x, motion, t, gaps, dims, noises, history)
    return _assemble(x, t, gaps, mean, variance, online, dims)


def _estimate(x, motion: str, t: np.ndarray, gaps: Gaps, dims: list[int], noises: tuple,
              history: int | None) -> tuple[np.ndarray, np.ndarray]:
    """The motion model's estimates of the positions ``dims`` at the gaps' steps and their
    variance per axis, with the noise levels given in ``noises`` or estimated."""
    positions = np.ascontiguousarray(x.b[..., dims])  # (N, P, D): a strided view is slow to read
    data = getattr(x, "data", None)  # the points' position columns scale the default noise
    if data is not None and len(dims) < data.shape[1] - 1:
        data = data[:, [0, *dims]]
    noise = noise_levels(motion, t, positions, x.available, data, *noises)
    if motion == "static":
        return static(t, positions, gaps, noise)
    history = history if history is None else int(history)
    return constant_velocity(t, positions, x.available, gaps, noise, history)


def _position_dims(position_dims: Sequence[int] | None, d: int) -> list[int]:
    """The position dimensions, checked: distinct data dimensions ``1 .. d - 1``."""
    if position_dims is None:
        return list(range(1, d))
    dims = [int(k) for k in position_dims]
    whole = all(k == v for k, v in zip(dims, position_dims, strict=True))
    if not dims or len(set(dims)) != len(dims) or not whole:
        raise ValueError(f"position_dims must be distinct whole numbers, got {position_dims!r}")
    if any(not 1 <= k < d for k in dims):
        raise ValueError(
            f"position_dims must be data dimensions 1 .. {d - 1} (0 is time), got {list(position_dims)}"
        )
    return dims


def _check_arguments(x: object, motion: str, history: int | None) -> None:
    if motion not in MOTIONS:
        raise ValueError(f"motion must be one of {MOTIONS}, got {motion!r}")
    if not isinstance(x, TaskParameters | Demonstration):
        raise ValueError(f"fill_gaps takes TaskParameters or a Demonstration, got {type(x).__name__}")
    if history is not None and (int(history) != history or history < 2):
        raise ValueError(f"history must be an integer >= 2 or None (all sightings), got {history!r}")


def _times(x: TaskParameters | Demonstration, times: np.ndarray | None) -> np.ndarray:
    """The time of each step ``(N,)``, checked finite and strictly increasing."""
    if times is None:
        return np.array(x.data[:, 0]) if isinstance(x, Demonstration) else np.arange(x.n_steps, dtype=float)
    t = np.asarray(times, dtype=float)
    if t.shape != (x.n_steps,):
        raise ValueError(f"times must have shape ({x.n_steps},), one per step, got {t.shape}")
    if not np.all(np.isfinite(t)):
        raise ValueError("times must be finite")
    if np.any(np.diff(t) <= 0):
        n = int(np.flatnonzero(np.diff(t) <= 0)[0])
        raise ValueError(f"times must be strictly increasing; step {n + 1} is not after step {n}")
    return t


def find_gaps(available: np.ndarray, online: bool) -> Gaps:
    """The steps to fill ``(n, j)``: unobserved, with a sighting before them (online) or on either
    side (offline). Vectorised: the sightings around every step come from running maxima."""
    N, P = available.shape
    seen = np.ascontiguousarray(available.T)  # (P, N): the running maxima run along the steps
    index = np.arange(N)
    before = np.maximum.accumulate(np.where(seen, index, -1), axis=1)
    if online:
        after = np.full_like(before, N)
    else:
        after = np.minimum.accumulate(np.where(seen, index, N)[:, ::-1], axis=1)[:, ::-1]
    fill = ~seen & ((before >= 0) | (after < N))
    frame, step = np.nonzero(fill)  # frame-major: the steps of a gap are consecutive
    start = np.ones(len(step), dtype=bool)
    start[1:] = (frame[1:] != frame[:-1]) | (step[1:] != step[:-1] + 1)
    return Gaps(
        step=step, frame=frame, before=np.take(before, frame * N + step),
        after=np.take(after, frame * N + step),
        gap=np.cumsum(start) - 1, first=np.flatnonzero(start),
    )


def _check_gap_lengths(t: np.ndarray, gaps: Gaps, max_gap: float | None) -> None:
    """ValueError for a gap longer than ``max_gap`` (a negative or non-finite one too)."""
    if max_gap is None:
        return
    if not np.isfinite(max_gap) or max_gap < 0:
        raise ValueError(f"max_gap must be a finite time >= 0 or None (no limit), got {max_gap!r}")
    if not len(gaps.step):
        return
    N = len(t)
    last = np.r_[gaps.first[1:], len(gaps.step)] - 1
    first_step, last_step = gaps.step[gaps.first], gaps.step[last]
    a, c = gaps.before[gaps.first], gaps.after[gaps.first]
    start = np.where(a >= 0, t[np.maximum(a, 0)], t[first_step])
    stop = np.where(c < N, t[np.minimum(c, N - 1)], t[last_step])
    length = stop - start
    if np.any(length > max_gap):
        g = int(np.argmax(length))
        raise ValueError(
            f"frame {int(gaps.frame[gaps.first[g]])} is not seen for {length[g]:.4g} (steps "
            f"{int(first_step[g])}-{int(last_step[g])}), longer than max_gap = {max_gap:.4g}; "
            "raise max_gap, or leave that frame unobserved there"
        )


def static(t: np.ndarray, positions: np.ndarray, gaps: Gaps, noise: Noise) -> tuple[np.ndarray, np.ndarray]:
    """The random walk seen exactly at its sightings: held pose, or the Brownian bridge offline.

    Returns ``mean (M, D)`` and ``variance (M,)`` of the filled steps' origin positions.
    """
    N, P, D = positions.shape
    n, j, a, c = gaps.step, gaps.frame, gaps.before, gaps.after
    q = np.take(noise.process, j)
    has_a, has_c = a >= 0, c < N
    a0, c0 = np.maximum(a, 0), np.minimum(c, N - 1)
    ta, tc, tn = np.take(t, a0), np.take(t, c0), np.take(t, n)
    flat = positions.reshape(N * P, D)  # row gathers with take: far faster than fancy indexing
    pa, pc = np.take(flat, a0 * P + j, axis=0), np.take(flat, c0 * P + j, axis=0)
    bridge = has_a & has_c
    span = np.where(bridge, tc - ta, 1.0)
    weight = np.where(bridge, (tn - ta) / span, np.where(has_a, 0.0, 1.0))
    mean = pa + weight[:, None] * (pc - pa)
    variance = np.where(
        bridge, q * (tn - ta) * (tc - tn) / span, np.where(has_a, q * (tn - ta), q * (tc - tn))
    )
    return mean, variance


def _assemble(x, t: np.ndarray, gaps: Gaps, mean: np.ndarray, variance: np.ndarray, online: bool,
              dims: list[int]):
    """``x`` with the filled poses: ``A`` and the other parts of ``b`` (time, a heading) from the
    nearest sighting (online: the last), the position part ``dims`` of ``b`` the estimate,
    ``pose_covariance`` its variance.
    The result is built without the constructor's checks: the sightings' frames passed them, the
    estimates are finite and the covariances positive semi-definite by construction. The filled
    entries are written through flat ``(N P, ...)`` views (one index per filled step)."""
    N, P, d = x.b.shape
    n, j, a, c = gaps.step, gaps.frame, gaps.before, gaps.after
    if online:
        source = a
    else:
        tn = np.take(t, n)
        ahead, behind = np.take(t, np.minimum(c, N - 1)) - tn, tn - np.take(t, np.maximum(a, 0))
        nearer_after = (a < 0) | ((c < N) & (ahead < behind))
        source = np.where(nearer_after, c, a)
    row, source_row = n * P + j, source * P + j  # (N, P) flattened
    b = np.array(x.b)  # C order: flat element (n P + j) d + k is b[n, j, k]
    for k in sorted(set(range(d)) - set(dims)):
        b.put(row * d + k, np.take(b.reshape(N * P, d)[:, k], source_row))
    for i, k in enumerate(dims):
        b.put(row * d + k, mean[:, i])
    A = x.A
    if not _one_set_of_frames(A):  # constant frames keep their (broadcast) A
        A = np.array(A)
        A.reshape(N * P, d, d)[row] = np.take(A.reshape(N * P, d, d), source_row, axis=0)
    available = np.array(x.available)
    available.put(row, True)
    pose_covariance = None
    if len(n):
        pose_covariance = np.zeros((N, P, d, d))
        for k in dims:  # the position block's diagonal
            pose_covariance.put(row * d * d + k * (d + 1), variance)
    arrays = [_read_only(array) for array in (A, b, available)]
    arrays.append(None if pose_covariance is None else _read_only(pose_covariance))
    if isinstance(x, Demonstration):
        return Demonstration._validated(x.data, *arrays)
    return TaskParameters._validated(*arrays)


def _one_set_of_frames(A: np.ndarray) -> bool:
    """Whether ``A (N, P, d, d)`` is one set of frames broadcast over every step."""
    return A.shape[0] == 1 or A.strides[0] == 0
