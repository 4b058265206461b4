"""TP-GMM with partially observable task frames (Alizadeh, Calinon, Caldwell, ICRA 2014)."""

from __future__ import annotations

import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from workbench.model.chunks import chunk_slices, points_per_chunk
from workbench.model.data import Demonstration, TaskParameters, stack
from workbench.model.gaussian import LOG_2PI, inverse_cholesky, logsumexp
from workbench.model.products import FrameGroups, LocalPrecisions, log_product_densities
from workbench.model.reproduction import Reproduction, reproduce

E_STEPS = ("paper", "frames")
# Smallest log prior used in the E-step: a component whose prior underflows to 0 stays finite.
_LOG_TINY = float(np.log(np.finfo(float).tiny))


@dataclass(frozen=True)
class TrainingSet:
    """Stacked demonstrations and what EM needs of them, computed once per fit.

    Attributes
    ----------
    data : (N, d) array
    available : (N, P) bool array, the paper's ``V_n`` (and, by columns, ``W_j``)
    groups : FrameGroups of the N steps
    local : (N, P, d) array, ``A_{n,j}^-1 (xi_n - b_{n,j})``
    centre : (P, d) array, mean of the observed local points of each frame
    centred : (P, N, d) array, ``local - centre`` (centring keeps the M-step's second moments
        free of cancellation)
    centred_outer : (P, N, d * d) array, outer products of ``centred``
    """

    data: np.ndarray
    available: np.ndarray
    groups: FrameGroups
    local: np.ndarray
    centre: np.ndarray
    centred: np.ndarray
    centred_outer: np.ndarray

    @classmethod
    def from_demos(cls, demos: Sequence[Demonstration] | Demonstration) -> TrainingSet:
        data, A, b, available = stack(demos)
        groups = FrameGroups.from_frames(A, b, available)
        local = groups.local(data)
        weights = available.astype(float)
        counts = np.maximum(weights.sum(0), 1.0)
        centre = np.einsum("np,npd->pd", weights, local) / counts[:, None]
        centred = np.ascontiguousarray((local - centre).transpose(1, 0, 2))
        outer = (centred[..., :, None] * centred[..., None, :]).reshape(*centred.shape[:2], -1)
        return cls(data, available, groups, local, centre, centred, outer)

    @property
    def n_points(self) -> int:
        return self.data.shape[0]


def frame_marginals(training: TrainingSet, reg: float) -> tuple[np.ndarray, np.ndarray]:
    """Mean ``(P, d)`` and covariance ``(P, d, d)`` (``+ reg * I``) of each frame's observed
    local points: the broad Gaussian a component falls back to where it saw a frame too little."""
    weights = training.available.T.astype(float)  # (P, N)
    counts = np.maximum(weights.sum(1), 1.0)
    d = training.data.shape[1]
    second = np.einsum("pn,pnf->pf", weights, training.centred_outer).reshape(-1, d, d)
    return training.centre, second / counts[:, None, None] + reg * np.eye(d)


def weighted_frame_statistics(
    weights: np.ndarray,
    training: TrainingSet,
    marginal_cov: np.ndarray,
    reg: float,
    ddof: float = 0.0,
) -> tuple[np.ndarray, np.ndarray]:
    """Per frame and component weighted mean and covariance of the local points (eq 4).

    A component needs ``d + 1`` points' worth of weight in a frame to estimate a ``d``-dimensional
    covariance. Where it has less (the frame was hidden while the component was active), the
    missing weight is filled with pseudo-points distributed as the frame's marginal (all observed
    points of that frame): the estimate degrades smoothly to the broad marginal, which carries only
    what the frame says about the whole movement, so that frame loses importance there instead of
    getting a spuriously sharp Gaussian or a NaN. With enough weight the result is exactly eq 4.

    Parameters
    ----------
    weights : (N, P, K) array, ``gamma_{n,i}`` for ``n in W_j``, else 0
    training : TrainingSet (its centred local points and their outer products)
    marginal_cov : (P, d, d) array, the frames' marginal covariances (``frame_marginals``)
    ddof : 0 for the M-step, 1 for the initialisation (sample covariance, as pbdlib)

    Returns
    -------
    means : (P, K, d) array;  covariances : (P, K, d, d) array (``+ reg * I``)
    """
    d = training.data.shape[1]
    min_weight = d + 1.0
    by_frame = np.ascontiguousarray(weights.transpose(1, 2, 0))  # (P, K, N)
    total = by_frame.sum(-1)
    safe_total = np.maximum(total, np.finfo(float).tiny)
    centred_mean = (by_frame @ training.centred) / safe_total[..., None]  # (P, K, d)
    second = (by_frame @ training.centred_outer).reshape(*total.shape, d, d)
    scatter = second - total[..., None, None] * np.einsum("pkd,pke->pkde", centred_mean, centred_mean)
    cov = scatter / np.maximum(total - ddof, np.finfo(float).tiny)[..., None, None]

    short = total < min_weight
    if short.any():
        # pseudo-points from the marginal sit at centred mean 0 with covariance marginal_cov
        pseudo = (min_weight - total)[..., None]
        blended = total[..., None] * centred_mean / min_weight
        own = centred_mean - blended
        blended_cov = (
            scatter
            + total[..., None, None] * np.einsum("pkd,pke->pkde", own, own)
            + pseudo[..., None] * (marginal_cov[:, None] + np.einsum("pkd,pke->pkde", blended, blended))
        ) / min_weight
        centred_mean = np.where(short[..., None], blended, centred_mean)
        cov = np.where(short[..., None, None], blended_cov, cov)
    return centred_mean + training.centre[:, None, :], cov + reg * np.eye(d)


def _check_number(value: object, name: str, minimum: float) -> None:
    """Raise ``ValueError`` unless ``value`` is a finite real number ``>= minimum``."""
    if isinstance(value, bool) or not isinstance(value, int | float | np.integer | np.floating):
        raise ValueError(f"{name} must be a number, got {value!r}")
    if not (np.isfinite(value) and value >= minimum):
        raise ValueError(f"{name} must be a finite number >= {minimum}, got {value!r}")


class TPGMM:
    """Task-parameterized GMM whose frames may be unobserved at some time steps.

    Parameters
    ----------
    n_components : int
        Number of Gaussian components ``K``.
    reg : float
        ``reg * I`` is added to every local covariance after each M-step (and at init).
    e_step : {"paper", "frames"}
        ``"paper"``: responsibilities from the product Gaussian ``N(xi_n | mu_{n,i}, Sigma_{n,i})``
        over the available frames (eqs 1-3). ``"frames"``: from the product of the local
        likelihoods ``prod_{j in V_n} N(A^-1 (xi_n - b) | Z^mu, Z^Sigma)``, as pbdlib-matlab's
        ``EM_tensorGMM.m``; this is the exact EM of the M-step's objective, so its
        log-likelihood never decreases.
    max_iter, min_iter, tol
        EM stops after iteration ``k`` when ``k > min_iter`` and ``LL_k - LL_{k-1} < tol``, or at
        ``max_iter`` (pbdlib's rule; ``LL_k`` is computed in iteration ``k``'s E-step).
    random_state : int or None
        Accepted for scikit-learn compatibility; the equal-time-interval initialisation of the
        paper is deterministic, so no randomness is used.

    Attributes
    ----------
    priors_ : (K,) array
    means_ : (P, K, d) array, ``Z^mu`` in local frame coordinates
    covariances_ : (P, K, d, d) array, ``Z^Sigma``
    n_iter_ : int;  converged_ : bool
    log_likelihood_ : float, mean log-likelihood per point at the final parameters
    log_likelihood_history_ : (n_iter_,) array, ``LL_k`` of each iteration
    n_frames_ : int (P);  n_features_ : int (d)
    """

    def __init__(
        self,
        n_components: int = 6,
        reg: float = 1e-4,
        e_step: str = "paper",
        max_iter: int = 100,
        min_iter: int = 5,
        tol: float = 1e-5,
        random_state: int | None = None,
    ) -> None:
        self.n_components = n_components
        self.reg = reg
        self.e_step = e_step
        self.max_iter = max_iter
        self.min_iter = min_iter
        self.tol = tol
        self.random_state = random_state

    # -- scikit-learn style parameters -------------------------------------------------------
    _PARAM_NAMES = ("n_components", "reg", "e_step", "max_iter", "min_iter", "tol", "random_state")

    def get_params(self, deep: bool = True) -> dict:
        return {name: getattr(self, name) for name in self._PARAM_NAMES}

    def set_params(self, **params) -> TPGMM:
        for name, value in params.items():
            if name not in self._PARAM_NAMES:
                raise ValueError(f"unknown parameter {name!r}; valid: {', '.join(self._PARAM_NAMES)}")
            setattr(self, name, value)
        return self

    def __repr__(self) -> str:
        args = ", ".join(f"{k}={v!r}" for k, v in self.get_params().items())
        return f"TPGMM({args})"

    def _check_params(self) -> None:
        k = self.n_components
        if isinstance(k, bool) or not isinstance(k, int | np.integer) or k < 1:
            raise ValueError(f"n_components must be a positive integer, got {k!r}")
        _check_number(self.reg, "reg", minimum=0.0)
        if self.e_step not in E_STEPS:
            raise ValueError(f"e_step must be one of {E_STEPS}, got {self.e_step!r}")
        for name, minimum in (("max_iter", 1), ("min_iter", 0)):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < minimum:
                raise ValueError(f"{name} must be an integer >= {minimum}, got {value!r}")
        _check_number(self.tol, "tol", minimum=0.0)

    # -- EM ----------------------------------------------------------------------------------
    def fit(
        self,
        demos: Sequence[Demonstration] | Demonstration,
        progress: Callable[[int, float], None] | None = None,
    ) -> TPGMM:
        """Fit by EM over the available frames only (eqs 1-4). Returns ``self``.

        Parameters
        ----------
        demos : sequence of Demonstration, all with the same number of frames and dimension
        progress : callable, optional
            Called after each iteration's E-step as ``progress(iteration, log_likelihood)``
            (iterations from 1, ``LL_k`` mean per point), e.g. to show a long fit's progress.
        """
        self._check_params()
        training = TrainingSet.from_demos(demos)
        n_points, n_frames = training.available.shape
        if self.n_components > n_points:
            raise ValueError(
                f"n_components={self.n_components} is more than the {n_points} data points; "
                "use fewer components"
            )
        never = np.flatnonzero(~training.available.any(0))
        if never.size:
            raise ValueError(
                f"frame {int(never[0])} is never observed in any demonstration; every frame must be "
                "observed at least once to be learned (drop it or add a demonstration that sees it)"
            )
        marginal = frame_marginals(training, self.reg)
        priors, means, covs = self._initialise(training, marginal)
        history: list[float] = []
        converged = False
        for iteration in range(1, int(self.max_iter) + 1):
            gamma, ll = self._e_step(training, priors, means, covs)
            history.append(ll)
            if progress is not None:
                progress(iteration, ll)
            priors, means, covs = self._m_step(training, gamma, marginal)
            if iteration > max(self.min_iter, 1) and history[-1] - history[-2] < self.tol:
                converged = True
                break
        self.priors_, self.means_, self.covariances_ = priors, means, covs
        self.n_iter_ = iteration
        self.converged_ = converged
        self.log_likelihood_history_ = np.asarray(history)
        self.log_likelihood_ = float(self._e_step(training, priors, means, covs)[1])
        self.n_frames_ = n_frames
        self.n_features_ = training.data.shape[1]
        if not converged and self.max_iter > self.min_iter:
            warnings.warn(
                f"EM did not converge in {self.max_iter} iterations (tol={self.tol}); "
                "raise max_iter or tol",
                stacklevel=2,
            )
        return self

    def _initialise(self, training: TrainingSet, marginal) -> tuple[np.ndarray, ...]:
        """Equal time intervals: bin ``i`` holds ``edges[i] <= t < edges[i+1]``."""
        time = training.data[:, 0]
        edges = np.linspace(time.min(), time.max(), self.n_components + 1)
        member = (time[:, None] >= edges[:-1]) & (time[:, None] < edges[1:])
        counts = member.sum(0).astype(float)
        if counts.sum() == 0:
            raise ValueError("all time stamps are equal; the time-based initialisation needs a time range")
        weights = member[:, None, :] * training.available[:, :, None]
        means, covs = weighted_frame_statistics(
            weights.astype(float), training, marginal[1], self.reg, ddof=1.0
        )
        return counts / counts.sum(), means, covs

    def _log_components(self, training: TrainingSet, means, covs) -> np.ndarray:
        """``log N_{n,i}`` of the chosen E-step: ``(N, K)``, computed in chunks of points so that
        the temporaries do not grow with N."""
        n_points = training.n_points
        n_frames, k, d = means.shape
        out = np.empty((n_points, k))
        chunks = chunk_slices(n_points, points_per_chunk(k, n_frames, d))
        if self.e_step == "paper":
            local = LocalPrecisions.from_model(means, covs)
            for part in chunks:
                out[part] = log_product_densities(
                    training.groups, local, training.data, part.start, part.stop
                )
            return out
        # quadratic forms expanded around each frame's centre, so that they are two matrix
        # products over the points instead of N * P * K small solves
        inv_chol, logdet = inverse_cholesky(covs, "local covariance Z^Sigma")
        precision = np.swapaxes(inv_chol, -1, -2) @ inv_chol  # (P, K, d, d)
        centred_means = means - training.centre[:, None, :]
        weighted_means = (precision @ centred_means[..., None])[..., 0]
        flat_precision = np.swapaxes(precision.reshape(n_frames, k, d * d), 1, 2)
        constant = (centred_means * weighted_means).sum(-1)[:, None, :] + logdet[:, None, :] + d * LOG_2PI
        seen = training.available.astype(float)
        for part in chunks:
            quad = (
                training.centred_outer[:, part] @ flat_precision
                - 2.0 * training.centred[:, part] @ np.swapaxes(weighted_means, 1, 2)
            )  # (P, n, K)
            per_frame = -0.5 * (quad + constant)
            out[part] = (seen[part].T[:, :, None] * per_frame).sum(0)
        return out

    def _e_step(self, training: TrainingSet, priors, means, covs) -> tuple[np.ndarray, float]:
        """Responsibilities ``gamma (N, K)`` (eq 3) and the mean log-likelihood per point."""
        log_prior = np.log(np.maximum(priors, np.finfo(float).tiny))
        joint = self._log_components(training, means, covs)
        joint += log_prior
        log_norm = logsumexp(joint, axis=1, keepdims=True)
        joint -= log_norm
        return np.exp(joint, out=joint), float(log_norm.mean())

    def _m_step(self, training: TrainingSet, gamma: np.ndarray, marginal) -> tuple[np.ndarray, ...]:
        """Eq 4: priors over all points, frame statistics over ``W_j`` only."""
        weights = gamma[:, None, :] * training.available[:, :, None]
        means, covs = weighted_frame_statistics(weights, training, marginal[1], self.reg)
        return gamma.sum(0) / training.n_points, means, covs

    # -- evaluation --------------------------------------------------------------------------
    def _check_fitted(self) -> None:
        if not hasattr(self, "priors_"):
            raise ValueError("this TPGMM is not fitted yet; call fit(demos) first")

    def _check_compatible(self, n_frames: int, dim: int, what: str) -> None:
        if n_frames != self.n_frames_ or dim != self.n_features_:
            raise ValueError(
                f"{what} has {n_frames} frames of dimension {dim}, but the model was trained with "
                f"{self.n_frames_} frames of dimension {self.n_features_}"
            )

    def score_samples(self, demos: Sequence[Demonstration] | Demonstration) -> np.ndarray:
        """Log-likelihood of each point under the model's E-step likelihood: ``(N,)``."""
        self._check_fitted()
        training = TrainingSet.from_demos(demos)
        self._check_compatible(training.available.shape[1], training.data.shape[1], "the data")
        log_prior = np.log(np.maximum(self.priors_, np.finfo(float).tiny))
        joint = log_prior + self._log_components(training, self.means_, self.covariances_)
        return logsumexp(joint, axis=1)

    def score(self, demos: Sequence[Demonstration] | Demonstration) -> float:
        """Mean log-likelihood per point."""
        return float(self.score_samples(demos).mean())

    @property
    def n_parameters(self) -> int:
        """Free parameters: ``K - 1`` priors and, per component and frame, a mean and a covariance."""
        self._check_fitted()
        d = self.n_features_
        return (self.n_components - 1) + self.n_components * self.n_frames_ * (d + d * (d + 1) // 2)

    def bic(self, demos: Sequence[Demonstration] | Demonstration) -> float:
        """Bayesian information criterion ``-2 log L + n_parameters log N`` (lower is better)."""
        log_lik = self.score_samples(demos)
        return float(-2.0 * log_lik.sum() + self.n_parameters * np.log(log_lik.size))

    def reproduce(
        self,
        t: np.ndarray,
        task: TaskParameters | Demonstration,
        fusion: str = "components",
        covariance: str = "paper",
    ) -> Reproduction:
        """GMR on time for new task parameters (eqs 5-10); see ``workbench.model.reproduction``.

        Parameters
        ----------
        t : (T,) array of times
        task : TaskParameters with T steps (a Demonstration reproduces its own frames)
        fusion : "components" (paper) or "frames" (pbdlib demo_TPGMR01)
        covariance : "paper" (eq 7, ``sum phi^2 [...]``) or "moment" (law of total covariance)
        """
        self._check_fitted()
        if isinstance(task, Demonstration):
            task = task.task
        if not isinstance(task, TaskParameters):
            raise ValueError(f"task must be TaskParameters, got {type(task).__name__}")
        self._check_compatible(task.n_frames, task.dim, "the task")
        t = np.asarray(t, dtype=float)
        if t.ndim != 1 or t.shape[0] != task.n_steps:
            raise ValueError(f"t must have shape ({task.n_steps},) to match the task, got {t.shape}")
        if not np.all(np.isfinite(t)):
            raise ValueError("t has a non-finite value")
        # overflow far from the training data is caught as a ValueError by the finiteness check
        with np.errstate(over="ignore", invalid="ignore"):
            return reproduce(
                self.priors_, self.means_, self.covariances_, t, task, fusion, covariance, self.reg
            )
