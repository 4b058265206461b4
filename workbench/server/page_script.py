"""A small script in every workbench page: keyboard shortcuts, and a clear message when the
server is gone.

viser 1.1.1 sends no key events to Python and offers no way to add a script to its page. Its
HTML element sets its content as ``innerHTML``, where a ``<script>`` does not run but an event
handler attribute does: the element is an invisible image whose ``onerror`` (a ``data:`` URL
that is no image fails at once, without a request) installs the script once per page.

* **Space** clicks Play/Pause and **Ctrl+Z** (Cmd+Z) clicks Undo, as a mouse click on the
  button would (so the server sees the same GUI event), unless the focus is in a text field
  (where the keys type and undo typing).
* **Plot legends** show values only while the cursor is over their plot (:data:`LEGEND_CSS`).
* **The server stopped**: while disconnected, viser greys its GUI out and makes it inert
  (``pointer-events: none`` on the panel, so on this element too; an older client removed the
  elements instead). When that lasts :data:`STOPPED_AFTER_MS`, a banner says that the workbench
  server stopped and how to restart it; a reconnect takes it away.
"""

from __future__ import annotations

import html
import json
from collections.abc import Mapping, Sequence

__all__ = ["LEGEND_CSS", "STOPPED_AFTER_MS", "STOPPED_MESSAGE", "page_script_html"]

STOPPED_AFTER_MS = 3000
"""How long the page may be disconnected before it says the server stopped (viser reconnects
within about a second after a dropped connection)."""
STOPPED_MESSAGE = (
    "The workbench server stopped. Restart it with `workbench serve` and reload this page."
)
ANCHOR = "data-workbench-page"
"""The attribute of the invisible element (present while connected)."""

_IDLE = ".uplot:not(:hover) .u-legend.u-live"  # (a :has(:hover) selector made the page crawl)
LEGEND_CSS = (
    f"{_IDLE} .u-value, {_IDLE} tr.u-series:first-child {{visibility: hidden}} "
    f"{_IDLE} th::after {{visibility: hidden}}"
)
"""A live uPlot legend shows each series' value under the cursor, and ``name: --`` rows while the
cursor is elsewhere: those values (and the x row) are hidden until the cursor is over the plot or
its legend, without moving the legend."""

_SCRIPT = """
(function () {
  var w = window, d = document;
  w.__workbenchButtons = BUTTONS;
  w.__workbenchSeen = Date.now();
  if (w.__workbenchPage) return;
  w.__workbenchPage = true;
  var style = d.createElement("style");
  style.textContent = LEGEND_CSS;
  d.head.appendChild(style);
  var TEXT_TYPES = ["text", "number", "search", "email", "password", "url", "tel"];
  function typing(el) {
    if (!el) return false;
    if (el.isContentEditable || el.tagName === "TEXTAREA" || el.tagName === "SELECT") return true;
    return el.tagName === "INPUT" && TEXT_TYPES.indexOf((el.type || "text").toLowerCase()) >= 0;
  }
  function press(which) {
    var labels = w.__workbenchButtons[which] || [];
    var buttons = d.querySelectorAll("button");
    for (var i = 0; i < buttons.length; i++) {
      if (labels.indexOf(buttons[i].textContent.trim()) >= 0) {
        if (!buttons[i].disabled) buttons[i].click();
        return;
      }
    }
  }
  w.addEventListener("keydown", function (e) {
    if (typing(d.activeElement) || e.altKey) return;
    var undo = (e.ctrlKey || e.metaKey) && !e.shiftKey && (e.key === "z" || e.key === "Z");
    var space = e.key === " " && !e.ctrlKey && !e.metaKey && !e.shiftKey;
    if (!undo && !space) return;
    e.preventDefault();
    e.stopPropagation();
    if (d.activeElement && d.activeElement !== d.body) d.activeElement.blur();
    if (!e.repeat) press(undo ? "undo" : "play");
  }, true);
  var banner = null;
  setInterval(function () {
    var anchor = d.querySelector("[ANCHOR]");
    var here = anchor !== null && getComputedStyle(anchor).pointerEvents !== "none";
    if (here) w.__workbenchSeen = Date.now();
    var stopped = !here && Date.now() - w.__workbenchSeen > STOPPED_AFTER_MS;
    if (stopped && banner === null) {
      banner = d.createElement("div");
      banner.id = "workbench-stopped";
      banner.setAttribute("role", "alert");
      banner.textContent = MESSAGE;
      banner.style.cssText = "position:fixed;top:40%;left:50%;transform:translate(-50%,-50%);" +
        "z-index:100000;max-width:28em;padding:1em 1.4em;border-radius:8px;background:#b00020;" +
        "color:#fff;font:600 16px/1.4 system-ui,sans-serif;text-align:center;" +
        "box-shadow:0 4px 24px rgba(0,0,0,.4)";
      d.body.appendChild(banner);
    } else if (!stopped && banner !== null) {
      banner.remove();
      banner = null;
    }
  }, 250);
})();
"""


def page_script_html(buttons: Mapping[str, Sequence[str]]) -> str:
    """The HTML element that installs the page script.

    Parameters
    ----------
    buttons : ``{"play": labels, "undo": labels}``: the labels each shortcut's button may show
        (e.g. ``("Play", "Pause")``)

    Returns
    -------
    An ``<img>`` tag for ``gui.add_html``: invisible, its ``onerror`` runs the script.
    """
    script = (
        _SCRIPT.replace("BUTTONS", json.dumps({k: list(v) for k, v in buttons.items()}))
        .replace("STOPPED_AFTER_MS", str(STOPPED_AFTER_MS))
        .replace("MESSAGE", json.dumps(STOPPED_MESSAGE.replace("`", "")))
        .replace("ANCHOR", ANCHOR)
        .replace("LEGEND_CSS", json.dumps(LEGEND_CSS))
    )
    code = " ".join(line.strip() for line in script.strip().splitlines())
    return (f'<img {ANCHOR} alt="" src="data:," style="display:none" '
            f'onerror="{html.escape(code, quote=True)}">')
