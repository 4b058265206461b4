"""The faster viser cast (workbench.server.viser_speedups) casts exactly as viser's own."""

from __future__ import annotations

import numpy as np
import numpy.typing as npt
import pytest
import viser

from workbench.server import viser_speedups

HINTS_AND_VALUES = [
    (npt.NDArray[np.float32], [[1, 2, 3]], "points"),
    (npt.NDArray[np.float32], np.arange(6.0).reshape(2, 3), "vertices"),
    (npt.NDArray[np.float16], [0.5, 1.5], "points"),
    (npt.NDArray[np.float64], np.arange(3, dtype=np.float32), "values"),
    (npt.NDArray[np.uint8], np.array([255, 0, 10]), "colors"),
    (npt.NDArray[np.uint8], np.array([[0.5, 0.25, 1.0]]), "color"),
    (npt.NDArray[np.uint8], np.array([1, 2], dtype=np.uint8), "faces"),  # not a colour: as given
    (tuple[npt.NDArray[np.float64], ...], (np.arange(3), [1.0, 2.0]), "data"),
    (tuple[float, ...], (1, 2.5), "position"),
    (bool, True, "visible"),
    (str, "text", "content"),
    (float, 3, "value"),
]


class _Viser:
    """Stands in for a handle: viser's cast calls itself through ``self``."""

    _cast_value_recursive = viser_speedups.original_cast_value_recursive


def test_viser_is_the_version_the_speedup_replaces():
    """An upgrade of viser must look at viser_speedups again (its cast may have changed)."""
    assert viser.__version__ == viser_speedups.VISER_VERSION
    assert viser_speedups.install()


@pytest.mark.parametrize(("hint", "value", "name"), HINTS_AND_VALUES)
def test_fast_cast_equals_visers_own(hint, value, name):
    want = viser_speedups.original_cast_value_recursive(_Viser(), hint, value, name)
    got = viser_speedups.cast_value_recursive(None, hint, value, name)
    assert type(got) is type(want)
    for g, w in zip(got if isinstance(got, tuple) else (got,), want if isinstance(want, tuple) else (want,),
                    strict=True):
        assert type(g) is type(w)
        if isinstance(w, np.ndarray):
            assert g.dtype == w.dtype and np.array_equal(g, w)
        else:
            assert g == w


def test_a_handle_set_through_the_fast_cast_sends_the_cast_value():
    """End to end on a real server: a scene handle's points are stored as viser casts them."""
    viser_speedups.install()
    server = viser.ViserServer(port=0, verbose=False)
    try:
        handle = server.scene.add_line_segments("/s", np.zeros((2, 2, 3)), colors=(10, 20, 30))
        handle.points = [[[0, 0, 0], [1, 2, 3]], [[1, 1, 1], [2, 2, 2]]]
        assert handle.points.dtype == np.float32 and handle.points[0, 1, 2] == 3.0
        handle.colors = np.array([0.5, 0.5, 1.0])
        assert handle.colors.dtype == np.uint8
    finally:
        server.stop()
