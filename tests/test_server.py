"""The viser app in-process: a real ViserServer on a free loopback port, real websocket clients
(what a browser tab sends and receives), GUI handles driven from Python, gizmo drags injected as
the client's ``TransformControlsUpdateMessage`` or through the plain drag handler."""

from __future__ import annotations

import contextlib
import math
import threading
import time

import numpy as np
import pytest
import viser
from _executors import HeldExecutor
from _waiting import wait_until

from workbench.server import ClientView, WorkbenchApp, geometry, is_loopback, plots
from workbench.server.view import FADED_OPACITY, bic_range_note
from workbench.server.wsclient import ViserWebsocketClient
from workbench.session import MAX_COMPONENTS, Session
from workbench.tasks import dust

K = dust.TASK.default_n_components
"""The bundled set's K (the task's default)."""


@contextlib.contextmanager
def running_app(**options):
    """A :class:`WorkbenchApp` on a real viser server on a free loopback port, closed after."""
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    application = WorkbenchApp(server, **options)
    try:
        yield application
    finally:
        application.close()
        server.stop()


@pytest.fixture(scope="module")
def app():
    with running_app(fit_in_subprocess=True) as application:
        yield application


class Connection:
    """One websocket client and its server-side view."""

    def __init__(self, app: WorkbenchApp) -> None:
        known = set(app.views)
        self.client = ViserWebsocketClient(app.server.get_port())
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline:
            new = set(app.views) - known
            if new:
                self.view: ClientView = app.views[new.pop()]
                break
            time.sleep(0.01)
        else:
            raise TimeoutError("no view for the new client")
        assert self.view.wait_idle()
        self.session: Session = self.view.session
        self.owner = str(self.view.client.client_id)

    def drag(self, name: str, position, yaw: float, phase: str = "update") -> None:
        self.client.send_transform_update(
            f"/frames/{name}", position, geometry.yaw_to_wxyz(yaw), owner=self.owner, phase=phase
        )

    def settle(self, predicate=lambda: True, timeout: float = 10.0) -> None:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if self.view.wait_idle(timeout) and predicate():
                return
            time.sleep(0.01)
        raise TimeoutError("the view did not settle")

    def close(self) -> None:
        self.client.close()


def test_loopback_detection() -> None:
    assert is_loopback("127.0.0.1") and is_loopback("localhost") and is_loopback("::1")
    assert not is_loopback("0.0.0.0") and not is_loopback("192.168.1.10")


def test_scene_and_plots_on_connect(conn: Connection) -> None:
    view, s = conn.view, conn.session
    # The gizmos: only the non-robot frames, translation in the table plane, yaw only.
    assert set(view.scene.gizmos) == {"dust_pan", "dust_1", "dust_2"}
    for name, gizmo in view.scene.gizmos.items():
        assert gizmo.active_axes == (True, True, False)
        x, y, yaw = s.poses[name]
        np.testing.assert_allclose(gizmo.position[:2], (x, y))
        assert geometry.wxyz_to_yaw(gizmo.wxyz) == pytest.approx(yaw)
        assert view.scene.shapes[name].color == dust.FRAME_COLORS[name]
    assert view.scene.robot.color == dust.FRAME_COLORS["robot"]
    # The paper's colours in the importance plot, one line per frame.
    strokes = [series.get("stroke") for series in view.plots.importance_plot.series[1:5]]
    assert strokes == [geometry.css(dust.FRAME_COLORS[n]) for n in dust.FRAME_NAMES]
    # Drawn outputs match the session.
    np.testing.assert_allclose(view.scene.tube.vertices, s.tube.vertices, atol=1e-6)
    np.testing.assert_allclose(view.scene.trajectory.points[:, 0], s.reproduction.mean[:-1, :3],
                               atol=1e-6)
    assert view.scene.tube.opacity is not None and view.scene.tube.opacity < 1
    # The browser received the scene: transform controls for each frame, the plots.
    assert conn.client.wait_for(
        lambda: len(conn.client.messages("TransformControlsMessage")) == 3
        and len(conn.client.messages("GuiUplotMessage")) >= 2
    )
    names = {m["name"] for m in conn.client.messages("TransformControlsMessage")}
    assert names == {"/frames/dust_pan", "/frames/dust_1", "/frames/dust_2"}
    # Live legends: hovering a plot shows the values under the cursor.
    for plot in (view.plots.importance_plot, view.plots.precision_plot, view.model.bic_plot):
        assert plot.legend == {"live": True}
    # Cheap, readable lighting: no environment map, no shadows, a hemisphere light instead.
    assert conn.client.wait_for(lambda: conn.client.messages("EnvironmentMapMessage"))
    assert conn.client.messages("EnvironmentMapMessage")[-1]["hdri_data"] is None
    lights = conn.client.messages("EnableLightsMessage")
    assert lights and lights[-1]["cast_shadow"] is False
    assert conn.client.messages("HemisphereLightMessage")
    # The initial camera looks at (near) the table centre from behind the robot and above.
    look_at = [m for m in conn.client.messages("SetCameraLookAtMessage") if m["initial"]]
    position = [m for m in conn.client.messages("SetCameraPositionMessage") if m["initial"]]
    assert look_at and position
    table_centre = (np.mean(dust.TABLE_X), np.mean(dust.TABLE_Y), dust.TABLE_HEIGHT)
    assert np.linalg.norm(np.subtract(look_at[-1]["look_at"], table_centre)) < 0.1
    x, _, z = position[-1]["position"]
    assert x < 0.0 and z > 0.5  # the robot base (at the origin) is between camera and table


def test_injected_drag_updates_session_scene_and_plots(conn: Connection) -> None:
    view, s = conn.view, conn.session
    tube = view.scene.tube.vertices.copy()
    importance = [a.copy() for a in view.plots.importance_plot.data]
    trajectory = view.scene.trajectory.points.copy()
    received = conn.client.frames
    conn.drag("dust_1", (0.62, 0.12, 0.0), 0.9, phase="start")
    conn.drag("dust_1", (0.62, 0.12, 0.0), 0.9, phase="end")
    conn.settle(lambda: s.poses["dust_1"][:2] == (0.62, 0.12))
    x, y, yaw = s.poses["dust_1"]
    assert yaw == pytest.approx(0.9)
    assert not np.allclose(view.scene.tube.vertices, tube)
    assert not np.allclose(view.scene.trajectory.points, trajectory)
    assert any(not np.allclose(a, b) for a, b in zip(view.plots.importance_plot.data, importance,
                                                     strict=True))
    fx, fy, fyaw = view.frames.pose_fields["dust_1"]
    assert (fx.value, fy.value, fyaw.value) == pytest.approx((0.62, 0.12, math.degrees(0.9)),
                                                             abs=1e-3)
    np.testing.assert_allclose(view.scene.tube.vertices, s.tube.vertices, atol=1e-6)
    # The updated outputs were sent to the browser.
    assert conn.client.wait_for(lambda: conn.client.frames > received)
    assert s.events[-1].name == "move_frame"


def test_while_a_frame_is_dragged_the_tube_is_coarse_and_full_again_at_the_end(conn: Connection) -> None:
    """During a drag the scene shows a ring of DRAG_TUBE_RING vertices at every DRAG_TUBE_EVERY-th
    step and the last, each centred on the reproduction's position there; the drag's end brings
    back the session's full tube."""
    from workbench.server.scene import DRAG_TUBE_EVERY, DRAG_TUBE_RING

    view, s = conn.view, conn.session
    conn.drag("dust_2", (0.55, -0.05, 0.0), 0.2, phase="start")
    conn.drag("dust_2", (0.56, -0.05, 0.0), 0.2)
    conn.settle(lambda: s.poses["dust_2"][:2] == (0.56, -0.05))
    steps = list(range(0, len(s.t), DRAG_TUBE_EVERY))
    if steps[-1] != len(s.t) - 1:
        steps.append(len(s.t) - 1)
    rings = view.scene.tube.vertices.reshape(-1, DRAG_TUBE_RING, 3)
    assert len(rings) == len(steps) < len(s.t)
    centres = s.task.position(s.reproduction.mean[steps])
    np.testing.assert_allclose(rings.mean(axis=1), centres, atol=1e-5)  # a ring's vertices are symmetric
    assert view.scene.tube.faces.max() == len(rings) * DRAG_TUBE_RING - 1
    conn.drag("dust_2", (0.56, -0.05, 0.0), 0.2, phase="end")
    conn.settle(lambda: len(view.scene.tube.vertices) == len(s.tube.vertices))
    np.testing.assert_allclose(view.scene.tube.vertices, s.tube.vertices, atol=1e-6)
    np.testing.assert_array_equal(view.scene.tube.faces, s.tube.faces)


def test_plain_drag_handler_clamps_to_table(conn: Connection) -> None:
    view, s = conn.view, conn.session
    view.handle_drag("dust_2", (5.0, -5.0, 0.3), geometry.yaw_to_wxyz(-2.0))
    assert s.poses["dust_2"] == pytest.approx((dust.TABLE_X[1], dust.TABLE_Y[0], -2.0))
    np.testing.assert_allclose(view.scene.gizmos["dust_2"].position[:2],
                               (dust.TABLE_X[1], dust.TABLE_Y[0]))
    events = len(s.events)
    view.handle_drag("dust_2", (5.0, -5.0, 0.3), geometry.yaw_to_wxyz(-2.0))
    assert len(s.events) == events  # the same pose again is not a new event


def test_drags_are_coalesced_newest_wins(conn: Connection) -> None:
    s = conn.session
    events = len(s.events)
    conn.drag("dust_pan", (0.5, -0.3, 0.0), 0.0, phase="start")
    xs = np.linspace(0.4, 0.7, 60)
    for x in xs:
        conn.drag("dust_pan", (x, -0.3, 0.0), 0.1)
    conn.drag("dust_pan", (xs[-1], -0.3, 0.0), 0.1, phase="end")
    conn.settle(lambda: s.poses["dust_pan"][0] == pytest.approx(xs[-1]))
    moves = len(s.events) - events
    assert 1 <= moves < len(xs)  # no backlog: intermediate poses were dropped
    assert s.poses["dust_pan"] == pytest.approx((xs[-1], -0.3, 0.1))


def test_gui_observed_window_and_pose_fields(conn: Connection) -> None:
    view, s = conn.view, conn.session
    assert not view.scene.outlines["dust_2"].visible
    view.frames.observed_boxes["dust_2"].value = False
    conn.settle(lambda: view.scene.shapes["dust_2"].opacity is not None)
    assert s.observed["dust_2"] is False
    # Not observed: still in its own colour (see-through), with a dashed outline, labelled.
    assert view.scene.shapes["dust_2"].color == dust.FRAME_COLORS["dust_2"]
    assert view.scene.shapes["dust_2"].opacity == pytest.approx(FADED_OPACITY)
    assert 0.25 <= FADED_OPACITY <= 0.5
    assert view.scene.outlines["dust_2"].visible
    j = s.frame_names.index("dust_2")
    np.testing.assert_array_equal(view.plots.importance_plot.data[1 + j], 0.0)
    assert view.scene.labels["dust_2"].text.endswith("(not observed)")
    view.frames.observed_boxes["dust_2"].value = True
    conn.settle(lambda: view.scene.shapes["dust_2"].opacity is None)
    assert view.scene.shapes["dust_2"].color == dust.FRAME_COLORS["dust_2"]
    assert not view.scene.outlines["dust_2"].visible

    view.frames.window_sliders["dust_1"].value = (2.0, 6.0)
    conn.settle()
    assert s.windows["dust_1"] == (2.0, 6.0)
    view.playback.time_slider.value = 8.0  # outside dust 1's window: drawn faded
    conn.settle(lambda: view.scene.shapes["dust_1"].opacity is not None)
    assert s.time == 8.0
    np.testing.assert_allclose(view.scene.tool.position, s.output_at()[:3], atol=1e-6)
    marker = view.plots.precision_plot.data[-1]
    assert view.plots.precision_plot.data[0][int(np.argmax(marker))] == pytest.approx(8.0)

    fx, fy, fyaw = view.frames.pose_fields["dust_pan"]
    assert fx.enter("0.5") and fyaw.enter("45")  # typed, then Enter
    conn.settle(lambda: view.scene.gizmos["dust_pan"].position[0] == pytest.approx(0.5))
    assert s.poses["dust_pan"][0] == 0.5
    assert s.poses["dust_pan"][2] == pytest.approx(math.radians(45.0))
    assert geometry.wxyz_to_yaw(view.scene.gizmos["dust_pan"].wxyz) == pytest.approx(math.radians(45))


def test_threshold_gate_highlighted(conn: Connection) -> None:
    view, s = conn.view, conn.session
    gated = view.plots.precision_plot.data[3]
    assert not gated.any()
    high = float(np.median(s.log10_precision))
    view.confidence.threshold_field.enter(str(high))
    conn.settle(lambda: view.plots.precision_plot.data[3].any())
    assert s.confidence_threshold == high
    np.testing.assert_allclose(view.plots.precision_plot.data[2], high)
    assert f"({int(s.confidence_gate.sum())} of" in view.confidence.gate_info.content


def test_refused_action_shows_message_and_changes_nothing(conn: Connection) -> None:
    view, s = conn.view, conn.session
    before = (s.poses, len(s.events))
    notifications = len(conn.client.messages("NotificationShowMessage"))
    field = view.frames.pose_fields["dust_1"][0]
    field.enter("5.0")  # off the table: refused at the field, the typed text stays
    conn.settle(lambda: "refused" in view.status.content)
    assert (s.poses, len(s.events)) == before
    assert field.text.value == "5.0" and field.error and field.note.visible
    assert "dust_1 x must be 0.15 to 1 m" in view.status.content
    assert view.last_refusal and "out of range" in view.last_refusal
    assert conn.client.wait_for(
        lambda: len(conn.client.messages("NotificationShowMessage")) > notifications
    )
    view.frames.window_sliders["dust_2"].value = (4.0, 4.0)  # empty window
    conn.settle(lambda: view.frames.window_sliders["dust_2"].value == (0.0, dust.DURATION))
    assert s.windows["dust_2"] == (0.0, dust.DURATION)
    assert "t0 < t1" in view.status.content
    # A refused background refit: the message shows, the model stays.
    model = s.model
    view.model.k_field.text.value = "0"
    view.model.refit_button.value = True
    conn.settle(lambda: "n_components (K) must be 1 to 20" in view.status.content)
    assert s.model is model and view.model.k_field.text.value == "0"
    assert not view.model.refit_button.disabled
    # The server keeps serving, and the next accepted action clears the stale refusal.
    assert view.status.content.startswith("**Status:** refused")
    view.playback.time_slider.value = 1.0
    conn.settle(lambda: s.time == 1.0)
    assert view.status.content == "**Status:** Ready."
    view.frames.pose_fields["dust_1"][0].enter("5.0")
    conn.settle(lambda: "out of range" in view.status.content)
    view.handle_drag("dust_1", (0.5, 0.2, 0.0), geometry.yaw_to_wxyz(0.3))  # a drag, accepted
    conn.settle(lambda: view.status.content == "**Status:** Ready.")


def test_two_clients_are_independent(app: WorkbenchApp) -> None:
    a, b = Connection(app), Connection(app)
    try:
        assert a.session is not b.session
        b_pose = b.session.poses["dust_1"]
        b_tube = b.view.scene.tube.vertices.copy()
        a.drag("dust_1", (0.7, -0.1, 0.0), 0.3, phase="start")
        a.drag("dust_1", (0.7, -0.1, 0.0), 0.3, phase="end")
        a.settle(lambda: a.session.poses["dust_1"][:2] == (0.7, -0.1))
        a.view.frames.observed_boxes["dust_pan"].value = False
        a.settle()
        b.settle()
        assert b.session.poses["dust_1"] == b_pose
        assert b.session.observed["dust_pan"] is True
        np.testing.assert_array_equal(b.view.scene.tube.vertices, b_tube)
        np.testing.assert_allclose(b.view.scene.gizmos["dust_1"].position[:2], b_pose[:2])
        assert b.session.events == []
    finally:
        a.close()
        b.close()


def test_background_refit_keeps_dragging_responsive(conn: Connection) -> None:
    view, s = conn.view, conn.session
    executor = HeldExecutor()  # the fit stays in progress until this test releases it
    s.fit_executor = executor
    executor.hold()
    try:
        view.model.k_field.text.value = "11"  # typed; the click on Refit applies both
        view.model.reg_field.text.value = "3e-4"
        view.model.refit_button.value = True  # click
        assert view.busy and view.model.refit_button.disabled
        assert "Fitting K=11" in view.status.content
        assert executor.started.wait(60), "the refit did not reach the fit executor"
        renders = view.render_count
        for x in np.linspace(0.5, 0.6, 6):
            view.handle_drag("dust_1", (float(x), 0.2, 0.0), geometry.yaw_to_wxyz(0.4))
            assert s.poses["dust_1"][0] == pytest.approx(x)
            assert s.model.n_components == K  # the previous model serves until the new one lands
        assert view.busy and view.model.refit_button.disabled  # the fit is still held
        assert view.render_count >= renders + 6
        np.testing.assert_allclose(view.scene.tube.vertices, s.tube.vertices, atol=1e-6)
    finally:
        executor.release()
    conn.settle(lambda: s.model.n_components == 11)
    executor.shutdown()
    assert s.settings["reg"] == 3e-4
    assert "K = 11" in view.model.fit_info.content
    assert f"BIC {s.bic:,.0f}" in view.model.fit_info.content
    assert s.bic == pytest.approx(s.model.bic(s.demoset.demos))
    assert not view.model.refit_button.disabled and view.status.content.endswith("Ready.")
    assert view.model.k_field.value == 11
    assert s.poses["dust_1"][0] == pytest.approx(0.6)


def test_reproduce_setting_applies_while_a_refit_runs(conn: Connection) -> None:
    view, s = conn.view, conn.session
    executor = HeldExecutor()
    s.fit_executor = executor
    executor.hold()
    tube = view.scene.tube.vertices.copy()
    try:
        view.model.k_field.text.value = str(K + 1)
        view.model.refit_button.value = True
        assert executor.started.wait(60)
        view.model.fusion_field.value = "frames"
        assert wait_until(lambda: s.settings["fusion"] == "frames"), "fusion waited for the fit"
        assert wait_until(lambda: not np.allclose(view.scene.tube.vertices, tube))  # redrawn
        assert view.busy and s.model.n_components == K  # the fit is still held
    finally:
        executor.release()
    conn.settle(lambda: s.model.n_components == K + 1)
    executor.shutdown()
    assert s.settings["fusion"] == "frames" and view.model.fusion_field.value == "frames"


def test_bic_panel_marks_best_k(conn: Connection) -> None:
    view, s = conn.view, conn.session
    view.model.k_range.value = (2, 4)
    view.model.bic_button.value = True
    conn.settle(lambda: view.model.bic_plot.visible)
    selection = s.model_selection
    assert selection.k == [2, 3, 4]
    x, bic, marker = view.model.bic_plot.data
    assert x[int(np.argmax(marker))] == selection.best_k
    assert f"best K = {selection.best_k}" in view.model.bic_plot.title
    assert f"best K = {selection.best_k}" in view.status.content
    # Plotted in thousands (short tick labels), the series label says so.
    np.testing.assert_allclose(bic[[0, -1]] * plots.BIC_SCALE, [selection.bic[0], selection.bic[-1]])
    assert view.model.bic_plot.series[1]["label"] == "BIC / 1,000"
    # On this data the BIC still falls at K = 4: the readout says to widen the range.
    assert selection.best_k == 4
    assert "still falling" in view.status.content and "widen" in view.status.content
    assert view.model.bic_info.visible and "still falling at K = 4" in view.model.bic_info.content


def test_bic_range_note() -> None:
    assert bic_range_note([2, 3, 4, 5], 3) == ""
    assert "widen the K range" in bic_range_note([2, 3, 4, 5], 5)
    assert "lower the range's start" in bic_range_note([2, 3, 4, 5], 2)
    assert bic_range_note([1, 2, 3], 1) == ""  # K = 1 is the smallest there is
    assert "largest K" in bic_range_note([18, 19, MAX_COMPONENTS], MAX_COMPONENTS)
    assert "Only K = 3" in bic_range_note([3], 3)


def test_reproduce_settings_apply_at_once(conn: Connection) -> None:
    view, s = conn.view, conn.session
    fits = s.stats["fits"]
    tube = view.scene.tube.vertices.copy()
    view.model.covariance_field.value = "moment"
    conn.settle(lambda: not np.allclose(view.scene.tube.vertices, tube))
    assert s.settings["covariance"] == "moment" and s.stats["fits"] == fits


def test_overlays_and_reset(conn: Connection) -> None:
    view, s = conn.view, conn.session
    assert not view.scene.demos.visible and not view.scene.gaussians["dust_1"].visible
    view.overlays.show_demos.value = True
    view.overlays.show_gaussians.value = True
    view.overlays.show_tube.value = False
    conn.settle(lambda: view.scene.gaussians["dust_1"].visible)
    assert view.scene.demos.visible and not view.scene.tube.visible
    g = s.frame_gaussians["dust_1"]
    np.testing.assert_allclose(view.scene.gaussians["dust_1"].points[:, 0].reshape(K, 32, 3)
                               .mean(axis=1)[:, :2], g.means[:, :2], atol=1e-3)
    # Each drawn ellipse is the 1-sigma contour of its component's xy covariance.
    for name, g in s.frame_gaussians.items():
        rings = view.scene.gaussians[name].points[:, 0].reshape(K, 32, 3)[:, :, :2] - g.means[:, None, :2]
        inverse = np.linalg.inv(g.covariances[:, :2, :2])
        np.testing.assert_allclose(np.einsum("kni,kij,knj->kn", rings, inverse, rings), 1.0,
                                   rtol=1e-5)
    assert view.overlays.gaussians_info.visible and "1-sigma" in view.overlays.gaussians_info.content
    view.handle_drag("dust_1", (0.8, 0.4, 0.0), geometry.yaw_to_wxyz(1.0))
    view.frames.observed_boxes["dust_2"].value = False
    view.playback.reset_button.value = True
    conn.settle(lambda: view.frames.observed_boxes["dust_2"].value is True)
    assert s.poses == Session().poses
    np.testing.assert_allclose(view.scene.gizmos["dust_1"].position[:2], dust.default_poses()["dust_1"][:2])
    assert view.frames.pose_fields["dust_1"][0].value == pytest.approx(dust.default_poses()["dust_1"][0])


def test_play_pause(conn: Connection) -> None:
    view, s = conn.view, conn.session
    view.playback.play_button.value = True
    assert view.playback.play_button.label == "Pause"
    conn.settle(lambda: s.time >= 0.3, timeout=10)
    view.playback.play_button.value = True
    assert view.playback.play_button.label == "Play"
    player = view.playback._player
    player.join(10)  # paused: the playback thread ends (after at most one more step)
    assert not player.is_alive()
    t = s.time
    conn.settle(lambda: view.playback.time_slider.value == pytest.approx(t))
    # Recorded as two events, play and pause (with the time it stopped at), not one per tick.
    assert [e.name for e in s.events[-2:]] == ["play", "pause"] and s.events[-1].args == {"t": t}
    assert not any(e.name == "set_time" for e in s.events)


def test_disconnect_closes_view(app: WorkbenchApp) -> None:
    c = Connection(app)
    client_id = c.view.client.client_id
    c.close()
    deadline = time.monotonic() + 10
    while client_id in app.views and time.monotonic() < deadline:
        time.sleep(0.02)
    assert client_id not in app.views


class Hook:
    """What ``on_session`` returns (e.g. a recorder): must be closed when the client leaves."""

    def __init__(self, session: Session) -> None:
        self.session = session
        self.closed = threading.Event()

    def close(self) -> None:
        self.closed.set()


@pytest.mark.filterwarnings("ignore:Queued a .* on a closed connection:UserWarning")
def test_tab_closed_while_its_session_is_built_leaks_nothing() -> None:
    building, release = threading.Event(), threading.Event()
    hooks: list[Hook] = []

    def slow_session() -> Session:
        building.set()
        assert release.wait(60), "the test never released the session"
        return Session()

    def on_session(session: Session) -> Hook:
        hooks.append(Hook(session))
        return hooks[-1]

    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    application = WorkbenchApp(server, slow_session, on_session=on_session)
    try:
        client = ViserWebsocketClient(server.get_port())
        assert building.wait(30)
        client.close()  # the tab closes while its session is being built
        assert wait_until(lambda: application._gone), "the disconnect was not seen"
        release.set()
        assert wait_until(lambda: hooks and hooks[0].closed.is_set())
        assert application.views == {} and application._gone == set()
        assert hooks[0].session.events == []
    finally:
        release.set()
        application.close()
        server.stop()


class BrokenViewSession(Session):
    """A session the view cannot subscribe to: building the ClientView raises."""

    def subscribe(self, callback):
        raise RuntimeError("cannot subscribe")


def test_failed_view_closes_the_session_hook() -> None:
    hooks: list[Hook] = []

    def on_session(session: Session) -> Hook:
        hooks.append(Hook(session))
        return hooks[-1]

    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    application = WorkbenchApp(server, BrokenViewSession, on_session=on_session)
    client = ViserWebsocketClient(server.get_port())
    try:
        assert client.wait_for(
            lambda: any("could not open a session" in str(m.get("props"))
                        for m in client.messages("NotificationShowMessage")), 30
        )
        assert len(hooks) == 1 and hooks[0].closed.is_set()
        assert application.views == {}
    finally:
        client.close()
        application.close()
        server.stop()


def test_low_evidence_gaussians_fade_and_the_empty_ones_are_not_drawn(conn: Connection) -> None:
    from types import SimpleNamespace

    from workbench.server.scene import HIDDEN_EVIDENCE, LOW_EVIDENCE_COLOR
    from workbench.session import FrameGaussians

    view, s = conn.view, conn.session
    real = s.frame_gaussians
    last = K - 1
    evidence = np.ones(K)
    evidence[[1, 2, last]] = 0.5, 0.0, HIDDEN_EVIDENCE / 2
    huge = real["dust_1"].covariances.copy()
    huge[[2, last]] *= 1e10  # what a component that never saw the frame looks like
    frames = dict(real, dust_1=FrameGaussians(real["dust_1"].means, huge, evidence))
    widest = view.scene.draw_gaussians(SimpleNamespace(frame_gaussians=frames), True)
    handle = view.scene.gaussians["dust_1"]
    colours = np.asarray(handle.colors).reshape(K, 32, 2, 3)[:, 0, 0].astype(float)
    colour, blank = np.array(s.task.colors["dust_1"], float), np.array(LOW_EVIDENCE_COLOR, float)
    np.testing.assert_allclose(colours[0], colour, atol=0.5)  # plenty of evidence: its colour
    np.testing.assert_allclose(colours[1], (colour + blank) / 2, atol=1.0)  # half: half faded
    rings = np.asarray(handle.points).reshape(K, 32, 2, 3)
    for k in (2, last):  # no evidence: collapsed to its centre, not drawn 1e5 times too wide
        centre = np.broadcast_to(real["dust_1"].means[k, :2], (32, 2, 2))
        np.testing.assert_allclose(rings[k, :, :, :2], centre)
    drawn = [k for k in range(K) if k not in (2, last)]
    widths = np.sqrt(np.linalg.eigvalsh(real["dust_1"].covariances[drawn, :2, :2])[:, 1])
    assert widest["dust_1"] == pytest.approx(widths.max())
