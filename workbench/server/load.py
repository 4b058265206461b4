"""Many tabs dragging at once: headless websocket clients (what a browser tab sends) that drag a
frame's gizmo at a steady rate and time each drag until the server's redraw of it arrives.

A drag is *answered* by the first render batch that shows its pose or a later one of the same
tab (the server coalesces a drag that a newer one overtook): the batch's update of the frame's
x field to the dragged x, which the view sends in the same batch as the scene. Every drag of a
tab has its own x, so the answer names the drag. Used by ``benchmarks/bench_tabs.py`` and the
many-tabs test.
"""

from __future__ import annotations

import dataclasses
import math
import random
import threading
import time
from collections.abc import Sequence

import numpy as np

from workbench.server import geometry
from workbench.server.wsclient import ViserWebsocketClient, decode_batch

X_STEP = 2e-3
"""x advances this much per drag (m) and turns back at the ends of its span. The frames panel
shows x to at least 3 decimals, so a shown x is within a quarter step of its drag's x: an answer
is matched to the nearest drag x (:meth:`DraggingTab.nearest_x`), whatever the decimals shown."""


@dataclasses.dataclass
class TabResult:
    """What one dragging tab saw.

    Attributes
    ----------
    sent : drags sent; answered : drags answered
    latencies : (answered,) seconds from each answered drag's send to its answer
    frames : websocket frames received
    disconnected : the server closed the connection before the tab did
    drawn : render batches that answered at least one new drag (the drags the server drew; the
        others were overtaken by a newer one of the same tab before it drew them)
    """

    sent: int
    answered: int
    latencies: np.ndarray
    frames: int
    disconnected: bool
    drawn: int = 0


class DraggingTab:
    """One headless tab that drags frame ``frame`` along x, ``rate`` times a second.

    Parameters
    ----------
    port : the workbench server's port; host : its address
    frame : the movable frame dragged (its gizmo and its folder in the frames panel)
    x_span : (x0, x1) the x range of the drag (inside the workspace); y, yaw : held fixed
    timeout : seconds to wait for the workbench to arrive
    """

    def __init__(
        self, port: int, frame: str = "dust_1", *, host: str = "127.0.0.1",
        x_span: tuple[float, float] = (0.4, 0.8), y: float = 0.2, yaw: float = 0.4,
        timeout: float = 60.0,
    ) -> None:
        self.frame = frame
        self.x_span = x_span
        self.y, self.yaw = y, yaw
        self._cond = threading.Condition()
        self._sent: list[float] = []
        self._index_of_x: dict[float, int] = {}
        self._answered_upto = -1  # every drag up to this index is answered
        self._answer_time: dict[int, float] = {}
        self._drawn = 0  # answers that drew a new drag
        self._x_uuid: str | None = None
        self._gizmo: tuple[str, str] | None = None  # (name, owner)
        self._folder_uuid: str | None = None
        self._parent: dict[str, str | None] = {}  # container uuid -> its container
        self.client = ViserWebsocketClient(port, host, decode=False, on_frame=self._on_frame)
        if not self.client.wait_for(lambda: self._x_uuid is not None and self._gizmo is not None,
                                    timeout):
            self.client.close()
            raise TimeoutError(f"tab dragging {frame!r}: no workbench within {timeout} s")

    @property
    def owner(self) -> str:
        """The client id the server gave this tab (its gizmos' owner)."""
        return self._gizmo[1]

    # -- receiving --------------------------------------------------------------------------
    def _on_frame(self, now: float, frame: bytes) -> None:
        for message in decode_batch(frame)["messages"]:
            kind = message.get("type")
            if kind == "GuiUpdateMessage":
                if message.get("uuid") == self._x_uuid:
                    self._on_x(now, message.get("updates", {}).get("value"))
            elif kind == "TransformControlsMessage":
                if message.get("name") == f"/frames/{self.frame}":
                    self._gizmo = (message["name"], str(message.get("owner", "")))
            elif kind == "GuiFolderMessage":
                if message.get("props", {}).get("label") == self.frame:
                    self._folder_uuid = message["uuid"]
                self._parent[message["uuid"]] = message.get("container_uuid")
            elif kind == "GuiFormMessage":
                self._parent[message["uuid"]] = message.get("container_uuid")
            elif kind in ("GuiNumberMessage", "GuiTextMessage") and self._x_uuid is None:
                # The frame's x field: inside its folder (typed fields are text inputs, each in
                # its own form), labelled "x ..." (the time-window fields come first)
                label = str(message.get("props", {}).get("label", ""))
                if label.split(" ")[0] in ("x", "x1") and self._inside_frame_folder(
                    message.get("container_uuid")
                ):
                    self._x_uuid = message["uuid"]

    def _inside_frame_folder(self, container: str | None) -> bool:
        seen = set()
        while container is not None and container not in seen:
            if container == self._folder_uuid:
                return True
            seen.add(container)
            container = self._parent.get(container)
        return False

    def _on_x(self, now: float, value: object) -> None:
        if isinstance(value, str):  # a typed field shows its value as text
            try:
                value = float(value)
            except ValueError:
                return
        if not isinstance(value, (int, float)):
            return
        x = self.nearest_x(float(value))
        if x is None:
            return
        with self._cond:
            index = self._index_of_x.get(x)
            if index is None or index <= self._answered_upto:
                return
            for i in range(self._answered_upto + 1, index + 1):
                self._answer_time[i] = now
            self._answered_upto = index
            self._drawn += 1
            self._cond.notify_all()

    def nearest_x(self, shown: float) -> float | None:
        """The drag x (a point of the zigzag's grid) nearest to a ``shown`` x, or None when
        ``shown`` is not within half a step of one (not a drag's answer)."""
        if not math.isfinite(shown):
            return None
        x0 = self.x_span[0]
        k = round((shown - x0) / X_STEP)
        x = round(x0 + X_STEP * k, 9)
        return x if abs(shown - x) < X_STEP / 2 else None

    # -- sending ----------------------------------------------------------------------------
    def drag_x(self, i: int) -> float:
        """The x of drag ``i``: a zigzag over :attr:`x_span` in steps of :data:`X_STEP`."""
        x0, x1 = self.x_span
        n = int(round((x1 - x0) / X_STEP))
        k = i % (2 * n)
        return round(x0 + X_STEP * (k if k < n else 2 * n - k), 9)

    def send_drag(self, phase: str = "update") -> None:
        """Send the next drag (``phase`` "start" / "end" wraps it in the drag start / end)."""
        name, owner = self._gizmo
        with self._cond:
            i = len(self._sent)
            x = self.drag_x(i)
            # A zigzag revisits an x: the newer drag takes it over (the old one is answered or
            # overtaken by then, the server having drawn later poses in between).
            self._index_of_x[x] = i
            self._sent.append(time.perf_counter())
        self.client.send_transform_update(
            name, (x, self.y, 0.0), geometry.yaw_to_wxyz(self.yaw), owner=owner, phase=phase
        )

    def wait_answered(self, timeout: float) -> bool:
        """Block until every drag sent so far is answered; False on timeout."""
        deadline = time.monotonic() + timeout
        with self._cond:
            while self._answered_upto < len(self._sent) - 1:
                left = deadline - time.monotonic()
                if left <= 0 or self.client.closed:
                    return False
                self._cond.wait(min(left, 0.05))
            return True

    def result(self) -> TabResult:
        with self._cond:
            sent = list(self._sent)
            answers = dict(self._answer_time)
            drawn = self._drawn
        latencies = np.array([answers[i] - sent[i] for i in sorted(answers)])
        return TabResult(len(sent), len(answers), latencies, self.client.frames, self.client.closed,
                         drawn)

    def close(self) -> None:
        self.client.close()


def drag_together(
    tabs: Sequence[DraggingTab], seconds: float, rate: float = 20.0, *, seed: int = 0,
    settle: float = 30.0,
) -> list[TabResult]:
    """Every tab drags at ``rate`` Hz for ``seconds`` (each from its own thread, phases spread
    by ``seed``), then waits up to ``settle`` seconds for the last answers.

    Returns
    -------
    one :class:`TabResult` per tab, in order
    """
    n_drags = max(2, int(round(seconds * rate)))
    period = 1.0 / rate
    rng = random.Random(seed)
    phases = [rng.uniform(0.0, period) for _ in tabs]
    start = time.perf_counter() + 0.1

    def drag(tab: DraggingTab, phase: float) -> None:
        for i in range(n_drags):
            due = start + phase + i * period
            delay = due - time.perf_counter()
            if delay > 0:
                time.sleep(delay)
            if tab.client.closed:
                return
            tab.send_drag("start" if i == 0 else "end" if i == n_drags - 1 else "update")

    threads = [
        threading.Thread(target=drag, args=(tab, phase), name=f"drag-{i}", daemon=True)
        for i, (tab, phase) in enumerate(zip(tabs, phases, strict=True))
    ]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    deadline = time.monotonic() + settle
    for tab in tabs:
        tab.wait_answered(max(0.0, deadline - time.monotonic()))
    return [tab.result() for tab in tabs]


def summary(results: Sequence[TabResult]) -> dict[str, float]:
    """p50 / p95 / max latency (ms) over every answered drag, drags sent, answered and drawn."""
    latencies = np.concatenate([r.latencies for r in results]) * 1e3
    has = len(latencies) > 0
    return {
        "sent": float(sum(r.sent for r in results)),
        "answered": float(sum(r.answered for r in results)),
        "drawn": float(sum(r.drawn for r in results)),
        "p50": float(np.percentile(latencies, 50)) if has else math.nan,
        "p95": float(np.percentile(latencies, 95)) if has else math.nan,
        "max": float(latencies.max()) if has else math.nan,
    }
