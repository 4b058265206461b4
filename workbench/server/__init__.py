"""viser app over the headless Session: one view (scene, GUI, plots) per connected client."""

from workbench.server.app import WorkbenchApp, is_loopback
from workbench.server.view import ClientView

__all__ = ["ClientView", "WorkbenchApp", "is_loopback"]
