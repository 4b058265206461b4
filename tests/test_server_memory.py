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


def test_during_a_robot_run_the_ghost_is_where_the_run_last_saw_the_frame(conn):
    from workbench.session.robot import LiveRun

    view, s = conn.view, conn.session
    s.set_remember(FRAME, True)
    state = s.robot_state()
    run = LiveRun(s, dt=0.05, state=state)  # stepped here, as the Robot panel's thread would
    hidden = {**state, "observed": {**state["observed"], FRAME: False}}
    moved = {**hidden, "poses": {**state["poses"], FRAME: (0.7, 0.1, 0.4)}}
    for k in range(30):
        run.step(state if k < 10 else moved)
    with view.robot._lock:
        view.robot.run = run
    view.request_render()
    ghosts = view.frames.ghosts
    conn.settle(lambda: ghosts.nodes[FRAME].visible)
    x, y, _ = state["poses"][FRAME]  # the pose seen before the occlusion, not the moved one
    np.testing.assert_allclose(ghosts.nodes[FRAME].position[:2], (x, y), atol=1e-6)
    np.testing.assert_allclose(ring_radius(view, FRAME), run.remembered()[FRAME].radius, rtol=1e-5)
    run.stepper.abort()  # the run is over: the plan's ghost again (seen throughout: none)
    view.request_render()
    conn.settle(lambda: not ghosts.nodes[FRAME].visible)
