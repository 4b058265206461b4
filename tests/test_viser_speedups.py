"""The faster viser cast (workbench.server.viser_speedups) casts exactly as viser's own."""

from __future__ import annotations

import numpy as np
import numpy.typing as npt
import pytest
import viser

from workbench.server import viser_speedups

HINTS_AND_VALUES = [
    (npt.NDArray[np.float32], [[1, 2, 3]], "points"),
    (npt.NDArray[np.float32], np.arange(6.0).reshape(2, 3), "vertices"),
    (npt.NDArray[np.float16], [0.5, 1.5], "points"),
    (npt.NDArray[np.float64], np.arange(3, dtype=np.float32), "values"),
    (npt.NDArray[np.uint8], np.array([255, 0, 10]), "colors"),
    (npt.NDArray[np.uint8], np.array([[0.5, 0.25, 1.0]]), "color"),
    (npt.NDArray[np.uint8], np.array([1, 2], dtype=np.uint8), "faces"),  # not a colour: as given
    (tuple[npt.NDArray[np.float64], ...], (np.arange(3), [1.0, 2.0]), "data"),
    (tuple[float, ...], (1, 2.5), "position"),
    (bool, True, "visible"),
    (str, "text", "content"),
    (float, 3, "value"),
]


class _Viser:
    """Stands in for a handle: viser's cast calls itself through ``self``."""

    _cast_value_recursive = viser_speedups.original_cast_value_recursive


def test_viser_is_the_version_the_speedup_replaces():
    """An upgrade of viser must look at viser_speedups again (its cast may have changed)."""
    assert viser.__version__ == viser_speedups.VISER_VERSION
    assert viser_speedups.install()


@pytest.mark.parametrize(("hint", "value", "name"), HINTS_AND_VALUES)
def test_fast_cast_equals_visers_own(hint, value, name):
    want = viser_speedups.original_cast_value_recursive(_Viser(), hint, value, name)
    got = viser_speedups.cast_value_recursive(None, hint, value, name)
    assert type(got) is type(want)
    for g, w in zip(got if isinstance(got, tuple) else (got,), want if isinstance(want, tuple) else (want,),
                    strict=True):
        assert type(g) is type(w)
        if isinstance(w, np.ndarray):
            assert g.dtype == w.dtype and np.array_equal(g, w)
        else:
            assert g == w


def test_a_handle_set_through_the_fast_cast_sends_the_cast_value():
    """End to end on a real server: a scene handle's points are stored as viser casts them."""
    viser_speedups.install()
    server = viser.ViserServer(port=0, verbose=False)
    try:
        handle = server.scene.add_line_segments("/s", np.zeros((2, 2, 3)), colors=(10, 20, 30))
        handle.points = [[[0, 0, 0], [1, 2, 3]], [[1, 1, 1], [2, 2, 2]]]
        assert handle.points.dtype == np.float32 and handle.points[0, 1, 2] == 3.0
        handle.colors = np.array([0.5, 0.5, 1.0])
        assert handle.colors.dtype == np.uint8
    finally:
        server.stop()


def _connected(server: viser.ViserServer):
    from workbench.server.wsclient import ViserWebsocketClient

    ws = ViserWebsocketClient(server.get_port())
    assert ws.wait_for(lambda: bool(server.get_clients()))
    return ws, next(iter(server.get_clients().values()))


class _CountedWakes:
    """Counts the callbacks scheduled on viser's event loop (each one writes its wake-up socket)
    and passes them on unchanged."""

    def __init__(self, loop) -> None:
        self.loop, self.count = loop, 0

    def call_soon_threadsafe(self, callback, *args):
        self.count += 1
        return self.loop.call_soon_threadsafe(callback, *args)

    def __getattr__(self, name: str):  # everything else (e.g. ``create_task``) is the loop's own
        return getattr(self.loop, name)


def _marks(ws, label: str) -> list[dict]:
    return [m for m in ws.messages() if m.get("type") == "GuiUpdateMessage"
            and str(m.get("updates", {}).get("_markdown", "")).startswith(label)]


def test_send_batch_sends_a_redraw_as_one_batch_with_one_wake_of_the_loop():
    """Hook 10: three updates queued in ``send_batch`` reach the client in one websocket batch,
    after one wake of the event loop; viser's ``atomic()`` plus ``flush()`` woke it twice."""
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    ws, client = _connected(server)
    try:
        notes = [client.gui.add_markdown(f"note {i}") for i in range(4)]
        buffer = client._websock_connection.get_message_buffer()
        counted = _CountedWakes(buffer.event_loop)
        buffer.event_loop = counted
        try:
            with viser_speedups.send_batch(client):
                for i, note in enumerate(notes[:3]):
                    note.content = f"batched {i}"
                assert buffer.atomic_counter == 1  # held until the block ends
            assert counted.count == 1
            assert ws.wait_for(lambda: len(_marks(ws, "batched")) == 3)
            counted.count = 0
            with client.atomic():
                notes[3].content = "viser's own"
            client.flush()
            assert counted.count == 2
        finally:
            buffer.event_loop = counted.loop
        assert ws.wait_for(lambda: bool(_marks(ws, "viser's own")))
        batches = [b for b in ws.batches
                   if any(m in b["messages"] for m in _marks(ws, "batched"))]
        assert len(batches) == 1 and buffer.atomic_counter == 0
    finally:
        ws.close()
        server.stop()


def test_send_batch_inside_an_atomic_block_waits_for_its_end():
    """Nested in the connection's ``atomic()``, the batch is not released by its own end (the
    outer block's messages go together), and it is sent when the outer block ends."""
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    ws, client = _connected(server)
    try:
        note = client.gui.add_markdown("start")
        buffer = client._websock_connection.get_message_buffer()
        with client.atomic():
            with viser_speedups.send_batch(client):
                note.content = "inner"
            assert buffer.atomic_counter == 1
            note.content = "inner and outer"
        client.flush()
        assert ws.wait_for(lambda: bool(_marks(ws, "inner and outer")))
        assert buffer.atomic_counter == 0
    finally:
        ws.close()
        server.stop()


def test_send_batch_on_a_server_handle_takes_visers_own_atomic_and_flush():
    """A ``ViserServer`` standing in for a client (scripts) has no connection of its own: its
    broadcast reaches a connected client through viser's ``atomic()`` and ``flush()``."""
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    ws, _client = _connected(server)
    try:
        note = server.gui.add_markdown("start")
        with viser_speedups.send_batch(server):
            note.content = "broadcast"
        assert ws.wait_for(lambda: bool(_marks(ws, "broadcast")))
    finally:
        ws.close()
        server.stop()


POSE_CASES = [
    ((1.0, 2.0, 3.0), (1.0, 2.0, 3.0)),
    ((1.0, 2.0, 3.0), (1.0 + 1e-9, 2.0, 3.0)),  # within atol
    ((1e6, 0.0, 0.0), (1e6 + 5.0, 0.0, 0.0)),  # within rtol * |b| = 10
    ((1e6, 0.0, 0.0), (1e6 + 20.0, 0.0, 0.0)),
    ((0.0, 0.0, 0.0), (1e-7, 0.0, 0.0)),
    ((float("inf"), 0.0, 0.0), (float("inf"), 0.0, 0.0)),
    ((float("inf"), 0.0, 0.0), (float("-inf"), 0.0, 0.0)),
    ((float("inf"), 0.0, 0.0), (1e308, 0.0, 0.0)),
    ((float("nan"), 0.0, 0.0), (float("nan"), 0.0, 0.0)),
    ((1.0, 0.0, 0.0, 0.0), (0.9999999, 0.0, 0.0, 1e-9)),
    ((1.0, 0.0, 0.0, 0.0), (0.0, 1.0, 0.0, 0.0)),
]


@pytest.mark.parametrize(("new", "current"), POSE_CASES)
def test_pose_comparison_equals_numpys_allclose(new, current):
    """Hook 11: the comparison of the pose setter is ``np.allclose(new, current)``."""
    assert viser_speedups.all_close(new, list(current)) == bool(np.allclose(new, current))


def test_pose_comparison_on_random_vectors_near_each_other():
    rng = np.random.default_rng(0)
    for _ in range(2000):
        current = rng.normal(size=3) * 10.0 ** rng.integers(-9, 9)
        new = current + rng.normal(size=3) * 10.0 ** rng.integers(-12, 2)
        assert viser_speedups.all_close(tuple(new), current.tolist()) == bool(np.allclose(new, current))


@pytest.mark.parametrize(("new", "current"), POSE_CASES)
def test_pose_setter_queues_exactly_what_visers_own_does(new, current):
    """Both versions leave ``current`` and the queued messages alike, for every case."""
    results = []
    for setter in (viser_speedups.original_set_pose_vector, viser_speedups.set_pose_vector):
        vector, queued = np.array(current, dtype=float), []
        setter(vector, new, len(new), queued.append, lambda v: ("message", v))
        results.append((vector, queued))
    (want_vector, want_queued), (got_vector, got_queued) = results
    np.testing.assert_array_equal(got_vector, want_vector)
    assert repr(got_queued) == repr(want_queued)


def test_a_scene_node_moved_through_the_fast_setter_reaches_the_client():
    """End to end: the installed setter sends a real move, and skips a move within tolerance."""
    viser_speedups.install()
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    ws, client = _connected(server)
    try:
        handle = client.scene.add_frame("/moved", show_axes=False)
        handle.position = (0.25, 0.5, 0.75)
        handle.position = (0.25 + 1e-12, 0.5, 0.75)  # unchanged for viser: not sent
        handle.wxyz = (0.0, 1.0, 0.0, 0.0)

        def moves():
            return [m for m in ws.messages() if m.get("name") == "/moved"
                    and m["type"] in ("SetPositionMessage", "SetOrientationMessage")]

        assert ws.wait_for(lambda: len(moves()) == 2)
        assert [tuple(m.get("position", m.get("wxyz"))) for m in moves()] == [
            (0.25, 0.5, 0.75), (0.0, 1.0, 0.0, 0.0)]
        np.testing.assert_array_equal(handle.position, [0.25, 0.5, 0.75])
    finally:
        ws.close()
        server.stop()
