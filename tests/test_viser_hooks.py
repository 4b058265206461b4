"""Each private viser symbol the workbench still uses (numbered in the code where it is used, with
the upstream feature that would remove it) exists and behaves as the workbench expects, on a real
viser server on 127.0.0.1; a viser upgrade that moves one fails here, by name.

Hooks 9 (``AssignablePropsBase._cast_value_recursive``), 10 (the connection's message buffer, for
one wake of the event loop per redraw) and 11 (``_scene_handles._set_pose_vector``) are tested in
``test_viser_speedups.py``.
"""

from __future__ import annotations

import time

import pytest
import viser
import viser._messages as viser_messages
from viser.infra._messages import get_type_hints_cached

from workbench.server import guard as guard_module
from workbench.server.guard import ClientInputGuard, Rejected
from workbench.server.scene import _skip_self_sync
from workbench.server.wsclient import ViserWebsocketClient


@pytest.fixture
def server():
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    yield server
    server.stop()


def _client(server: viser.ViserServer) -> tuple[ViserWebsocketClient, viser.ClientHandle]:
    ws = ViserWebsocketClient(server.get_port())
    deadline = time.monotonic() + 10
    while not server.get_clients() and time.monotonic() < deadline:
        time.sleep(0.01)
    return ws, next(iter(server.get_clients().values()))


def test_hook_1_websock_server_registers_a_handler_of_our_own(server):
    """``server._websock_server.register_handler``: the guard's Rejected messages reach it."""
    assert callable(server._websock_server.register_handler)
    guard = ClientInputGuard(server)
    assert Rejected in server._websock_server._incoming_handlers
    guard.close()


def test_hook_2_a_gui_input_and_its_state_by_uuid(server):
    """``GuiApi._gui_input_handle_from_uuid`` and ``handle._impl`` (``value``, ``removed``)."""
    slider = server.gui.add_slider("x", min=0.0, max=1.0, step=0.1, initial_value=0.3)
    guard = ClientInputGuard(server)
    state = guard.gui_state(slider._impl.uuid)
    assert state is slider._impl and state.value == pytest.approx(0.3) and not state.removed
    assert server.gui._gui_input_handle_from_uuid[slider._impl.uuid] is slider
    guard.close()


def test_hook_3_a_gui_value_is_queued_to_the_client_directly(server):
    """``state.gui_api._websock_interface.queue_message(GuiUpdateMessage(uuid, {...}))``."""
    slider = server.gui.add_slider("x", min=0.0, max=1.0, step=0.1, initial_value=0.3)
    interface = slider._impl.gui_api._websock_interface
    assert callable(interface.queue_message)
    interface.queue_message(viser_messages.GuiUpdateMessage(slider._impl.uuid, {"value": 0.3}))


def test_hook_4_the_message_decoder_is_a_classmethod_we_can_replace(server):
    """``viser._messages.Message.deserialize``: the guard's decoder is installed in front of it."""
    guard = ClientInputGuard(server)
    installed = viser_messages.Message.__dict__["deserialize"]
    assert installed.__func__ is guard_module._guarded_decode
    assert callable(guard_module._viser_decode)  # viser's own decoder, called after the checks
    guard.close()


def test_hooks_5_6_message_classes_by_name_and_their_type_hints():
    """``Message._subclass_from_type_string()`` and ``get_type_hints_cached``."""
    classes = viser_messages.Message._subclass_from_type_string()
    update = classes["GuiUpdateMessage"]
    assert update is viser_messages.GuiUpdateMessage
    hints = get_type_hints_cached(update)
    assert {"uuid", "updates"} <= set(hints)
    assert "TransformControlsUpdateMessage" in classes


def test_hooks_7_8_owner_id_and_the_gizmo_echo(server):
    """``scene._owner_id`` ("" for the server's scene) and ``handle._impl_aux.sync_cb``, which
    ``_skip_self_sync`` clears for a client's gizmo only."""
    assert server.scene._owner_id == ""
    ws, client = _client(server)
    try:
        assert client.scene._owner_id != ""
        shared = server.scene.add_transform_controls("/shared")
        own = client.scene.add_transform_controls("/own")
        assert shared._impl_aux.sync_cb is not None and own._impl_aux.sync_cb is not None
        _skip_self_sync(server.scene, shared)
        _skip_self_sync(client.scene, own)
        assert shared._impl_aux.sync_cb is not None and own._impl_aux.sync_cb is None
    finally:
        ws.close()
