"""Headless Session: the state of one user of the workbench, every change as an event.

- :mod:`~workbench.session.core`: :class:`Session` (the operations' home, dispatch)
- :mod:`~workbench.session.state`: the declared parts of the state and their store
- :mod:`~workbench.session.derived`: outputs cached on the parts they read
- :mod:`~workbench.session.journal`: the operation registry, :class:`Event` and the event log
- :mod:`~workbench.session.frames`: frame poses, observed flags, observation windows, availability
- :mod:`~workbench.session.modelling`: model settings and refits, loading datasets, model size by BIC
- :mod:`~workbench.session.outputs`: reproduction, flow tube, confidence gate, frame Gaussians
- :mod:`~workbench.session.teaching`: taught demonstrations, removing them, saving the set
- :mod:`~workbench.session.fitting`: loading datasets with their task, the fitted-model cache
- :mod:`~workbench.session.progress`: progress of running fits, also from a worker process
- :mod:`~workbench.session.checks`: argument validation and the accepted model settings
- :mod:`~workbench.session.limits`: the allowed range of every typed input (for GUI fields)
- :mod:`~workbench.session.playing`: playback recorded as ``play`` and ``pause`` events
- :mod:`~workbench.session.comparison`: the "every frame seen" reference, gated intervals
- :mod:`~workbench.session.novelty`: how far the frame placement is from the demonstrations'
- :mod:`~workbench.session.undoing`: undo of the last change, itself an ``undo`` event
"""

from workbench.session.checks import (
    COVARIANCES,
    E_STEPS,
    FIT_SETTINGS,
    FUSIONS,
    MAX_COMPONENTS,
    MAX_REG,
    REPRODUCE_SETTINGS,
    SETTINGS,
)
from workbench.session.core import OPERATIONS, Event, Session
from workbench.session.fitting import MODEL_CACHE, FittedModel
from workbench.session.outputs import FrameGaussians
from workbench.session.progress import FitProgress
from workbench.session.state import Part, Store, Versions
from workbench.session.teaching import DemonstrationInfo
from workbench.tube import flow_tube

__all__ = [
    "COVARIANCES",
    "E_STEPS",
    "FIT_SETTINGS",
    "FUSIONS",
    "MAX_COMPONENTS",
    "MAX_REG",
    "MODEL_CACHE",
    "OPERATIONS",
    "Part",
    "REPRODUCE_SETTINGS",
    "SETTINGS",
    "DemonstrationInfo",
    "Event",
    "FitProgress",
    "FittedModel",
    "FrameGaussians",
    "Session",
    "Store",
    "Versions",
    "flow_tube",
]
