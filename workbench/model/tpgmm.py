"""TP-GMM with partially observable task frames (Alizadeh, Calinon, Caldwell, ICRA 2014)."""

from __future__ import annotations

import warnings
from collections.abc import Callable, Sequence

import numpy as np

from workbench.model.candidates import frame_relevance
from workbench.model.checks import check_spread, check_time_bins, singular_fit_error
from workbench.model.chunks import chunk_slices, points_per_chunk
from workbench.model.convergence import is_settled, should_stop, unsettled_message
from workbench.model.data import Demonstration
from workbench.model.e_step import frame_log_densities, responsibilities
from workbench.model.evidence import (
    FramePrior,
    component_weights,
    default_min_evidence,
    frame_marginals,
    weighted_frame_statistics,
)
from workbench.model.exceptions import ConvergenceWarning, DeadComponentWarning
from workbench.model.gaussian import CovarianceError, logsumexp
from workbench.model.on_demand import defer, on_demand, resolved_state, snapshot
from workbench.model.pose_training import deconvolve
from workbench.model.pose_training import log_components as pose_log_components
from workbench.model.products import LocalPrecisions, log_product_densities
from workbench.model.regression import Regression
from workbench.model.settings import E_STEPS, REG_MODES, SETTINGS, Range, check_in_range, default  # noqa: F401
from workbench.model.training import StatisticsSettings, TrainingSet

# Smallest log prior used in the E-step: a component whose prior underflows to 0 stays finite.
_LOG_TINY = float(np.log(np.finfo(float).tiny))


def _check_number(value: object, name: str, minimum: float) -> None:
    """Raise ``ValueError`` unless ``value`` is a finite real number ``>= minimum``."""
    check_in_range(value, name, Range(minimum, None))


class TPGMM(Regression):
    """Task-parameterized GMM whose frames may be unobserved at some time steps.

    Parameters
    ----------
    n_components : int
        Number of Gaussian components ``K``.
    reg : float
        Regularisation added to the diagonal of every local covariance after each M-step (and at
        init); how depends on ``reg_mode``.
    e_step : {"paper", "frames"}
        ``"paper"``: responsibilities from the product Gaussian ``N(xi_n | mu_{n,i}, Sigma_{n,i})``
        over the available frames (eqs 1-3). ``"frames"``: from the product of the local
        likelihoods ``prod_{j in V_n} N(A^-1 (xi_n - b) | Z^mu, Z^Sigma)``, as pbdlib-matlab's
        ``EM_tensorGMM.m``; its M-step maximises the expected log-likelihood exactly, so its
        log-likelihood does not decrease as long as ``reg`` is negligible and every component has
        ``min_evidence`` in every frame (``reg`` and the low-evidence widening can lower it
        slightly: pbdlib's Data02 run with ``reg = 1e-4`` stops because ``LL_6 < LL_5``).
    max_iter, min_iter, tol
        EM stops after iteration ``k > min_iter`` when the ``stopping`` rule holds, or at
        ``max_iter``; ``LL_k`` is the mean log-likelihood per point of iteration ``k``'s E-step.
    stopping : {"settled", "pbdlib"}
        ``"settled"``: converged when the last ``SETTLE_WINDOW`` (5) changes of ``LL`` all lie in
        one band of width ``tol`` (a drop is not convergence; ``workbench.model.convergence``).
        ``"pbdlib"``: EM_tensorGMM's rule ``LL_k - LL_{k-1} < tol``, which also stops on a drop,
        to reproduce pbdlib's runs. Either way ``converged_`` is True only when the log-likelihood
        has settled, and a fit that has not warns with a ``ConvergenceWarning`` saying how far
        from settled it was.
    random_state : int or None
        Accepted for scikit-learn compatibility; the equal-time-interval initialisation of the
        paper is deterministic, so no randomness is used (``sample`` takes its own seed).
    min_evidence : float or None
        Weight of observed points from which a component's frame Gaussian is eq 4 unchanged; with
        less its covariance is widened so that its precision falls to 0 with the evidence
        (``workbench.model.evidence``). Default ``d + d (d + 1) / 2``; at least ``d + 1``.
    reg_mode : {"absolute", "relative", "relative_time"}
        ``"absolute"`` (pbdlib): ``reg`` on every local coordinate, time included. ``"relative"``:
        ``reg`` times the data's spread along each output coordinate of each frame (the diagonal
        of ``FramePrior.scale``), and on time the variance of one sampling step ``Delta^2 / 12``
        (``Delta`` the median step between time stamps), so that results do not depend on units
        and a component on a single time stamp is not singular; ``"relative_time"`` regularises
        time by ``reg`` times its spread instead.

    Attributes
    ----------
    priors_ : (K,) array
    means_ : (P, K, d) array, ``Z^mu`` in local frame coordinates
    covariances_ : (P, K, d, d) array, ``Z^Sigma``
    frame_evidence_ : (K, P) array, weight of the observed points of frame ``j`` in component ``i``
        (``sum_{n in W_j} gamma_{n,i}`` of the final M-step); below ``min_evidence_`` the frame's
        Gaussian is widened
    min_evidence_ : float, the ``min_evidence`` used
    evidence_share_ : (K, P) array in [0, 1], ``min(1, frame_evidence_ / min_evidence_)``: 1 where
        the frame Gaussian is eq 4, towards 0 where it is widened (e.g. the opacity of a drawn
        Gaussian)
    n_live_components_ : int, components with at least one point's worth of responsibility
    frame_relevance_ : (P,) array in [0, 1], each frame's peak importance (eq 8) over the training
        demonstrations, each reproduced with its own frames and availability
        (``workbench.model.candidates``): a frame whose peak stays low never matters. Computed on
        first access from the fitted state (``workbench.model.on_demand``: it reproduces every
        training demonstration, which a fit nobody reads it from need not do); pickling computes it
    data_min_, data_max_ : (d,) arrays, range of the training data (global coordinates)
    n_iter_ : int;  converged_ : bool
    log_likelihood_ : float, mean log-likelihood per point at the final parameters
    log_likelihood_history_ : (n_iter_,) array, ``LL_k`` of each iteration
    n_frames_ : int (P);  n_features_ : int (d)
    """

    def __init__(
        self,
        n_components: int = 1,
        reg: float = default("reg"),
        e_step: str = default("e_step"),
        max_iter: int = default("max_iter"),
        min_iter: int = default("min_iter"),
        tol: float = default("tol"),
        random_state: int | None = default("random_state"),
        min_evidence: float | None = default("min_evidence"),
        reg_mode: str = default("reg_mode"),
        stopping: str = default("stopping"),
        min_demonstrations: float = default("min_demonstrations"),
    ) -> None:
        self.n_components = n_components
        self.reg = reg
        self.e_step = e_step
        self.max_iter = max_iter
        self.min_iter = min_iter
        self.tol = tol
        self.random_state = random_state
        self.min_evidence = min_evidence
        self.reg_mode = reg_mode
        self.stopping = stopping
        self.min_demonstrations = min_demonstrations

    # -- scikit-learn style parameters -------------------------------------------------------
    _PARAM_NAMES = (
        "n_components", "reg", "e_step", "max_iter", "min_iter", "tol", "random_state",
        "min_evidence", "reg_mode", "stopping", "min_demonstrations",
    )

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
        """Each parameter through its spec (:mod:`workbench.model.settings`), one message each."""
        for name in self._PARAM_NAMES:
            if name != "min_evidence":  # its bound depends on the data's dimension
                SETTINGS[name].check(getattr(self, name))

    def _min_evidence(self, d: int) -> float:
        """The evidence from which eq 4 is used unchanged, validated against the dimension."""
        if self.min_evidence is None:
            return default_min_evidence(d)
        _check_number(self.min_evidence, "min_evidence", minimum=d + 1.0)
        return float(self.min_evidence)

    def _min_demonstrations(self) -> float:
        _check_number(self.min_demonstrations, "min_demonstrations", minimum=1.0)
        return float(self.min_demonstrations)

    def _reg_diagonal(self, prior: FramePrior) -> np.ndarray:
        """Regularisation of each frame's local coordinates, ``(P, d)`` (see ``reg_mode``)."""
        n_frames, d = prior.centre.shape
        if self.reg_mode == "absolute":
            return np.full((n_frames, d), float(self.reg))
        diagonal = self.reg * np.diagonal(prior.scale, axis1=-2, axis2=-1)
        if self.reg_mode == "relative":  # time: known to one sampling step, whatever reg
            diagonal[:, 0] = prior.time_resolution
        return diagonal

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
        d = training.data.shape[1]
        min_evidence = self._min_evidence(d)
        check_time_bins(training.data[:, 0], int(self.n_components), training.stamps)
        never = np.flatnonzero(~training.available.any(0))
        if never.size:
            raise ValueError(
                f"frame {int(never[0])} is never observed in any demonstration; every frame must be "
                "observed at least once to be learned (drop it or add a demonstration that sees it)"
            )
        prior = frame_marginals(training, self.reg)
        check_spread(prior, self.reg_mode)
        priors, means, covs, evidence, history = self._run_em(training, prior, progress)
        iteration = len(history)
        converged = is_settled(history, self.tol)
        self.priors_, self.means_, self.covariances_ = priors, means, covs
        self.frame_evidence_ = evidence.evidence.T.copy()
        self.min_evidence_ = min_evidence
        self.demo_evidence_ = evidence.demos.T.copy()
        self.evidence_share_ = np.minimum(
            np.clip(self.frame_evidence_ / min_evidence, 0.0, 1.0), evidence.demo_share.T
        )
        self.n_iter_ = iteration
        self.converged_ = converged
        self.log_likelihood_history_ = np.asarray(history)
        self.log_likelihood_ = self._log_likelihood(training, priors, means, covs)
        self.n_frames_ = n_frames
        self.n_features_ = d
        columns = np.ascontiguousarray(training.data.T)  # a minimum is exact in any order: long rows
        self.data_min_, self.data_max_ = columns.min(1), columns.max(1)
        self.reg_diagonal_ = self._reg_diagonal(prior)
        self.n_live_components_ = int(np.sum(priors * n_points >= 1.0))
        demos = [demos] if isinstance(demos, Demonstration) else list(demos)
        defer(self, "frame_relevance_", snapshot(self), demos)  # reproduces every demonstration
        self._warn_fit_problems()
        return self

    frame_relevance_ = on_demand(frame_relevance)

    def __getstate__(self) -> dict:
        """The pickled state: every fitted attribute, the deferred ones computed (no training data)."""
        return resolved_state(self)

    def _run_em(self, training: TrainingSet, prior: FramePrior, progress) -> tuple:
        """EM from the initialisation until ``stopping`` holds or ``max_iter``: priors, means,
        covariances, evidence and the log-likelihood history. A covariance that becomes singular
        is a ``CovarianceError`` saying why and what would help (``checks.singular_fit_error``).
        The settings are read and checked once, not at every iteration."""
        fixed = self._statistics_settings(training, prior)
        priors, means, covs, evidence = self._initialise(training, prior, fixed)
        history: list[float] = []
        tol, min_iter, stopping = self.tol, int(self.min_iter), self.stopping
        for iteration in range(1, int(self.max_iter) + 1):
            try:
                gamma, ll = self._e_step(training, priors, means, covs)
            except CovarianceError as error:
                raise singular_fit_error(
                    covs, fixed.reg, self.reg_mode, int(self.n_components), iteration
                ) from error
            history.append(ll)
            if progress is not None:
                progress(iteration, ll)
            current = (means, covs)
            last = iteration == int(self.max_iter) or should_stop(history, tol, min_iter, stopping)
            priors, means, covs, evidence = self._m_step(training, gamma, prior, fixed, last)
            if training.pose is not None:  # estimated poses: the latent-pose M-step (pose_training)
                means, covs = deconvolve(
                    training.pose, training.centred, training.centre, gamma, current, (means, covs),
                    training.available,
                )
            if last:
                break
        return priors, means, covs, evidence, history

    def _statistics_settings(self, training: TrainingSet, prior: FramePrior) -> StatisticsSettings:
        """What every M-step passes to ``weighted_frame_statistics``, validated once per fit."""
        return StatisticsSettings(
            prior, self._reg_diagonal(prior), self._min_evidence(training.data.shape[1]),
            self._min_demonstrations(),
        )

    def _warn_fit_problems(self) -> None:
        """``ConvergenceWarning`` when EM stopped before the log-likelihood settled (at
        ``max_iter``, or by pbdlib's rule), saying how far from settled it was;
        ``DeadComponentWarning`` with the count of dead components."""
        if not self.converged_:
            message = unsettled_message(
                list(self.log_likelihood_history_), float(self.tol), int(self.max_iter),
                int(self.min_iter), self.stopping,
            )
            warnings.warn(message, ConvergenceWarning, stacklevel=3)
        dead = self.n_components - self.n_live_components_
        if dead:
            warnings.warn(
                f"{dead} of the {self.n_components} components ended EM with less than one point's "
                f"worth of responsibility (dead); use fewer components (e.g. "
                f"n_components={self.n_live_components_}); BIC counts only the live ones",
                DeadComponentWarning,
                stacklevel=3,
            )

    def _initialise(
        self, training: TrainingSet, prior: FramePrior, fixed: StatisticsSettings | None = None
    ) -> tuple[np.ndarray, ...]:
        """Equal time intervals: bin ``i`` holds ``edges[i] <= t < edges[i+1]``.

        Returns priors ``(K,)``, means ``(P, K, d)``, covariances ``(P, K, d, d)`` and the
        evidence ``(P, K)`` (observed points of each frame in each bin).
        """
        time = training.data[:, 0]
        edges = np.linspace(time.min(), time.max(), self.n_components + 1)
        member = (time >= edges[:-1, None]) & (time < edges[1:, None])  # (K, N): long rows
        counts = member.sum(1).astype(float)
        if counts.sum() == 0:
            raise ValueError("all time stamps are equal; the time-based initialisation needs a time range")
        fixed = fixed or self._statistics_settings(training, prior)
        stats = weighted_frame_statistics(  # its evidence is replaced by the first M-step's
            np.ascontiguousarray(member.T, dtype=float), training, fixed.scale, fixed.reg,
            fixed.min_evidence, ddof=1.0,
            mask=training.available, min_demos=fixed.min_demos, demos_needed=False,
        )
        return counts / counts.sum(), stats.means, stats.covariances, stats

    def _log_components(self, training: TrainingSet, means, covs) -> np.ndarray:
        """``log N_{n,i}`` of the chosen E-step, with the points seen through an estimated pose given
        their uncertainty (``Sigma + A^-1 C A^-T``, ``pose_training``): ``(N, K)``."""
        return np.ascontiguousarray(self._log_component_rows(training, means, covs).T)

    def _log_component_rows(self, training: TrainingSet, means, covs) -> np.ndarray:
        """``_log_components`` component-major, ``(K, N)`` (``workbench.model.e_step``), in
        chunks of points so that the temporaries do not grow with N."""
        if self.e_step == "paper":
            n_frames, k, d = means.shape
            out = np.empty((k, training.n_points))
            local = LocalPrecisions.from_model(means, covs)
            for part in chunk_slices(training.n_points, points_per_chunk(k, n_frames, d)):
                out[:, part] = log_product_densities(
                    training.groups, local, training.data, part.start, part.stop
                ).T
        else:
            out = frame_log_densities(training, means, covs)
        if training.pose is not None:
            out[:, training.pose.rows] = pose_log_components(
                training.pose, training.data, means, covs, self.e_step
            ).T
        return out

    def _e_step(self, training: TrainingSet, priors, means, covs) -> tuple[np.ndarray, float]:
        """Responsibilities ``gamma (N, K)`` (eq 3) and the mean log-likelihood per point."""
        return responsibilities(self._log_component_rows(training, means, covs), priors)

    def _log_likelihood(self, training: TrainingSet, priors, means, covs) -> float:
        """The mean log-likelihood per point of ``_e_step``, without the responsibilities."""
        return responsibilities(self._log_component_rows(training, means, covs), priors, False)[1]

    def _m_step(
        self, training: TrainingSet, gamma: np.ndarray, prior: FramePrior,
        fixed: StatisticsSettings | None = None, last: bool = True,
    ) -> tuple[np.ndarray, ...]:
        """Eq 4: priors over all points, frame statistics over ``W_j`` only (widened where the
        evidence is low). Returns priors, means, covariances and the evidence ``(P, K)``.
        ``fixed``: the settings of ``_statistics_settings`` (read from ``self`` when None);
        ``last``: whether the evidence's demonstrations are read (not needed before EM's last
        M-step where every frame is observed)."""
        fixed = fixed or self._statistics_settings(training, prior)
        stats = weighted_frame_statistics(
            gamma, training, fixed.scale, fixed.reg, fixed.min_evidence, mask=training.available,
            min_demos=fixed.min_demos, demos_needed=last,
        )
        priors = component_weights(gamma, training, stats) / training.n_points
        return priors, stats.means, stats.covariances, stats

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
        """Free parameters of the live components: ``K_live - 1`` priors and, per live component and
        frame, a mean and a covariance (a dead component, ``n_live_components_``, has none)."""
        self._check_fitted()
        d = self.n_features_
        live = getattr(self, "n_live_components_", self.n_components)
        return (live - 1) + live * self.n_frames_ * (d + d * (d + 1) // 2)

    def bic(self, demos: Sequence[Demonstration] | Demonstration) -> float:
        """Bayesian information criterion ``-2 log L + n_parameters log N`` (lower is better)."""
        log_lik = self.score_samples(demos)
        return float(-2.0 * log_lik.sum() + self.n_parameters * np.log(log_lik.size))
