"""The stacked training data of a fit and the fixed settings of its M-steps, computed once per fit."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from functools import cached_property
from typing import Any, NamedTuple

import numpy as np

from workbench.model.data import Demonstration, stack
from workbench.model.pose_training import PosePoints
from workbench.model.products import FrameGroups


@dataclass(frozen=True)
class TrainingSet:
    """Stacked demonstrations and what EM needs of them, computed once per fit.

    Only what the E- and M-steps read is kept: the per-step inverses of the frames (in
    ``groups``, whose ``A`` and ``b`` are not kept) and the centred local points.

    Attributes
    ----------
    data : (N, d) array
    available : (N, P) bool array, the paper's ``V_n`` (and, by columns, ``W_j``)
    groups : FrameGroups of the N steps (``FrameGroups.inverses_of_frames``)
    centre : (P, d) array, mean of the observed local points of each frame
    centred : (P, N, d) array, ``A_{n,j}^-1 (xi_n - b_{n,j}) - centre_j`` (centring keeps the
        second moments free of cancellation far from the origin)
    demo : (N,) int array, the demonstration of each point (for the evidence in demonstrations)
    """

    data: np.ndarray
    available: np.ndarray
    groups: FrameGroups
    centre: np.ndarray
    centred: np.ndarray
    demo: np.ndarray
    pose: PosePoints | None = None  # the points seen through a frame with an estimated pose

    @classmethod
    def from_demos(cls, demos: Sequence[Demonstration] | Demonstration) -> TrainingSet:
        data, A, b, available = stack(demos)
        groups = FrameGroups.inverses_of_frames(A, b, available)
        del A, b  # the stacked frames are not needed past their inverses
        centred = np.ascontiguousarray(groups.local(data).transpose(1, 0, 2))  # (P, N, d)
        counts = np.maximum(available.sum(0), 1).astype(float)
        centre = np.stack(
            [available[:, j].astype(float) @ centred[j] for j in range(centred.shape[0])]
        ) / counts[:, None]
        for a in range(centred.shape[2]):  # coordinate by coordinate: long inner loops, the same numbers
            centred[..., a] -= centre[:, None, a]
        demos = [demos] if isinstance(demos, Demonstration) else list(demos)
        demo = np.repeat(np.arange(len(demos)), [m.n_steps for m in demos])
        return cls(data, available, groups, centre, centred, demo, PosePoints.of(demos))

    @property
    def n_points(self) -> int:
        return self.data.shape[0]

    def outer_products(self, part: slice) -> np.ndarray:
        """``c c^T`` of the centred local points of steps ``part``, flattened: ``(P, n, d * d)``.
        They do not change during EM: for the whole set (one chunk) they are kept after the first
        E-step."""
        if part.start == 0 and part.stop == self.n_points:
            cached = self.__dict__.get("_outer")
            if cached is None:
                cached = self.__dict__["_outer"] = _outer(self.centred)
            return cached
        return _outer(self.centred[:, part])

    @cached_property
    def stamps(self) -> np.ndarray:
        """The distinct time stamps, sorted: ``(T,)`` (the time bins' check, the time resolution)."""
        return np.unique(self.data[:, 0])

    @cached_property
    def n_demos(self) -> int:
        """Number of demonstrations (those of ``demo``)."""
        return int(self.demo.max()) + 1

    @cached_property
    def all_observed(self) -> bool:
        """Whether every frame is observed at every step (the E- and M-steps' fast paths)."""
        return bool(self.available.all())


class StatisticsSettings(NamedTuple):
    """The fixed inputs of every M-step's ``weighted_frame_statistics``: ``Psi_j`` (the FramePrior,
    whose ``scale`` is computed where some evidence is low), the regularisation ``(P, d)``,
    ``min_evidence`` and ``min_demonstrations``."""

    scale: Any
    reg: np.ndarray
    min_evidence: float
    min_demos: float


def _outer(centred: np.ndarray) -> np.ndarray:
    """``(P, n, d)`` -> the flattened outer products ``(P, n, d * d)``, entry by entry (long inner
    loops; the products of the broadcast ``c[..., :, None] * c[..., None, :]``)."""
    n_frames, n, d = centred.shape
    out = np.empty((n_frames, n, d, d))
    for a in range(d):
        for b in range(d):
            np.multiply(centred[..., a], centred[..., b], out=out[..., a, b])
    return out.reshape(n_frames, n, d * d)
