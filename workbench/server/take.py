"""A take: the tool's pose sampled while the user teaches a demonstration with the mouse, and its
resampling into a demonstration of the task (pure: no viser, no Session).

A take is a list of samples ``(wall time, tool position (3,), tool heading, frames observed)``
taken at a steady rate (:data:`SAMPLE_PERIOD`) while the user drags the tool's gizmo. Stopping
the take maps its wall-clock span onto the task's time range, whatever its length, and
resamples it to the task's number of steps (:func:`resample_take`): positions and heading are
interpolated linearly (the heading unwrapped first, so a turn through +-180 degrees stays a turn),
and the availability of each frame is held from the last sample at or before each step. So a
frame unticked during part of a take is missing only for that part of the demonstration -- the
part of the movement the user made while it was hidden -- and observed for the rest.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

__all__ = ["MAX_PAUSE", "SAMPLE_PERIOD", "STILL_DISTANCE", "Take", "TakeSample", "Trimmed",
           "resample_take", "trim_take"]

SAMPLE_PERIOD = 0.025
"""Seconds between two samples of a take (40 Hz)."""
STILL_DISTANCE = 1e-3
"""Metres (and radians of heading) the tool must move between two samples to count as moving."""
MAX_PAUSE = 1.0
"""Default longest pause (s) a take keeps; longer stillness is shortened to it (Teach panel)."""


@dataclass(frozen=True)
class TakeSample:
    """One sample of the tool during a take.

    Attributes
    ----------
    time : float, wall-clock seconds (any origin, increasing)
    position : (3,) tuple, the tool's x, y, z in the scene
    heading : float, the tool's rotation about the vertical (rad)
    observed : tuple of bool, per movable frame (in :attr:`Take.frame_names` order)
    """

    time: float
    position: tuple[float, float, float]
    heading: float
    observed: tuple[bool, ...]


class Take:
    """The samples of one take, appended from a sampler thread and read from others.

    Parameters
    ----------
    frame_names : the movable frames whose "observed" flag each sample records
    """

    def __init__(self, frame_names: Sequence[str]) -> None:
        self.frame_names = tuple(frame_names)
        self._samples: list[TakeSample] = []
        self._lock = threading.Lock()

    def add(
        self, time: float, position: Sequence[float], heading: float, observed: Mapping[str, bool]
    ) -> None:
        """Append a sample; ``observed`` maps each of :attr:`frame_names` to its flag.

        A sample not later than the previous one is dropped (a clock that did not advance).
        """
        values = tuple(float(v) for v in position)
        if len(values) != 3 or not all(math.isfinite(v) for v in (*values, heading, time)):
            raise ValueError(f"a take sample needs a finite time, (x, y, z) and heading, got "
                             f"{time!r}, {position!r}, {heading!r}")
        sample = TakeSample(float(time), values, float(heading),
                            tuple(bool(observed[n]) for n in self.frame_names))
        with self._lock:
            if self._samples and sample.time <= self._samples[-1].time:
                return
            self._samples.append(sample)

    @property
    def samples(self) -> list[TakeSample]:
        with self._lock:
            return list(self._samples)

    def __len__(self) -> int:
        with self._lock:
            return len(self._samples)

    @property
    def duration(self) -> float:
        """Wall-clock seconds from the first to the last sample (0 with fewer than two)."""
        with self._lock:
            return self._samples[-1].time - self._samples[0].time if len(self._samples) > 1 else 0.0

    def arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``times (N,)``, ``positions (N, 3)``, ``headings (N,)``, ``observed (N, P)`` bool."""
        samples = self.samples
        P = len(self.frame_names)
        return (
            np.array([s.time for s in samples], dtype=float),
            np.array([s.position for s in samples], dtype=float).reshape(-1, 3),
            np.array([s.heading for s in samples], dtype=float),
            np.array([s.observed for s in samples], dtype=bool).reshape(-1, P),
        )


@dataclass(frozen=True)
class Trimmed:
    """What :func:`trim_take` did: seconds of stillness dropped before the first movement and
    after the last one, and the pauses shortened (their number and the seconds they lost)."""

    lead: float
    tail: float
    pauses: int
    cut: float

    def describe(self) -> str:
        """One line for the Teach panel ("" when nothing was trimmed)."""
        parts = []
        if self.lead > 0.05 or self.tail > 0.05:
            parts.append(f"trimmed {self.lead:.1f} s of stillness before and {self.tail:.1f} s after")
        if self.pauses:
            parts.append(f"shortened {self.pauses} pause{'s' * (self.pauses > 1)} by {self.cut:.1f} s")
        return "; ".join(parts)


def trim_take(
    times: np.ndarray, positions: np.ndarray, headings: np.ndarray, max_pause: float = MAX_PAUSE,
    still: float = STILL_DISTANCE,
) -> tuple[np.ndarray, np.ndarray, Trimmed]:
    """The take the user meant: stillness before the first and after the last movement dropped,
    every pause longer than ``max_pause`` shortened to it.

    An interval between two samples is *still* when the tool moved less than ``still`` (metres,
    and radians of heading). The sample where the movement starts and the one where it ends are
    kept, so is every sample inside a pause (a frame unticked while the tool stood still stays
    unticked for that part): a long pause is compressed in time, not cut out.

    Parameters
    ----------
    times : (N,) increasing sample times (s); positions : (N, 3); headings : (N,)
    max_pause : longest still stretch kept as it was (s), > 0
    still : the movement threshold

    Returns
    -------
    keep : (M,) int, indices of the samples kept, in order
    new_times : (M,) their times, increasing, the first equal to ``times[keep[0]]``
    trimmed : what was done
    """
    if not max_pause > 0:
        raise ValueError(f"the longest pause must be a positive number of seconds, got {max_pause}")
    times = np.asarray(times, dtype=float)
    step = np.maximum(np.linalg.norm(np.diff(positions, axis=0), axis=1),
                      np.abs(np.diff(np.unwrap(headings))))
    moving = np.flatnonzero(step >= still)
    if moving.size == 0:
        raise ValueError("the take never moved the tool: press Record, drag the tool's gizmo, "
                         "then press Stop")
    first, last = int(moving[0]), int(moving[-1]) + 1  # the samples that start and end it
    keep = np.arange(first, last + 1)
    dt = np.diff(times[keep])
    is_still = step[first:last] < still
    pauses, cut = 0, 0.0
    edges = np.flatnonzero(np.diff(np.concatenate([[0], is_still.astype(np.int8), [0]])))
    for start, stop in zip(edges[::2], edges[1::2], strict=True):  # runs of still intervals
        length = dt[start:stop].sum()
        if length > max_pause:
            dt[start:stop] *= max_pause / length
            pauses, cut = pauses + 1, cut + length - max_pause
    new_times = times[first] + np.concatenate([[0.0], np.cumsum(dt)])
    report = Trimmed(float(times[first] - times[0]), float(times[-1] - times[last]), pauses, float(cut))
    return keep, new_times, report


def _check_take(times: np.ndarray, positions: np.ndarray, headings: np.ndarray, observed: np.ndarray,
                task_times: np.ndarray, base: np.ndarray) -> None:
    """``ValueError`` for a take too short to resample, out of order, or of the wrong shapes."""
    n = len(times)
    if n < 2 or not times[-1] > times[0]:
        raise ValueError(
            "the take is too short: press Record, drag the tool for a moment, then press Stop"
        )
    if np.any(np.diff(times) <= 0):
        raise ValueError("take sample times must be strictly increasing")
    if positions.shape != (n, 3) or headings.shape != (n,) or observed.ndim != 2 or len(observed) != n:
        raise ValueError(
            f"a take of {n} samples needs positions ({n}, 3), headings ({n},) and observed ({n}, P); "
            f"got {positions.shape}, {headings.shape}, {observed.shape}"
        )
    if base.ndim != 2 or len(base) != len(task_times):
        raise ValueError(f"base_outputs must be (T, D) with T = {len(task_times)}, got {base.shape}")


def resample_take(
    times: np.ndarray,
    positions: np.ndarray,
    headings: np.ndarray,
    observed: np.ndarray,
    task_times: np.ndarray,
    base_outputs: np.ndarray,
    position_dims: Sequence[int],
    heading_dim: int | None,
    heading_reference: float = 0.0,
) -> tuple[np.ndarray, np.ndarray]:
    """Resample a take onto the task's time grid.

    Parameters
    ----------
    times : (N,) increasing wall-clock times of the samples
    positions : (N, 3) tool positions; headings : (N,) tool headings (rad)
    observed : (N, P) bool, each movable frame's flag at each sample
    task_times : (T,) the task's time grid (``task.times()``); the take's first sample maps to
        ``task_times[0]`` and its last to ``task_times[-1]``
    base_outputs : (T, D) outputs for the dimensions the take does not set (e.g. the current
        reproduction): every output but the position and heading ones is copied from here
    position_dims : output indices of x, y (and z) -- taken from ``positions[:, :len]``
    heading_dim : output index of the heading, or None
    heading_reference : the heading is put on the ``2 pi`` branch nearest this at the first sample

    Returns
    -------
    samples : (T, 1 + D) rows ``[t, outputs...]`` (for ``Session.add_demonstration``)
    available : (T, P) bool, each frame's flag at the last sample at or before each step
    """
    times = np.asarray(times, dtype=float)
    positions = np.asarray(positions, dtype=float)
    headings = np.asarray(headings, dtype=float)
    observed = np.asarray(observed, dtype=bool)
    task_times = np.asarray(task_times, dtype=float)
    base = np.asarray(base_outputs, dtype=float)
    _check_take(times, positions, headings, observed, task_times, base)
    n = len(times)
    u = (times - times[0]) / (times[-1] - times[0])
    u_steps = (task_times - task_times[0]) / (task_times[-1] - task_times[0])
    outputs = base.copy()
    for k, dim in enumerate(position_dims):
        outputs[:, dim] = np.interp(u_steps, u, positions[:, k])
    if heading_dim is not None:
        unwrapped = np.unwrap(headings)
        unwrapped += 2 * math.pi * round((heading_reference - unwrapped[0]) / (2 * math.pi))
        outputs[:, heading_dim] = np.interp(u_steps, u, unwrapped)
    held = np.searchsorted(u, u_steps, side="right") - 1
    available = observed[np.clip(held, 0, n - 1)]
    return np.concatenate([task_times[:, None], outputs], axis=1), available
