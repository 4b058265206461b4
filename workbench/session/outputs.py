"""What a Session computes from its state: reproduction, flow tube, confidence gate, frame
Gaussians. Each is cached on the parts of the state it read (:mod:`workbench.session.derived`)."""

from __future__ import annotations

import functools
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
import trimesh

from workbench.model import Reproduction
from workbench.session.checks import number
from workbench.session.frames import default_frames
from workbench.tube import TUBE_RING, tube_faces, tube_vertices

__all__ = ["FrameGaussians", "OutputsMixin", "threshold_below"]


@dataclass(frozen=True)
class FrameGaussians:
    """The model's Gaussians of one frame mapped to the workspace by the frame's current pose
    (Fig. 3 style), outputs only.

    Attributes
    ----------
    means : (K, D) array, ``A Z^mu + b`` output block
    covariances : (K, D, D) array, ``A Z^Sigma A^T`` output block
    evidence : (K,) array in [0, 1], ``model.evidence_share_[:, j]``: how much of the points a
        component needs it saw in this frame (1: plenty; near 0: the Gaussian is the broad
        low-evidence widening and says almost nothing, so a view fades or hides it)
    """

    means: np.ndarray
    covariances: np.ndarray
    evidence: np.ndarray


class OutputsMixin:
    """The Session's outputs, each derived from the state (:attr:`Session.outputs`)."""

    @property
    def reproduction(self) -> Reproduction:
        """The GMR reproduction for the current frames and settings (cached)."""

        def compute() -> Reproduction:
            self.stats["reproductions"] += 1
            return self.reproduce(self.memory.task)  # the frames, with the remembered ones (memory.py)

        return self.outputs.get("reproduction", compute)

    def reproduce(self, task, model=None) -> Reproduction:
        """The current model's (or ``model``'s) reproduction on the time grid for task parameters
        ``task``, with the current reproduction settings (not cached)."""
        settings = self.state.settings
        model = self.state.model if model is None else model
        return model.reproduce(self.grid, task, fusion=settings["fusion"], covariance=settings["covariance"])

    @property
    def tube(self) -> trimesh.Trimesh:
        """Flow tube of the reproduction: 1-sigma position covariance ellipses along the mean
        (positions as drawn: ``task.position``; a 2-D task's tube lies at the surface height)."""
        return self.outputs.get("tube", self._compute_tube)

    def coarse_tube(self, every: int, ring: int) -> trimesh.Trimesh:
        """:attr:`tube` at a lower detail (cached): a ring of ``ring`` vertices at every
        ``every``-th step and at the last one. A view shows it while a frame is being dragged,
        where a redraw is due every 50 ms; the full tube follows when the drag ends."""
        if every < 1 or ring < 3:
            raise ValueError(f"coarse_tube needs every >= 1 and ring >= 3, got {every} and {ring}")
        return self.outputs.get("coarse_tube", lambda: self._compute_tube(every, ring), (every, ring))

    def _compute_tube(self, every: int = 1, ring: int = TUBE_RING) -> trimesh.Trimesh:
        vertices = self.tube_vertices(every, ring)
        return trimesh.Trimesh(vertices=vertices, faces=tube_faces(len(vertices) // ring, ring),
                               process=False)

    def tube_vertices(
        self, every: int = 1, ring: int = TUBE_RING, out: np.ndarray | None = None
    ) -> np.ndarray:
        """The vertices ``(n * ring, 3)`` of :attr:`tube` (``every`` 1, ``ring`` ``TUBE_RING``)
        or :meth:`coarse_tube` (``n`` rings), computed anew (not cached) into ``out`` if it has
        their shape: a view updating its tube reuses its buffer and the faces
        (``workbench.tube.tube_faces(n, ring)``), which stay as long as the steps do."""
        if every < 1 or ring < 3:
            raise ValueError(f"a tube needs every >= 1 and ring >= 3, got {every} and {ring}")
        with self.lock:
            rep = self.reproduction
            dims = self.task.position_dims
            steps, block = _tube_index(len(rep.t), every, tuple(dims))
            covariance = np.zeros((len(steps), 3, 3))
            covariance[:, : len(dims), : len(dims)] = rep.covariance[block]
            if len(dims) == 2:  # a flat ribbon has no height: give it a hair of thickness to stay a tube
                covariance[:, 2, 2] = 1e-8
            # the GMR covariances were factorised (reproduce refuses any that is not positive
            # definite), so their position blocks are too: no second check per redraw
            vertices = tube_vertices(self.task.position(rep.mean[steps]), covariance, ring=ring,
                                     validate=False, out=out)
            self.stats["tubes"] += 1
            return vertices

    @property
    def log10_precision(self) -> np.ndarray:
        """``log10 |Sigma_hat_n^-1|``, ``(T,)``."""
        return self.reproduction.log_precision / math.log(10.0)

    @property
    def confidence_gate(self) -> np.ndarray:
        """``(T,)`` bool: steps whose ``log10`` precision is below the confidence threshold,
        where a robot should wait (e.g. for an occluded frame to reappear); with the novelty
        gate on, also the steps a novel frame placement affects (``novelty_gate_steps``)."""

        def compute() -> np.ndarray:
            self.stats["gates"] += 1
            gate = self.log10_precision < self.state.threshold
            if self.state.novelty_gate:  # a placement no demonstration had closes it too
                gate |= self.novelty_gate_steps()
            return gate

        return self.outputs.get("gate", compute).copy()

    @property
    def frame_gaussians(self) -> dict[str, FrameGaussians]:
        """Each frame's Gaussians mapped to the workspace by its current pose (Fig. 3), cached."""
        return self.outputs.get("gaussians", self._compute_gaussians)

    def _compute_gaussians(self) -> dict[str, FrameGaussians]:
        model = self.state.model
        frames = self.task_parameters(self.grid[:1])
        share = getattr(model, "evidence_share_", None)
        # a drag moves one frame: the others' Gaussians are those of the last computation
        # (the same model and the same frame, bit for bit)
        kept = self.__dict__.get("_kept_gaussians", {})
        out, keys = {}, {}
        for j, name in enumerate(self.frame_names):
            A, b = frames.A[0, j], frames.b[0, j]
            keys[name] = (model, A.tobytes(), b.tobytes())
            last = kept.get(name)
            if last is not None and last[0][0] is model and last[0][1:] == keys[name][1:]:
                out[name] = last[1]
                continue
            means = model.means_[j] @ A.T + b  # (K, d)
            covs = A @ model.covariances_[j] @ A.T
            evidence = np.ones(len(means)) if share is None else share[:, j].copy()
            out[name] = FrameGaussians(means[:, 1:].copy(), covs[:, 1:, 1:].copy(), evidence)
        self.__dict__["_kept_gaussians"] = {name: (keys[name], out[name]) for name in out}
        self.stats["gaussians"] += 1
        return out

    def output_at(self, t: float | None = None) -> np.ndarray:
        """The reproduced outputs at time ``t`` (default: playback time), ``(D,)``, linearly
        interpolated between the reproduction's steps."""
        t = self.state.time if t is None else number(t, "t")
        rep = self.reproduction
        return np.array([np.interp(t, rep.t, rep.mean[:, i]) for i in range(rep.mean.shape[1])])

    @property
    def default_confidence_threshold(self) -> float:
        """The threshold :meth:`reset` restores (and a new Session starts with): one decade below
        the least precise step of the *current* model with every frame at its default pose and
        observed throughout, rounded down to a tenth -- nothing is gated until information goes
        missing.

        It is derived from the current dataset, model and reproduction settings only (not from
        the construction-time model, not from the frames' current poses), so replaying a
        session's events -- even of a session recorded mid-way, after refits -- restores the
        same value at every ``reset``. Cached until the dataset or model changes.
        """
        return self.outputs.get("default_threshold", lambda: default_threshold(
            self.task, self.grid, self.reference_yaws, self.state.model, self.state.settings,
        ))


@functools.lru_cache(maxsize=16)
def _tube_index(n_steps: int, every: int, dims: tuple[int, ...]) -> tuple[np.ndarray, tuple]:
    """The steps ``(n,)`` of a tube with a ring at every ``every``-th step and the last, and the
    index of their position blocks ``(n, len(dims), len(dims))`` in a covariance ``(T, D, D)``."""
    steps = np.unique(np.r_[np.arange(0, n_steps, every), n_steps - 1])
    steps.setflags(write=False)
    return steps, np.ix_(steps, list(dims), list(dims))


def default_threshold(
    task, grid: np.ndarray, reference_yaws: Mapping[str, float], model, settings: Mapping[str, Any]
) -> float:
    """The default confidence threshold of ``model`` on ``task`` with its frames at their default
    poses (:func:`~workbench.session.frames.default_frames`), observed throughout, on the time
    ``grid (T,)`` (:attr:`OutputsMixin.default_confidence_threshold`)."""
    frames = task.task_parameters(default_frames(task)["poses"], grid, reference_yaws=reference_yaws)
    rep = model.reproduce(grid, frames, fusion=settings["fusion"], covariance=settings["covariance"])
    return threshold_below(rep.log_precision / math.log(10.0))


def threshold_below(log10_precision: np.ndarray) -> float:
    """The default confidence threshold of a reproduction whose ``log10 |Sigma_hat^-1|`` is
    ``log10_precision (T,)``: one decade below its least precise step, rounded down to a tenth."""
    return math.floor((float(np.min(log10_precision)) - 1.0) * 10.0) / 10.0
