"""A minimal viser websocket client (what a browser tab does on the wire), for tests and
benchmarks: it connects with viser's version subprotocol, reads every batch the server sends and
can send client messages such as ``TransformControlsUpdateMessage``.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable

import msgspec.msgpack
import viser
import websockets.sync.client
import zstandard


def decode_batch(frame: bytes) -> dict:
    """Decode one server -> client frame (zstd-compressed msgpack header; raw buffers dropped).

    Returns
    -------
    dict with ``messages`` (list of dicts with a ``type`` key), ``timestampSec`` and
    ``binaryBufferLengths``.
    """
    size = int.from_bytes(frame[:8], "little")
    compressed = int.from_bytes(frame[8:16], "little")
    inner = zstandard.ZstdDecompressor().decompress(frame[16 : 16 + compressed], max_output_size=size)
    return msgspec.msgpack.decode(inner)


class ViserWebsocketClient:
    """Connect to ``ws://host:port`` like a browser tab and record what arrives.

    Parameters
    ----------
    port : the viser server's port; host : its address
    decode : decode every received frame (``batches``); otherwise only count and time them
    on_frame : called with ``(receive_time, frame_bytes)`` for every frame (in the reader thread)
    local_storage : the browser's localStorage as a dict (shared by the clients given the same
        dict, as a browser's tabs share theirs); the client answers the server's reads and applies
        its writes, as viser's browser client does (without ``decode``: until its first read).
    """

    def __init__(
        self,
        port: int,
        host: str = "127.0.0.1",
        *,
        decode: bool = True,
        on_frame: Callable[[float, bytes], None] | None = None,
        local_storage: dict[str, str] | None = None,
    ) -> None:
        self._ws = websockets.sync.client.connect(
            f"ws://{host}:{port}",
            subprotocols=[f"viser-v{viser.__version__}"],
            max_size=None,
            compression=None,
        )
        self.decode = decode
        self.on_frame = on_frame
        self.local_storage = {} if local_storage is None else local_storage
        self._storage_unread = True
        self.frames = 0
        self.batches: list[dict] = []
        self._cond = threading.Condition()
        self._closed = False
        self._thread = threading.Thread(target=self._read, name="viser-ws-client", daemon=True)
        self._thread.start()
        # viser counts a client as connected once it reports its camera (as the browser does).
        self.send(
            {
                "type": "ViewerCameraMessage",
                "wxyz": [1.0, 0.0, 0.0, 0.0],
                "position": [-0.6, 0.0, 1.3],
                "fov": 1.0,
                "near": 0.01,
                "far": 100.0,
                "image_height": 720,
                "image_width": 1280,
                "look_at": [0.55, 0.0, 0.0],
                "up_direction": [0.0, 0.0, 1.0],
            }
        )

    def _read(self) -> None:
        try:
            for frame in self._ws:
                now = time.perf_counter()
                if not isinstance(frame, bytes):
                    continue
                if self.on_frame is not None:
                    self.on_frame(now, frame)
                # Without ``decode``, frames are still read until the server's localStorage
                # read at connect (it waits for the answer) is answered.
                batch = decode_batch(frame) if self.decode or self._storage_unread else None
                if batch is not None:
                    self._answer_storage(batch["messages"])
                    if not self.decode:
                        batch = None
                with self._cond:
                    self.frames += 1
                    if batch is not None:
                        self.batches.append(batch)
                    self._cond.notify_all()
        except websockets.exceptions.ConnectionClosed:
            pass
        finally:
            with self._cond:
                self._closed = True
                self._cond.notify_all()

    def _answer_storage(self, messages: list[dict]) -> None:
        for message in messages:
            kind = message.get("type")
            if kind == "LocalStorageSetItemMessage":
                self.local_storage[message["key"]] = message["value"]
            elif kind == "LocalStorageRemoveItemMessage":
                self.local_storage.pop(message["key"], None)
            elif kind == "LocalStorageClearMessage":
                self.local_storage.clear()
            elif kind == "LocalStorageGetItemRequestMessage":
                self._storage_unread = False
                self.send({"type": "LocalStorageGetItemResponseMessage", "error": None,
                           "value": self.local_storage.get(message["key"]),
                           "request_uuid": message["request_uuid"]})

    def messages(self, type_name: str | None = None) -> list[dict]:
        """All received messages so far, optionally only those of one type."""
        with self._cond:
            out = [m for batch in self.batches for m in batch["messages"]]
        return out if type_name is None else [m for m in out if m.get("type") == type_name]

    def wait_for(self, predicate: Callable[[], bool], timeout: float = 10.0) -> bool:
        deadline = time.monotonic() + timeout
        with self._cond:
            while not predicate():
                left = deadline - time.monotonic()
                if left <= 0 or self._closed:
                    return bool(predicate())
                self._cond.wait(min(left, 0.05))
        return True

    @property
    def closed(self) -> bool:
        """True once the connection is closed (by either side)."""
        with self._cond:
            return self._closed

    def send_raw(self, data: bytes | str) -> None:
        """Send one websocket frame as it is (bytes: a binary frame, str: a text frame)."""
        self._ws.send(data)

    def send(self, message: dict) -> None:
        """Send a client -> server message, e.g. ``{"type": "GuiUpdateMessage", ...}``."""
        self._ws.send(msgspec.msgpack.encode(message))

    def send_transform_update(
        self, name: str, position, wxyz, owner: str = "", phase: str = "update"
    ) -> None:
        """What the browser sends while the user drags a transform gizmo.

        ``owner`` is ``str(client_id)`` for a client-scoped gizmo (as the workbench's are).
        ``phase`` ``"start"`` / ``"end"`` sends the drag start / end message around it.
        """
        name = name if name.startswith("/") else "/" + name
        if phase == "start":
            self.send({"type": "TransformControlsDragStartMessage", "name": name, "owner": owner})
        self.send(
            {
                "type": "TransformControlsUpdateMessage",
                "name": name,
                "wxyz": [float(v) for v in wxyz],
                "position": [float(v) for v in position],
                "owner": owner,
            }
        )
        if phase == "end":
            self.send({"type": "TransformControlsDragEndMessage", "name": name, "owner": owner})

    def close(self) -> None:
        self._ws.close()
        self._thread.join(5.0)
