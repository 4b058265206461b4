"""What the reproduction is compared with: the "every frame seen" reference and where the
confidence gate is closed, with the frames that are not seen there.

* :attr:`ComparisonMixin.reference_reproduction`: the reproduction of the same poses with every
  frame observed at every step -- the path a hidden or windowed frame is drawn against.
* :meth:`ComparisonMixin.gated_intervals`: the gated steps as time intervals, each naming the
  movable frames not observed anywhere in it (``"2.1-3.8 s, dust_1 not seen"``).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from workbench.model import Reproduction

__all__ = ["ComparisonMixin", "GatedInterval", "gated_intervals"]


@dataclass(frozen=True)
class GatedInterval:
    """A run of gated steps.

    Attributes
    ----------
    t0, t1 : float, the times of its first and last step
    steps : int, how many steps
    unseen : tuple of str, the movable frames not observed at any of its steps
    """

    t0: float
    t1: float
    steps: int
    unseen: tuple[str, ...]

    @property
    def text(self) -> str:
        """E.g. ``"2.1-3.8 s, dust_1 not seen"`` (or ``"..., every frame seen"``)."""
        if self.unseen:
            who = " and ".join(self.unseen) + " not seen"
        else:
            who = "every frame seen"
        return f"{self.t0:.1f}-{self.t1:.1f} s, {who}"


def gated_intervals(
    t: np.ndarray, gate: np.ndarray, available: np.ndarray, names: Sequence[str],
    movable: Sequence[str],
) -> tuple[GatedInterval, ...]:
    """The runs of ``True`` in ``gate`` as intervals.

    Parameters
    ----------
    t : (T,) times; gate : (T,) bool; available : (T, P) bool, where each frame is observed
    names : the P frame names; movable : the names that may be hidden (the others are ignored)
    """
    gate = np.asarray(gate, dtype=bool)
    edges = np.flatnonzero(np.diff(np.concatenate([[0], gate.astype(np.int8), [0]])))
    out = []
    for start, stop in zip(edges[::2], edges[1::2], strict=True):
        seen = np.asarray(available[start:stop]).any(axis=0)
        unseen = tuple(n for j, n in enumerate(names) if n in movable and not seen[j])
        out.append(GatedInterval(float(t[start]), float(t[stop - 1]), int(stop - start), unseen))
    return tuple(out)


class ComparisonMixin:
    """The reference reproduction and the gated intervals."""

    @property
    def reference_reproduction(self) -> Reproduction:
        """The reproduction of the current poses with every frame observed throughout (cached;
        the same object as :attr:`reproduction` when nothing is hidden or windowed)."""
        with self.lock:
            if self.current_availability().all():
                return self.reproduction
            return self.outputs.get("reference", lambda: self.reproduce(self.task_parameters(self.grid)))

    def gated_intervals(self) -> tuple[GatedInterval, ...]:
        """The gated steps (:attr:`confidence_gate`) as intervals naming the unseen frames."""
        with self.lock:
            return gated_intervals(
                self.grid, self.confidence_gate, self.current_availability(), self.frame_names,
                self.movable_frames,
            )
