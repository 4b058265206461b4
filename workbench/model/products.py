"""Per-step products of the linearly transformed component Gaussians (eqs 1-2, 10).

Task frames are usually constant over long stretches (constant per demonstration in the dust
task), so the products are computed once per run of equal consecutive ``(A_n, b_n, V_n)`` and
gathered back to the time steps: exact, and 100x cheaper than one product per step.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from workbench.model.data import constant_runs
from workbench.model.gaussian import inverse_cholesky, product_of_gaussians


@dataclass(frozen=True)
class FrameGroups:
    """Runs of equal consecutive frame configurations of a stack of steps.

    Attributes
    ----------
    A : (U, P, d, d) array; unobserved frames are replaced by the identity
    b : (U, P, d) array; unobserved frames are replaced by 0
    available : (U, P) bool array
    index : (N,) int array, the group of each step
    """

    A: np.ndarray
    b: np.ndarray
    available: np.ndarray
    index: np.ndarray

    @classmethod
    def from_frames(cls, A: np.ndarray, b: np.ndarray, available: np.ndarray) -> FrameGroups:
        """Group steps ``A (N, P, d, d)``, ``b (N, P, d)``, ``available (N, P)`` by configuration."""
        n, p, d, _ = A.shape
        A = np.where(available[..., None, None], A, np.eye(d))
        b = np.where(available[..., None], b, 0.0)
        keys = np.concatenate([A.reshape(n, -1), b.reshape(n, -1), available], axis=1)
        first, index = constant_runs(keys)
        return cls(A[first], b[first], available[first], index)

    def local(self, data: np.ndarray) -> np.ndarray:
        """``solve(A, xi - b)`` for each step and frame: ``data (N, d)`` -> ``(N, P, d)``."""
        diff = data[:, None, :] - self.b[self.index]
        return np.linalg.solve(self.A[self.index], diff[..., None])[..., 0]

    def inverse_A(self) -> np.ndarray:
        """``A^-1`` of each group and frame, ``(U, P, d, d)`` (only U * P small solves)."""
        eye = np.broadcast_to(np.eye(self.A.shape[-1]), self.A.shape)
        return np.linalg.solve(self.A, eye)


def transformed_precisions(
    groups: FrameGroups, means: np.ndarray, covariances: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Precision and precision-weighted mean of ``N(A Z^mu + b, A Z^Sigma A^T)`` (eq 1).

    Parameters
    ----------
    means : (P, K, d) array, ``Z^mu``
    covariances : (P, K, d, d) array, ``Z^Sigma``

    Returns
    -------
    precisions : (U, K, P, d, d) array, ``(A Z^Sigma A^T)^-1 = A^-T Z^Sigma^-1 A^-1``
    precision_means : (U, K, P, d) array, ``(A Z^Sigma A^T)^-1 (A Z^mu + b)``
    """
    inv_chol, _ = inverse_cholesky(covariances, "local covariance Z^Sigma")
    whitener = np.einsum("pkde,upef->ukpdf", inv_chol, groups.inverse_A())
    precisions = np.swapaxes(whitener, -1, -2) @ whitener
    global_means = np.einsum("upde,pke->ukpd", groups.A, means) + groups.b[:, None, :, :]
    precision_means = np.einsum("ukpde,ukpe->ukpd", precisions, global_means)
    return precisions, precision_means


def component_products(
    groups: FrameGroups, means: np.ndarray, covariances: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``N(mu_{n,i}, Sigma_{n,i})``: product over the available frames of each group (eqs 1-2).

    Returns
    -------
    mean : (U, K, d) array
    precision : (U, K, d, d) array, ``Sigma_{n,i}^-1``
    logdet_precision : (U, K) array
    """
    precisions, precision_means = transformed_precisions(groups, means, covariances)
    return product_of_gaussians(precisions, precision_means, groups.available[:, None, :])


def transformed_covariances(groups: FrameGroups, covariances: np.ndarray) -> np.ndarray:
    """``Sigma_{n,i,j} = A_{n,j} Z^Sigma_{i,j} A_{n,j}^T`` (eq 10): ``(U, P, K, d, d)``."""
    return np.einsum("upde,pkef,upgf->upkdg", groups.A, covariances, groups.A)
