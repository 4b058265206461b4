"""The floating status panel of a tab: the status line (its own tab) and, in a second tab, where
the tab's session is recorded."""

from __future__ import annotations

from pathlib import Path
from typing import Any

STATUS_WIDTH = 340  # px of the floating status panel
NOT_RECORDED = "This tab's session is not recorded."


def add_status_panel(view: Any, gui: Any, message: str) -> Any:
    """The status line (returned) in its own small panel floating at the bottom left of the
    scene, so it stays visible however far the control panel scrolls; sets the view's
    ``status_panel`` and ``session_info``. A GUI without panels gets a plain status line."""
    add_panel = getattr(gui, "add_panel", None)
    if add_panel is None:
        return gui.add_markdown(f"**Status:** {message}")
    view.status_panel = add_panel()
    with view.status_panel.add_tab("Status"):
        status = gui.add_markdown(f"**Status:** {message}")
    with view.status_panel.add_tab("Session"):
        view.session_info = gui.add_markdown(NOT_RECORDED)
    view.status_panel.float(x=12, y=-12, width=STATUS_WIDTH)
    view.status_panel.expand()  # the mobile bottom sheet starts panels collapsed
    return status


def session_text(folder: Path | None) -> str:
    """What the Session tab says about a session recorded in ``folder`` (None: not recorded)."""
    if folder is None:
        return NOT_RECORDED
    return (f"Session `{Path(folder).name}`, recorded in `{Path(folder).resolve()}` "
            "(`workbench replay` rebuilds it).")
