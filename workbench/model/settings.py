"""One declarative spec per model setting, as scikit-learn's ``_parameter_constraints``: its name,
type, bounds, default and one line of help. The estimator (:class:`~workbench.model.tpgmm.TPGMM`,
``reproduce``), the Session, the GUI fields and the CLI flags all validate through
:meth:`Setting.check`, so a value is refused with the same message wherever it is typed.

A setting has the estimator's bounds and, where the interactive workbench accepts less (at most
:data:`MAX_COMPONENTS` components, ``reg > 0``), narrower ``workbench`` bounds; the number of
components has no default here: each task gives its own (``Task.default_n_components``).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from workbench.model.evidence import MIN_DEMONSTRATIONS

__all__ = [
    "COVARIANCES", "E_STEPS", "FUSIONS", "MAX_COMPONENTS", "MAX_REG", "REG_MODES", "SETTINGS",
    "STOPPING_RULES", "Range", "Setting", "allowed_text", "check_in_range", "check_settings", "default",
]

E_STEPS = ("paper", "frames")
REG_MODES = ("absolute", "relative", "relative_time")
STOPPING_RULES = ("settled", "pbdlib")
FUSIONS = ("components", "frames")
COVARIANCES = ("paper", "moment")
MAX_COMPONENTS = 20
"""Most Gaussian components the workbench fits (the estimator has no such limit)."""
MAX_REG = 1.0
"""Largest regularisation the workbench accepts (``reg * I`` in squared output units)."""


def allowed_text(low: float | None, high: float | None, integer: bool = False, low_open: bool = False,
                 unit: str = "") -> str:
    """A range in words: ``"1 to 20, whole number"``, ``"> 0 and <= 1"``, ``">= 0"``."""
    unit = f" {unit}" if unit else ""
    if low is None and high is None:
        return "any whole number" if integer else "any finite number"
    if low_open and high is not None:
        text = f"> {low:g} and <= {high:g}{unit}"
    elif low_open:
        text = f"> {low:g}{unit}"
    elif high is None:
        text = f">= {low:g}{unit}"
    elif low is None:
        text = f"<= {high:g}{unit}"
    else:
        text = f"{low:g} to {high:g}{unit}"
    return f"{text}, whole number" if integer else text


@dataclass(frozen=True)
class Range:
    """The numbers a setting (or any typed input) accepts: ``low``/``high`` (None: unbounded),
    whole numbers only, ``low`` itself excluded, a unit for messages."""

    low: float | None = None
    high: float | None = None
    integer: bool = False
    low_open: bool = False
    unit: str = ""

    @property
    def allowed(self) -> str:
        return allowed_text(self.low, self.high, self.integer, self.low_open, self.unit)

    def check(self, value: Any, what: str) -> float | int:
        """``value`` (an int for a whole-number range) if allowed, else ``ValueError`` naming
        ``what`` and the allowed range."""
        return check_in_range(value, what, self)


def check_in_range(value: Any, what: str, limits: Range) -> float | int:
    """The one validator of numbers: ``value`` if it is a finite number in ``limits`` (a whole
    number for an integer range), else ``ValueError("<what> must be <allowed> ...")``."""
    allowed = limits.allowed
    if isinstance(value, bool) or not isinstance(value, int | float | np.integer | np.floating):
        kind = "a whole number" if limits.integer else "a number"
        raise ValueError(f"{what} must be {kind} ({allowed}), got {value!r}")
    if not math.isfinite(value):
        raise ValueError(f"{what} must be a finite number ({allowed}), got {value!r}")
    if limits.integer:
        if not float(value).is_integer():
            raise ValueError(f"{what} must be a whole number ({allowed}), got {value:g}")
        value = int(value)
    low, high = limits.low, limits.high
    too_low = low is not None and (value <= low if limits.low_open else value < low)
    if too_low or (high is not None and value > high):
        raise ValueError(f"{what} must be {allowed}; {value:g} is out of range")
    return value if limits.integer else float(value)


@dataclass(frozen=True)
class Setting:
    """One model setting.

    Attributes
    ----------
    name : the keyword (``TPGMM(name=...)``, ``Session.refit(name=...)``)
    label : how messages and fields name it (``"n_components (K)"``)
    help : one line of help (GUI tooltips, CLI ``--help``)
    default : the default (None for ``n_components``: the task's)
    choices : the allowed strings of a choice setting, else None
    bounds : the estimator's range of a numeric setting, else None
    workbench : the narrower range the Session, the GUI and the CLI accept, else None (``bounds``)
    nullable : None is allowed (``random_state``, ``min_evidence``)
    fit : changing it refits (else it only changes the reproduction)
    """

    name: str
    label: str
    help: str
    default: Any
    choices: tuple[str, ...] | None = None
    bounds: Range | None = None
    workbench: Range | None = None
    nullable: bool = False
    fit: bool = True

    def range(self, workbench: bool = False) -> Range | None:
        """The accepted range: the workbench's when asked and narrower, else the estimator's."""
        return self.workbench if workbench and self.workbench is not None else self.bounds

    def check(self, value: Any, workbench: bool = False) -> Any:
        """``value`` as the setting holds it, or ``ValueError`` with the one message."""
        if value is None and self.nullable:
            return None
        if self.choices is not None:
            if value not in self.choices:
                raise ValueError(f"{self.label} must be one of {self.choices}, got {value!r}")
            return str(value)
        return check_in_range(value, self.label, self.range(workbench))


SETTINGS: dict[str, Setting] = {s.name: s for s in (
    Setting("n_components", "n_components (K)",
            "number of Gaussian components K (each covers one phase of the movement)",
            None, bounds=Range(1, None, integer=True), workbench=Range(1, MAX_COMPONENTS, integer=True)),
    Setting("reg", "reg", "regularisation added to the diagonal of every covariance", 1e-4,
            bounds=Range(0.0, None), workbench=Range(0.0, MAX_REG, low_open=True)),
    Setting("reg_mode", "reg_mode",
            "absolute: reg on every coordinate; relative: reg times the data's spread", "absolute",
            choices=REG_MODES),
    Setting("e_step", "e_step", "paper: product of the frames' Gaussians (eqs 1-3); frames: pbdlib's",
            "paper", choices=E_STEPS),
    Setting("tol", "tol", "EM stops when the log-likelihood per point moves less than this", 1e-5,
            bounds=Range(0.0, None)),
    Setting("max_iter", "max_iter", "EM iterations at most", 100, bounds=Range(1, None, integer=True)),
    Setting("min_iter", "min_iter", "EM iterations before the stopping rule is tried", 5,
            bounds=Range(0, None, integer=True)),
    Setting("stopping", "stopping",
            "settled: the log-likelihood stays within tol for 5 iterations; pbdlib: one change < tol",
            "settled", choices=STOPPING_RULES),
    Setting("random_state", "random_state", "seed (the paper's initialisation is deterministic)", None,
            bounds=Range(None, None, integer=True), nullable=True),
    Setting("min_evidence", "min_evidence",
            "observed weight from which a component's frame Gaussian is eq 4 unchanged (None: default)",
            None, bounds=Range(0.0, None, low_open=True), nullable=True),
    Setting("min_demonstrations", "min_demonstrations",
            "demonstrations (effective number) from which a component's frame Gaussian is trusted",
            MIN_DEMONSTRATIONS, bounds=Range(1.0, None)),
    Setting("fusion", "fusion", "components: product per component then GMR (paper); frames: pbdlib's",
            "components", choices=FUSIONS, fit=False),
    Setting("covariance", "covariance", "paper: eq 7's sum of phi^2 terms; moment: the mixture's moment",
            "paper", choices=COVARIANCES, fit=False),
)}
"""Every model setting, by name."""


def default(name: str) -> Any:
    """The default of setting ``name``."""
    return SETTINGS[name].default


def check_settings(settings: Mapping[str, Any], workbench: bool = False) -> dict:
    """A validated copy of ``settings`` (names of :data:`SETTINGS`); ``ValueError`` for an unknown
    name or a refused value."""
    unknown = sorted(set(settings) - set(SETTINGS))
    if unknown:
        raise ValueError(f"unknown model setting(s) {unknown}; known settings are {list(SETTINGS)}")
    return {name: SETTINGS[name].check(value, workbench) for name, value in settings.items()}
