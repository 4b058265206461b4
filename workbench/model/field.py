"""The GMR of a fitted model at single phases, for fixed frame poses and any availability: the
per-step reproduction a robot run follows (:class:`ReferenceField`).

What depends only on the availability pattern (the products of the frames' Gaussians, eqs 1-2)
is computed once per pattern and cached; a step is then a K-component conditioning and one
``D x D`` Cholesky. :meth:`ReferenceField.reproduce` gives the model's full reproduction over
a grid of phases with an availability per phase (what a controller plans with).

A field may carry a ``pose_covariance (P, d, d)``: frames whose origin is known only up to that
covariance (a remembered frame, ``workbench.model.fill_gaps``), used as ``A Z^Sigma A^T +
pose_covariance`` in the products (``pose_products.py``). Such a field has nothing to cache
across steps (a robot run makes a new one whenever the uncertainty grows), so its products are
formed at each call.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from workbench.model.conditioning import Conditioner, Split, gmr_logdet, mix
from workbench.model.data import TaskParameters
from workbench.model.gaussian import log_normalize, spd_solve_identity
from workbench.model.pose_products import pose_component_moments
from workbench.model.products import FrameGroups, component_products
from workbench.model.reproduction import COVARIANCES, FUSIONS, Reproduction

__all__ = ["ReferenceField"]

LN10 = math.log(10.0)


class ReferenceField:
    """The GMR of a fitted model for fixed frame poses, at single phases and any availability.

    Parameters
    ----------
    model : a fitted :class:`~workbench.model.TPGMM`
    A : (P, d, d);  b : (P, d)  the frames at their current poses
    fusion, covariance : as :meth:`TPGMM.reproduce`
    pose_covariance : (P, d, d) array or None, the covariance of each frame origin's position in
        global coordinates (zero in the time row and column; zero rows for the frames known
        exactly); None or all zero: the paper's exactly known frames

    ``fusion="components"`` (the paper's): the products of the available frames' Gaussians
    (eqs 1-2) depend only on the availability pattern, so they are computed once per pattern and
    cached; a step is then the GMR of K components at one phase (eqs 5-7), with the building
    blocks of :func:`workbench.model.reproduction.reproduce` and its fall of the precision beyond
    the training range. ``fusion="frames"`` evaluates the model's own ``reproduce`` at the phase
    (each frame's GMR depends on the phase: nothing is worth caching).
    """

    def __init__(
        self, model: Any, A: np.ndarray, b: np.ndarray, fusion: str = "components", covariance: str = "paper",
        pose_covariance: np.ndarray | None = None,
    ) -> None:
        if fusion not in FUSIONS:
            raise ValueError(f"fusion must be one of {FUSIONS}, got {fusion!r}")
        if covariance not in COVARIANCES:
            raise ValueError(f"covariance must be one of {COVARIANCES}, got {covariance!r}")
        self._model = model
        self._log_prior = np.log(np.maximum(np.asarray(model.priors_, dtype=float), np.finfo(float).tiny))
        self._A, self._b = np.asarray(A, dtype=float), np.asarray(b, dtype=float)
        self._fusion, self._covariance = fusion, covariance
        self._split = Split.of((0,), self._A.shape[-1])
        self._range = None
        if hasattr(model, "data_min_"):
            self._range = (float(model.data_min_[0]), float(model.data_max_[0]))
        self._patterns: dict[bytes, Conditioner] = {}
        self.n_outputs = self._A.shape[-1] - 1
        self.pose_covariance = None
        if pose_covariance is not None:  # validated (shape, finite, PSD, zero on time) as a task's
            P = self._A.shape[0]
            checked = TaskParameters(self._A, self._b, np.ones(P, dtype=bool)[None], n_steps=1,
                                     pose_covariance=np.asarray(pose_covariance, dtype=float)[None])
            if checked.pose_covariance is not None:
                self.pose_covariance = np.array(checked.pose_covariance[0])

    @property
    def model(self) -> Any:
        """The fitted model."""
        return self._model

    @property
    def fusion(self) -> str:
        return self._fusion

    @property
    def covariance(self) -> str:
        return self._covariance

    @property
    def A(self) -> np.ndarray:
        """``(P, d, d)``, the frames' linear parts (a copy)."""
        return self._A.copy()

    @property
    def b(self) -> np.ndarray:
        """``(P, d)``, the frames' origins (a copy)."""
        return self._b.copy()

    def _task(self, available: np.ndarray, n_steps: int) -> TaskParameters:
        """The frames at ``n_steps`` steps with ``available (n_steps, P)``, with the pose covariance."""
        cov = self.pose_covariance
        return TaskParameters(self._A, self._b, available, n_steps=n_steps, pose_covariance=cov)

    def evaluate(self, t: float, available: np.ndarray) -> tuple[np.ndarray, float]:
        """The reference ``(D,)`` and ``log10 |Sigma_hat^-1|`` at phase ``t`` with the frames
        ``available (P,)`` bool; ``(nan..., -inf)`` when no frame is available."""
        available = np.asarray(available, dtype=bool)
        if not available.any():
            return np.full(self.n_outputs, np.nan), -math.inf
        if self._fusion == "frames":
            task = self._task(available[None], 1)
            rep = self._model.reproduce(
                np.array([float(t)]), task, fusion="frames", covariance=self._covariance
            )
            return rep.mean[0], float(rep.log_precision[0]) / LN10
        with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
            mean, log_precision = self._components_gmr(float(t), available)
        if not (np.all(np.isfinite(mean)) and math.isfinite(log_precision)):
            raise ValueError(
                "the reference is not finite: the frames are too far outside the range of the "
                "training data; move them closer to where they were demonstrated"
            )
        return mean, log_precision / LN10

    def _products(self, available: np.ndarray) -> Conditioner:
        """Per component, the product of the available frames' Gaussians (eqs 1-2), prepared for
        conditioning on time (cached per availability pattern)."""
        key = available.tobytes()
        cached = self._patterns.get(key)
        if cached is None:
            if self.pose_covariance is None:
                groups = FrameGroups.from_frames(self._A[None], self._b[None], available[None])
                mean, precision, _ = component_products(groups, self._model.means_, self._model.covariances_)
                mean, cov = mean[0], spd_solve_identity(precision[0])
            else:  # eq 2 with A Z^Sigma A^T + pose_covariance
                mean, cov = pose_component_moments(
                    self._A[None], self._b[None], available[None], self.pose_covariance[None],
                    np.asarray(self._model.means_), np.asarray(self._model.covariances_),
                )
                mean, cov = mean[0], cov[0]
            cached = Conditioner.of(mean, cov, self._split, "component covariance (eq 2)")
            self._patterns[key] = cached
        return cached

    def _components_gmr(self, t: float, available: np.ndarray) -> tuple[np.ndarray, float]:
        """Eqs 5-7 at one ``t``: the mean ``(D,)`` and ``log |Sigma_hat^-1|``."""
        products = self._products(available)
        x = np.array([t])
        phi, log_norm = log_normalize(self._log_prior + products.log_marginal(x))
        mean, cov = mix(phi, products.mean(x), products.cond_cov, self._covariance)
        log_precision = -float(gmr_logdet(cov[None])[0])
        if self._range is not None and not self._range[0] <= t <= self._range[1]:
            # beyond the training inputs the precision falls with their density, as in reproduce
            inside = np.array([min(max(t, self._range[0]), self._range[1])])
            _, log_norm_inside = log_normalize(self._log_prior + products.log_marginal(inside))
            log_precision += self.n_outputs * min(float(log_norm - log_norm_inside), 0.0)
        return mean, log_precision

    def reproduce(self, phases: np.ndarray, available: np.ndarray) -> Reproduction:
        """The model's reproduction at ``phases (T,)`` with the frames ``available (T, P)`` bool
        at each (every phase needs one frame), for these frames' poses."""
        phases = np.asarray(phases, dtype=float).reshape(-1)
        available = np.asarray(available, dtype=bool).reshape(len(phases), -1)
        if not available.any(axis=1).all():
            raise ValueError("no frame is seen at some phase of the reproduction; observe a frame there")
        task = self._task(available, len(phases))
        return self._model.reproduce(phases, task, fusion=self._fusion, covariance=self._covariance)
