"""The plots' time marker (workbench.server.plots.with_marker) against np.interp and by hand."""

from __future__ import annotations

import numpy as np
import pytest

from workbench.server.plots import with_marker


@pytest.mark.parametrize("marker", [-1.0, 0.0, 0.3, 1.25, 2.0, 3.999, 4.0, 9.0])
def test_three_samples_at_the_marker_the_curves_unchanged(marker: float) -> None:
    x = np.array([0.0, 1.0, 2.0, 3.0, 4.0])
    ys = [x**2, np.sin(x), np.array([1.0, 0.0, 1.0, 0.0, 1.0])]
    out = with_marker(x, ys, marker)
    m = min(max(marker, 0.0), 4.0)
    i = int(np.searchsorted(x, m, side="right"))  # after every sample <= m
    assert len(out) == 2 + len(ys) and all(len(a) == len(x) + 3 for a in out)
    np.testing.assert_array_equal(out[0], np.r_[x[:i], m, m, m, x[i:]])
    for y, series in zip(ys, out[1:-1], strict=True):
        np.testing.assert_array_equal(np.r_[series[:i], series[i + 3:]], y)
        np.testing.assert_allclose(series[i:i + 3], np.interp(m, x, y), rtol=0, atol=1e-15)
    expected_marker = np.full(len(x) + 3, -1.0)
    expected_marker[i + 1] = 2.0
    np.testing.assert_array_equal(out[-1], expected_marker)


def test_by_hand_a_marker_half_way_between_two_samples() -> None:
    out = with_marker(np.array([0.0, 2.0]), [np.array([10.0, 20.0])], 1.0)
    assert [list(a) for a in out] == [[0.0, 1.0, 1.0, 1.0, 2.0], [10.0, 15.0, 15.0, 15.0, 20.0],
                                      [-1.0, -1.0, 2.0, -1.0, -1.0]]


def test_no_series_but_the_marker() -> None:
    out = with_marker(np.array([0.0, 1.0, 2.0]), [], 1.0)
    assert len(out) == 2
    np.testing.assert_array_equal(out[0], [0.0, 1.0, 1.0, 1.0, 1.0, 2.0])
