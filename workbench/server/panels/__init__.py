"""The GUI panels of the workbench, one module per panel.

A panel is a class built with ``Panel(view)`` inside the view's ``client.gui`` (it adds its folder
and widgets there and wires their callbacks through ``view.guarded``), and redrawn by the view's
render loop with ``panel.draw(view, force)`` inside the render batch. Panels read the Session
through ``view.session``, call its operations, and hold no model logic.

A module of this package that defines ``PANEL = PanelSpec(name, order, Panel)`` is a panel of every
view (:func:`panel_specs`): adding a panel is adding its module, nothing else.
"""

from __future__ import annotations

import importlib
import pkgutil
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol


class Panel(Protocol):
    """What the view's render loop needs of a panel."""

    def draw(self, view: Any, force: bool) -> None:
        """Bring the panel up to date with ``view.session`` (everything if ``force``)."""


@dataclass(frozen=True)
class PanelSpec:
    """A panel module's declaration.

    Attributes
    ----------
    name : the view's attribute that holds the panel (``view.plots``)
    order : where the panel is shown, lowest first (the built-in ones are 10, 20, ..., 80; a
        panel is built after the ones shown above it, so it may use them)
    build : ``build(view) -> panel``, the panel's class
    """

    name: str
    order: int
    build: Callable[[Any], Panel]


def panel_specs() -> list[PanelSpec]:
    """Every ``PANEL`` of this package's modules, in their order."""
    specs = []
    for info in pkgutil.iter_modules(__path__):
        spec = getattr(importlib.import_module(f"{__name__}.{info.name}"), "PANEL", None)
        if isinstance(spec, PanelSpec):
            specs.append(spec)
    names = [spec.name for spec in specs]
    if len(set(names)) != len(names):
        raise ValueError(f"two panels share a name: {sorted(names)}")
    return sorted(specs, key=lambda spec: (spec.order, spec.name))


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
