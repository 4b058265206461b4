"""Teaching in the view: a take recorded by dragging the tool's gizmo over a real websocket
(what the browser sends), stopped, previewed, kept, listed, removed and saved."""

from __future__ import annotations

import time

import numpy as np
import pytest
import viser
from test_server import Connection, running_app

from workbench.server import WorkbenchApp, geometry
from workbench.session import Session


@pytest.fixture(scope="module")
def app(tmp_path_factory):
    with running_app(fit_in_subprocess=True, save_dir=tmp_path_factory.mktemp("saved")) as application:
        yield application


def _wait(predicate, what: str, timeout: float = 20.0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(0.01)
    raise AssertionError(f"timed out waiting for {what}")


def _drag_tool(conn: Connection, position, heading: float) -> None:
    """Send a tool-gizmo pose and wait until the take has sampled it."""
    teach = conn.view.teach
    conn.client.send_transform_update(
        "/teach/tool", position, geometry.yaw_to_wxyz(heading), owner=conn.owner
    )
    n = len(teach.take)

    def sampled() -> bool:
        _, positions, _, _ = teach.take.arrays()
        return len(positions) > n + 1 and np.allclose(positions[-1], position)

    _wait(sampled, f"the take to sample the tool at {position}")


def test_a_take_with_a_frame_unticked_midway_is_kept_listed_removed_and_saved(
    conn: Connection,
) -> None:
    view, s = conn.view, conn.session
    teach = view.teach
    n_before = s.demoset.n_demos
    view.teach.record_button.value = True  # click Record
    _wait(lambda: teach.recording and teach.take is not None, "the take to start")
    assert teach.record_button.disabled and not teach.stop_button.disabled
    path = [(0.3, -0.2, 0.05), (0.45, -0.1, 0.03), (0.6, 0.0, 0.03), (0.7, 0.2, 0.08)]
    _drag_tool(conn, path[0], 0.1)
    _drag_tool(conn, path[1], 0.2)
    view.frames.observed_boxes["dust_2"].value = False  # untick dust_2 for the middle part
    _wait(lambda: not teach.take.arrays()[3][-1, 2], "a sample with dust_2 unticked")
    _drag_tool(conn, path[2], 0.3)
    view.frames.observed_boxes["dust_2"].value = True
    _wait(lambda: teach.take.arrays()[3][-1, 2], "a sample with dust_2 ticked again")
    _drag_tool(conn, path[3], 0.4)
    # The drawn tool follows the gizmo while recording.
    np.testing.assert_allclose(view.scene.tool.position, path[3])

    teach.stop_button.value = True  # click Stop
    _wait(lambda: teach.preview is not None, "the take's preview")
    preview = teach.preview
    task = s.task
    assert preview.shape == (task.n_steps, 1 + len(task.output_names))
    np.testing.assert_allclose(preview[:, 0], task.times())
    np.testing.assert_allclose(preview[-1, 1:4], path[3], atol=1e-9)  # the pose at Stop
    assert preview[-1, 4] == pytest.approx(0.4)
    assert view.scene.take_line.visible and not view.scene.take_gizmo.visible
    assert not teach.keep_button.disabled and not teach.discard_button.disabled

    teach.keep_button.value = True  # click Keep: taught and refitted in the background
    conn.settle(lambda: s.demoset.n_demos == n_before + 1)
    info = s.demonstrations[-1]
    assert info.origin == "taught" and info.frames_missing == ("dust_2",)
    assert set(info.frames_seen) == set(s.frame_names)
    available = s.demoset.demos[-1].available[:, s.frame_names.index("dust_2")]
    assert available[0] and available[-1] and not available.all()  # missing only midway
    event = [e for e in s.events if e.name == "add_demonstration"][-1]
    assert event.args["available"]["dust_2"] == available.tolist()
    np.testing.assert_allclose(event.args["samples"], preview)
    conn.settle(lambda: f"{n_before + 1}: taught" in teach.demos_info.content)
    assert "missing dust_2" in teach.demos_info.content
    assert f"{n_before + 1} demonstrations" in view.model.fit_info.content
    assert not view.scene.take_line.visible

    saved_dir = view.save_dir
    teach.save_button.value = True  # click Save dataset
    conn.settle(lambda: teach.saved_path is not None)
    assert str(saved_dir) in teach.saved_path and teach.saved_path in teach.save_info.content
    reloaded = Session(dataset=teach.saved_path)
    assert reloaded.demoset.n_demos == n_before + 1
    np.testing.assert_allclose(reloaded.demoset.demos[-1].data, s.demoset.demos[-1].data)

    view.teach.remove_index.value = n_before + 1
    teach.remove_button.value = True  # click Remove
    conn.settle(lambda: s.demoset.n_demos == n_before)
    assert all(d.origin == "dataset" for d in s.demonstrations)


def test_discard_drops_the_take_and_teaches_nothing(
    conn: Connection,
) -> None:
    view, s = conn.view, conn.session
    teach = view.teach
    n_before = len(s.events)
    teach.record_button.value = True
    _wait(lambda: teach.recording, "the take to start")
    _drag_tool(conn, (0.5, 0.1, 0.05), 0.0)
    teach.stop_button.value = True
    _wait(lambda: teach.preview is not None, "the preview")
    teach.discard_button.value = True
    conn.settle(lambda: teach.preview is None and not view.scene.take_line.visible)
    assert not teach.record_button.disabled and teach.keep_button.disabled
    assert len(s.events) == n_before  # nothing taught


def test_a_pbdlib_task_is_drawn_from_its_description() -> None:
    from _pbdlib import pbdlib_file

    from workbench.server.scene import camera_for

    path = str(pbdlib_file("Data02.mat"))
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    application = WorkbenchApp(server, lambda: Session(dataset=path))
    try:
        conn = Connection(application)
        view, s = conn.view, conn.session
        task = s.task
        assert set(view.scene.gizmos) == {"frame_1", "frame_2"} and view.scene.robot is None
        assert conn.client.wait_for(lambda: {"/workspace", "/tool/part_0"} <= {
            m.get("name") for m in conn.client.messages()})
        names = {m.get("name") for m in conn.client.messages()}
        assert "/table" not in names and "/tool/part_1" not in names
        assert not view.scene.segments.visible  # no heading in Data02: no orientation ticks
        # A flat trajectory on the workspace: x1, x2 of the reproduction, z just above it.
        points = view.scene.trajectory.points
        np.testing.assert_allclose(points[:, 0, :2], s.reproduction.mean[:-1, :2], atol=1e-6)
        assert np.ptp(points[:, :, 2]) < 1e-9 and points[0, 0, 2] > task.surface_height
        np.testing.assert_allclose(view.scene.tool.position[:2], s.output_at(), atol=1e-6)
        # Fields and slider in the task's terms: x1 / x2, its time range, K = 3.
        assert view.playback.time_slider.min == pytest.approx(task.time_range[0])
        assert view.playback.time_slider.max == pytest.approx(task.time_range[1])
        fx, fy, _ = view.frames.pose_fields["frame_2"]
        assert (fx.label, fy.label) == ("x1", "x2")
        assert view.model.k_field.value == 3
        assert [series["label"] for series in view.plots.importance_plot.series[1:3]] == [
            "frame_1", "frame_2"]
        # The camera is framed on the workspace, from above.
        look_at = [m for m in conn.client.messages("SetCameraLookAtMessage") if m["initial"]]
        target, position = camera_for(task)
        np.testing.assert_allclose(look_at[-1]["look_at"], target)
        (x0, x1), (y0, y1) = task.workspace
        assert x0 < target[0] < x1 and y0 < target[1] < y1 and position[2] > max(x1 - x0, y1 - y0)
        # Dragging a frame moves it within the workspace (clamped at its edge).
        view.handle_drag("frame_1", (100.0, -0.5, 0.0), geometry.yaw_to_wxyz(0.3))
        assert s.poses["frame_1"] == pytest.approx((x1, -0.5, 0.3))
        conn.close()
    finally:
        application.close()
        server.stop()
