"""A child process that ends when its parent dies, however the parent died.

``kill -9`` of ``workbench serve`` runs none of its clean-up, so its fit worker (and through the
worker, multiprocessing's resource tracker) and the ``--workers`` servers would run for ever.
Each of them watches its parent instead: once the parent is gone the child is re-parented, its
``getppid()`` changes, and it exits. This works on every POSIX system and, unlike Linux's
``PR_SET_PDEATHSIG``, does not fire when merely the parent's *thread* that started it ends.

The parent is the process that started the child (known before the child runs any code of ours),
not whatever ``getppid()`` says when the watch starts: a parent killed while the child was still
starting up would otherwise leave the child watching ``init`` for ever.
"""

from __future__ import annotations

import multiprocessing
import os
import threading

ORPHAN_EXIT_CODE = 70
"""The exit code of a process that ended because its parent died."""


def exit_with_parent(interval: float = 0.5, parent: int | None = None) -> threading.Thread:
    """Watch this process's parent from a daemon thread; ``os._exit`` once it has died.

    Parameters
    ----------
    interval : seconds between two looks at the parent
    parent : the parent's pid; default the process that started this one through
        ``multiprocessing`` (``multiprocessing.parent_process()``), else ``os.getppid()`` now

    Returns
    -------
    The watching thread (already started).
    """
    if parent is None:
        starter = multiprocessing.parent_process()
        parent = starter.pid if starter is not None else os.getppid()
    stop = threading.Event()

    def watch() -> None:
        while os.getppid() == parent:
            if stop.wait(interval):
                return
        os._exit(ORPHAN_EXIT_CODE)

    thread = threading.Thread(target=watch, name="exit-with-parent", daemon=True)
    thread.start()
    return thread
