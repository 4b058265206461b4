"""The tasks the workbench knows by name, so that ``io`` and the command line ask for a task
instead of importing a task module: the task a file names (``meta.task`` of older files), and the
simulated demonstrator of ``workbench demos``.

A task module registers itself in :data:`NAMED_TASKS` below (a name, its description and, if it
has one, its demonstrator); nothing outside ``workbench/tasks/`` names a task module.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

from workbench.tasks.demoset import DemoSet
from workbench.tasks.task import Task

__all__ = ["BUNDLED_TASK", "NAMED_TASKS", "Demonstrator", "demonstrator", "task_named"]

Occlusions = Mapping[int, Sequence[tuple[str, float, float]]]


@dataclass(frozen=True)
class Demonstrator:
    """A task's simulated demonstrator: ``generate(n, seed, occlusions)`` gives a DemoSet.

    Attributes
    ----------
    task : Task
    generate : (n, seed, occlusions or None) -> DemoSet
    default_occlusions : the windows of the bundled set, demo index -> ((frame, t0, t1), ...)
    """

    task: Task
    generate: Callable[[int, int, Occlusions | None], DemoSet]
    default_occlusions: Occlusions


NAMED_TASKS: dict[str, str] = {"dust_sweep": "workbench.tasks.dust"}
"""Task name (``meta.task`` of a dataset) -> the module holding its ``TASK`` and, for a
simulated task, ``generate_dataset`` and ``DEFAULT_OCCLUSIONS``."""
ALIASES = {"dust": "dust_sweep"}
BUNDLED_TASK = "dust_sweep"
"""The task of the bundled demonstrations (``static/``)."""


def _module(name: str):
    name = ALIASES.get(name, name)
    if name not in NAMED_TASKS:
        raise ValueError(f"unknown task {name!r}; the named tasks are {sorted(NAMED_TASKS)}")
    return importlib.import_module(NAMED_TASKS[name])


def task_named(name: str) -> Task | None:
    """The description of the task called ``name``, or None if no task has that name."""
    if ALIASES.get(name, name) not in NAMED_TASKS:
        return None
    return _module(name).TASK


def demonstrator(name: str = BUNDLED_TASK) -> Demonstrator:
    """The simulated demonstrator of task ``name`` (``ValueError`` if it has none)."""
    module = _module(name)
    if not hasattr(module, "generate_dataset"):
        raise ValueError(f"task {name!r} has no simulated demonstrator")
    return Demonstrator(
        task=module.TASK,
        generate=lambda n, seed, occlusions: module.generate_dataset(n=n, seed=seed, occlusions=occlusions),
        default_occlusions=module.DEFAULT_OCCLUSIONS,
    )
