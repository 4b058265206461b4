"""Camera framing for the canvas's shape, by hand."""

from __future__ import annotations

import math

import numpy as np
import pytest

from workbench.server.framing import framed_camera

LOOK_AT, POSITION = (0.0, 0.0, 0.0), (0.0, -1.0, 1.0)  # 45 deg down from behind, distance sqrt 2


def test_landscape_canvases_step_back_only_when_narrower_than_the_reference() -> None:
    look_at, position = framed_camera(LOOK_AT, POSITION, 1.6, math.radians(75))
    np.testing.assert_allclose(position, POSITION)
    np.testing.assert_allclose(look_at, LOOK_AT)
    look_at, position = framed_camera(LOOK_AT, POSITION, 0.88, math.radians(75))  # 1.1 / 0.88
    np.testing.assert_allclose(position, (0.0, -1.25, 1.25))
    np.testing.assert_allclose(look_at, LOOK_AT)


def test_a_portrait_canvas_frames_the_workspace_in_its_top_band() -> None:
    # 2.5 times as far (1 / 0.4), then down along the screen's up (0, 1, 1) / sqrt 2 by
    # 0.6 * distance * tan(45 deg) = 0.6 * 2.5 sqrt 2: by (0, 1.5, 1.5)
    look_at, position = framed_camera(LOOK_AT, POSITION, 0.5, math.radians(90))
    np.testing.assert_allclose(position, (0.0, -4.0, 1.0), atol=1e-12)
    np.testing.assert_allclose(look_at, (0.0, -1.5, -1.5), atol=1e-12)
    # the workspace's centre (the old look-at point) is 0.6 of the half-height above the centre
    forward = (look_at - position) / np.linalg.norm(look_at - position)
    up = np.array([0.0, 1.0, 1.0]) / math.sqrt(2)
    seen = np.asarray(LOOK_AT) - position
    assert (seen @ up) / (seen @ forward) == pytest.approx(0.6)


def test_bad_canvas_shapes_are_refused() -> None:
    with pytest.raises(ValueError, match="aspect must be positive"):
        framed_camera(LOOK_AT, POSITION, 0.0, 1.0)
    with pytest.raises(ValueError, match="field of view"):
        framed_camera(LOOK_AT, POSITION, 1.0, 4.0)
