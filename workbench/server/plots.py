"""uPlot data and series for the workbench plots (pure numpy; the view only assigns them).

A vertical marker (the current time, or the chosen K) is drawn by inserting three samples at the
marker's x into every series: the marker series is ``-1, 2, -1`` there and -1 elsewhere, on a
scale fixed to ``[0, 1]`` (uPlot clips to the plot area, so only the full-height vertical line
shows); the other series are interpolated there, so their curves are unchanged.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from workbench.server.geometry import css

MARKER_COLOR = (255, 140, 0)
GATE_COLOR = (220, 0, 0)
UNSEEN_STRIP = 0.08
"""Height of a frame's "not seen" strip on the precision plot, as a fraction of the plot."""


def with_marker(x: np.ndarray, ys: Sequence[np.ndarray], marker: float) -> tuple[np.ndarray, ...]:
    """``(x', *ys', m)``: the series with a vertical marker at ``x = marker``.

    Parameters
    ----------
    x : (N,) increasing array
    ys : sequence of (N,) arrays
    marker : float, clipped to ``[x[0], x[-1]]``

    Returns
    -------
    tuple of (N + 3,) float arrays: x, each y (linearly interpolated at the marker), the marker
    series (2 at the middle inserted sample, -1 elsewhere).
    """
    x = np.asarray(x, dtype=float)
    m = float(np.clip(marker, x[0], x[-1]))
    i = int(np.searchsorted(x, m, side="right"))
    series = np.empty((len(ys) + 2, len(x) + 3))  # x, the ys, the marker: one array, one pass
    series[0] = np.concatenate([x[:i], [m, m, m], x[i:]])
    if len(ys):
        y = np.asarray(ys, dtype=float)  # (S, N)
        lo, hi = max(i - 1, 0), min(i, len(x) - 1)  # the samples on either side of the marker
        share = 0.0 if hi == lo else (m - x[lo]) / (x[hi] - x[lo])
        at_marker = y[:, lo] + share * (y[:, hi] - y[:, lo])
        body = series[1:-1]
        body[:, :i], body[:, i + 3:] = y[:, :i], y[:, i:]
        body[:, i:i + 3] = at_marker[:, None]
    series[-1] = -1.0
    series[-1, i + 1] = 2.0
    return tuple(series)


def importance_plot(
    t: np.ndarray, importance: np.ndarray, frame_names: Sequence[str],
    colors: Mapping[str, tuple[int, int, int]], time: float,
    unseen: Mapping[str, np.ndarray] | None = None,
) -> tuple[tuple[np.ndarray, ...], tuple[dict, ...], dict]:
    """Data, series and scales of the importance plot (one line per frame, paper colours).

    Parameters
    ----------
    t : (T,) array; importance : (T, P) array; time : the current time (marked)
    unseen : optional ``{name: (T,) bool}``, where each frame is not observed (shaded in its
        colour); give the same names at every call (the series are fixed when the plot is built)
    """
    unseen = unseen or {}
    data = with_marker(
        t,
        [importance[:, j] for j in range(importance.shape[1])]
        + [np.asarray(v, dtype=float) for v in unseen.values()],
        time,
    )
    series = (
        {"label": "t [s]"},
        *(
            {"label": name, "stroke": css(colors[name]), "width": 2, "points": {"show": False}}
            for name in frame_names
        ),
        *(_unseen_series(name, colors[name], "y") for name in unseen),
        _marker_series("now", "y"),
    )
    scales = {"x": {"time": False}, "y": {"range": (0.0, 1.0)}}
    return data, series, scales


IMPORTANCE_AXES = ({"label": "time [s]"}, {"label": "importance F (eq. 8)"})
"""Axis labels of the importance plot."""
PRECISION_AXES = ({"label": "time [s]"}, {"label": "log10 precision (eq. 7)"})
"""Axis labels of the precision plot."""


def precision_plot(
    t: np.ndarray, log10_precision: np.ndarray, gate: np.ndarray, threshold: float, time: float,
    unseen: Mapping[str, np.ndarray] | None = None,
    colors: Mapping[str, tuple[int, int, int]] | None = None,
) -> tuple[tuple[np.ndarray, ...], tuple[dict, ...], dict]:
    """Data, series and scales of the log10 precision plot: the curve, the threshold, the gated
    steps as a shaded band, where each frame is not seen (shaded in its colour) and the time.

    Parameters
    ----------
    t, log10_precision : (T,) arrays; gate : (T,) bool; threshold : float; time : float
    unseen : optional ``{name: (T,) bool}`` as in :func:`importance_plot`; colors : their colours
    """
    unseen = unseen or {}
    data = with_marker(
        t,
        [log10_precision, np.full(len(t), float(threshold)), np.asarray(gate, dtype=float)]
        + [np.asarray(v, dtype=float) for v in unseen.values()],
        time,
    )
    series = (
        {"label": "t [s]"},
        {"label": "log10 precision", "stroke": css((0, 0, 0)), "width": 2,
         "points": {"show": False}},
        {"label": "threshold", "stroke": css(GATE_COLOR), "width": 1, "dash": (6.0, 4.0),
         "points": {"show": False}},
        {"label": "gated", "stroke": css(GATE_COLOR, 0.0), "fill": css(GATE_COLOR, 0.18),
         "scale": "marker", "points": {"show": False}},
        # Where a frame is not seen: a strip along the bottom in its colour, so that it never
        # looks like the full-height red of the gated steps (a red frame's band did).
        *(_unseen_series(name, (colors or {}).get(name, (120, 120, 120)), "unseen", 0.45)
          for name in unseen),
        _marker_series("now", "marker"),
    )
    scales = {"x": {"time": False}, "marker": {"range": (0.0, 1.0)},
              "unseen": {"range": (0.0, 1.0 / UNSEEN_STRIP)}}
    return data, series, scales


STIFFNESS_AXES = ({"label": "time [s]"}, {"label": "log10 |Kp| (LQR stiffness)"})
"""Axis labels of the stiffness plot."""


def stiffness_plot(
    t: np.ndarray, log10_stiffness: np.ndarray, time: float,
    unseen: Mapping[str, np.ndarray] | None = None,
    colors: Mapping[str, tuple[int, int, int]] | None = None,
) -> tuple[tuple[np.ndarray, ...], tuple[dict, ...], dict]:
    """Data, series and scales of the LQR's stiffness ``log10 |Kp_t|`` along the reproduction,
    where each frame is not seen shaded in its colour, and the time.

    Parameters
    ----------
    t, log10_stiffness : (N,) arrays;  time : float
    unseen : optional ``{name: (N,) bool}`` as in :func:`importance_plot`; colors : their colours
    """
    unseen = unseen or {}
    data = with_marker(
        t, [log10_stiffness] + [np.asarray(v, dtype=float) for v in unseen.values()], time
    )
    series = (
        {"label": "t [s]"},
        {"label": "log10 |Kp|", "stroke": css((30, 110, 230)), "width": 2, "points": {"show": False}},
        # Where a frame is not seen: a strip along the bottom in its colour, so that it never
        # looks like the full-height red of the gated steps (a red frame's band did).
        *(_unseen_series(name, (colors or {}).get(name, (120, 120, 120)), "unseen", 0.45)
          for name in unseen),
        _marker_series("now", "marker"),
    )
    scales = {"x": {"time": False}, "marker": {"range": (0.0, 1.0)},
              "unseen": {"range": (0.0, 1.0 / UNSEEN_STRIP)}}
    return data, series, scales


BIC_SCALE = 1000.0
"""The BIC plot shows ``BIC / BIC_SCALE`` (short tick labels that fit the narrow panel)."""
BIC_AXES = ({"incrs": (1, 2, 5, 10)}, {})
"""Axes of the BIC plot: whole-number K ticks on x; y as uPlot's default."""


def bic_plot(
    k: Sequence[int], bic: Sequence[float], chosen: int
) -> tuple[tuple[np.ndarray, ...], tuple[dict, ...], dict]:
    """Data, series and scales of the BIC plot with the chosen ``K`` marked.

    Parameters
    ----------
    k : (N,) increasing K values; bic : (N,) their BIC; chosen : the K to mark

    The y values are ``bic / BIC_SCALE`` (the series label says so).
    """
    data = with_marker(
        np.asarray(k, dtype=float), [np.asarray(bic, dtype=float) / BIC_SCALE], float(chosen)
    )
    series = (
        {"label": "K"},
        {"label": f"BIC / {BIC_SCALE:,.0f}", "stroke": css((0, 0, 0)), "width": 2,
         "points": {"show": True}},
        _marker_series(f"best K = {chosen}", "marker"),
    )
    k = np.asarray(k, dtype=float)
    # Half a step of room on each side: a best K at an end of the range stays visible.
    x_range = (float(k.min()) - 0.5, float(k.max()) + 0.5)
    scales = {"x": {"time": False, "range": x_range}, "marker": {"range": (0.0, 1.0)}}
    return data, series, scales


def _unseen_series(name: str, color: tuple[int, int, int], scale: str, alpha: float = 0.14) -> dict:
    """A band where frame ``name`` is not observed (1 there, 0 elsewhere), in its colour."""
    return {"label": f"{name} not seen", "stroke": css(color, 0.0), "fill": css(color, alpha),
            "scale": scale, "points": {"show": False}}


def _marker_series(label: str, scale: str) -> dict:
    return {"label": label, "stroke": css(MARKER_COLOR), "width": 2, "scale": scale,
            "points": {"show": False}}


LOGLIK_COLOR = (31, 119, 180)
RMSE_COLOR = (214, 39, 40)
CROSSVAL_AXES = (
    {"incrs": (1, 2, 5, 10)},
    {"scale": "loglik", "label": "held-out log-lik. / point", "stroke": css(LOGLIK_COLOR)},
    {"scale": "rmse", "side": 1, "label": "RMSE", "stroke": css(RMSE_COLOR), "grid": {"show": False}},
)
"""Axes of the cross-validation plot: K; held-out log-likelihood on the left, RMSE on the right."""


def crossval_plot(
    k: Sequence[int], loglik: Sequence[float], loglik_sd: Sequence[float], rmse: Sequence[float],
    rmse_sd: Sequence[float], chosen: int,
) -> tuple[tuple[np.ndarray, ...], tuple[dict, ...], dict]:
    """Data, series and scales of the cross-validation plot: held-out log-likelihood and RMSE
    against K, each with error bars of one standard deviation over the folds, the chosen K marked.

    Each K is three samples at the same x: the curves are flat over them, and the lower and upper
    error series leave the curve at the middle one only (to ``mean - sd``, ``mean + sd``), so they
    draw a vertical bar there and lie on the curve elsewhere. The marker is 2 at the middle sample
    of the chosen K (-1 elsewhere, on a ``[0, 1]`` scale): a full-height line.

    Parameters
    ----------
    k : (N,) increasing K values; loglik, loglik_sd, rmse, rmse_sd : (N,) their means and standard
        deviations over the folds; chosen : the K to mark
    """
    k = np.asarray(k, dtype=float)
    x = np.repeat(k, 3)
    middle = np.zeros(x.size, dtype=bool)
    middle[1::3] = True

    def with_bars(mean: Sequence[float], sd: Sequence[float]) -> tuple[np.ndarray, ...]:
        curve = np.repeat(np.asarray(mean, dtype=float), 3)
        spread = np.where(middle, np.repeat(np.asarray(sd, dtype=float), 3), 0.0)
        return curve, curve - spread, curve + spread

    marker = np.where(middle & (x == float(chosen)), 2.0, -1.0)
    data = (x, *with_bars(loglik, loglik_sd), *with_bars(rmse, rmse_sd), marker)
    series = (
        {"label": "K"},
        *_with_bar_series("held-out log-lik.", "loglik", LOGLIK_COLOR),
        *_with_bar_series("RMSE", "rmse", RMSE_COLOR),
        _marker_series(f"best K = {chosen}", "marker"),
    )
    scales = {"x": {"time": False, "range": (float(k.min()) - 0.5, float(k.max()) + 0.5)},
              "loglik": {"auto": True}, "rmse": {"auto": True}, "marker": {"range": (0.0, 1.0)}}
    return data, series, scales


def _with_bar_series(label: str, scale: str, color: tuple[int, int, int]) -> tuple[dict, ...]:
    """A curve with points and its lower and upper error series (thin, same colour)."""
    bar = {"stroke": css(color), "width": 1, "scale": scale, "points": {"show": False}}
    return (
        {"label": label, "stroke": css(color), "width": 2, "scale": scale, "points": {"show": True}},
        {"label": f"{label} - sd", **bar},
        {"label": f"{label} + sd", **bar},
    )
