"""A client's camera is framed for its canvas, and framed again when viser's page puts it back on
the unframed initial camera by itself (workbench.server.client_camera), on a real server with a
client speaking viser's websocket protocol."""

from __future__ import annotations

import math

import numpy as np
import pytest
import viser
from _waiting import wait_until

from workbench.server import WorkbenchApp
from workbench.server.app import configure_stage
from workbench.server.scene import camera_for
from workbench.server.wsclient import ViserWebsocketClient
from workbench.session import Session
from workbench.tasks.dust import TASK

PHONE = (420, 850)  # a phone-sized canvas: portrait, framed in its top band
FOV = 1.0  # rad


def _report(client: ViserWebsocketClient, look_at, position, size) -> None:
    """What the page sends when its camera moves (the orientation is not read by the framing)."""
    client.send({"type": "ViewerCameraMessage", "wxyz": [1.0, 0.0, 0.0, 0.0],
                 "position": [float(v) for v in position], "fov": FOV, "near": 0.01, "far": 100.0,
                 "image_width": size[0], "image_height": size[1],
                 "look_at": [float(v) for v in look_at], "up_direction": [0.0, 0.0, 1.0]})


def _moves(client: ViserWebsocketClient) -> list[list[float]]:
    """The positions the server sent this client's camera to (not the shared initial camera)."""
    return [m["position"] for m in client.messages("SetCameraPositionMessage") if not m["initial"]]


@pytest.fixture
def served():
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    configure_stage(server, TASK)
    app = WorkbenchApp(server, Session)
    client = ViserWebsocketClient(server.get_port())
    try:
        (view,) = app.wait_for_views(1)
        yield client, view
    finally:
        client.close()
        app.close()
        server.stop()


def test_a_phone_canvas_reset_to_the_initial_camera_by_the_page_is_framed_again(served):
    client, view = served
    look_at, position = np.array(camera_for(TASK))
    # By hand (framing.py): aspect 420 / 850 < 0.75 is portrait, so the camera steps back 2.5x
    # (1 / FREE_BAND), then moves down the screen's up by 0.6 * distance * tan(FOV / 2).
    back = look_at + 2.5 * (position - look_at)
    forward = (look_at - back) / np.linalg.norm(look_at - back)
    screen_up = np.cross(np.cross(forward, (0.0, 0.0, 1.0)), forward)
    screen_up /= np.linalg.norm(screen_up)
    framed = back - 0.6 * np.linalg.norm(look_at - back) * math.tan(FOV / 2) * screen_up

    _report(client, look_at, position, PHONE)

    def framed_once() -> bool:
        return any(np.allclose(p, framed, atol=1e-6) for p in _moves(client))

    assert wait_until(framed_once), "the camera framed for the phone canvas"
    sent = len(_moves(client))
    # the page's own initial-camera effect puts the camera back, the canvas unchanged
    _report(client, look_at, position, PHONE)
    assert wait_until(lambda: len(_moves(client)) > sent), "the camera framed again"
    assert np.allclose(_moves(client)[-1], framed, atol=1e-6)


def test_an_orbited_camera_or_an_unchanged_canvas_is_left_where_it_is(served):
    client, view = served
    look_at, position = np.array(camera_for(TASK))
    _report(client, look_at, position, PHONE)
    assert wait_until(lambda: view.client.camera.image_width == PHONE[0]), "the phone canvas reported"
    assert wait_until(lambda: len(_moves(client)) > 0), "the first framing"
    orbited = look_at + np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]) @ (position - look_at)
    _report(client, look_at, orbited, PHONE)
    assert wait_until(lambda: np.allclose(view.client.camera.position, orbited)), "the orbit reported"
    assert not view.camera_framing.frame_if_needed()
    # a pose just off the initial one by more than the tolerance is the user's, too
    nudged = position + (0.0, 0.01, 0.0)
    _report(client, look_at, nudged, PHONE)
    assert wait_until(lambda: np.allclose(view.client.camera.position, nudged)), "the nudge reported"
    assert not view.camera_framing.frame_if_needed()


def test_a_landscape_canvas_at_the_initial_camera_needs_no_framing(served):
    """Framed and unframed poses agree on a wide canvas: a report there moves nothing."""
    client, view = served
    look_at, position = np.array(camera_for(TASK))
    _report(client, look_at, position, (1600, 900))
    assert wait_until(lambda: view.client.camera.image_width == 1600), "the wide canvas reported"
    view.camera_framing.frame_if_needed()  # the new size (maybe already done by the callback)
    assert not view.camera_framing.frame_if_needed()
