"""The GUI panels of the workbench, one module per panel.

A panel is a class built with ``Panel(view)`` inside the view's ``client.gui`` (it adds its folder
and widgets there and wires their callbacks through ``view.guarded``), and redrawn by the view's
render loop with ``panel.draw(view, force)`` inside the render batch. Panels read the Session
through ``view.session``, call its operations, and hold no model logic.
"""

from __future__ import annotations

from typing import Any, Protocol


class Panel(Protocol):
    """What the view's render loop needs of a panel."""

    def draw(self, view: Any, force: bool) -> None:
        """Bring the panel up to date with ``view.session`` (everything if ``force``)."""


class Drawn:
    """Remembers what a panel drew last, so that a redraw touches only what changed."""

    def __init__(self) -> None:
        self._keys: dict[str, Any] = {}

    def changed(self, part: str, key: Any, force: bool = False, *, check_only: bool = False) -> bool:
        """True (and remember ``key``, unless ``check_only``) when ``part`` was drawn with another
        key, or ``force``."""
        if not force and part in self._keys and self._keys[part] == key:
            return False
        if not check_only:
            self._keys[part] = key
        return True
