"""Gaussian conditioning on any subset of coordinates, and mixing of conditioned components (GMR).

Conditioning goes through the Cholesky factor of the covariance with the input coordinates first:
with ``L = chol(Sigma[in + out, in + out])`` the conditional covariance is ``L_oo L_oo^T``, positive
definite by construction (no Schur complement ``Sigma_oo - Sigma_oi Sigma_ii^-1 Sigma_io`` used
unchecked: it cancels when the output is almost a function of the input). A long stack conditioned
on time alone forms that complement as the factorisation's first step does, ``Sigma_oo - L_o0
L_o0^T``, and checks it positive definite in one entry-major factorisation of the whole stack
(what LAPACK checks, without its per-matrix cost); the values agree to rounding.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from workbench.model.batched import ENTRY_MAJOR_BATCH, cholesky_entries, spd_logdets
from workbench.model.gaussian import (
    LOG_2PI,
    CovarianceError,
    cholesky,
    normalize_rows,
    not_positive_definite,
)


@dataclass(frozen=True)
class Split:
    """Input and output coordinates of a regression on ``d``-dimensional points."""

    inputs: tuple[int, ...]
    outputs: tuple[int, ...]

    @classmethod
    def of(cls, input_dims, d: int) -> Split:
        """Validate ``input_dims`` (distinct coordinates in ``0..d-1``, at least one left out);
        a tuple's split is kept (a drag asks for the same one at every step)."""
        if type(input_dims) is tuple:
            try:
                return _kept_split(input_dims, d)
            except TypeError:  # an unhashable entry: validated below, with its message
                pass
        return cls._validated(input_dims, d)

    @classmethod
    def _validated(cls, input_dims, d: int) -> Split:
        try:
            inputs = tuple(int(k) for k in np.atleast_1d(np.asarray(input_dims)))
        except (TypeError, ValueError):
            raise ValueError(
                f"input_dims must be a sequence of coordinate indices, got {input_dims!r}"
            ) from None
        if not inputs or len(set(inputs)) != len(inputs) or not all(0 <= k < d for k in inputs):
            raise ValueError(
                f"input_dims must be distinct coordinates in 0..{d - 1}, got {input_dims!r}"
            )
        outputs = tuple(k for k in range(d) if k not in inputs)
        if not outputs:
            raise ValueError(f"input_dims={input_dims!r} leaves no output coordinate; condition on fewer")
        return cls(inputs, outputs)

    @property
    def order(self) -> list[int]:
        return [*self.inputs, *self.outputs]


@lru_cache(maxsize=64)
def _kept_split(input_dims: tuple, d: int) -> Split:
    return Split._validated(input_dims, d)


@dataclass(frozen=True)
class Conditioner:
    """Stacked Gaussians prepared for conditioning on their input coordinates.

    Attributes
    ----------
    mean_in : (..., I) array;  mean_out : (..., D) array
    chol_in : (..., I, I) array, ``L_ii``;  gain : (..., D, I) array, ``L_oi``
    cond_cov : (..., D, D) array, ``L_oo L_oo^T`` (independent of the input value)
    logdet_in : (...) array, ``log |Sigma_ii|``
    """

    mean_in: np.ndarray
    mean_out: np.ndarray
    chol_in: np.ndarray
    gain: np.ndarray
    cond_cov: np.ndarray
    logdet_in: np.ndarray

    @classmethod
    def of(cls, mean: np.ndarray, cov: np.ndarray, split: Split, what: str) -> Conditioner:
        order = split.order
        n_in = len(split.inputs)
        long = cov.ndim > 2 and cov[..., 0, 0].size >= ENTRY_MAJOR_BATCH
        if split.inputs == (0,) and long and np.all(np.isfinite(cov)):  # NaN: as LAPACK has it
            return cls._on_time(mean, cov, what)
        if order == list(range(len(order))):  # inputs first already (e.g. time): no reordering
            chol = cholesky(cov, what)
            mean_in, mean_out = mean[..., :n_in], mean[..., n_in:]
        else:
            chol = cholesky(cov[..., order, :][..., :, order], what)
            mean_in, mean_out = mean[..., list(split.inputs)], mean[..., list(split.outputs)]
        chol_in = chol[..., :n_in, :n_in]
        out = chol[..., n_in:, n_in:]
        logdet_in = 2.0 * np.log(np.diagonal(chol_in, axis1=-2, axis2=-1)).sum(-1)
        return cls(
            mean_in, mean_out, chol_in, chol[..., n_in:, :n_in], out @ np.swapaxes(out, -1, -2),
            logdet_in,
        )

    @classmethod
    def _on_time(cls, mean: np.ndarray, cov: np.ndarray, what: str) -> Conditioner:
        """:meth:`of` for a long stack conditioned on coordinate 0 (time), without a LAPACK call
        per matrix: the Cholesky factor's first column is ``Sigma_o0 / sqrt(Sigma_00)``, and
        ``L_oo L_oo^T`` is the Schur complement ``Sigma_oo - L_o0 L_o0^T`` that the factorisation
        forms (and checks positive definite) before factorising it. Here it is formed the same
        way and checked by one entry-major factorisation of the whole stack (the same error)."""
        variance = cov[..., 0, 0]
        if not np.all(variance > 0.0):
            raise not_positive_definite(what)
        chol_in = np.sqrt(variance)[..., None, None]
        gain = cov[..., 1:, :1] / chol_in
        cond_cov = cov[..., 1:, 1:] - gain * np.swapaxes(gain, -1, -2)
        cholesky_entries(np.ascontiguousarray(np.moveaxis(cond_cov, (-2, -1), (0, 1))), what)
        return cls(mean[..., :1], mean[..., 1:], chol_in, gain, cond_cov, np.log(variance))

    def take(self, index: np.ndarray) -> Conditioner:
        """The Gaussians of ``index`` along the first axis (e.g. a group per time step)."""
        return Conditioner(*(getattr(self, f)[index] for f in self.__dataclass_fields__))

    def whiten(self, x: np.ndarray) -> np.ndarray:
        """``L_ii^-1 (x - mean_in)``; ``x`` broadcasts against ``mean_in``."""
        residual = x - self.mean_in
        if residual.shape[-1] == 1:
            return residual / self.chol_in[..., 0]
        chol = np.broadcast_to(self.chol_in, (*residual.shape, residual.shape[-1]))
        return np.linalg.solve(chol, residual[..., None])[..., 0]

    def log_marginal(self, x: np.ndarray) -> np.ndarray:
        """``log N(x | mean_in, Sigma_ii)``."""
        z = self.whiten(x)
        return -0.5 * ((z * z).sum(-1) + self.logdet_in + z.shape[-1] * LOG_2PI)

    def mean(self, x: np.ndarray) -> np.ndarray:
        """Conditional mean ``mean_out + L_oi L_ii^-1 (x - mean_in)``."""
        return self.mean_out + np.einsum("...di,...i->...d", self.gain, self.whiten(x))


def mix(weights: np.ndarray, means: np.ndarray, covs: np.ndarray, covariance: str):
    """GMR output from component weights ``(..., K)``, conditional means ``(..., K, D)`` and
    covariances ``(..., K, D, D)``. ``"moment"`` sums ``w (S + (m_i - m)(m_i - m)^T)`` around the
    mixture mean (no ``E[m m^T] - m m^T`` cancellation far from the origin)."""
    mean = np.einsum("...k,...kd->...d", weights, means)
    if covariance == "paper":
        if weights.ndim == 2 and covs.ndim == 4 and covs.shape[0] == 1:  # shared: one GEMM
            k, dim = covs.shape[1], covs.shape[-1]
            return mean, ((weights * weights) @ covs[0].reshape(k, dim * dim)).reshape(-1, dim, dim)
        return mean, np.einsum("...k,...kde->...de", weights**2, covs)
    deviation = means - mean[..., None, :]
    spread = np.einsum("...k,...kd,...ke->...de", weights, deviation, deviation)
    return mean, np.einsum("...k,...kde->...de", weights, covs) + spread


def gmr_logdet(cov: np.ndarray) -> np.ndarray:
    """``log |cov|`` of the GMR covariances ``(T, D, D)``, with an error that says what is wrong."""
    fast = spd_logdets(cov)
    if fast is not None:
        return fast
    try:
        chol = np.linalg.cholesky(cov)
    except np.linalg.LinAlgError:
        finite = np.all(np.isfinite(cov), axis=(-2, -1))
        smallest = np.where(finite, np.linalg.eigvalsh(np.where(finite[:, None, None], cov, 1.0))[:, 0], -1.0)
        n = int(np.argmax(smallest <= 0.0))
        if not np.all(np.isfinite(cov[n])):
            raise ValueError(
                f"the GMR covariance at step {n} is not finite: the task's frames are too far from "
                "the training data; move them closer to where they were demonstrated"
            ) from None
        cond = np.linalg.cond(cov[n])
        raise CovarianceError(
            f"the GMR covariance at step {n} is not positive definite (condition number "
            f"{cond:.3g}): it is below double precision's resolution relative to its largest "
            "direction, because the components' conditional covariances span too many orders of "
            "magnitude; regularise relative to the data (reg_mode='relative') or rescale the data"
        ) from None
    return 2.0 * np.log(np.diagonal(chol, axis1=-2, axis2=-1)).sum(-1)


def gmr_on_time(
    mean: np.ndarray, cov: np.ndarray, index: np.ndarray, t: np.ndarray, log_prior: np.ndarray,
    covariance: str, what: str,
):
    """GMR conditioned on coordinate 0 (time) of few groups of Gaussians: what
    ``Conditioner.of(...).take(index)``, ``log_marginal``, ``mean`` and ``mix`` give, the same
    values, with 2-d arrays instead of trailing axes of one input.

    Parameters
    ----------
    mean : (U, K, d) array;  cov : (U, K, d, d) array, the Gaussians of each group
    index : (T,) int array, the group of each step;  t : (T, 1) array, the times
    log_prior : (K,) array;  covariance : "paper" or "moment" (``mix``)

    Returns
    -------
    phi : (T, K);  log_norm : (T,);  out_mean : (T, D);  out_cov : (T, D, D)
    log_density : callable, ``(T, 1)`` times -> ``(T,)`` the log density of the times, step by step
    """
    chol = cholesky(cov, what)
    std = chol[..., 0, 0]  # (U, K)
    logdet_in = 2.0 * np.log(std)
    lower = chol[..., 1:, 1:]
    cond_cov = lower @ np.swapaxes(lower, -1, -2)  # (U, K, D, D)
    mean_out, gain = mean[..., 1:], chol[..., 1:, 0]
    if mean.shape[0] == 1:  # constant frames: one group broadcasts over the steps
        mean_in, std, logdet_in = mean[0, :, 0, None], std[0, :, None], logdet_in[0, :, None]  # (K, 1)
        mean_out, gain = mean_out[0], gain[0]
    else:  # component-major (K, T): each row one long inner loop
        mean_in, std, logdet_in = mean[index, :, 0].T, std[index].T, logdet_in[index].T
        mean_out, gain, cond_cov = mean_out[index], gain[index], cond_cov[index]
    prior = log_prior[:, None]

    def whitened(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        z = (points[:, 0] - mean_in) / std  # (K, T)
        return z, prior + -0.5 * (z * z + logdet_in + LOG_2PI)

    z, log_joint = whitened(t)
    phi, log_norm = normalize_rows(log_joint)
    phi = np.ascontiguousarray(phi.T)  # (T, K)
    if covariance == "paper" and mean.shape[0] == 1:  # GEMMs: sum phi_i (mu_i + g_i z_i), sum phi_i^2 S_i
        k, dim = cond_cov.shape[1], cond_cov.shape[-1]
        out_mean = phi @ mean_out + (phi * z.T) @ gain
        out_cov = ((phi * phi) @ cond_cov[0].reshape(k, dim * dim)).reshape(-1, dim, dim)
    else:
        out_mean, out_cov = mix(phi, mean_out + gain * z.T[..., None], cond_cov, covariance)
    return phi, log_norm, out_mean, out_cov, lambda points: normalize_rows(whitened(points)[1])[1]
