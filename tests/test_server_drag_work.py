"""What a drag redraws: the plots, the flow tube and the confidence readout at most every
``drag_rate.DRAG_PERIOD`` while a frame is dragged (the stiffness plot every
``DRAG_STIFFNESS_PERIOD``), their newest data once the period is over and the final state at the
drag's end; the stiffness plot from the LQR's gains without its rollout. The clock of the rate
limit is a fake one (no timing is asserted); the expected plots are computed from the Session's
outputs by the plot builders (and the stiffness by the full ``lqr_tracking``)."""

from __future__ import annotations

import numpy as np
import pytest
import viser
from _waiting import wait_until

from workbench.model.control import lqr_stiffness, lqr_tracking
from workbench.server import ClientView, drag_rate, geometry, plots
from workbench.server.panels import plots as plots_panel
from workbench.session import Session
from workbench.tube import flow_tube


@pytest.fixture
def view(monkeypatch):
    now = [100.0]
    monkeypatch.setattr(drag_rate, "clock", lambda: now[0])
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    view = ClientView(server, Session(), background=False)
    view.now = now
    try:
        yield view
    finally:
        view.close()
        server.stop()


def expected_importance(session: Session) -> list:
    rep = session.reproduction
    data = plots.importance_plot(rep.t, rep.importance, session.frame_names, session.task.colors,
                                 session.time, plots_panel.unseen_steps(session))[0]
    return [np.asarray(a) for a in data]


def expected_log10_stiffness(session: Session) -> np.ndarray:
    rep = session.reproduction
    plan = lqr_tracking(rep, dt=float(rep.t[1] - rep.t[0]))
    return np.linalg.slogdet(plan.stiffness[:-1])[1] / np.log(10.0)


def shown(plot) -> list:
    return [np.asarray(a) for a in plot.data]


def assert_same(got: list, want: list) -> None:
    assert len(got) == len(want)
    for a, b in zip(got, want, strict=True):
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-12)


def same(got: list, want: list) -> bool:
    if len(got) != len(want):
        return False
    return all(np.allclose(a, b, rtol=0, atol=1e-12) for a, b in zip(got, want, strict=True))



def drag(view: ClientView, x: float) -> None:
    view.handle_drag("dust_1", (x, 0.2, 0.0), geometry.yaw_to_wxyz(0.4))


def test_plots_keep_their_rate_while_dragging_and_show_the_newest_and_final_state(view) -> None:
    s = view.session
    before = shown(view.plots.importance_plot)
    view._dragging.add("dust_1")  # what the gizmo's drag start does
    view.now[0] += 0.01  # within the period of the plots drawn when the tab opened
    drag(view, 0.45)
    assert_same(shown(view.plots.importance_plot), before)  # the scene moved, the plots wait
    np.testing.assert_allclose(view.scene.trajectory.points[:, 0], s.reproduction.mean[:-1, :3],
                               atol=1e-6)
    view.now[0] += 1.0  # the period is over: the render asked for later draws the newest data
    assert view.wait_idle()
    assert_same(shown(view.plots.importance_plot), expected_importance(s))
    view.now[0] += 0.01
    drag(view, 0.5)  # throttled again ...
    assert not np.allclose(shown(view.plots.importance_plot)[1], expected_importance(s)[1])
    view._end_drag("dust_1")  # ... and the drag's end draws the final state at once
    view.render()
    assert_same(shown(view.plots.importance_plot), expected_importance(s))
    want = expected_log10_stiffness(s)
    curve = plots.with_marker(s.reproduction.t[: len(want)], [want], s.time)[1]
    np.testing.assert_allclose(np.asarray(view.plots.stiffness_plot.data[1]), curve, rtol=1e-12)


def test_plots_follow_every_change_when_no_frame_is_dragged(view) -> None:
    s = view.session
    view.now[0] += 0.01  # well within the period: not dragging, so no limit
    s.move_frame("dust_2", x=0.5, y=0.3, yaw=0.2)
    view.render()
    assert_same(shown(view.plots.importance_plot), expected_importance(s))


def test_the_stiffness_without_rollout_is_the_tracking_s_and_cached() -> None:
    s = Session()
    rep = s.reproduction
    dt = float(rep.t[1] - rep.t[0])
    np.testing.assert_array_equal(lqr_stiffness(rep, dt=dt), lqr_tracking(rep, dt=dt).stiffness)
    first = s.lqr_stiffness()
    np.testing.assert_array_equal(first, s.lqr_plan().stiffness)
    first[:] = 0.0  # a caller's copy: the cache is untouched
    np.testing.assert_array_equal(s.lqr_stiffness(), s.lqr_plan().stiffness)
    s.move_frame("dust_1", x=0.45, y=0.2, yaw=0.4)
    np.testing.assert_array_equal(s.lqr_stiffness(), s.lqr_plan().stiffness)
    with pytest.raises(ValueError, match="control_cost"):
        s.lqr_stiffness(control_cost=-1.0)


def test_the_tube_updated_in_place_is_the_mesh_built_anew(view) -> None:
    """While dragging, the scene writes the coarse tube's vertices into its buffer (faces sent
    once); at the drag's end the full tube: each the mesh trimesh builds from the reproduction."""
    s, tube = view.session, view.scene.tube
    np.testing.assert_allclose(tube.vertices, s.tube.vertices, atol=1e-6)
    view._dragging.add("dust_1")
    for x in (0.45, 0.47, 0.5):
        view.now[0] += 1.5 * drag_rate.DRAG_PERIOD  # each drag past the tube's period: redrawn at once
        drag(view, x)
        coarse = flow_tube_of(s, every=2, ring=8)
        np.testing.assert_allclose(tube.vertices, coarse.vertices, rtol=0, atol=1e-6)
        np.testing.assert_array_equal(tube.faces, coarse.faces)
    view._end_drag("dust_1")
    view.render()
    full = flow_tube_of(s, every=1, ring=16)
    np.testing.assert_allclose(tube.vertices, full.vertices, rtol=0, atol=1e-6)
    np.testing.assert_array_equal(tube.faces, full.faces)


def flow_tube_of(session: Session, every: int, ring: int):
    """The reproduction's tube built by ``flow_tube`` (a trimesh mesh), rings at every ``every``-th
    step and the last, the covariance's position block given a hair of height as the Session's."""
    rep = session.reproduction
    steps = sorted(set(range(0, len(rep.t), every)) | {len(rep.t) - 1})
    dims = list(session.task.position_dims)
    cov = np.zeros((len(steps), 3, 3))
    cov[:, : len(dims), : len(dims)] = rep.covariance[steps][:, dims][:, :, dims]
    return flow_tube(session.task.position(rep.mean[steps]), cov, ring=ring)


def test_while_other_tabs_wait_the_plots_wait_too_but_not_past_their_patience(view, monkeypatch) -> None:
    s = view.session
    monkeypatch.setattr(ClientView, "others_waiting", property(lambda self: True))
    before = shown(view.plots.importance_plot)
    view._dragging.add("dust_1")
    view.now[0] += 2 * plots_panel.DRAG_PLOT_PERIOD  # the rate allows a redraw, the others go first
    drag(view, 0.45)
    assert_same(shown(view.plots.importance_plot), before)
    view.now[0] += plots_panel.DRAG_PLOT_PATIENCE  # waited long enough: drawn despite the others
    # (polled: the later render runs on the scheduler's real clock, the rates read the fake one)
    assert wait_until(lambda: same(shown(view.plots.importance_plot), expected_importance(s)))
    view.now[0] += drag_rate.DRAG_STIFFNESS_PATIENCE  # and the stiffness, which waits longer
    assert view.wait_idle()


def test_the_tube_keeps_its_rate_while_dragging_and_ends_as_the_full_tube(view) -> None:
    s, tube = view.session, view.scene.tube
    view._dragging.add("dust_1")
    view.now[0] += 1.5 * drag_rate.DRAG_PERIOD
    drag(view, 0.45)
    first = flow_tube_of(s, every=2, ring=8)
    np.testing.assert_allclose(tube.vertices, first.vertices, rtol=0, atol=1e-6)
    view.now[0] += 0.01  # within the period: the path follows the drag, the tube waits
    drag(view, 0.5)
    np.testing.assert_allclose(view.scene.trajectory.points[:, 0], s.reproduction.mean[:-1, :3],
                               atol=1e-6)
    np.testing.assert_allclose(tube.vertices, first.vertices, rtol=0, atol=1e-6)
    view.now[0] += 1.0  # the period is over: the later render draws the newest coarse tube
    assert view.wait_idle()
    newest = flow_tube_of(s, every=2, ring=8)
    assert not np.allclose(newest.vertices, first.vertices, atol=1e-4)  # the drag moved it
    np.testing.assert_allclose(tube.vertices, newest.vertices, rtol=0, atol=1e-6)
    view.now[0] += 0.01
    drag(view, 0.55)  # throttled again, and the drag ends within the period: the full tube
    view._end_drag("dust_1")
    view.render()
    full = flow_tube_of(s, every=1, ring=16)
    np.testing.assert_allclose(tube.vertices, full.vertices, rtol=0, atol=1e-6)
    np.testing.assert_array_equal(tube.faces, full.faces)


def test_the_stiffness_plot_has_its_slower_rate_and_its_final_state(view) -> None:
    s = view.session
    stiffness_before = np.asarray(view.plots.stiffness_plot.data[1])
    view._dragging.add("dust_1")
    view.now[0] += 1.5 * drag_rate.DRAG_STIFFNESS_PERIOD  # both periods over: both plots drawn
    drag(view, 0.45)
    drawn = np.asarray(view.plots.stiffness_plot.data[1])
    assert not np.allclose(drawn, stiffness_before)
    view.now[0] += 1.5 * drag_rate.DRAG_PERIOD
    drag(view, 0.5)  # past the importance plot's period, within the stiffness plot's
    assert_same(shown(view.plots.importance_plot), expected_importance(s))
    np.testing.assert_array_equal(np.asarray(view.plots.stiffness_plot.data[1]), drawn)
    view._end_drag("dust_1")
    view.render()
    want = expected_log10_stiffness(s)
    curve = plots.with_marker(s.reproduction.t[: len(want)], [want], s.time)[1]
    np.testing.assert_allclose(np.asarray(view.plots.stiffness_plot.data[1]), curve, rtol=1e-12)


def test_the_gate_readout_keeps_its_rate_while_dragging_and_ends_exact(view) -> None:
    s, gate_info = view.session, view.confidence.gate_info
    s.set_confidence_threshold(float(np.median(s.log10_precision)))  # some steps gated
    view.render()
    before = gate_info.content
    assert before.startswith("**Gated")
    view._dragging.add("dust_1")
    view.now[0] += 0.01  # within the period of the readout drawn by the render above
    drag(view, 0.79)  # far off: the gated steps change
    assert gate_info.content == before
    view._end_drag("dust_1")
    view.render()
    intervals = s.gated_intervals()
    steps = sum(i.steps for i in intervals)
    assert f"({steps} of {len(s.t)} steps)" in gate_info.content
    assert gate_info.content != before


def test_a_later_render_that_a_drag_made_needless_is_dropped(view) -> None:
    """A throttled output asks for a later render; a drag's render that draws it first drops that
    render, and one that asks again moves it: each wait ends in one render of the newest data."""
    s = view.session
    view._dragging.add("dust_1")
    view.now[0] += 1.5 * drag_rate.DRAG_STIFFNESS_PERIOD
    drag(view, 0.45)  # every output drawn
    view.now[0] += 0.01
    drag(view, 0.47)  # every throttled output waits and asks for a later render
    view.now[0] += 1.5 * drag_rate.DRAG_PERIOD
    drag(view, 0.5)  # the plots, tube and readout drawn; the stiffness plot still waits
    assert_same(shown(view.plots.importance_plot), expected_importance(s))
    count = view.render_count
    view.now[0] += 1.0
    assert view.wait_idle()
    assert view.render_count == count + 1  # the stiffness plot's render only
    want = expected_log10_stiffness(s)
    curve = plots.with_marker(s.reproduction.t[: len(want)], [want], s.time)[1]
    np.testing.assert_allclose(np.asarray(view.plots.stiffness_plot.data[1]), curve, rtol=1e-12)


def test_while_other_tabs_wait_the_stiffness_waits_up_to_its_own_patience(view, monkeypatch) -> None:
    """The stiffness plot (its period 0.5 s) waits for a free moment up to
    ``DRAG_STIFFNESS_PATIENCE`` (2 s) while other tabs wait; then it is drawn (the full LQR's)."""
    s = view.session
    monkeypatch.setattr(ClientView, "others_waiting", property(lambda self: True))

    def stiffness_curve() -> np.ndarray:
        want = expected_log10_stiffness(s)
        return plots.with_marker(s.reproduction.t[: len(want)], [want], s.time)[1]

    view._dragging.add("dust_1")
    view.now[0] += 2 * drag_rate.DRAG_STIFFNESS_PERIOD  # past its period and the plots' patience
    drag(view, 0.45)
    assert wait_until(lambda: same(shown(view.plots.importance_plot), expected_importance(s)))
    assert not np.allclose(shown(view.plots.stiffness_plot)[1], stiffness_curve())  # the old pose's
    view.now[0] += drag_rate.DRAG_STIFFNESS_PATIENCE
    assert view.wait_idle()  # its later render, past the patience, draws it
    np.testing.assert_allclose(shown(view.plots.stiffness_plot)[1], stiffness_curve(), rtol=1e-12)
