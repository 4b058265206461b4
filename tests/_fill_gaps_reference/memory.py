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

from dataclasses import dataclass

import numpy as np

from _fill_gaps_reference.memory_kalman import HISTORY, constant_velocity
from _fill_gaps_reference.memory_noise import Noise, noise_levels
from workbench.model.data import Demonstration, TaskParameters, _read_only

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

    Returns
    -------
    The same type as ``x``: ``A`` and ``b`` with the estimated poses where filled, ``available``
    True there, and ``pose_covariance (N, P, d, d)``: ``var * I`` on the position block of each
    filled step (``var`` the estimate's variance per axis, the same on every axis since the noise is
    isotropic), zero where the frame is seen or left unobserved.
    """
    _check_arguments(x, motion, history)
    t = _times(x, times)
    gaps = find_gaps(x.available, online)
    _check_gap_lengths(t, gaps, max_gap)
    positions = x.b[..., 1:]
    noise = noise_levels(
        motion, t, positions, x.available, getattr(x, "data", None),
        process_noise, measurement_noise, velocity_noise,
    )
    if motion == "static":
        mean, variance = static(t, positions, gaps, noise)
    else:
        mean, variance = constant_velocity(
            t, positions, x.available, gaps, noise, history if history is None else int(history)
        )
    return _assemble(x, t, gaps, mean, variance, online)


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
    index = np.arange(N)[:, None]
    before = np.maximum.accumulate(np.where(available, index, -1), axis=0)
    after = np.minimum.accumulate(np.where(available, index, N)[::-1], axis=0)[::-1]
    if online:
        after = np.full_like(after, N)
    fill = ~available & (before >= 0) | ~available & (after < N)
    frame, step = np.nonzero(fill.T)  # frame-major: the steps of a gap are consecutive
    start = np.ones(len(step), dtype=bool)
    start[1:] = (frame[1:] != frame[:-1]) | (step[1:] != step[:-1] + 1)
    return Gaps(
        step=step, frame=frame, before=before[step, frame], after=after[step, frame],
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
    N = len(t)
    n, j, a, c = gaps.step, gaps.frame, gaps.before, gaps.after
    q = noise.process[j]
    has_a, has_c = a >= 0, c < N
    ta, tc, tn = t[np.maximum(a, 0)], t[np.minimum(c, N - 1)], t[n]
    pa, pc = positions[np.maximum(a, 0), j], positions[np.minimum(c, N - 1), j]
    bridge = has_a & has_c
    span = np.where(bridge, tc - ta, 1.0)
    weight = np.where(bridge, (tn - ta) / span, np.where(has_a, 0.0, 1.0))
    mean = pa + weight[:, None] * (pc - pa)
    variance = np.where(
        bridge, q * (tn - ta) * (tc - tn) / span, np.where(has_a, q * (tn - ta), q * (tc - tn))
    )
    return mean, variance


def _assemble(x, t: np.ndarray, gaps: Gaps, mean: np.ndarray, variance: np.ndarray, online: bool):
    """``x`` with the filled poses: ``A`` and the time part of ``b`` from the nearest sighting
    (online: the last), the position part of ``b`` the estimate, ``pose_covariance`` its variance.
    The result is built without the constructor's checks: the sightings' frames passed them, the
    estimates are finite and the covariances positive semi-definite by construction."""
    N, P, d = x.b.shape
    n, j, a, c = gaps.step, gaps.frame, gaps.before, gaps.after
    if online:
        source = a
    else:
        nearer_after = (a < 0) | ((c < N) & (t[np.minimum(c, N - 1)] - t[n] < t[n] - t[np.maximum(a, 0)]))
        source = np.where(nearer_after, c, a)
    b = np.array(x.b)
    b[n, j, 0] = x.b[source, j, 0]
    b[n, j, 1:] = mean
    A = x.A
    if not _one_set_of_frames(A):  # constant frames keep their (broadcast) A
        A = np.array(A)
        A[n, j] = x.A[source, j]
    available = np.array(x.available)
    available[n, j] = True
    pose_covariance = None
    if len(n):
        pose_covariance = np.zeros((N, P, d, d))
        diagonal = np.arange(1, d)
        pose_covariance[n[:, None], j[:, None], diagonal, diagonal] = variance[:, None]
    arrays = [_read_only(array) for array in (A, b, available)]
    arrays.append(None if pose_covariance is None else _read_only(pose_covariance))
    if isinstance(x, Demonstration):
        return Demonstration._validated(x.data, *arrays)
    return TaskParameters._validated(*arrays)


def _one_set_of_frames(A: np.ndarray) -> bool:
    """Whether ``A (N, P, d, d)`` is one set of frames broadcast over every step."""
    return A.shape[0] == 1 or A.strides[0] == 0
