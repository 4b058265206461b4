"""The constant-velocity memory of a frame (``memory.fill_gaps``): a Kalman filter and a
Rauch-Tung-Striebel smoother on each frame's origin, batched over all gaps of all frames.

Model, per frame and per position axis (the noise is isotropic, so one ``2 x 2`` covariance
serves every axis): state ``s = (p, v)``, ``s(t + h) = F(h) s(t) + w``, ``F(h) = [[1, h], [0, 1]]``,
``w ~ N(0, Q(h))``, ``Q(h) = q [[h^3 / 3, h^2 / 2], [h^2 / 2, h]]`` (white acceleration of
spectral density ``q``, exact for any ``h``); a sighting is ``y = p + e``, ``e ~ N(0, r)``. The
filter starts at a frame's first sighting with ``p = y`` (variance ``r``) and ``v = 0`` (variance
``velocity``). Between sightings there is nothing to update, so the filter's prediction over a gap
and the smoother's pass back through it are closed forms per unobserved step: with ``a`` the last
sighting before and ``c`` the first after, ``s_n^- = F(t_n - t_a) s_a``, ``P_n^- = F P_a F^T +
Q(t_n - t_a)`` and, offline, ``G_n = P_n^- F(t_c - t_n)^T (P_c^-)^-1``, ``s_n = s_n^- + G_n
(s_c^s - s_c^-)``, ``P_n = P_n^- + G_n (P_c^s - P_c^-) G_n^T`` (the product of the one-step RTS
gains through a stretch without sightings). Only the sightings around each gap (``history`` on
each side) are filtered step by step, all gaps at once. Before a frame's first sighting (offline)
the same filter runs backward in time from the sightings after the gap (the model is the same
backward, with the velocity reversed).

The filters over the windows use stacked ``2 x 2`` matmuls (their rounding is the reference's:
BLAS fuses multiply-adds, which entry-wise numpy cannot reproduce, and a velocity extrapolated
over a long gap amplifies the last bits); everything per filled step is written out by entries
and gathered with ``np.take`` (row gathers many times faster than fancy indexing).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

HISTORY = 50
"""Sightings filtered on each side of a gap: the filter forgets geometrically, so more change
the estimate by less than the noise (``history=None`` filters all of them)."""


@dataclass(frozen=True)
class Sightings:
    """Every frame's sightings, frame-major: ``t (S,)``, ``offset (P + 1,)`` (frame ``j``'s are
    ``offset[j]:offset[j + 1]``), ``key (S,)`` (``j N + n`` of each, increasing), and the
    positions ``(N P, D)`` they are read from (``take``: row gathers, far faster than fancy
    indexing)."""

    t: np.ndarray
    offset: np.ndarray
    key: np.ndarray
    n_steps: int
    positions: np.ndarray

    @classmethod
    def of(cls, t: np.ndarray, positions: np.ndarray, available: np.ndarray) -> Sightings:
        frame, step = np.nonzero(np.ascontiguousarray(available.T))
        offset = np.r_[0, np.cumsum(available.sum(0))]
        N, P, D = positions.shape
        return cls(np.take(t, step), offset, frame * N + step, N, positions.reshape(N * P, D))

    def y(self, index: np.ndarray) -> np.ndarray:
        """The positions ``(..., D)`` of the sightings ``index (...)``."""
        frame, step = np.divmod(np.take(self.key, index), self.n_steps)
        n_frames = len(self.offset) - 1
        return np.take(self.positions, step * n_frames + frame, axis=0)

    def index(self, frame: np.ndarray, step: np.ndarray) -> np.ndarray:
        """The index among all sightings of the sightings ``(step, frame)``."""
        return np.searchsorted(self.key, frame * self.n_steps + step)

    def window(self, frame: np.ndarray, step: np.ndarray, size: int, backward: bool):
        """``size`` sightings ending at ``(step, frame)`` (forward; padded before the frame's first)
        or starting there, in reverse order (backward; time negated): ``t (G, W)``, ``y (G, W, D)``,
        ``valid (G, W)`` (the valid ones are a suffix)."""
        at = self.index(frame, step)
        shift = np.arange(size) - (size - 1)
        index = at[:, None] - shift[None] if backward else at[:, None] + shift[None]
        valid = index < self.offset[frame + 1][:, None] if backward else index >= self.offset[frame][:, None]
        index = np.clip(index, 0, len(self.t) - 1)
        t = np.take(self.t, index)
        return -t if backward else t, self.y(index), valid

    def following(self, frame: np.ndarray, step: np.ndarray, size: int):
        """``size`` sightings starting at ``(step, frame)``: ``t``, ``y``, ``valid`` (a prefix)."""
        index = self.index(frame, step)[:, None] + np.arange(size)[None]
        valid = index < self.offset[frame + 1][:, None]
        index = np.clip(index, 0, len(self.t) - 1)
        return np.take(self.t, index), self.y(index), valid


def transition(h: np.ndarray) -> np.ndarray:
    """``F(h) (..., 2, 2)``."""
    F = np.zeros((*np.shape(h), 2, 2))
    F[..., 0, 0] = F[..., 1, 1] = 1.0
    F[..., 0, 1] = h
    return F


def process(h: np.ndarray, q: np.ndarray) -> np.ndarray:
    """``Q(h) (..., 2, 2)`` for spectral densities ``q`` broadcast against ``h``."""
    Q = np.empty((*np.broadcast(h, q).shape, 2, 2))
    Q[..., 0, 0] = q * h**3 / 3.0
    Q[..., 0, 1] = Q[..., 1, 0] = q * h**2 / 2.0
    Q[..., 1, 1] = q * h
    return Q


def predict(m: np.ndarray, P: np.ndarray, h: np.ndarray, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``m (..., 2, D)``, ``P (..., 2, 2)`` carried over ``h (...)``."""
    F = transition(h)
    return F @ m, F @ P @ np.swapaxes(F, -1, -2) + process(h, q)


def update(m: np.ndarray, P: np.ndarray, y: np.ndarray, r: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The Kalman update of ``m (G, 2, D)``, ``P (G, 2, 2)`` by a sighting ``y (G, D)`` of variance
    ``r (G,)`` (no change where the prediction and the sighting are both exact)."""
    S = P[:, 0, 0] + r
    gain = np.divide(P[:, :, 0], S[:, None], out=np.zeros_like(P[:, :, 0]), where=S[:, None] > 0)
    m = m + gain[:, :, None] * (y - m[:, 0])[:, None, :]
    P = P - gain[:, :, None] * gain[:, None, :] * S[:, None, None]
    return m, P


def inverse(P: np.ndarray) -> np.ndarray:
    """The (pseudo-)inverse of symmetric positive semi-definite ``P (..., 2, 2)`` in closed form."""
    a, b, c = P[..., 0, 0], P[..., 0, 1], P[..., 1, 1]
    det = a * c - b * b
    trace = a + c
    regular = det > 1e-12 * trace * trace
    scale = np.where(regular, 1.0 / np.where(regular, det, 1.0), 0.0)
    rank_one = ~regular & (trace > 0)
    out = np.empty_like(P)
    out[..., 0, 0], out[..., 1, 1] = c * scale, a * scale
    out[..., 0, 1] = out[..., 1, 0] = -b * scale
    pinv = P / np.where(rank_one, trace * trace, 1.0)[..., None, None]  # lambda u u^T -> u u^T / lambda
    return np.where(rank_one[..., None, None], pinv, out)


def filtered(t: np.ndarray, y: np.ndarray, valid: np.ndarray, q, r, velocity):
    """The filter over windows of sightings ``t (G, W)``, ``y (G, W, D)`` (``valid`` a suffix),
    from each window's first sighting: the state ``m (G, 2, D)``, ``P (G, 2, 2)`` at its last."""
    G, W, D = y.shape
    m, P = np.zeros((G, 2, D)), np.zeros((G, 2, 2))
    started = np.zeros(G, dtype=bool)
    previous = np.zeros(G)
    start_P = np.zeros((G, 2, 2))
    start_P[:, 0, 0], start_P[:, 1, 1] = r, velocity
    for w in range(W):
        ok = valid[:, w]
        mp, Pp = update(*predict(m, P, np.where(started, t[:, w] - previous, 0.0), q), y[:, w], r)
        start_m = np.zeros((G, 2, D))
        start_m[:, 0] = y[:, w]
        first = (ok & ~started)[:, None, None]
        later = (ok & started)[:, None, None]
        m = np.where(first, start_m, np.where(later, mp, m))
        P = np.where(first, start_P, np.where(later, Pp, P))
        started |= ok
        previous = np.where(ok, t[:, w], previous)
    return m, P


def smoothed_after(m, P, t_start, t, y, valid, q, r):
    """From the filtered state ``m, P`` at ``t_start (G,)``, filter the sightings ``t (G, W)``,
    ``y (G, W, D)`` (``valid`` a prefix, never empty) and smooth back to the first of them.

    Returns the predicted ``(m, P)`` at the first sighting and the smoothed one there.
    """
    G, W, D = y.shape
    pred_m, pred_P = np.empty((W, G, 2, D)), np.empty((W, G, 2, 2))
    filt_m, filt_P = np.empty((W, G, 2, D)), np.empty((W, G, 2, 2))
    previous = t_start
    for w in range(W):
        ok = valid[:, w]
        h = np.where(ok, t[:, w] - previous, 0.0)
        pred_m[w], pred_P[w] = predict(m, P, h, q)
        um, uP = update(pred_m[w], pred_P[w], y[:, w], r)
        m = np.where(ok[:, None, None], um, m)
        P = np.where(ok[:, None, None], uP, P)
        filt_m[w], filt_P[w] = m, P
        previous = np.where(ok, t[:, w], previous)
    sm, sP = m, P
    for w in range(W - 2, -1, -1):
        ok = valid[:, w + 1][:, None, None]
        F = transition(np.where(valid[:, w + 1], t[:, w + 1] - t[:, w], 0.0))
        gain = filt_P[w] @ np.swapaxes(F, -1, -2) @ inverse(pred_P[w + 1])
        gm = filt_m[w] + gain @ (sm - pred_m[w + 1])
        gP = filt_P[w] + gain @ (sP - pred_P[w + 1]) @ np.swapaxes(gain, -1, -2)
        sm, sP = np.where(ok, gm, filt_m[w]), np.where(ok, gP, filt_P[w])
    return (pred_m[0], pred_P[0]), (sm, sP)


def constant_velocity(t, positions, available, gaps, noise, history: int | None):
    """The filled steps' origin positions under constant velocity: ``mean (M, D)``, ``variance (M,)``.

    Online (or after a frame's last sighting) the filter's prediction from the last sighting ``a``;
    between sightings (offline) the smoother; before the first (offline) the filter run backward
    from the first sighting ``c``. The per-step algebra is written out by entries (the position
    row is all that is returned), since stacked ``2 x 2`` matmuls are slow in numpy.
    """
    N, D = len(t), positions.shape[-1]
    seen = Sightings.of(t, positions, available)
    size = int(np.max(np.diff(seen.offset))) if history is None else history
    frame, a, c = gaps.frame[gaps.first], gaps.before[gaps.first], gaps.after[gaps.first]
    q, r, velocity = noise.process[frame], noise.measurement[frame], noise.velocity[frame]
    backward = a < 0
    anchor = np.where(backward, c, a)
    m, P = np.empty((len(frame), 2, D)), np.empty((len(frame), 2, 2))
    for side in (False, True):
        pick = backward == side
        if pick.any():
            wt, wy, ok = seen.window(frame[pick], anchor[pick], size, side)
            m[pick], P[pick] = filtered(wt, wy, ok, q[pick], r[pick], velocity[pick])
    g = gaps.gap
    h = np.abs(np.take(t, gaps.step) - np.take(t, np.take(anchor, g)))
    p00, p01, p11, qg = (np.take(x, g) for x in (P[:, 0, 0], P[:, 0, 1], P[:, 1, 1], q))
    mean = np.take(m[:, 0], g, axis=0) + h[:, None] * np.take(m[:, 1], g, axis=0)  # F(h) m, position row
    row = (p00 + 2.0 * h * p01 + h * h * p11 + qg * h**3 / 3.0, p01 + h * p11 + qg * h * h / 2.0)
    variance = row[0]
    both = (a >= 0) & (c < N)
    if both.any():
        _smooth_through(mean, variance, row, gaps, seen, (m, P), both, size, t, q, r)
    return mean, np.maximum(variance, 0.0)


def _smooth_through(mean, variance, row, gaps, seen, filtered_state, both, size, t, q, r) -> None:
    """Offline, the gaps with sightings on both sides: ``mean`` and ``variance`` of their steps
    (in place) moved by the smoother, ``G_n (s_c^s - s_c^-)`` and ``G_n (P_c^s - P_c^-) G_n^T``."""
    m, P = filtered_state
    frame, a, c = gaps.frame[gaps.first], gaps.before[gaps.first], gaps.after[gaps.first]
    ft, fy, ok = seen.following(frame[both], c[both], size)
    (pm, pP), (sm, sP) = smoothed_after(m[both], P[both], t[a[both]], ft, fy, ok, q[both], r[both])
    index = np.full(len(frame), -1)
    index[both] = np.arange(int(both.sum()))
    at = np.flatnonzero(np.take(index, gaps.gap) >= 0)
    k = np.take(index, np.take(gaps.gap, at))
    s = np.take(t, np.take(c, np.take(gaps.gap, at))) - np.take(t, np.take(gaps.step, at))
    # row 0 of P_n^- F(s)^T, then the gain's row 0: that times (P_c^-)^-1
    left = (np.take(row[0], at) + s * np.take(row[1], at), np.take(row[1], at))
    inv = inverse(pP)
    i00, i10, i01, i11 = (np.take(inv[:, u, v], k) for u, v in ((0, 0), (1, 0), (0, 1), (1, 1)))
    gain = (left[0] * i00 + left[1] * i10, left[0] * i01 + left[1] * i11)
    dm, dP = sm - pm, sP - pP  # per gap, then gathered: the same differences
    d00, d01, d11 = (np.take(dP[:, u, v], k) for u, v in ((0, 0), (0, 1), (1, 1)))
    for axis in range(mean.shape[1]):  # mean[at] += gain dm, by flat gathers and puts
        flat = at * mean.shape[1] + axis
        moved = gain[0] * np.take(dm[:, 0, axis], k) + gain[1] * np.take(dm[:, 1, axis], k)
        mean.put(flat, np.take(mean, flat) + moved)
    variance.put(at, np.take(variance, at) + (
        gain[0] ** 2 * d00 + 2.0 * gain[0] * gain[1] * d01 + gain[1] ** 2 * d11
    ))
