"""Numerical core: TP-GMM with partially observable frames, GMR, importance. numpy/scipy only."""

from workbench.model.candidates import frame_relevance, known_frames
from workbench.model.control import Tracking, lqr_tracking
from workbench.model.crossval import CrossValidation, cross_validate
from workbench.model.data import Demonstration, TaskParameters
from workbench.model.exceptions import (
    ConvergenceWarning,
    DeadComponentWarning,
    ExtrapolationWarning,
    UnknownFrameWarning,
)
from workbench.model.memory import fill_gaps
from workbench.model.reproduction import Reproduction
from workbench.model.selection import ModelSelection, select_n_components
from workbench.model.tpgmm import TPGMM

__all__ = [
    "TPGMM",
    "ConvergenceWarning",
    "CrossValidation",
    "DeadComponentWarning",
    "ExtrapolationWarning",
    "Demonstration",
    "ModelSelection",
    "Reproduction",
    "TaskParameters",
    "UnknownFrameWarning",
    "Tracking",
    "cross_validate",
    "fill_gaps",
    "frame_relevance",
    "known_frames",
    "lqr_tracking",
    "select_n_components",
]
