"""The importance and precision plots of ``session.rrd``: curves drawn as 2-D line strips, x = the
reproduction's time (s), in a 2-D view.

Why line strips and not rerun time series: a rerun time series is plotted against the *active*
timeline, so the curves of every event, all indexed on the ``time`` timeline, were drawn over each
other. A line strip is one value per event (latest-at on the ``event`` timeline), so scrubbing the
``event`` timeline shows the curves of that event only, while their x axis stays the
reproduction's time. The axes (frame, ticks, labels) are line strips and labelled points too.

Series are named in a legend row above each plot (:func:`legend`), never on the curves: rerun
draws a line strip's label at the strip's middle, so the curves' names piled up mid-plot.

A 2-D view's y axis points down, so a value ``v`` in ``[lo, hi]`` is drawn at
``y = -(v - lo) / (hi - lo) * height``; ``height`` is half the time span, so a plot is 2:1.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class PlotBox:
    """A plot's frame: x from ``t0`` to ``t1`` (s), values from ``lo`` to ``hi``."""

    t0: float
    t1: float
    lo: float
    hi: float

    @property
    def height(self) -> float:
        return 0.5 * (self.t1 - self.t0)

    def points(self, t: np.ndarray, values: np.ndarray) -> np.ndarray:
        """``(N, 2)`` plot coordinates of ``values (N,)`` at times ``t (N,)``."""
        t = np.asarray(t, dtype=float)
        y = (np.asarray(values, dtype=float) - self.lo) / (self.hi - self.lo)
        return np.column_stack([t, -np.clip(y, -0.05, 1.05) * self.height]).astype(np.float32)

    def bounds(self) -> tuple[list[float], list[float]]:
        """``(x_range, y_range)`` of the plot and its tick labels, for the view's visual bounds."""
        pad = 0.08 * (self.t1 - self.t0)
        return [self.t0 - 1.5 * pad, self.t1 + 0.5 * pad], [-self.height - 1.1 * pad, 2.0 * pad]


def nice_ticks(lo: float, hi: float, n: int = 4) -> np.ndarray:
    """About ``n`` round tick values covering ``[lo, hi]`` (steps of 1, 2 or 5 times 10^k)."""
    span = max(hi - lo, 1e-9)
    raw = span / n
    magnitude = 10.0 ** math.floor(math.log10(raw))
    step = next(m * magnitude for m in (1.0, 2.0, 5.0, 10.0) if m * magnitude >= raw)
    first = math.ceil(lo / step - 1e-9) * step
    return np.arange(first, hi + 1e-9 * span, step)


def value_range(values: np.ndarray, *extra: float) -> tuple[float, float]:
    """A round ``(lo, hi)`` holding the finite ``values`` and ``extra`` (e.g. a threshold)."""
    finite = np.asarray(values, dtype=float)
    finite = np.concatenate([finite[np.isfinite(finite)], [v for v in extra if math.isfinite(v)]])
    if finite.size == 0:
        return 0.0, 1.0
    lo, hi = float(finite.min()), float(finite.max())
    if hi - lo < 1e-6:
        lo, hi = lo - 0.5, hi + 0.5
    ticks = nice_ticks(lo, hi)
    step = ticks[1] - ticks[0] if len(ticks) > 1 else 1.0
    return math.floor(lo / step) * step, math.ceil(hi / step) * step


def axes(box: PlotBox, unit_label: str) -> tuple[list[np.ndarray], np.ndarray, list[str]]:
    """The frame, grid lines and tick labels of ``box``.

    Returns
    -------
    strips : list of ``(M, 2)`` arrays (the frame, then one grid line per y tick)
    label_points : ``(L, 2)``, where the tick labels go
    labels : list of ``L`` strings (y ticks, x ticks in seconds, then ``unit_label``)
    """
    h = box.height
    strips = [np.array([[box.t0, 0.0], [box.t0, -h], [box.t1, -h], [box.t1, 0.0], [box.t0, 0.0]])]
    points, labels = [], []
    gap = 0.02 * (box.t1 - box.t0)
    for value in nice_ticks(box.lo, box.hi):
        (_, y), = box.points(np.array([box.t0]), np.array([value]))
        strips.append(np.array([[box.t0, y], [box.t1, y]]))
        points.append([box.t0 - 4 * gap, y])
        labels.append(f"{value:g}")
    for t in nice_ticks(box.t0, box.t1, n=5):
        points.append([t, 3 * gap])  # below the bottom line (y = 0; the y axis points down)
        labels.append(f"{t:g} s")
    points.append([box.t0 + 2 * gap, -h - 2 * gap])
    labels.append(unit_label)
    return [s.astype(np.float32) for s in strips], np.array(points, dtype=np.float32), labels


def legend(box: PlotBox, n: int) -> np.ndarray:
    """``(n, 2)`` places of ``n`` series names in a row above the plot's top right (the top-left
    corner holds the unit label), the last name at the right edge."""
    span = box.t1 - box.t0
    step, gap = min(0.2, 0.8 / max(n, 1)) * span, 0.02 * span
    x = box.t1 - 2 * gap - step * np.arange(n - 1, -1, -1)
    return np.column_stack([x, np.full(n, -box.height - 3 * gap)]).astype(np.float32)


def end_label(box: PlotBox, value: float) -> np.ndarray:
    """``(1, 2)``: where a horizontal line at ``value`` is named, just above its right end."""
    gap = 0.02 * (box.t1 - box.t0)
    (_, y), = box.points(np.array([box.t1]), np.array([value]))
    return np.array([[box.t1 - 4 * gap, y - 1.5 * gap]], dtype=np.float32)


def spans(t: np.ndarray, flags: np.ndarray) -> list[tuple[float, float]]:
    """The ``(start, end)`` times of each run of true ``flags (N,)`` over ``t (N,)``."""
    flags = np.asarray(flags, dtype=bool)
    out = []
    edges = np.flatnonzero(np.diff(np.concatenate([[0], flags.astype(int), [0]])))
    for start, stop in zip(edges[::2], edges[1::2], strict=True):
        out.append((float(t[start]), float(t[stop - 1])))
    return out
