"""``workbench serve`` with only what every drag needs of the server besides the model and the
drawing: each drag is received, applied to the Session (recorded as ever), and answered with the
frame's pose fields alone; the reproduction is computed once and then reused for every pose.

Not a way to run the workbench: the floor of a drag's CPU on this machine (viser's websocket
round trip, the Session's event and its recording, the fields), against which
``bench_tabs.py`` measures the real server (``bench_tabs.py --floor`` runs this one).

Run: ``python benchmarks/serve_floor.py serve [serve options]``.
"""

from __future__ import annotations

import sys

from workbench.server import view as view_module
from workbench.session import outputs as outputs_module


def _fields_only(self: view_module.ClientView) -> None:
    """A render that only shows the frames' pose fields (what the drag benchmark reads)."""
    if self._closed.is_set():
        return
    with self._render_lock, view_module.viser_speedups.send_batch(self.client):
        self.frames.draw(self, False)


def _first_reproduction(self) -> object:
    """The first reproduction of the Session, for every pose after it."""
    kept = self.__dict__.get("_floor_reproduction")
    if kept is None:
        kept = self.__dict__["_floor_reproduction"] = self.reproduce(self.memory.task)
    return kept


def main() -> int:
    view_module.ClientView.render = _fields_only
    outputs_module.OutputsMixin.reproduction = property(_first_reproduction)
    from workbench.cli import main as workbench_main

    return workbench_main(sys.argv[1:])


if __name__ == "__main__":
    sys.exit(main())
