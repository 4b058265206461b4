"""Remembered frames in the viser view (issue 23): the "remember" box, the ghost with its growing
uncertainty circle, the paper's dropped path and the "fill gaps before training" switch, on a real
viser server with a real websocket client."""

from __future__ import annotations

import numpy as np
import pytest
from test_server import Connection, running_app

from workbench.server import geometry
from workbench.server.memory_view import GHOST_OPACITY, RING_POINTS
from workbench.session import Session

FRAME = "dust_1"


@pytest.fixture(scope="module")
def app():
    with running_app() as application:
        yield application


@pytest.fixture
def conn(app):
    connection = Connection(app)
    yield connection
    connection.close()


def ring_radius(view, name: str) -> np.ndarray:
    """The distances of the drawn circle's points from the ghost's origin (its local frame)."""
    points = np.asarray(view.frames.ghosts.rings[name].points, dtype=float).reshape(-1, 3)
    return np.linalg.norm(points[:, :2], axis=1)


def test_remember_and_unobserved_draws_the_ghost_with_its_growing_circle(conn):
    view, s = conn.view, conn.session
    ghost = view.frames.ghosts.nodes[FRAME]
    assert not ghost.visible and not s.remembered[FRAME]
    view.frames.remember_boxes[FRAME].value = True
    conn.settle(lambda: s.remembered[FRAME])
    assert not ghost.visible  # remembered but seen: no ghost
    view.frames.observed_boxes[FRAME].value = False
    view.playback.time_slider.value = 2.0
    conn.settle(lambda: ghost.visible and s.time == 2.0)
    j = s.frame_names.index(FRAME)
    x, y, yaw = s.poses[FRAME]
    np.testing.assert_allclose(ghost.position[:2], (x, y), atol=1e-6)
    glyph = view.frames.ghosts.glyphs[FRAME]  # a faded copy of the frame's glyph, fainter than the frame
    assert glyph.shape.opacity == GHOST_OPACITY < view.scene.shapes[FRAME].opacity
    assert glyph.label.text == f"{FRAME} (remembered)"
    assert geometry.wxyz_to_yaw(ghost.wxyz) == pytest.approx(yaw)
    radii = []
    for t in (2.0, 5.0, 9.0):
        view.playback.time_slider.value = t
        conn.settle(lambda t=t: s.time == t)
        n = int(np.flatnonzero(s.t <= t)[-1])
        expected = np.sqrt(s.memory.variance[n, j])  # the fill_gaps pose covariance of that step
        assert expected > 0
        np.testing.assert_allclose(ring_radius(view, FRAME), expected, rtol=1e-5)
        assert len(ring_radius(view, FRAME)) == 2 * RING_POINTS
        radii.append(view.frames.ghosts.radii[FRAME])
    assert radii[0] < radii[1] < radii[2]
    assert view.frames.ghosts.nodes["dust_2"].visible is False


def test_the_dashed_grey_path_is_the_papers_reproduction_with_the_frame_dropped(conn):
    view, s = conn.view, conn.session
    view.frames.remember_boxes[FRAME].value = True
    view.frames.observed_boxes[FRAME].value = False
    conn.settle(lambda: view.frames.ghosts.dropped.visible)
    paper = Session()
    paper.set_observed(FRAME, False)  # computed apart: the paper drops the frame throughout
    segments = geometry.polyline_segments(view.scene.positions(paper.reproduction.mean))[::2]
    np.testing.assert_allclose(np.asarray(view.frames.ghosts.dropped.points), segments, atol=1e-6)
    assert np.abs(s.reproduction.mean - paper.reproduction.mean).max() > 1e-3  # the two paths differ
    view.frames.remember_boxes[FRAME].value = False
    ghosts = view.frames.ghosts
    conn.settle(lambda: not ghosts.dropped.visible and not ghosts.nodes[FRAME].visible)


def test_the_fill_gaps_switch_refits_in_the_background(conn):
    view, s = conn.view, conn.session
    box = view.model.fill_gaps
    assert box.value is False and not s.fill_gaps_before_training  # off by default
    box.value = True
    conn.settle(lambda: s.fill_gaps_before_training, timeout=60)
    assert s.events[-1].name == "set_fill_gaps"
    box.value = False
    conn.settle(lambda: not s.fill_gaps_before_training, timeout=60)
