"""The regression side of a fitted TPGMM: ``reproduce`` (GMR on any inputs), ``predict`` and
``sample``, scikit-learn style. Mixed into ``TPGMM``; reads only its fitted attributes."""

from __future__ import annotations

import warnings

import numpy as np

from workbench.model.conditioning import Split
from workbench.model.data import Demonstration, TaskParameters
from workbench.model.evidence import EVIDENCE_FLOOR
from workbench.model.exceptions import ExtrapolationWarning
from workbench.model.frame_covariances import time_conditionals
from workbench.model.products import local_precisions
from workbench.model.reproduction import Reproduction, reproduce
from workbench.model.time_weights import time_trust

EXTRAPOLATION_MARGIN = 0.05
"""Inputs beyond the training range by more than this fraction of it warn (``ExtrapolationWarning``)."""


class Regression:
    """``reproduce``, ``predict`` and ``sample`` for a fitted model with ``priors_``, ``means_``,
    ``covariances_``, ``n_frames_``, ``n_features_`` (and, when fitted by EM, ``evidence_share_``,
    ``data_min_``, ``data_max_``, ``reg_diagonal_``; a model without them counts as having plenty
    of evidence, no known input range and ``reg * I``)."""

    def _evidence_and_range(self, split: Split) -> dict:
        """The fitted evidence shares ``(P, K)``, input range ``(2, I)`` and regularisation
        ``(P, d)`` for ``reproduce``."""
        reg = getattr(self, "reg_diagonal_", None)
        share = getattr(self, "evidence_share_", None)
        input_range = None
        if hasattr(self, "data_min_"):
            inputs = list(split.inputs)
            input_range = np.array([self.data_min_[inputs], self.data_max_[inputs]])
        share = None if share is None else np.maximum(share.T, EVIDENCE_FLOOR)
        evidence = getattr(self, "frame_evidence_", None)
        return {
            "reg": float(self.reg) if reg is None else reg,
            "share": share,
            "input_range": input_range,
            "time_trust": time_trust(None if evidence is None else evidence.T, share),
        }

    def _local_precision(self) -> np.ndarray:
        """``local_precisions(covariances_)``, kept between reproductions (``_kept_of_covariances``)."""
        return self._kept_of_covariances()[0]

    def _kept_of_covariances(self) -> tuple[np.ndarray, np.ndarray]:
        """``local_precisions(covariances_)`` and each component's conditional given time
        (``frame_covariances.time_conditionals``), kept between reproductions (a drag reproduces
        at every step). The cache holds a copy of the covariances they were computed from and is
        used only while ``covariances_`` still equals it, so a refit or an edited attribute is seen."""
        covariances = self.covariances_
        cached = self.__dict__.get("_local_precision_cache")
        if (  # a model pickled before the conditionals were kept holds a pair: computed anew
            cached is not None and len(cached) == 3 and cached[0].shape == covariances.shape
            and np.array_equal(cached[0], covariances)
        ):
            return cached[1:]
        kept = local_precisions(covariances), time_conditionals(covariances)
        for array in kept:
            array.setflags(write=False)
        self._local_precision_cache = (np.array(covariances, dtype=float), *kept)
        return kept

    def _prepare(self, inputs, task, input_dims) -> tuple[np.ndarray, TaskParameters, Split]:
        self._check_fitted()
        if isinstance(task, Demonstration):
            task = task.task
        if not isinstance(task, TaskParameters):
            raise ValueError(f"task must be TaskParameters, got {type(task).__name__}")
        self._check_compatible(task.n_frames, task.dim, "the task")
        split = Split.of(input_dims, self.n_features_)
        inputs = np.asarray(inputs, dtype=float)
        given_shape = inputs.shape
        n_in = len(split.inputs)
        name = "t" if split.inputs == (0,) else "inputs"
        if inputs.ndim == 1 and n_in == 1:
            inputs = inputs[:, None]
        if inputs.ndim != 2 or inputs.shape != (task.n_steps, n_in):
            want = f"({task.n_steps},)" if n_in == 1 else f"({task.n_steps}, {n_in})"
            raise ValueError(f"{name} must have shape {want} to match the task, got {given_shape}")
        if not np.isfinite(inputs).all():
            raise ValueError(f"{name} has a non-finite value")
        return inputs, task, split

    def reproduce(
        self,
        inputs: np.ndarray,
        task: TaskParameters | Demonstration,
        input_dims=(0,),
        fusion: str = "components",
        covariance: str = "paper",
    ) -> Reproduction:
        """GMR for new task parameters (eqs 5-10); see ``workbench.model.reproduction``.

        Parameters
        ----------
        inputs : (T,) array of times, or (T, I) array of the coordinates ``input_dims``
        task : TaskParameters with T steps (a Demonstration reproduces its own frames)
        input_dims : coordinates to condition on (default ``(0,)``, time); the outputs are the
            other coordinates in order
        fusion : "components" (paper) or "frames" (pbdlib demo_TPGMR01)
        covariance : "paper" (eq 7, ``sum phi^2 [...]``) or "moment" (law of total covariance)

        Warns ``ExtrapolationWarning`` when inputs lie beyond the training range by more than
        ``EXTRAPOLATION_MARGIN`` of it; the reproduction's ``log_precision`` falls there.
        """
        inputs, task, split = self._prepare(inputs, task, input_dims)
        known = self._evidence_and_range(split)
        local_precision, conditionals = self._kept_of_covariances()
        # overflow far from the training data is caught as a ValueError by the finiteness check
        with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
            rep = reproduce(
                self.priors_, self.means_, self.covariances_, inputs, task, fusion, covariance,
                input_dims=split.inputs, margin=EXTRAPOLATION_MARGIN,
                local_precision=local_precision, time_conditionals=conditionals, **known,
            )
        if rep.extrapolated.any():
            message = _extrapolation_message(rep, known["input_range"])
            warnings.warn(message, ExtrapolationWarning, stacklevel=2)
        return rep

    def predict(self, inputs: np.ndarray, task, input_dims=(0,), **kwargs) -> np.ndarray:
        """The GMR mean only, ``(T, D)`` (``reproduce(...).mean``)."""
        return self.reproduce(inputs, task, input_dims, **kwargs).mean

    def sample(
        self, n_samples: int, inputs: np.ndarray, task, input_dims=(0,), random_state=None, **kwargs
    ) -> np.ndarray:
        """Trajectories drawn from the GMR distribution: ``(n_samples, T, D)``.

        Each trajectory is ``mean_n + S_n z`` with ``S_n = Sigma_hat_n^(1/2)`` the symmetric square
        root of the GMR covariance at step ``n`` and one standard normal ``z`` per trajectory: at
        every step it is distributed exactly as ``N(mean_n, Sigma_hat_n)``, it is as smooth as the
        mean and the covariance (a fresh ``z`` per step would give white noise around the mean),
        and the law of whole trajectories (cross-time covariances ``S_n S_m``) turns with the
        world: rotating every frame by ``R`` gives ``R S_n S_m R^T``. A Cholesky factor would not
        (``L_n L_m^T`` depends on the world axes).

        ``random_state`` : int, ``numpy.random.Generator`` or None (seeds the draws).
        """
        if isinstance(n_samples, bool) or not isinstance(n_samples, int | np.integer) or n_samples < 1:
            raise ValueError(f"n_samples must be a positive integer, got {n_samples!r}")
        rep = self.reproduce(inputs, task, input_dims, **kwargs)
        rng = np.random.default_rng(random_state)
        z = rng.standard_normal((n_samples, rep.mean.shape[1]))
        return rep.mean[None] + np.einsum("tde,se->std", symmetric_sqrt(rep.covariance), z)


def symmetric_sqrt(cov: np.ndarray) -> np.ndarray:
    """``V diag(sqrt(lambda)) V^T`` of symmetric positive semi-definite ``cov (..., D, D)``: the
    square root that turns with a rotation of the axes, ``(R C R^T)^(1/2) = R C^(1/2) R^T``."""
    values, vectors = np.linalg.eigh(cov)
    return (vectors * np.sqrt(np.maximum(values, 0.0))[..., None, :]) @ np.swapaxes(vectors, -1, -2)


def _extrapolation_message(rep: Reproduction, input_range: np.ndarray) -> str:
    """Which inputs lie outside which training range, for the ``ExtrapolationWarning``."""
    low, high = input_range
    outside = rep.inputs[rep.extrapolated]
    worst = outside[np.argmax(np.abs(outside - (low + high) / 2).max(1))]
    ranges = ", ".join(
        f"coordinate {k} in [{lo:.4g}, {hi:.4g}]" for k, lo, hi in zip(rep.input_dims, low, high, strict=True)
    )
    return (
        f"{int(rep.extrapolated.sum())} of {len(rep.inputs)} inputs lie outside the training range "
        f"({ranges}), e.g. {np.array2string(worst, precision=4)}; the reproduction extrapolates there "
        "and its log_precision is lowered accordingly"
    )
