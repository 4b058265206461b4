"""Drive the real workbench in a real browser: a ``workbench serve`` subprocess on a loopback port,
Debian's Chromium through Playwright, and a page object that reads what the page shows.

Used by the browser tests (``tests/browser``), ``benchmarks/bench_browser.py`` and
``scripts/screenshots.py``. Everything read here comes from the page itself: the DOM (labels,
fields, status line, notifications, plot legends), the uPlot charts the viser client registers
under ``window.__viserTestpoints.uplots`` and the viser client's scene tree
(``window.__viserSceneTree``, ``window.__viserMutable``), i.e. what the browser would draw.
"""

from __future__ import annotations

import io
import json
import math
import os
import shutil
import signal
import subprocess
import sys
import threading
import time
import urllib.request
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

CHROMIUM_ARGS = (
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    # Without these Chromium keeps trying to reach Google's services (there is no network).
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
)
VIEWPORT = {"width": 1400, "height": 900}
RESUME_GRACE = 10.0
"""The browser tests' server keeps a dropped tab's session this long (``serve --resume-grace``)."""
GUI_TIMEOUT = 60.0  # seconds from goto to the workbench's panels (~5 s here, slower when cold)
STEP_TIMEOUT = 30.0  # seconds for one action to show on the page
FIT_TIMEOUT = 90.0  # seconds for a refit / BIC (the server fits in a worker process it may spawn)
ACTION_TIMEOUT = 60.0  # seconds Playwright may wait for an element to be ready (click, fill)
THROTTLE_MS = 120
"""Wait before typing and before Enter: the viser client sends at most one GUI message per 50 ms
and keeps only the latest pending one, so a field's update sent within 50 ms of another message
(the previous Enter, the form's "edited" mark, a later Enter) can be replaced and never reach the
server. A person's actions are further apart; a script's are not."""
IMPORTANCE_TITLE = "Frame importance"
PRECISION_TITLE = "log10 precision"
BIC_TITLE = "BIC"


class BrowserUnavailable(RuntimeError):
    """Playwright or Chromium is missing (the message says what to install)."""


# ----------------------------------------------------------------------------------------------
# Chromium
def find_chromium() -> str:
    """Path of the real Chromium binary (not Debian's ``chromium`` wrapper script).

    Takes ``$WORKBENCH_CHROMIUM`` if set (and fails if it is not executable), else the files of
    the Debian ``chromium`` package (``dpkg -L chromium``), then the usual install locations.

    Raises
    ------
    BrowserUnavailable
        when no Chromium binary is found.
    """
    chosen = os.environ.get("WORKBENCH_CHROMIUM")
    if chosen:
        if os.path.isfile(chosen) and os.access(chosen, os.X_OK):
            return chosen
        raise BrowserUnavailable(f"WORKBENCH_CHROMIUM={chosen!r} is not an executable file")
    candidates: list[str] = []
    if shutil.which("dpkg"):
        try:
            listing = subprocess.run(
                ["dpkg", "-L", "chromium"], capture_output=True, text=True, timeout=10
            ).stdout.split()
        except (OSError, subprocess.SubprocessError):
            listing = []
        candidates += [p for p in listing if p.endswith("/chromium/chromium")]
    candidates += ["/usr/lib/chromium/chromium", "/usr/lib/chromium-browser/chromium-browser"]
    for path in candidates:
        if os.path.isfile(path) and os.access(path, os.X_OK):
            return path
    raise BrowserUnavailable(
        "Chromium is not installed: `apt-get install chromium` (Debian), or set "
        "WORKBENCH_CHROMIUM to a Chromium binary"
    )


def launch_chromium(playwright: Any, executable: str | None = None) -> Any:
    """Launch headless Chromium with flags that work on a machine without network or GPU."""
    return playwright.chromium.launch(
        executable_path=executable or find_chromium(), args=list(CHROMIUM_ARGS), headless=True
    )


def require_playwright() -> Any:
    """``playwright.sync_api.sync_playwright`` (raises :class:`BrowserUnavailable` if missing)."""
    try:
        from playwright.sync_api import sync_playwright
    except ImportError as error:
        raise BrowserUnavailable(
            f"playwright for Python is not installed ({error}): pip install -e '.[test]'"
        ) from error
    return sync_playwright


# ----------------------------------------------------------------------------------------------
# the server
class WorkbenchServer:
    """``python -m workbench serve`` in a subprocess on ``127.0.0.1`` and a free port.

    Parameters
    ----------
    sessions_dir : where the server records each browser client's session
    extra_args : more ``serve`` arguments (e.g. ``["-k", "4"]``)

    Use as a context manager, or call :meth:`start` and :meth:`stop`.
    """

    def __init__(self, sessions_dir: str | os.PathLike, extra_args: Sequence[str] = ()) -> None:
        self.sessions_dir = Path(sessions_dir)
        self.extra_args = list(extra_args)
        self.url: str | None = None
        self.process: subprocess.Popen | None = None
        self.output: list[str] = []
        self._ready = threading.Event()
        self._reader: threading.Thread | None = None

    def start(self, timeout: float = 60.0) -> WorkbenchServer:
        """Start the server and wait until it prints its URL and answers HTTP."""
        command = [
            sys.executable, "-m", "workbench", "serve", "--host", "127.0.0.1", "--port", "0",
            "--sessions-dir", str(self.sessions_dir), *self.extra_args,
        ]
        env = {**os.environ, "PYTHONUNBUFFERED": "1"}
        self.process = subprocess.Popen(
            command, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env
        )
        self._reader = threading.Thread(target=self._read, name="workbench-serve-out", daemon=True)
        self._reader.start()
        deadline = time.monotonic() + timeout
        while not self._ready.wait(0.1):
            if self.process.poll() is not None or time.monotonic() > deadline:
                self.stop()
                raise RuntimeError(
                    f"`{' '.join(command)}` did not start (exit code {self.process.returncode}):\n"
                    + "".join(self.output)
                )
        while True:  # the URL is printed once the socket listens; check it serves the page
            try:
                with urllib.request.urlopen(self.url, timeout=5) as response:
                    if response.status == 200:
                        return self
            except OSError:
                pass
            if time.monotonic() > deadline:
                self.stop()
                raise RuntimeError(f"{self.url} does not answer:\n" + "".join(self.output))
            time.sleep(0.1)

    def _read(self) -> None:
        assert self.process is not None and self.process.stdout is not None
        for line in self.process.stdout:
            self.output.append(line)
            if "serving on http://" in line and self.url is None:
                self.url = line.split("serving on ", 1)[1].split()[0]
                self._ready.set()

    def stop(self, timeout: float = 20.0) -> int | None:
        """Ctrl-C the server (SIGINT) and wait; kill it if it does not stop. Returns its exit code."""
        if self.process is None:
            return None
        if self.process.poll() is None:
            self.process.send_signal(signal.SIGINT)
            try:
                self.process.wait(timeout)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait(5)
        if self._reader is not None:
            self._reader.join(5)
        return self.process.returncode

    def session_folders(self) -> list[Path]:
        """The session folders recorded so far, oldest first."""
        if not self.sessions_dir.is_dir():
            return []
        return sorted(p for p in self.sessions_dir.iterdir() if (p / "events.jsonl").exists())

    def __enter__(self) -> WorkbenchServer:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()


def read_events(folder: str | os.PathLike) -> list[dict]:
    """The user actions recorded in ``folder/events.jsonl`` (header and footer lines left out)."""
    path = Path(folder) / "events.jsonl"
    events = []
    for line in path.read_text().splitlines():
        if not line.strip():
            continue
        try:
            record = json.loads(line)
        except json.JSONDecodeError:  # a line being written right now
            continue
        if "seq" in record and "name" in record:
            events.append(record)
    return events


def wait_until(
    predicate: Callable[[], Any], what: str, timeout: float = STEP_TIMEOUT, interval: float = 0.02
) -> Any:
    """Poll ``predicate`` until it returns something truthy; ``AssertionError`` naming ``what``."""
    deadline = time.monotonic() + timeout
    while True:
        value = predicate()
        if value:
            return value
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout} s waiting for {what}")
        time.sleep(interval)


# ----------------------------------------------------------------------------------------------
# the page
_PLOT_JS = """(title) => {
  const entries = Object.values((window.__viserTestpoints || {}).uplots || {});
  for (const {chart} of entries) {
    const el = chart.root.querySelector('.u-title');
    const text = el ? el.textContent : '';
    if (text.startsWith(title)) {
      return {title: text, labels: chart.series.map(s => s.label),
              data: chart.data.map(a => Array.from(a)),
              width: chart.width, height: chart.height};
    }
  }
  return null;
}"""

_NODE_POINTS_JS = """(name) => {
  const tree = window.__viserSceneTree;
  const node = tree && tree.getState()[name];
  if (!node) return null;
  const points = node.message.props.points;
  return points ? Array.from(points) : null;
}"""

_NODE_POSE_JS = """(name) => {
  const m = window.__viserMutable;
  const obj = m && m.nodeRefFromName[name];
  if (!obj) return null;
  const q = obj.quaternion;
  return {position: obj.position.toArray(), xyzw: [q.x, q.y, q.z, q.w], visible: obj.visible};
}"""

_LABEL_TEXT_JS = """(name) => {
  const tree = window.__viserSceneTree;
  const node = tree && tree.getState()[name];
  return node ? node.message.props.text : null;
}"""

_GUI_READY_JS = """(title) => {
  const entries = Object.values((window.__viserTestpoints || {}).uplots || {});
  return entries.some(({chart}) => {
    const el = chart.root.querySelector('.u-title');
    return el && el.textContent.startsWith(title) && chart.data[0].length > 1;
  });
}"""


_CAMERA_JS = """() => {
  const m = window.__viserMutable;
  const cam = m && m.camera;
  const root = m && m.nodeRefFromName[""];
  if (!cam) return null;
  cam.updateMatrixWorld();
  const r = m.canvas.getBoundingClientRect();
  return {view: Array.from(cam.matrixWorldInverse.elements),
          projection: Array.from(cam.projectionMatrix.elements),
          root: root ? Array.from(root.matrixWorld.elements) : null,
          rect: [r.x, r.y, r.width, r.height]};
}"""


def project(camera: dict, points: np.ndarray) -> np.ndarray:
    """Page pixel coordinates ``(N, 2)`` of scene points ``(N, 3)`` (the workbench's coordinates,
    +z up) seen by ``camera`` (what :meth:`WorkbenchPage.camera` returns: three.js column-major
    matrices, the scene root's transform that turns +z up, and the canvas box)."""
    view = np.asarray(camera["view"], dtype=float).reshape(4, 4).T
    if camera.get("root") is not None:
        view = view @ np.asarray(camera["root"], dtype=float).reshape(4, 4).T
    projection = np.asarray(camera["projection"], dtype=float).reshape(4, 4).T
    points = np.atleast_2d(np.asarray(points, dtype=float))
    clip = np.c_[points, np.ones(len(points))] @ (projection @ view).T
    ndc = clip[:, :3] / clip[:, 3:4]
    x, y, width, height = camera["rect"]
    return np.stack([x + (ndc[:, 0] + 1) / 2 * width, y + (1 - ndc[:, 1]) / 2 * height], axis=1)


_WORLD_MATRIX_JS = """(name) => {
  const m = window.__viserMutable;
  const obj = m && m.nodeRefFromName[name];
  const root = m && m.nodeRefFromName[""];
  if (!obj) return null;
  obj.updateWorldMatrix(true, false);
  return {matrix: Array.from(obj.matrixWorld.elements),
          root: root ? Array.from(root.matrixWorld.elements) : null};
}"""


class WorkbenchPage:
    """One browser tab on the workbench, driven like a person and read from what it shows.

    Parameters
    ----------
    page : a Playwright ``Page``
    server : the :class:`WorkbenchServer` it talks to (to find this tab's session folder)
    """

    def __init__(self, page: Any, server: WorkbenchServer) -> None:
        self.page = page
        self.server = server
        self.session_folder: Path | None = None
        self.console_errors: list[str] = []
        """Console messages of type error (e.g. a failed websocket message)."""
        self.page_errors: list[str] = []
        """Uncaught exceptions in the page."""
        page.on("console", self._on_console)
        page.on("pageerror", lambda error: self.page_errors.append(str(error)))

    def _on_console(self, message: Any) -> None:
        if message.type == "error":
            self.console_errors.append(message.text)

    # -- opening ----------------------------------------------------------------------------------
    def open(self, timeout: float = GUI_TIMEOUT) -> WorkbenchPage:
        """Go to the server's URL and wait until the viser client has connected and the workbench's
        panels and plots are shown; remember the session folder the server opened for this tab.
        """
        before = set(self.server.session_folders())
        self.page.goto(self.server.url)
        self.page.wait_for_function(_GUI_READY_JS, arg=IMPORTANCE_TITLE, timeout=timeout * 1000)
        self.status_line.wait_for(timeout=timeout * 1000)
        new = wait_until(
            lambda: [p for p in self.server.session_folders() if p not in before],
            "the server to open a session folder for this tab", timeout=timeout,
        )
        if len(new) != 1:
            raise AssertionError(f"expected one new session folder for this tab, got {new}")
        self.session_folder = new[0]
        return self

    # -- panels -----------------------------------------------------------------------------------
    def folder(self, title: str, expand: bool = True) -> Any:
        """The GUI folder titled ``title`` (a Locator), opened if it was collapsed."""
        folder = self.page.locator(
            f"xpath=//div[@data-with-border='true'][./div[normalize-space(text())='{title}']]"
        ).first
        if expand:
            body = folder.locator("xpath=./div[2]")
            if body.get_attribute("aria-hidden") == "true":
                folder.locator("xpath=./div[1]").click()
                body.wait_for(state="visible")
        return folder

    @property
    def status_line(self) -> Any:
        """The workbench's status line (``Status: ...``)."""
        return self.page.locator("p", has_text="Status:").first

    def status(self) -> str:
        return self.status_line.inner_text().strip()

    def field(self, folder: str, label: str) -> Any:
        """The input of the field labelled ``label`` (a number or a typed text field, whose label
        may carry an invalid mark) in GUI folder ``folder``."""
        return self.folder(folder).locator(
            f"xpath=.//label[starts-with(normalize-space(.), '{label}')]/../../..//input"
        ).first

    def set_number(self, folder: str, label: str, value: float | str) -> None:
        """Type ``value`` into the number field ``label`` of GUI folder ``folder`` and press Enter."""
        field = self.field(folder, label)
        self.page.wait_for_timeout(THROTTLE_MS)  # the previous message has gone out
        field.fill(str(value))
        self.page.wait_for_timeout(THROTTLE_MS)
        field.press("Enter")

    def number(self, folder: str, label: str) -> str:
        """What the number field ``label`` of ``folder`` shows."""
        return self.field(folder, label).input_value()

    def checkbox(self, folder: str, label: str) -> Any:
        return self.folder(folder).get_by_label(label, exact=True)

    def click(self, folder: str, button: str) -> None:
        self.folder(folder).get_by_role("button", name=button).click()

    def dismiss_notifications(self) -> None:
        """Close the notifications shown (e.g. viser's "Software WebGL rendering detected")."""
        buttons = self.page.locator(".mantine-Notification-closeButton")
        for _ in range(buttons.count()):
            try:
                buttons.first.click(timeout=2000)
            except Exception:  # it closed by itself meanwhile
                pass
        self.page.wait_for_timeout(400)  # the closing animation

    def notifications(self) -> list[str]:
        """The text of each notification shown."""
        return [t.strip() for t in self.page.locator(".mantine-Notification-root").all_inner_texts()]

    # -- plots ------------------------------------------------------------------------------------
    def plot(self, title: str) -> dict | None:
        """The uPlot chart whose title starts with ``title``, as the page holds it.

        Returns
        -------
        dict with ``title``, ``labels`` (series labels, x first), ``data`` (list of arrays, x
        first), ``width`` and ``height`` (pixels), or None if the page shows no such plot.
        """
        out = self.page.evaluate(_PLOT_JS, title)
        if out is not None:
            out["data"] = [np.asarray(a, dtype=float) for a in out["data"]]
        return out

    def importance(self) -> dict[str, np.ndarray]:
        """Frame importance per frame name, (N,) each, from the importance plot (``t`` included)."""
        plot = self.plot(IMPORTANCE_TITLE)
        assert plot is not None, "the page shows no frame importance plot"
        return dict(zip(["t", *plot["labels"][1:]], plot["data"], strict=True))

    def wait_plot(
        self, title: str, predicate: Callable[[dict], bool], what: str, timeout: float = STEP_TIMEOUT
    ) -> dict:
        """Wait until the plot ``title`` satisfies ``predicate``; returns the plot."""

        def check() -> dict | None:
            plot = self.plot(title)
            return plot if plot is not None and predicate(plot) else None

        return wait_until(check, what, timeout)

    # -- 3D scene ---------------------------------------------------------------------------------
    def trajectory(self) -> np.ndarray:
        """The GMR trajectory the page draws: (N, 3) points along the line (segment starts + end)."""
        points = self.page.evaluate(_NODE_POINTS_JS, "/reproduction/trajectory")
        assert points is not None, "the scene has no /reproduction/trajectory line"
        segments = np.asarray(points, dtype=float).reshape(-1, 2, 3)
        return np.concatenate([segments[:, 0], segments[-1:, 1]])

    def frame_pose(self, name: str) -> tuple[float, float, float]:
        """``(x, y, yaw)`` of frame ``name``'s transform control as the page draws it."""
        pose = self.page.evaluate(_NODE_POSE_JS, f"/frames/{name}")
        assert pose is not None, f"the scene has no transform control /frames/{name}"
        x, y, _ = pose["position"]
        qx, qy, qz, qw = pose["xyzw"]
        return float(x), float(y), float(2.0 * math.atan2(qz, qw))

    def scene_label(self, path: str) -> str | None:
        """The text of a 3D label (e.g. ``/frames/dust_2/label``)."""
        return self.page.evaluate(_LABEL_TEXT_JS, path)

    def canvas_pixels(self) -> np.ndarray:
        """A screenshot of the 3D canvas, (H, W, 3) uint8."""
        from PIL import Image

        box = self.page.evaluate(
            "() => { const r = window.__viserMutable.canvas.getBoundingClientRect();"
            " return {x: r.x, y: r.y, width: r.width, height: r.height}; }"
        )
        png = self.page.screenshot(clip=box)
        return np.asarray(Image.open(io.BytesIO(png)).convert("RGB"))

    # -- real mouse input on the 3D canvas --------------------------------------------------------
    def camera(self) -> dict:
        """The page's camera (view and projection matrices) and the canvas box, for :func:`project`."""
        camera = self.page.evaluate(_CAMERA_JS)
        assert camera is not None, "the page exposes no camera"
        return camera

    def drawn_matrix(self, node: str) -> np.ndarray:
        """``(4, 4)`` pose where the page draws scene node ``node``, in the workbench's
        coordinates (+z up), from its world matrix: what the user sees, also during and after a
        drag (a transform control's own position attribute keeps its pre-drag value)."""
        out = self.page.evaluate(_WORLD_MATRIX_JS, node)
        assert out is not None, f"the scene has no node {node}"
        matrix = np.asarray(out["matrix"], dtype=float).reshape(4, 4).T
        if out["root"] is not None:
            matrix = np.linalg.inv(np.asarray(out["root"], dtype=float).reshape(4, 4).T) @ matrix
        return matrix

    def drawn_pose(self, node: str) -> tuple[float, float, float]:
        """``(x, y, yaw)`` where the page draws scene node ``node`` (see :meth:`drawn_matrix`)."""
        matrix = self.drawn_matrix(node)
        return float(matrix[0, 3]), float(matrix[1, 3]), float(math.atan2(matrix[1, 0], matrix[0, 0]))

    def gizmo_arrow(self, node: str, axis: int, fraction: float = 0.9) -> np.ndarray:
        """Page pixel ``(2,)`` of a transform control's translation arrow: the point at
        ``fraction`` of its length (the control's scale, in world units, as the page has it)
        along its local axis (0 x, 1 y), where the page draws it."""
        matrix = self.drawn_matrix(node)
        scale = self.page.evaluate(
            "(name) => window.__viserSceneTree.getState()[name].message.props.scale", node
        )
        axis_direction = matrix[:3, axis] / np.linalg.norm(matrix[:3, axis])
        return project(self.camera(), matrix[:3, 3] + fraction * scale * axis_direction)[0]

    def drag_gizmo_arrow(
        self, node: str, axis: int, pixels: float, pause_ms: int = 0, steps: int = 20
    ) -> None:
        """Press transform control ``node``'s ``axis`` arrow (0 x, 1 y) with the mouse and drag
        it ``pixels`` along its on-screen direction in ``steps`` moves."""
        grip = self.gizmo_arrow(node, axis)
        origin = self.gizmo_arrow(node, axis, fraction=0.0)
        direction = (grip - origin) / np.linalg.norm(grip - origin)
        self.mouse_drag(grip, grip + pixels * direction, steps=steps, pause_ms=pause_ms)

    def mouse_drag(
        self, start: Sequence[float], end: Sequence[float], steps: int = 20, pause_ms: int = 0
    ) -> None:
        """Press the left button at page pixel ``start``, move to ``end`` in ``steps`` moves
        (``pause_ms`` apart), release: a person dragging with the mouse."""
        mouse = self.page.mouse
        mouse.move(float(start[0]), float(start[1]))
        mouse.down()
        for k in range(1, steps + 1):
            u = k / steps
            mouse.move(float(start[0] + u * (end[0] - start[0])),
                       float(start[1] + u * (end[1] - start[1])))
            if pause_ms:
                self.page.wait_for_timeout(pause_ms)
        mouse.up()

    # -- the server's record of this tab ----------------------------------------------------------
    def events(self) -> list[dict]:
        """The actions the server recorded for this tab's session."""
        assert self.session_folder is not None, "open() the page first"
        return read_events(self.session_folder)

    def wait_event(self, name: str, match: Callable[[dict], bool] = lambda args: True) -> dict:
        """Wait until this tab's events.jsonl records an event ``name`` whose args match."""
        return wait_until(
            lambda: next(
                (e for e in reversed(self.events()) if e["name"] == name and match(e["args"])), None
            ),
            f"event {name!r} in {self.session_folder}/events.jsonl",
        )


def percentiles(values: Iterable[float], qs: Sequence[float] = (50, 95)) -> list[float]:
    return [float(np.percentile(np.asarray(list(values), dtype=float), q)) for q in qs]

