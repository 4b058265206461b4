"""How the demonstrations of a cross-validation sweep reach the executor that fits them, once.

Each fit of a sweep is a small task ``run_task(data, task)``; the demonstrations (``data``) are
sent once, never pickled into every task. :func:`open_channel` picks the way by the executor:

* ``None``: in this process (no copy).
* a ``ThreadPoolExecutor``: the same objects, shared by the threads (no copy).
* a ``ProcessPoolExecutor``: the demonstrations are pickled once to a temporary file; each task
  carries only its path and a token, and each worker process reads the file on its first task
  and keeps the demonstrations in a module-level cache keyed by the token (:func:`run_cached`).
  The file is removed when the sweep ends.
* a ``distributed`` client executor (``Client.get_executor()``, recognised by duck typing: an
  executor whose ``_client`` has ``scatter``; this module never imports dask): the
  demonstrations are scattered to the workers once (``client.scatter(..., broadcast=True)``)
  and every task references that future.
* any other ``concurrent.futures.Executor``: the demonstrations travel with each task (the only
  way that works everywhere).

A ``distributed.Client`` itself is accepted too (its ``get_executor()`` is used).
"""

from __future__ import annotations

import os
import pickle
import socket
import tempfile
import uuid
from collections import OrderedDict
from collections.abc import Sequence
from concurrent.futures import Executor, Future, ProcessPoolExecutor, ThreadPoolExecutor
from dataclasses import dataclass
from typing import Any

import numpy as np

from workbench.model.data import Demonstration, broadcast_over_steps

__all__ = ["TrainingData", "open_channel", "describe_executor", "run_cached", "worker_name"]


class TrainingData:
    """The demonstrations of a sweep; pickled compactly and faithfully.

    A frame array that is one step broadcast over all steps (stride 0) travels as that one step
    and is broadcast again on arrival, so a worker fits exactly the arrays (values and layout) this
    process would (numpy would otherwise pickle the broadcast array in full, as an ordinary one).
    """

    def __init__(self, demos: Sequence[Demonstration]) -> None:
        self.demos = tuple(demos)

    def __reduce__(self):
        return (_rebuild, (tuple(_compact(demo) for demo in self.demos),))


def _compact(demo: Demonstration) -> tuple[np.ndarray, ...]:
    """``data`` and ``A, b, available``, each of the three as its first step if broadcast, and the
    pose covariance (None without one)."""
    arrays = (demo.A, demo.b, demo.available)
    frames = (array[0] if broadcast_over_steps(array) else array for array in arrays)
    return (demo.data, *frames, demo.pose_covariance)


def _rebuild(items: tuple[tuple[np.ndarray, ...], ...]) -> TrainingData:
    return TrainingData([
        Demonstration(data, A, b, available, pose_covariance=pose) for data, A, b, available, pose in items
    ])


def worker_name() -> str:
    """``"host:pid"`` of the process running a task (the sweep's record of where each fit ran)."""
    return f"{socket.gethostname()}:{os.getpid()}"


# -- the channels ---------------------------------------------------------------------------------


class Channel:
    """Submits ``function(data, task)`` where the data is; :meth:`close` frees what it holds."""

    def __init__(self, executor: Executor, data: Any) -> None:
        self.executor, self.data = executor, data

    def submit(self, function, task) -> Future:
        return self.executor.submit(function, self.data, task)

    def parallelism(self) -> int | None:
        """How many tasks the executor runs at once, if it says (None: unknown)."""
        workers = getattr(self.executor, "_max_workers", None)
        return workers if isinstance(workers, int) and workers > 0 else None

    def close(self) -> None:
        self.data = None


@dataclass(frozen=True)
class FileRef:
    """Where a worker process finds a sweep's demonstrations: a pickle file and its token."""

    token: str
    path: str


class FileChannel(Channel):
    """Process pools: the demonstrations pickled once to a file that each worker reads once."""

    def __init__(self, executor: Executor, data: TrainingData) -> None:
        handle, path = tempfile.mkstemp(prefix="workbench-sweep-", suffix=".pickle")
        try:
            with os.fdopen(handle, "wb") as file:
                pickle.dump(data, file, protocol=pickle.HIGHEST_PROTOCOL)
        except BaseException:
            os.unlink(path)
            raise
        super().__init__(executor, FileRef(uuid.uuid4().hex, path))

    def submit(self, function, task) -> Future:
        return self.executor.submit(run_cached, function, self.data, task)

    def close(self) -> None:
        if self.data is not None:
            try:
                os.unlink(self.data.path)
            except FileNotFoundError:
                pass
        super().close()


class ScatterChannel(Channel):
    """Dask: the demonstrations scattered to every worker once; tasks reference the future."""

    def __init__(self, executor: Executor, client: Any, data: TrainingData) -> None:
        super().__init__(executor, client.scatter(data, broadcast=True, hash=False))
        self.client = client

    def parallelism(self) -> int | None:
        threads = sum(self.client.nthreads().values())
        return threads or None

    def submit(self, function, task) -> Future:
        # pure=False: every fit is its own task (dask would otherwise key it by its arguments)
        return self.executor.submit(function, self.data, task, pure=False)

    def close(self) -> None:
        future = self.data
        super().close()
        if future is not None:
            future.release()


def dask_client(executor: Any) -> Any | None:
    """The ``distributed.Client`` behind a client executor (duck-typed), else None."""
    client = getattr(executor, "_client", None)
    return client if callable(getattr(client, "scatter", None)) else None


def as_executor(executor: Any) -> Executor | None:
    """``executor`` itself, or a ``distributed.Client``'s executor; ``ValueError`` otherwise."""
    if executor is None or isinstance(executor, Executor):
        return executor
    if callable(getattr(executor, "scatter", None)) and callable(getattr(executor, "get_executor", None)):
        return executor.get_executor()
    raise ValueError(
        f"executor must be a concurrent.futures.Executor (or a dask.distributed Client), got "
        f"{type(executor).__name__}"
    )


def open_channel(executor: Executor, data: TrainingData) -> Channel:
    """The channel that sends ``data`` once to ``executor`` (see the module docstring)."""
    client = dask_client(executor)
    if client is not None:
        return ScatterChannel(executor, client, data)
    if isinstance(executor, ProcessPoolExecutor):
        return FileChannel(executor, data)
    # a thread pool shares the objects; an unknown executor pickles them with each task
    return Channel(executor, data)


def describe_executor(executor: Any) -> str:
    """A short label: ``"in-process"``, ``"processes:2"``, ``"dask tcp://127.0.0.1:8786"``, ..."""
    if executor is None:
        return "in-process"
    client = dask_client(executor)
    if client is not None:
        scheduler = getattr(client, "scheduler", None)
        return f"dask {getattr(scheduler, 'address', '?')}"
    workers = getattr(executor, "_max_workers", None)
    if isinstance(executor, ProcessPoolExecutor):
        return f"processes:{workers}"
    if isinstance(executor, ThreadPoolExecutor):
        return f"threads:{workers}"
    return type(executor).__name__


# -- in a worker process --------------------------------------------------------------------------

CACHE_SIZE = 2
"""Sweeps whose demonstrations a worker process keeps (the newest ones)."""
_LOADED: OrderedDict[str, TrainingData] = OrderedDict()


def run_cached(function, ref: FileRef, task) -> Any:
    """``function(data, task)`` with the data of ``ref``, read from its file once per process."""
    data = _LOADED.get(ref.token)
    if data is None:
        with open(ref.path, "rb") as file:
            data = pickle.load(file)
        _LOADED[ref.token] = data
        while len(_LOADED) > CACHE_SIZE:
            _LOADED.popitem(last=False)
    return function(data, task)
