"""The allowed range of every number a user types (model settings, threshold, poses, windows).

One place says what each input accepts, so a GUI field can mark a typed value as invalid with
the allowed range *before* anything is applied, and the refusal reads the same as the Session's
own (:mod:`workbench.session.checks`): a value is refused with its reason, never clamped or
replaced. :func:`parse_input` turns typed text into a value or raises ``ValueError``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from workbench.model.settings import MAX_COMPONENTS, SETTINGS, Range, check_in_range

__all__ = ["Limit", "input_limits", "parse_input", "parse_number"]


@dataclass(frozen=True)
class Limit:
    """What one input accepts.

    Attributes
    ----------
    what : str, the input's name in messages ("K", "reg", "dust_1 x")
    low, high : float or None, the bounds (None: unbounded)
    integer : bool, whole numbers only
    low_open : bool, ``low`` itself excluded (``reg > 0``)
    unit : str, appended to the range in messages ("m", "s", "deg")
    """

    what: str
    low: float | None = None
    high: float | None = None
    integer: bool = False
    low_open: bool = False
    unit: str = ""

    @property
    def allowed(self) -> str:
        """The allowed range in words, e.g. ``"1 to 20, whole number"``, ``"> 0 and <= 1"``."""
        return self._range().allowed

    def _range(self) -> Range:
        return Range(self.low, self.high, self.integer, self.low_open, self.unit)

    def check(self, value: float) -> float | int:
        """``value`` if allowed, else ``ValueError`` naming the allowed range (the model
        settings' one validator, :func:`workbench.model.settings.check_in_range`)."""
        return check_in_range(value, self.what, self._range())

    @classmethod
    def of_setting(cls, name: str) -> Limit:
        """The limit of model setting ``name``: its spec's label and workbench bounds."""
        spec = SETTINGS[name]
        r = spec.range(workbench=True)
        return cls(spec.label, r.low, r.high, r.integer, r.low_open, r.unit)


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
        "threshold": Limit("the gate threshold (log10 precision)"),
        "time": Limit("time", start, end, unit="s"),
        "yaw": Limit("yaw", unit="deg"),
        "bic_k": Limit("K of the BIC range", 1, MAX_COMPONENTS, integer=True),
    }
    for name in task.movable_frames:
        limits[f"{name}.x"] = Limit(f"{name} x", x0, x1, unit=length)
        limits[f"{name}.y"] = Limit(f"{name} y", y0, y1, unit=length)
        if "z" in task.pose_coordinates:  # a 3D task: its height range, and roll and pitch
            z0, z1 = task.height_range
            limits[f"{name}.z"] = Limit(f"{name} z", z0, z1, unit=length)
            limits.update(roll=Limit("roll", unit="deg"), pitch=Limit("pitch", unit="deg"))
        limits[f"{name}.t0"] = Limit(f"{name} observed from", start, end, unit="s")
        limits[f"{name}.t1"] = Limit(f"{name} observed until", start, end, unit="s")
    return limits


def parse_input(limit: Limit, text: Any) -> float | int:
    """Typed ``text`` as the value ``limit`` allows, or ``ValueError`` with the allowed range."""
    try:
        value = parse_number(text, limit.what)
    except ValueError as error:
        raise ValueError(f"{error} ({limit.allowed})") from None
    return limit.check(value)
