"""The frame transforms a :class:`~workbench.tasks.task.Task` keeps, and the availability its
task parameters are built on.

A drag moves one frame: :meth:`Task.task_parameters` computes (and checks) the transform of each
frame once per pose and reference yaw and keeps it, so the other frames' are not computed again.
The transforms are kept on the task, shared by the sessions of one task (a server's tabs), at
most :data:`FRAME_CACHE` of them.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

__all__ = ["FRAME_CACHE", "availability", "frame_key", "kept_frame"]

FRAME_CACHE = 256
"""Frame transforms a task keeps, by frame, pose and reference yaw."""


def frame_key(name: str, poses: Mapping, reference: float) -> tuple | None:
    """The key of frame ``name``'s transform at its pose in ``poses`` (a tuple or list of
    numbers, as given) and its reference yaw; None (not kept) for a frame left out of ``poses``
    (its default, which depends on its availability) or a pose of another kind."""
    value = poses.get(name)
    if not isinstance(value, tuple | list):
        return None
    key = (name, tuple(value), reference)
    try:
        hash(key)
    except TypeError:
        return None
    return key


def kept_frame(cache: dict, key: tuple | None, frame: tuple[np.ndarray, ...]) -> tuple[np.ndarray, ...]:
    """``frame`` (its checked ``A``, ``b``), made read-only and kept in ``cache`` under ``key``
    (not when None); the cache is emptied when it holds :data:`FRAME_CACHE`."""
    for array in frame:
        array.setflags(write=False)
    if key is not None:
        if len(cache) >= FRAME_CACHE:
            cache.clear()
        cache[key] = frame
    return frame


def availability(
    available: Mapping[str, bool | np.ndarray] | np.ndarray, n_steps: int, index: Mapping[str, int],
    fixed: Sequence[str],
) -> np.ndarray:
    """``(T, P)`` bool, a private copy: ``available`` per frame name (a bool or ``(T,)`` bools;
    missing names observed throughout) or a ``(T, P)`` bool array in frame order (``index``:
    each frame's column); ``ValueError`` if a ``fixed`` frame is hidden anywhere."""
    names = index
    if isinstance(available, Mapping):
        avail = np.ones((n_steps, len(names)), dtype=bool)
        for name, flag in available.items():
            avail[:, index[name]] = _flags(name, flag, n_steps)
    else:
        avail = np.array(available, copy=True)
        if avail.dtype != bool or avail.shape != (n_steps, len(names)):
            raise ValueError(
                f"task parameters: available must be a mapping of frame names to flags or a ({n_steps}, "
                f"{len(names)}) boolean array, got {avail.dtype} of shape {avail.shape}"
            )
    for name in fixed:
        if not avail[:, index[name]].all():
            raise ValueError(
                f"task parameters: the {name} frame is fixed and always observed; it cannot be hidden"
            )
    return avail


def _flags(name: str, flag: bool | np.ndarray, n_steps: int) -> np.ndarray:
    value = np.asarray(flag)
    if value.dtype != bool:
        raise ValueError(f"task parameters: availability of {name!r} must be boolean, got {value.dtype}")
    if value.ndim == 0:
        value = np.full(n_steps, bool(value))
    if value.shape != (n_steps,):
        raise ValueError(
            f"task parameters: availability of {name!r} must be a bool or shape ({n_steps},), "
            f"got {value.shape}"
        )
    return value
