"""How novel the current frame placement is against the demonstrations (a range check).

Precision (``|Sigma_hat^-1|``) only says how much the observed frames agree; it cannot see that
a frame was put where no demonstration put one -- the reproduction then extrapolates with full
confidence. This module compares the **distance between every two frames** now with the
distances in the demonstrations: a pair is *outside* when its distance leaves the demonstrated
range ``[low, high]`` widened on each side by :data:`NOVELTY_MARGIN` times its width. Distances
do not depend on where the whole configuration sits, so moving every frame together is not
novel; a frame dragged away from the others is.

Orientations are checked the same way: the **heading of a movable frame against the direction
from another frame to it** (``yaw_j - atan2(y_j - y_i, x_j - x_i)``, modulo the frame's symmetry
period) is compared with the demonstrated headings. Angles live on a circle, so their range is the
shortest arc holding every demonstrated value, widened on each side by :data:`NOVELTY_MARGIN` times
its width (at least :data:`MIN_ANGLE_MARGIN`). This relative heading, unlike the heading of one
frame against another's, does not flag the bundled default placement: with a few demonstrations
whose frames were turned independently, two frames' relative yaw is rarely covered.

For a 3D task (7-number poses ``(x, y, z, qw, qx, qy, qz)``) the distances are 3D; the heading
check is planar-only (a yaw against a direction in the plane) and is skipped, which
:attr:`Novelty.skipped` says.

Only pairs that matter are checked: both frames observed at some step of the reproduction, and
at least one of them movable (for headings: the turned one). With the novelty gate on
(:meth:`NoveltyMixin.set_novelty_gate`) the confidence gate also closes at the steps where both
frames of an outside pair are observed.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from workbench.session.checks import flag as check_flag
from workbench.session.journal import operation
from workbench.session.state import Part
from workbench.tasks.task import nearest_angle_branch, wrap_angle

__all__ = [
    "MIN_ANGLE_MARGIN", "NOVELTY_MARGIN", "AngleRange", "Novelty", "NoveltyMixin", "PairRange",
    "angle_ranges", "demonstrated_distances", "demonstrated_headings", "pair_ranges",
]

NOVELTY_MARGIN = 0.1
"""Tolerance on each side of a demonstrated range, as a fraction of its width."""

MIN_ANGLE_MARGIN = math.radians(2.0)
"""Smallest tolerance on each side of a demonstrated heading arc (rad): demonstrated headings
are read back from the frames' rotations, so a pose copied from a demonstration may differ from
it by rounding, and one demonstration alone gives an arc of width zero."""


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
class AngleRange:
    """The heading of ``frame`` against the direction from ``other`` to it, now and in the
    demonstrations.

    Attributes
    ----------
    frame, other : the turned frame and the frame the direction is taken from
    angle : float, the heading now (rad), on the branch nearest the arc's middle
    low : float, where the shortest arc holding every demonstrated heading starts (rad, in
        ``[-period / 2, period / 2)``); it ends at ``low + width``
    width : float, the arc's width (rad, ``0 <= width < period``)
    period : float, the turned frame's symmetry period (rad)
    margin : float, the tolerance on each side (rad)
    """

    frame: str
    other: str
    angle: float
    low: float
    width: float
    period: float
    margin: float

    @property
    def high(self) -> float:
        return self.low + self.width

    @property
    def excess(self) -> float:
        """How far (rad) the heading is turned beyond the nearest demonstrated one; 0 inside
        the arc."""
        return max(0.0, abs(self.angle - (self.low + self.width / 2)) - self.width / 2)

    @property
    def outside(self) -> bool:
        return self.excess > self.margin

    def message(self, unit: str = "") -> str:  # noqa: ARG002 -- same call as PairRange's
        """Plain words, e.g. ``"dust_pan is turned 129° from any demonstration (heading against
        the line from robot: now 130°, demonstrations -101° to -34°)"``; empty when inside.
        The heading now is shown in ``[-180°, 180°)``."""
        if not self.outside:
            return ""
        deg = math.degrees
        return (
            f"{self.frame} is turned {deg(self.excess):.0f}° from any demonstration (heading "
            f"against the line from {self.other}: now {deg(wrap_angle(self.angle)):.0f}°, "
            f"demonstrations {deg(self.low):.0f}° to {deg(self.high):.0f}°)"
        )


@dataclass(frozen=True)
class Novelty:
    """Every checked pair of frames and the ones outside the demonstrated range."""

    pairs: tuple[PairRange, ...]
    unit: str = ""
    angles: tuple[AngleRange, ...] = ()
    skipped: str = ""
    """Why a check was not made (empty when all were): the heading check on a 3D task."""

    @property
    def outside(self) -> tuple[PairRange | AngleRange, ...]:
        """Every outside distance and heading (both name ``frame`` and ``other``)."""
        return tuple(p for p in (*self.pairs, *self.angles) if p.outside)

    @property
    def novel(self) -> bool:
        return bool(self.outside)

    @property
    def message(self) -> str:
        """One sentence per outside distance and per turned frame (its largest excess), or an
        empty string when the placement is familiar."""
        turned: dict[str, AngleRange] = {}
        for a in self.angles:
            if a.outside and (a.frame not in turned or a.excess > turned[a.frame].excess):
                turned[a.frame] = a
        parts = [p.message(self.unit) for p in self.pairs if p.outside]
        return "; ".join(parts + [a.message() for a in turned.values()])


SPATIAL_HEADINGS_SKIPPED = (
    "the heading check is planar-only (a frame's yaw against the direction from another frame in the "
    "plane) and is skipped for this task's 3D frames; only the distances between frames are checked"
)


def _position(pose: Sequence[float]) -> Sequence[float]:
    """``(x, y)`` of a planar pose ``(x, y, yaw)``, ``(x, y, z)`` of a 3D pose (7 numbers)."""
    return pose[:3] if len(pose) == 7 else pose[:2]


def demonstrated_distances(
    demo_positions: Sequence[Mapping[str, Sequence[float]]], pairs: Sequence[tuple[str, str]]
) -> dict[tuple[str, str], tuple[float, float]]:
    """The smallest and largest distance ``(low, high)`` of each pair over the demonstrations
    (see :func:`pair_ranges`); a pair no demonstration holds is left out."""
    out = {}
    for frame, other in pairs:
        seen = [
            math.dist(_position(demo[frame]), _position(demo[other]))
            for demo in demo_positions
            if frame in demo and other in demo
        ]
        if seen:
            out[(frame, other)] = (min(seen), max(seen))
    return out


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
    return _pair_ranges(demonstrated_distances(demo_positions, pairs), positions, pairs, margin)


def _pair_ranges(
    demonstrated: Mapping[tuple[str, str], tuple[float, float]],
    positions: Mapping[str, Sequence[float]],
    pairs: Sequence[tuple[str, str]],
    margin: float,
) -> tuple[PairRange, ...]:
    out = []
    for frame, other in pairs:
        if (frame, other) not in demonstrated:
            continue
        low, high = demonstrated[(frame, other)]
        distance = math.dist(_position(positions[frame]), _position(positions[other]))
        out.append(PairRange(frame, other, distance, low, high, margin * (high - low)))
    return tuple(out)


def heading_arc(angles: Sequence[float], period: float) -> tuple[float, float]:
    """The shortest arc holding every angle: ``(low, width)``, ``low`` in ``[-period/2, period/2)``.

    The arc is the circle minus its largest gap between two neighbouring angles (modulo
    ``period``); one angle gives width 0.
    """
    values = np.sort(np.mod(np.asarray(angles, dtype=float), period))
    gaps = np.diff(np.append(values, values[0] + period))
    largest = int(np.argmax(gaps))
    low = float(values[(largest + 1) % len(values)])
    low = float(nearest_angle_branch(low, 0.0, period))
    return (-period / 2 if low >= period / 2 else low), float(period - gaps[largest])


def facing(pose: Sequence[float], seen_from: Sequence[float]) -> float:
    """Heading (rad, unwrapped) of the frame at ``pose = (x, y, yaw)`` against the direction
    from ``seen_from`` to it."""
    return float(pose[2]) - math.atan2(pose[1] - seen_from[1], pose[0] - seen_from[0])


def demonstrated_headings(
    demo_poses: Sequence[Mapping[str, Sequence[float]]],
    pairs: Sequence[tuple[str, str]],
    periods: Mapping[str, float],
) -> dict[tuple[str, str], tuple[float, float]]:
    """The shortest arc ``(low, width)`` holding each pair's demonstrated headings (see
    :func:`angle_ranges`); a pair no demonstration holds is left out."""
    out = {}
    for frame, other in pairs:
        seen = [facing(d[frame], d[other]) for d in demo_poses if frame in d and other in d]
        if seen:
            out[(frame, other)] = heading_arc(seen, float(periods[frame]))
    return out


def angle_ranges(
    demo_poses: Sequence[Mapping[str, Sequence[float]]],
    poses: Mapping[str, Sequence[float]],
    pairs: Sequence[tuple[str, str]],
    periods: Mapping[str, float],
    margin: float = NOVELTY_MARGIN,
) -> tuple[AngleRange, ...]:
    """Heading of each turned frame against the direction from the other, now against the arc
    of its demonstrated values.

    Parameters
    ----------
    demo_poses : one ``{name: (x, y, yaw)}`` per demonstration; a frame missing from one leaves
        that demonstration out for its pairs
    poses : ``{name: (x, y, yaw)}`` now
    pairs : ``(frame, other)``: the turned frame and the one the direction is taken from; a pair
        no demonstration holds is skipped
    periods : ``{name: symmetry period (rad)}`` of every turned frame
    margin : tolerance as a fraction of each arc's width (at least :data:`MIN_ANGLE_MARGIN`)
    """
    return _angle_ranges(demonstrated_headings(demo_poses, pairs, periods), poses, pairs, periods, margin)


def _angle_ranges(
    demonstrated: Mapping[tuple[str, str], tuple[float, float]],
    poses: Mapping[str, Sequence[float]],
    pairs: Sequence[tuple[str, str]],
    periods: Mapping[str, float],
    margin: float,
) -> tuple[AngleRange, ...]:
    out = []
    for frame, other in pairs:
        if (frame, other) not in demonstrated:
            continue
        low, width = demonstrated[(frame, other)]
        period = float(periods[frame])
        angle = nearest_angle_branch(facing(poses[frame], poses[other]), low + width / 2, period)
        tolerance = max(margin * width, MIN_ANGLE_MARGIN)
        out.append(AngleRange(frame, other, float(angle), low, width, period, tolerance))
    return tuple(out)


class NoveltyMixin:
    """:attr:`novelty` and the novelty gate."""

    STATE = {
        "novelty_gate": Part("whether a novel placement closes the confidence gate", group="threshold",
                             recorded="novelty_gate", load=bool, default=False),
    }

    @property
    def novelty(self) -> Novelty:
        """The current frame placement against the demonstrations' (cached on the frames)."""
        return self.outputs.get("novelty", self._compute_novelty)

    @property
    def novelty_gate(self) -> bool:
        """Whether a novel placement closes the confidence gate (see :meth:`set_novelty_gate`)."""
        return self.state.novelty_gate

    @operation(undoes="the novelty gate option", text=lambda a: (
        f"novel placement {'closes' if a.get('flag') else 'does not close'} the gate"))
    def set_novelty_gate(self, flag: bool) -> None:  # noqa: FBT001 -- the event's args
        """Let a novel frame placement close the confidence gate (True) or only report it."""
        with self.lock:
            value = check_flag(flag, "flag")
            self.state.set(novelty_gate=value)
            self.emit("set_novelty_gate", {"flag": value})

    def novelty_gate_steps(self) -> np.ndarray:
        """``(T,)`` bool: steps where both frames of an outside pair are observed (all False
        when the placement is familiar)."""
        with self.lock:
            available = self.current_availability()
            names = self.frame_names
            steps = np.zeros(len(self.grid), dtype=bool)
            for pair in self.novelty.outside:
                steps |= available[:, names.index(pair.frame)] & available[:, names.index(pair.other)]
            return steps

    def _compute_novelty(self) -> Novelty:
        task = self.task
        names = task.frame_names
        seen_now = self.current_availability().any(axis=0)
        movable = set(task.movable_frames)
        pairs = [
            (names[j], names[i])
            for j in range(len(names))
            for i in range(j)
            if seen_now[i] and seen_now[j] and (names[i] in movable or names[j] in movable)
        ]
        turned = [
            (names[j], names[i])
            for j in range(len(names))
            for i in range(len(names))
            if i != j and seen_now[i] and seen_now[j] and names[j] in movable
        ]
        distances, headings, periods = self._demonstrated_ranges()
        unit = task.output_units[task.position_dims[0]]
        poses = self.state.poses
        spatial = any(len(pose) == 7 for pose in poses.values())
        return Novelty(
            _pair_ranges(distances, poses, pairs, NOVELTY_MARGIN), unit,
            () if spatial else _angle_ranges(headings, poses, turned, periods, NOVELTY_MARGIN),
            SPATIAL_HEADINGS_SKIPPED if spatial else "",
        )

    def _demonstrated_ranges(self) -> tuple[dict, dict, dict]:
        """Every pair's demonstrated distance range and heading arc (each frame's pose where it is
        first observed in each demonstration), and the frames' symmetry periods: they depend on
        the dataset alone, so a drag only compares the current poses with them."""

        def compute() -> tuple[dict, dict, dict]:
            task = self.task
            names = task.frame_names
            demo_positions = []
            for demo in self.state.demoset.demos:
                poses = {}
                available = np.asarray(demo.available, dtype=bool)
                for j, name in enumerate(names):
                    steps = np.flatnonzero(available[:, j])
                    if len(steps):  # the pose where the frame is first observed
                        poses[name] = task.poses_of(demo.A[steps[0]], demo.b[steps[0]])[name]
                demo_positions.append(poses)
            every = [(a, b) for a in names for b in names if a != b]
            periods = {f.name: f.symmetry_period for f in task.frames}
            spatial = any(len(pose) == 7 for poses in demo_positions for pose in poses.values())
            return (
                demonstrated_distances(demo_positions, every),
                {} if spatial else demonstrated_headings(demo_positions, every, periods),
                periods,
            )

        return self.outputs.get("demonstrated_ranges", compute)
