"""A take means what the user did (#29): sampling starts at the first drag of the tool, the frames'
gizmos are away during the take (a drag cannot move a frame), a frame moved by its typed fields is
warned about and Keep teaches with the poses at Record, the buttons that would change the training
set wait, and the path is sent in pieces; over a real websocket to a real viser server."""

from __future__ import annotations

import time

import numpy as np
import pytest
from test_server import Connection
from test_server_teach import _wait, app  # noqa: F401 (app: the module's server fixture)

from workbench.server import geometry
from workbench.server.scene import GIZMO_SCALE, TAKE_GIZMO_SCALE


def _drag_tool(conn: Connection, position, heading: float = 0.0) -> None:
    teach = conn.view.teach
    n = len(teach.take)
    conn.client.send_transform_update("/teach/tool", position, geometry.yaw_to_wxyz(heading),
                                      owner=conn.owner)
    _wait(lambda: len(teach.take) > n + 1 and np.allclose(teach.take.arrays()[1][-1], position),
          f"the take to sample {position}")


def test_a_take_samples_from_the_first_drag_with_the_frames_locked(conn: Connection) -> None:
    view, s = conn.view, conn.session
    teach = view.teach
    poses_at_record = s.poses
    teach.record_button.value = True
    _wait(lambda: teach.recording, "the take to start")
    at_record = tuple(float(v) for v in view.scene.take_gizmo.position)
    assert all(not g.visible for g in view.scene.gizmos.values())
    assert teach.remove_button.disabled and teach.save_button.disabled and view.robot.run_button.disabled
    time.sleep(0.3)  # the user takes a moment before dragging: nothing is sampled meanwhile
    assert len(teach.take) == 0
    # A drag that reaches a frame's gizmo during the take moves nothing.
    x, y, yaw = s.poses["dust_1"]
    conn.drag("dust_1", (x + 0.1, y, s.task.surface_height), yaw)
    start = teach.take  # (the same take object throughout)
    _drag_tool(conn, (0.4, -0.1, 0.05))
    assert s.poses["dust_1"] == poses_at_record["dust_1"]
    # The first sample is where the tool stood at Record, the second already the dragged pose.
    assert start.samples[0].position == pytest.approx(at_record, abs=1e-6)
    assert start.samples[1].position == pytest.approx((0.4, -0.1, 0.05), abs=1e-6)
    # The tool's gizmo is the big one: the thing to grab.
    gizmos = {m["name"]: m for m in conn.client.messages("TransformControlsMessage")}
    assert gizmos["/teach/tool"]["props"]["scale"] > gizmos["/frames/dust_1"]["props"]["scale"]
    assert TAKE_GIZMO_SCALE > GIZMO_SCALE
    # The frames panel may still move a frame: a warning, and Keep uses the poses at Record.
    s.move_frame("dust_2", x=0.75, y=-0.2, yaw=0.0)
    _drag_tool(conn, (0.6, 0.1, 0.05))
    conn.settle(lambda: "dust_2 moved during the take" in teach.take_info.content)
    with pytest.raises(ValueError, match="waits for the take"):
        teach._on_save(None)
    teach.stop_button.value = True
    _wait(lambda: teach.preview is not None, "the preview")
    assert all(g.visible for g in view.scene.gizmos.values())
    assert "Keep teaches it with the poses at Record" in teach.take_info.content
    n_demos = s.demoset.n_demos
    teach.keep_button.value = True
    conn.settle(lambda: s.demoset.n_demos == n_demos + 1)
    event = [e for e in s.events if e.name == "add_demonstration"][-1]
    assert event.args["poses"]["dust_2"] == list(poses_at_record["dust_2"])


def test_the_path_of_a_take_is_sent_in_pieces(conn: Connection) -> None:
    teach = conn.view.teach
    teach.record_button.value = True
    _wait(lambda: teach.recording, "the take to start")
    for k in range(12):
        _drag_tool(conn, (0.3 + 0.03 * k, 0.1 * np.sin(k), 0.05))
        conn.settle()
    pieces = [m for m in conn.client.messages("LineSegmentsMessage")
              if m["name"].startswith("/teach/live/")]
    assert len(pieces) >= 3
    sizes = [len(m["props"]["points"]) for m in pieces]
    assert max(sizes) < len(teach.take)  # no piece re-sends the whole path
    teach.stop_button.value = True
    _wait(lambda: teach.preview is not None, "the preview")
    teach.discard_button.value = True
    conn.settle(lambda: teach.preview is None)

    def removed() -> set[str]:
        return {m["name"] for m in conn.client.messages("RemoveSceneNodeMessage")}

    assert conn.client.wait_for(lambda: {m["name"] for m in pieces} <= removed())
