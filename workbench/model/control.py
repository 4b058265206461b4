"""Controllers that track a reproduction: the finite-horizon LQR whose state cost is the GMR
precision (minimal intervention control), and the critically damped spring-damper.

Both act on the discrete double integrator of unit mass, one control step ``dt``:
``x_{t+1} = x_t + dt v_t``, ``v_{t+1} = v_t + dt u_t``, with the policy
``u_t = -Kp_t x_t - Kv_t v_t - k_t``. The spring-damper is the constant policy
``Kp = omega^2 I``, ``Kv = 2 omega I`` around its command (integrated exactly over a step by
:func:`spring_damper_step`); the LQR's gains follow the reproduction's precision, so the robot is
stiff where the demonstrations agree and compliant where they vary. The derivation is in
``notes/MODEL.md`` ("Minimal-intervention tracking").
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.linalg import blas, lapack, solve_discrete_are

from workbench.model.gaussian import cholesky

__all__ = [
    "CONTROLLERS",
    "DEFAULT_CONTROL_COST",
    "DEFAULT_OMEGA",
    "Tracking",
    "lqr_stiffness",
    "lqr_tracking",
    "policy_step",
    "spring_damper_gains",
    "spring_damper_step",
    "stationary_gains",
    "step_response",
]

CONTROLLERS = ("lqr", "spring_damper")
DEFAULT_CONTROL_COST = 1e-2
"""``r`` of the LQR's control cost ``r |u|^2`` (the state cost is the GMR precision)."""
DEFAULT_OMEGA = 30.0
"""Natural frequency of the tracking spring-damper (rad/s): settles in ~0.2 s, follows a
reference moving at ``u`` about ``2 u / omega`` behind (1 cm at 0.15 m/s)."""


@dataclass(frozen=True)
class Tracking:
    """The optimal tracking of a reproduction (:func:`lqr_tracking`).

    Attributes
    ----------
    path : (T, D) array, the positions ``x_0 .. x_{T-1}``
    velocity : (T, D) array, ``v_0 .. v_{T-1}``
    stiffness : (T-1, D, D) array, ``Kp_t``;  damping : (T-1, D, D) array, ``Kv_t``
    feedforward : (T-1, D) array, ``k_t`` of the policy ``u_t = -Kp_t x_t - Kv_t v_t - k_t``
    dt : float, the control step;  control_cost : float, ``r``
    """

    path: np.ndarray
    velocity: np.ndarray
    stiffness: np.ndarray
    damping: np.ndarray
    feedforward: np.ndarray
    dt: float
    control_cost: float

    @property
    def control(self) -> np.ndarray:
        """``u_t (T-1, D)`` along the path."""
        return -(
            np.einsum("tde,te->td", self.stiffness, self.path[:-1])
            + np.einsum("tde,te->td", self.damping, self.velocity[:-1])
            + self.feedforward
        )

    def gains(self, t: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(Kp_t, Kv_t, k_t)`` of step ``t`` (``0 <= t < T-1``)."""
        return self.stiffness[t], self.damping[t], self.feedforward[t]


def _positive(value: Any, what: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float | np.integer | np.floating):
        raise ValueError(f"{what} must be a positive number, got {value!r}")
    value = float(value)
    if not (math.isfinite(value) and value > 0.0):
        raise ValueError(f"{what} must be a finite positive number, got {value!r}")
    return value


def _state(value: Any, default: np.ndarray, what: str) -> np.ndarray:
    if value is None:
        return default.copy()
    array = np.asarray(value, dtype=float)
    if array.shape != default.shape or not np.all(np.isfinite(array)):
        raise ValueError(
            f"{what} must be {default.shape[0]} finite numbers (one per output), got {value!r}"
        )
    return array.copy()


def _moments(reproduction: Any) -> tuple[np.ndarray, np.ndarray]:
    """The reproduction's ``mean (T, D)`` and ``covariance (T, D, D)``, checked."""
    mean = np.asarray(reproduction.mean, dtype=float)
    cov = np.asarray(reproduction.covariance, dtype=float)
    if mean.ndim != 2 or len(mean) < 1 or cov.shape != mean.shape + mean.shape[-1:]:
        raise ValueError(
            f"the reproduction must have a mean (T, D) and a covariance (T, D, D) with T >= 1; "
            f"got {mean.shape} and {cov.shape}"
        )
    if not (np.all(np.isfinite(mean)) and np.all(np.isfinite(cov))):
        raise ValueError("the reproduction is not finite; reproduce it again with the frames in range")
    return mean, cov


def stage_costs(mean: np.ndarray, covariance: np.ndarray) -> np.ndarray:
    """``(T, D+1, D+1)``: ``Y^T Y`` with ``Y = L^-1 [I | -mu]``, ``L L^T = Sigma``, so that
    ``[x; 1]^T (Y^T Y) [x; 1] = (x - mu)^T Sigma^-1 (x - mu)`` (a triangular solve per step, no
    inverse; positive semidefinite by construction)."""
    n_steps, d = mean.shape
    chol = cholesky(covariance, "reproduction covariance")
    rhs = np.concatenate([np.broadcast_to(np.eye(d), (n_steps, d, d)), -mean[..., None]], axis=-1)
    y = np.linalg.solve(chol, rhs)
    return np.swapaxes(y, -1, -2) @ y


def _augmented(stage: np.ndarray, d: int) -> np.ndarray:
    """Stage costs ``(T, D+1, D+1)`` on ``[x; 1]`` placed on the state ``[x; v; 1]``."""
    n = 2 * d + 1
    out = np.zeros((len(stage), n, n))
    keep = np.r_[0:d, 2 * d]
    out[:, keep[:, None], keep[None, :]] = stage
    return out


def _riccati(stage: np.ndarray, d: int, dt: float, r: float) -> np.ndarray:
    """Backward Riccati recursion on the augmented state ``z = [x; v; 1]``: the gains
    ``(T-1, D, 2D+1)`` ``[Kp | Kv | k]`` with ``u_t = -gains_t z_t``.

    ``P_{T-1} = Q_{T-1}``; with ``M = P A`` and its velocity rows ``G = M_v = B^T P A / dt``,
    ``H = P_vv + (r / dt^2) I`` and ``X = H^-1 G`` (a Cholesky factorisation and solve, LAPACK
    ``dposv``): ``K_t = X / dt`` and ``P_t = Q_t + A^T M - G^T X``. Each step is five BLAS/LAPACK
    calls on ``(2D+1)``-square Fortran-ordered matrices (at these sizes the cost per call is the
    Python overhead, so the algebra is arranged for the fewest calls, into preallocated buffers).
    """
    n_steps, n = len(stage), 2 * d + 1
    a = np.asfortranarray(np.eye(n))
    a[:d, d:2 * d] = dt * np.eye(d)
    v = slice(d, 2 * d)
    r_eye = (r / (dt * dt)) * np.eye(d)
    stages = np.asfortranarray(np.moveaxis(stage, 0, -1))  # (n, n, T): each step F-contiguous
    solved = np.empty((max(n_steps - 1, 0), d, n))
    hessian = np.empty((d, d), order="F")
    dgemm, dposv = blas.dgemm, lapack.dposv
    p = stages[:, :, -1].copy(order="F")
    for t in range(n_steps - 2, -1, -1):
        m = dgemm(1.0, p, a)
        g = m[v]
        np.add(p[v, v], r_eye, out=hessian)
        _, x, info = dposv(hessian, g, overwrite_a=1)
        if info != 0:
            raise ValueError(
                f"the LQR's control Hessian at step {t} is not positive definite (info {info}); "
                "raise control_cost"
            )
        p = dgemm(1.0, a, m, 1.0, stages[:, :, t], trans_a=1)
        p = dgemm(-1.0, g, x, 1.0, p, trans_a=1, overwrite_c=1)
        solved[t] = x
    return solved / dt


def _rollout(gains: np.ndarray, x0: np.ndarray, v0: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Positions and velocities ``(T, D)`` under the policy from ``(x0, v0)``: the closed loops
    ``z_{t+1} = (A - B [Kp | Kv | k]_t) z_t`` on ``z = [x; v; 1]``, formed at once, then applied
    in turn (one small matrix-vector product per step)."""
    n_steps, d = len(gains) + 1, len(x0)
    closed = np.broadcast_to(np.eye(2 * d + 1), (n_steps - 1, 2 * d + 1, 2 * d + 1)).copy()
    closed[:, :d, d:2 * d] += dt * np.eye(d)
    closed[:, d:2 * d] -= dt * gains
    z = np.empty((n_steps, 2 * d + 1))
    z[0, :d], z[0, d:2 * d], z[0, 2 * d] = x0, v0, 1.0
    for t in range(n_steps - 1):
        np.matmul(closed[t], z[t], out=z[t + 1])
    return z[:, :d].copy(), z[:, d:2 * d].copy()


def lqr_tracking(
    reproduction: Any,
    *,
    dt: float,
    control_cost: float = DEFAULT_CONTROL_COST,
    start: np.ndarray | None = None,
    velocity: np.ndarray | None = None,
) -> Tracking:
    """Track a reproduction with the finite-horizon LQR whose state cost is its precision.

    Minimises ``sum_{t=0}^{T-1} (x_t - mu_t)^T Sigma_t^-1 (x_t - mu_t) + sum_{t=0}^{T-2} r |u_t|^2``
    over the discrete double integrator ``x_{t+1} = x_t + dt v_t``, ``v_{t+1} = v_t + dt u_t``
    from ``x_0 = start``, ``v_0 = velocity``, by the backward Riccati recursion (see
    ``notes/MODEL.md``).

    Parameters
    ----------
    reproduction : anything with ``mean (T, D)`` and ``covariance (T, D, D)`` (a
        :class:`~workbench.model.Reproduction`)
    dt : control step (> 0)
    control_cost : ``r`` (> 0)
    start : (D,) initial position (default ``mu_0``)
    velocity : (D,) initial velocity (default 0)

    Returns
    -------
    Tracking
    """
    dt = _positive(dt, "dt")
    r = _positive(control_cost, "control_cost")
    mean, cov = _moments(reproduction)
    d = mean.shape[1]
    x0 = _state(start, mean[0], "start")
    v0 = _state(velocity, np.zeros(d), "velocity")
    gains = _riccati(_augmented(stage_costs(mean, cov), d), d, dt, r)
    path, vel = _rollout(gains, x0, v0, dt)
    return Tracking(
        path=path, velocity=vel, stiffness=gains[:, :, :d].copy(), damping=gains[:, :, d:2 * d].copy(),
        feedforward=gains[:, :, 2 * d].copy(), dt=dt, control_cost=r,
    )


def lqr_stiffness(reproduction: Any, *, dt: float, control_cost: float = DEFAULT_CONTROL_COST) -> np.ndarray:
    """``Kp_t (T-1, D, D)``, the stiffness of :func:`lqr_tracking` (the same recursion, without
    the rollout of the path: what a plot of the stiffness along the movement needs)."""
    dt = _positive(dt, "dt")
    r = _positive(control_cost, "control_cost")
    mean, cov = _moments(reproduction)
    d = mean.shape[1]
    return _riccati(_augmented(stage_costs(mean, cov), d), d, dt, r)[:, :, :d].copy()


def stationary_gains(covariance: np.ndarray, dt: float, control_cost: float) -> tuple[np.ndarray, np.ndarray]:
    """``(Kp, Kv)`` ``(D, D)`` that hold a point with the cost of one step held for ever: the
    infinite-horizon regulator of ``(x - c)^T Sigma^-1 (x - c) + r |u|^2`` (the discrete algebraic
    Riccati equation), the limit of the finite-horizon gains far from the horizon's end. Its closed
    loop is stable (the position is seen through the cost)."""
    dt = _positive(dt, "dt")
    r = _positive(control_cost, "control_cost")
    cov = np.asarray(covariance, dtype=float)
    d = cov.shape[-1]
    stage = stage_costs(np.zeros((1, d)), cov[None])[0][:d, :d]
    a = np.block([[np.eye(d), dt * np.eye(d)], [np.zeros((d, d)), np.eye(d)]])
    b = np.vstack([np.zeros((d, d)), dt * np.eye(d)])
    q = np.zeros((2 * d, 2 * d))
    q[:d, :d] = stage
    p = solve_discrete_are(a, b, q, r * np.eye(d))
    h = r * np.eye(d) + b.T @ p @ b
    k = np.linalg.solve(h, b.T @ p @ a)
    return k[:, :d], k[:, d:]


def policy_step(
    position: np.ndarray, velocity: np.ndarray, stiffness: np.ndarray, damping: np.ndarray,
    feedforward: np.ndarray, dt: float,
) -> tuple[np.ndarray, np.ndarray]:
    """One step of the double integrator under ``u = -Kp x - Kv v - k``: ``(x', v')`` ``(D,)``."""
    u = -(stiffness @ position + damping @ velocity + feedforward)
    return position + dt * velocity, velocity + dt * u


def step_response(tau: np.ndarray, omega: float) -> np.ndarray:
    """``g(tau) = (1 + omega tau) exp(-omega tau)``: the tracking error left ``tau`` after a unit
    jump of the command (critically damped, from rest), ``(...)`` like ``tau``."""
    tau = np.asarray(tau, dtype=float)
    return (1.0 + omega * tau) * np.exp(-omega * tau)


def spring_damper_step(
    position: np.ndarray, velocity: np.ndarray, command: np.ndarray, omega: float, dt: float
) -> tuple[np.ndarray, np.ndarray]:
    """Exact solution of ``x'' = omega^2 (c - x) - 2 omega x'`` over ``dt`` with the command ``c``
    held: ``(x', v')`` ``(D,)`` (any ``dt`` is stable, nothing overshoots a step)."""
    error = position - command
    decay = math.exp(-omega * dt)
    rate = velocity + omega * error
    return command + (error + rate * dt) * decay, (velocity - omega * rate * dt) * decay


def spring_damper_gains(omega: float, n_outputs: int) -> tuple[np.ndarray, np.ndarray]:
    """``(Kp, Kv) = (omega^2 I, 2 omega I)`` ``(D, D)``: the spring-damper as gains."""
    eye = np.eye(n_outputs)
    return omega * omega * eye, 2.0 * omega * eye
