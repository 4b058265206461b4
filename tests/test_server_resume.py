"""A tab whose connection drops gets its session back: a real viser server on 127.0.0.1, a real
websocket aborted from the server's side (a TCP drop, as a Wi-Fi blip or a proxy timeout), and
a client that keeps the browser's localStorage as viser's browser client does."""

from __future__ import annotations

import contextlib
import json
import time

import numpy as np
import pytest
import viser

from workbench.commands.serve import _continue_session, recording_hook
from workbench.recording import read_events
from workbench.server import WorkbenchApp, resume
from workbench.server.wsclient import ViserWebsocketClient
from workbench.session import Session


@contextlib.contextmanager
def served(tmp_path, **options):
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    app = WorkbenchApp(server, Session, on_session=recording_hook(str(tmp_path / "sessions")),
                       continue_from=_continue_session, **options)
    try:
        yield app
    finally:
        app.close()
        server.stop()


def _wait(predicate, what: str, timeout: float = 30.0) -> None:
    deadline = time.monotonic() + timeout
    while not predicate():
        assert time.monotonic() < deadline, f"timed out waiting for {what}"
        time.sleep(0.02)


def connect(app: WorkbenchApp, storage: dict) -> tuple[ViserWebsocketClient, int]:
    """A tab of the browser whose localStorage is ``storage``; returns it and its client id."""
    known = set(app.views)
    client = ViserWebsocketClient(app.server.get_port(), local_storage=storage)
    _wait(lambda: set(app.views) - known, "the new tab's view")
    (client_id,) = set(app.views) - known
    assert app.views[client_id].wait_idle()
    return client, client_id


def drop(app: WorkbenchApp, client_id: int) -> None:
    """Abort the client's TCP connection from the server's side; wait until the server saw it."""
    websock = app.server._websock_server  # viser keeps the raw connections only there
    connection = websock._live_connections[client_id]
    websock._background_event_loop.call_soon_threadsafe(connection.transport.abort)
    _wait(lambda: client_id not in app.views, "the server to see the drop")


def _teach(session: Session) -> None:
    t = np.linspace(0.0, 10.0, 40)
    outputs = np.tile(session.reproduction.mean[0], (40, 1)) + 0.01 * t[:, None]
    session.add_demonstration(np.column_stack([t, outputs]))


def test_a_dropped_tab_gets_its_session_its_taught_demonstration_and_its_recording_back(tmp_path):
    with served(tmp_path) as app:
        storage: dict[str, str] = {}
        first, client_id = connect(app, storage)
        session = app.views[client_id].session
        folder = app._hooks[client_id].folder
        session.move_frame("dust_1", x=0.5, y=0.1, yaw=0.2)
        _teach(session)
        n_demos = len(session.demonstrations)
        drop(app, client_id)
        assert len(app.shelf) == 1
        assert len(json.loads(storage[resume.STORAGE_KEY])) == 1
        again, new_id = connect(app, storage)
        view = app.views[new_id]
        assert view.session is session and app._hooks[new_id].folder == folder
        assert f"Session `{folder.name}`, recorded in `{folder.resolve()}`" in view.session_info.content
        assert session.poses["dust_1"] == pytest.approx((0.5, 0.1, 0.2))
        assert len(session.demonstrations) == n_demos
        assert view.status_message.startswith("Reconnected")
        session.move_frame("dust_1", x=0.55, y=0.1, yaw=0.2)  # recorded in the same folder
        seqs_before_close = [e.seq for e in session.events]
        again.close()
        first.close()
    names = [e["name"] for _, e in read_events(folder).events]
    assert names == ["move_frame", "add_demonstration", "move_frame"]
    assert [e["seq"] for _, e in read_events(folder).events] == seqs_before_close


def test_another_browser_gets_a_new_session_while_one_waits(tmp_path):
    with served(tmp_path) as app:
        mine: dict[str, str] = {}
        client, client_id = connect(app, mine)
        parked = app.views[client_id].session
        drop(app, client_id)
        other, other_id = connect(app, {})
        assert app.views[other_id].session is not parked and len(app.shelf) == 1
        forged, forged_id = connect(app, {resume.STORAGE_KEY: json.dumps(["guessed-token"])})
        assert app.views[forged_id].session is not parked and len(app.shelf) == 1
        for c in (client, other, forged):
            c.close()


def _button(client: ViserWebsocketClient, label: str) -> str:
    (uuid,) = [m["uuid"] for m in client.messages("GuiButtonMessage") if m["props"]["label"] == label]
    return uuid


def test_past_the_grace_period_a_new_session_starts_and_the_old_one_can_be_resumed(tmp_path):
    with served(tmp_path, resume_grace=0.2) as app:
        storage: dict[str, str] = {}
        client, client_id = connect(app, storage)
        old = app.views[client_id].session
        old.move_frame("dust_2", x=0.7, y=-0.2, yaw=-0.4)
        old.set_observed("dust_1", False)
        old_folder = app._hooks[client_id].folder
        drop(app, client_id)
        _wait(lambda: len(app.shelf) == 0, "the grace period to end")
        again, new_id = connect(app, storage)
        view = app.views[new_id]
        assert view.session is not old and view.session.poses != old.poses
        assert "A new session started" in view.status_message
        assert again.wait_for(lambda: [m for m in again.messages("GuiButtonMessage")
                                       if m["props"]["label"] == "Resume the previous session"])
        again.send({"type": "GuiUpdateMessage", "uuid": _button(again, "Resume the previous session"),
                    "updates": {"value": True}})
        _wait(lambda: view.status_message.startswith("Resumed"), "the resume")
        assert view.session.poses == old.poses and view.session.observed == old.observed
        new_folder = app._hooks[new_id].folder
        assert new_folder != old_folder
        client.close()
        again.close()
    # The resumed events are this session's own: its recording replays to the same state.
    assert [e["name"] for _, e in read_events(new_folder).events] == ["move_frame", "set_observed"]


def test_no_grace_period_closes_a_session_when_its_tab_leaves(tmp_path):
    with served(tmp_path, resume_grace=0) as app:
        storage: dict[str, str] = {}
        client, client_id = connect(app, storage)
        session = app.views[client_id].session
        drop(app, client_id)
        assert len(app.shelf) == 0
        again, new_id = connect(app, storage)
        assert app.views[new_id].session is not session
        client.close()
        again.close()


def test_the_shelf_hands_back_the_newest_matching_session_and_closes_the_rest():
    closed: list[str] = []
    now = [0.0]
    shelf = resume.SessionShelf(10.0, lambda parked: closed.append(parked.token), limit=2,
                                clock=lambda: now[0])
    try:
        shelf.park("a", "session a", None)
        now[0] = 1.0
        shelf.park("b", "session b", None)
        assert shelf.claim(["x"]) is None
        assert shelf.claim(["a", "b"]).session == "session b"  # the most recently parked
        shelf.park("c", "session c", None)
        shelf.park("d", "session d", None)  # over the limit of 2: the longest waiting goes
        assert closed == ["a"] and len(shelf) == 2
    finally:
        shelf.close()
    assert sorted(closed) == ["a", "c", "d"]
    with pytest.raises(ValueError, match="0 or more seconds"):
        resume.SessionShelf(-1.0, lambda parked: None)
