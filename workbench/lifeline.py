"""A child process that ends when its parent dies, however the parent died.

``kill -9`` of ``workbench serve`` runs none of its clean-up, so its fit worker (and through the
worker, multiprocessing's resource tracker) and the ``--workers`` servers would run for ever.
Each of them watches its parent instead: once the parent is gone the child is re-parented, its
``getppid()`` changes, and it exits. This works on every POSIX system and, unlike Linux's
``PR_SET_PDEATHSIG``, does not fire when merely the parent's *thread* that started it ends.
"""

from __future__ import annotations

import os
import threading

ORPHAN_EXIT_CODE = 70
"""The exit code of a process that ended because its parent died."""


def exit_with_parent(interval: float = 0.5) -> threading.Thread:
    """Watch this process's parent from a daemon thread; ``os._exit`` once it has died.

    Parameters
    ----------
    interval : seconds between two looks at the parent

    Returns
    -------
    The watching thread (already started).
    """
    parent = os.getppid()
    stop = threading.Event()

    def watch() -> None:
        while not stop.wait(interval):
            if os.getppid() != parent:
                os._exit(ORPHAN_EXIT_CODE)

    thread = threading.Thread(target=watch, name="exit-with-parent", daemon=True)
    thread.start()
    return thread
