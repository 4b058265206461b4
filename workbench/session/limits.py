"""The allowed range of every number a user types (model settings, threshold, poses, windows).

One place says what each input accepts, so a GUI field can mark a typed value as invalid with
the allowed range *before* anything is applied, and the refusal reads the same as the Session's
own (:mod:`workbench.session.checks`): a value is refused with its reason, never clamped or
replaced. :func:`parse_input` turns typed text into a value or raises ``ValueError``.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

from workbench.model.settings import MAX_COMPONENTS, SETTINGS, Range, check_in_range

__all__ = ["Limit", "input_limits", "parse_input", "parse_number"]


@dataclass(frozen=True)
class Limit(Range):
    """What one input accepts: a :class:`~workbench.model.settings.Range` (bounds, whole
    numbers, open low end, unit) with the input's name in messages, ``what`` ("K", "reg",
    "dust_1 x")."""

    what: str = "value"

    def check(self, value: Any, what: str | None = None) -> float | int:
        """``value`` if allowed, else ``ValueError`` naming the allowed range (the model
        settings' one validator, :func:`workbench.model.settings.check_in_range`)."""
        return check_in_range(value, self.what if what is None else what, self)

    @classmethod
    def of_setting(cls, name: str) -> Limit:
        """The limit of model setting ``name``: its spec's label and workbench bounds."""
        spec = SETTINGS[name]
        return cls(**dataclasses.asdict(spec.range(workbench=True)), what=spec.label)


def parse_number(text: Any, what: str) -> float:
    """The number typed in ``text`` (``"0.45"``, ``"1e-4"``, ``" -3 "``), or ``ValueError``."""
    if isinstance(text, bool):
        raise ValueError(f"{what} must be a number, got {text!r}")
    if isinstance(text, int | float):
        value = float(text)
    else:
        stripped = str(text).strip()
        if not stripped:
            raise ValueError(f"{what} is empty; type a number")
        try:
            value = float(stripped)
        except ValueError:
            raise ValueError(f"{what} must be a number, got {stripped!r}") from None
    if not math.isfinite(value):
        raise ValueError(f"{what} must be a finite number, got {text!r}")
    return value


def input_limits(session: Any) -> dict[str, Limit]:
    """Limits of the inputs of ``session``: ``n_components``, ``reg``, ``threshold``, ``time``,
    ``yaw`` (and ``roll``, ``pitch``), and per movable frame ``"<name>.x"``, ``"<name>.y"`` (and
    ``"<name>.z"`` for a 3D task), ``"<name>.t0"``, ``"<name>.t1"`` (the workspace and the time
    axis of its task)."""
    task = session.task
    (x0, x1), (y0, y1) = task.workspace
    start, end = task.time_range
    length = task.output_units[task.position_dims[0]]
    limits = {
        "n_components": Limit.of_setting("n_components"),
        "reg": Limit.of_setting("reg"),
        "threshold": Limit(what="the gate threshold (log10 precision)"),
        "time": Limit(start, end, unit="s", what="time"),
        "yaw": Limit(unit="deg", what="yaw"),
        "bic_k": Limit(1, MAX_COMPONENTS, integer=True, what="K of the BIC range"),
    }
    for name in task.movable_frames:
        limits[f"{name}.x"] = Limit(x0, x1, unit=length, what=f"{name} x")
        limits[f"{name}.y"] = Limit(y0, y1, unit=length, what=f"{name} y")
        if "z" in task.pose_coordinates:  # a 3D task: its height range, and roll and pitch
            z0, z1 = task.height_range
            limits[f"{name}.z"] = Limit(z0, z1, unit=length, what=f"{name} z")
            limits.update(roll=Limit(unit="deg", what="roll"), pitch=Limit(unit="deg", what="pitch"))
        limits[f"{name}.t0"] = Limit(start, end, unit="s", what=f"{name} observed from")
        limits[f"{name}.t1"] = Limit(start, end, unit="s", what=f"{name} observed until")
    return limits


def parse_input(limit: Limit, text: Any) -> float | int:
    """Typed ``text`` as the value ``limit`` allows, or ``ValueError`` with the allowed range."""
    try:
        value = parse_number(text, limit.what)
    except ValueError as error:
        raise ValueError(f"{error} ({limit.allowed})") from None
    return limit.check(value)
