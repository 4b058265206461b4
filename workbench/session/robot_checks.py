"""Checks of a robot run's arguments: occlusions, pushes, positive numbers."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

__all__ = ["check_kick", "check_occlusions", "check_push", "positive"]


def check_occlusions(
    occlusions: Mapping[str, Sequence[Sequence[float]]] | None,
    frame_names: Sequence[str],
    movable_frames: Sequence[str],
) -> dict[str, np.ndarray]:
    """Validated occlusions ``{frame: (n, 2) array of [w0, w1]}``; ``w1`` may be ``inf`` (an
    occlusion that never ends). ``ValueError`` for an unknown or fixed frame or a bad interval."""
    if occlusions is None:
        return {}
    if not isinstance(occlusions, Mapping):
        raise ValueError(
            f"occlusions must map frame names to lists of (w0, w1) wall-time intervals, e.g. "
            f"{{'{movable_frames[0] if movable_frames else 'frame'}': [(1.0, 6.0)]}}; got {occlusions!r}"
        )
    out = {}
    for name, intervals in occlusions.items():
        if name not in frame_names:
            raise ValueError(f"occlusions: unknown frame {name!r}; the frames are {list(frame_names)}")
        if name not in movable_frames:
            raise ValueError(f"occlusions: the {name} frame is fixed and always observed; occlude one of "
                             f"{list(movable_frames)}")
        try:
            array = np.array(intervals, dtype=float).reshape(-1, 2) if len(intervals) else np.zeros((0, 2))
            if array.size != 2 * len(intervals):
                raise ValueError
        except (TypeError, ValueError):
            raise ValueError(
                f"occlusions of {name!r} must be a list of (w0, w1) pairs, e.g. [(1.0, 6.0)]; "
                f"got {intervals!r}"
            ) from None
        for w0, w1 in array:
            if not math.isfinite(w0) or math.isnan(w1) or w1 == -math.inf:
                raise ValueError(
                    f"occlusion ({w0}, {w1}) of {name!r}: w0 must be finite and w1 finite or inf"
                )
            if w1 < w0:
                raise ValueError(
                    f"occlusion ({w0:g}, {w1:g}) of {name!r} ends before it starts; need w0 <= w1"
                )
        out[name] = array
    return out


def check_kick(kick: Any, n_outputs: int) -> np.ndarray:
    """A velocity kick ``(D,)`` of finite numbers, or ``ValueError``."""
    try:
        array = np.array(kick, dtype=float)
    except (TypeError, ValueError):
        array = None
    if array is None or array.shape != (n_outputs,) or not np.all(np.isfinite(array)):
        raise ValueError(
            f"a push's velocity kick must be {n_outputs} finite numbers (one per output), got {kick!r}"
        )
    return array


def check_push(push: Any, n_outputs: int) -> tuple[float, np.ndarray] | None:
    """``(wall_time, kick (D,))`` of a push, or None; ``ValueError`` for anything else."""
    if push is None:
        return None
    if not isinstance(push, Sequence) or isinstance(push, str) or len(push) != 2:
        raise ValueError(f"push must be (wall_time, velocity_kick), e.g. (2.0, [0.3, 0, 0, 0]); got {push!r}")
    wall = push[0]
    if isinstance(wall, bool) or not isinstance(wall, int | float | np.integer | np.floating) or not (
        math.isfinite(float(wall)) and float(wall) >= 0.0
    ):
        raise ValueError(f"push: the wall time must be a finite number of seconds >= 0, got {wall!r}")
    return float(wall), check_kick(push[1], n_outputs)


def positive(value: Any, what: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float | np.integer | np.floating):
        unit = "" if what == "control_cost" else " of seconds"
        raise ValueError(f"{what} must be a positive number{unit}, got {value!r}")
    value = float(value)
    if not (math.isfinite(value) and value > 0.0):
        raise ValueError(f"{what} must be a finite positive number, got {value!r}")
    return value
