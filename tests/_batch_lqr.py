"""The tracking problem of ``workbench.model.lqr_tracking`` solved as one least-squares problem
over all the controls (the independent solution its tests compare with).

Positions are linear in the initial state and the controls, ``x = S_x z_0 + S_u u``:
``x_t = x_0 + t dt v_0 + dt^2 sum_{s <= t-2} (t - 1 - s) u_s`` (and
``v_t = v_0 + dt sum_{s < t} u_s``), so the cost
``sum_t |L_t^-1 (x_t - mu_t)|^2 + r |u|^2`` (``L_t L_t^T = Sigma_t``) is the squared residual of the
stacked system ``[W S_u; sqrt(r) I] u = [W (mu - S_x z_0); 0]``, solved here by QR. The optimal
first control of the problem started at step ``t`` from state ``z`` is affine in ``z``; its
coefficients are the policy's gains at ``t`` (the principle of optimality).
"""

from __future__ import annotations

import numpy as np
import scipy.linalg


def transfer(n_steps: int, d: int, dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``S_x (T D, 2 D)``, ``S_u (T D, (T-1) D)`` of the positions and ``V_x``, ``V_u`` of the
    velocities, for ``z_0 = [x_0; v_0]`` and ``u = [u_0; ...; u_{T-2}]``."""
    t = np.arange(n_steps)[:, None]
    s = np.arange(n_steps - 1)[None, :]
    sx = np.hstack([np.ones((n_steps, 1)), dt * t])
    su = np.where(s <= t - 2, dt * dt * (t - 1 - s), 0.0)
    vx = np.hstack([np.zeros((n_steps, 1)), np.ones((n_steps, 1))])
    vu = np.where(s <= t - 1, dt, 0.0)
    eye = np.eye(d)
    return tuple(np.kron(m, eye) for m in (sx, su, vx, vu))


def _weighted(cov: np.ndarray, m: np.ndarray, d: int) -> np.ndarray:
    """``blockdiag(L_t^-1) @ m`` for ``m (T D, k)``, block by block."""
    blocks = m.reshape(len(cov), d, -1)
    out = [
        scipy.linalg.solve_triangular(np.linalg.cholesky(c), b, lower=True)
        for c, b in zip(cov, blocks, strict=True)
    ]
    return np.concatenate(out)


def _solve(mean: np.ndarray, cov: np.ndarray, dt: float, r: float):
    """The stacked least squares: ``(u_affine (n_u, 1 + 2D), sx, su, vx, vu)`` where the
    optimal controls from ``z_0`` are ``u_affine @ [1; z_0]``."""
    n_steps, d = mean.shape
    sx, su, vx, vu = transfer(n_steps, d, dt)
    lhs = np.vstack([_weighted(cov, su, d), np.sqrt(r) * np.eye(su.shape[1])])
    rhs = np.vstack([
        _weighted(cov, np.hstack([mean.reshape(-1, 1), -sx]), d),
        np.zeros((su.shape[1], 1 + 2 * d)),
    ])
    q, upper = np.linalg.qr(lhs)
    return scipy.linalg.solve_triangular(upper, q.T @ rhs), sx, su, vx, vu


def batch_optimum(mean: np.ndarray, cov: np.ndarray, dt: float, r: float, x0: np.ndarray, v0: np.ndarray):
    """The optimal ``path (T, D)``, ``velocity (T, D)``, controls ``(T-1, D)`` and the gains at
    step 0 ``(Kp_0, Kv_0, k_0)`` (from the same factorisation)."""
    n_steps, d = mean.shape
    affine, sx, su, vx, vu = _solve(mean, cov, dt, r)
    z0 = np.concatenate([x0, v0])
    u = affine @ np.concatenate([[1.0], z0])
    path = (sx @ z0 + su @ u).reshape(n_steps, d)
    return path, (vx @ z0 + vu @ u).reshape(n_steps, d), u.reshape(-1, d), _first_gains(affine, d)


def _first_gains(affine: np.ndarray, d: int):
    first = affine[:d]
    return -first[:, 1:1 + d], -first[:, 1 + d:], -first[:, 0]


def batch_gains(mean: np.ndarray, cov: np.ndarray, dt: float, r: float, t: int):
    """``(Kp_t, Kv_t, k_t)`` from the problem started at step ``t``: its optimal first control is
    ``u = -Kp x - Kv v - k``."""
    affine, *_ = _solve(mean[t:], cov[t:], dt, r)
    return _first_gains(affine, mean.shape[1])
