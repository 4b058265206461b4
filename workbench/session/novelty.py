"""How novel the current frame placement is against the demonstrations (a range check).

Precision (``|Sigma_hat^-1|``) only says how much the observed frames agree; it cannot see that
a frame was put where no demonstration put one -- the reproduction then extrapolates with full
confidence. This module compares the **distance between every two frames** now with the
distances in the demonstrations: a pair is *outside* when its distance leaves the demonstrated
range ``[low, high]`` widened on each side by :data:`NOVELTY_MARGIN` times its width. Distances
do not depend on where the whole configuration sits, so moving every frame together is not
novel; a frame dragged away from the others is.

Only pairs that matter are checked: both frames observed at some step of the reproduction, and
at least one of them movable. With the novelty gate on (:meth:`NoveltyMixin.set_novelty_gate`)
the confidence gate also closes at the steps where both frames of an outside pair are observed.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from workbench.session.checks import flag as check_flag

__all__ = ["NOVELTY_MARGIN", "Novelty", "PairRange", "NoveltyMixin", "pair_ranges"]

NOVELTY_MARGIN = 0.1
"""Tolerance on each side of a demonstrated distance range, as a fraction of its width."""


@dataclass(frozen=True)
class PairRange:
    """The distance of two frames now and in the demonstrations.

    Attributes
    ----------
    frame, other : the two frame names (``frame`` comes later in the task's frame list)
    distance : float, their distance now (task units)
    low, high : float, the smallest and largest distance in the demonstrations
    margin : float, the tolerance on each side (``NOVELTY_MARGIN * (high - low)``)
    """

    frame: str
    other: str
    distance: float
    low: float
    high: float
    margin: float

    @property
    def outside(self) -> bool:
        return not self.low - self.margin <= self.distance <= self.high + self.margin

    def message(self, unit: str = "") -> str:
        """Plain words, e.g. ``"dust_2 is farther from dust_pan than in any demonstration
        (0.62 m; demonstrations 0.20-0.45 m)"``; empty when inside the range."""
        if not self.outside:
            return ""
        side = "farther from" if self.distance > self.high else "closer to"
        unit = f" {unit}" if unit else ""
        return (
            f"{self.frame} is {side} {self.other} than in any demonstration "
            f"({self.distance:.2f}{unit}; demonstrations {self.low:.2f}-{self.high:.2f}{unit})"
        )


@dataclass(frozen=True)
class Novelty:
    """Every checked pair of frames and the ones outside the demonstrated range."""

    pairs: tuple[PairRange, ...]
    unit: str = ""

    @property
    def outside(self) -> tuple[PairRange, ...]:
        return tuple(p for p in self.pairs if p.outside)

    @property
    def novel(self) -> bool:
        return bool(self.outside)

    @property
    def message(self) -> str:
        """One sentence per outside pair, or an empty string when the placement is familiar."""
        return "; ".join(p.message(self.unit) for p in self.outside)


def pair_ranges(
    demo_positions: Sequence[Mapping[str, Sequence[float]]],
    positions: Mapping[str, Sequence[float]],
    pairs: Sequence[tuple[str, str]],
    margin: float = NOVELTY_MARGIN,
) -> tuple[PairRange, ...]:
    """Distance of each pair now against its range over the demonstrations.

    Parameters
    ----------
    demo_positions : one ``{name: (x, y)}`` per demonstration; a frame missing from one (never
        observed there) leaves that demonstration out for its pairs
    positions : ``{name: (x, y)}`` now
    pairs : ``(frame, other)`` names to check; a pair no demonstration holds is skipped
    margin : tolerance as a fraction of each range's width
    """
    out = []
    for frame, other in pairs:
        seen = [
            math.dist(demo[frame][:2], demo[other][:2])
            for demo in demo_positions
            if frame in demo and other in demo
        ]
        if not seen:
            continue
        low, high = min(seen), max(seen)
        distance = math.dist(positions[frame][:2], positions[other][:2])
        out.append(PairRange(frame, other, distance, low, high, margin * (high - low)))
    return tuple(out)


class NoveltyMixin:
    """:attr:`novelty` and the novelty gate; the state lives in
    :class:`workbench.session.core.Session`."""

    @property
    def novelty(self) -> Novelty:
        """The current frame placement against the demonstrations' (cached on the frames)."""
        with self._lock:
            return self._cached("novelty", self._output_key(), self._compute_novelty)

    @property
    def novelty_gate(self) -> bool:
        """Whether a novel placement closes the confidence gate (see :meth:`set_novelty_gate`)."""
        return self._novelty_gate

    def set_novelty_gate(self, flag: bool) -> None:  # noqa: FBT001 -- the event's args
        """Let a novel frame placement close the confidence gate (True) or only report it."""
        with self._lock:
            value = check_flag(flag, "flag")
            self._novelty_gate = value
            self._bump(threshold=True)  # the gate's cache key
            self._emit("set_novelty_gate", {"flag": value})

    def novelty_gate_steps(self) -> np.ndarray:
        """``(T,)`` bool: steps where both frames of an outside pair are observed (all False
        when the placement is familiar)."""
        with self._lock:
            available = self._availability()
            names = self.frame_names
            steps = np.zeros(len(self._t), dtype=bool)
            for pair in self.novelty.outside:
                steps |= available[:, names.index(pair.frame)] & available[:, names.index(pair.other)]
            return steps

    def _compute_novelty(self) -> Novelty:
        task = self.task
        names = task.frame_names
        seen_now = self._availability().any(axis=0)
        pairs = [
            (names[j], names[i])
            for j in range(len(names))
            for i in range(j)
            if seen_now[i] and seen_now[j]
            and (names[i] in task.movable_frames or names[j] in task.movable_frames)
        ]
        demo_positions = []
        for demo in self._demoset.demos:
            poses = {}
            available = np.asarray(demo.available, dtype=bool)
            for j, name in enumerate(names):
                steps = np.flatnonzero(available[:, j])
                if len(steps):  # the pose where the frame is first observed
                    poses[name] = task.poses_of(demo.A[steps[0]], demo.b[steps[0]])[name]
            demo_positions.append(poses)
        unit = task.output_units[task.position_dims[0]]
        return Novelty(pair_ranges(demo_positions, self._poses, pairs), unit)

