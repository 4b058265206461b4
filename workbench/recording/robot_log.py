"""The rerun side of a robot run: its samples on the ``wall_time`` timeline.

Logged once per ``stop_robot`` event from the run rebuilt by the Session
(:attr:`Session.last_execution <workbench.session.robot.ExecutionMixin.last_execution>`):

- ``robot/phase``, ``robot/waiting`` (1 while it waits), ``robot/log10_precision`` and
  ``robot/threshold``: scalars, one row per control step
- ``world/robot``: the robot's position, one point per control step
- ``world/robot/path``: the whole executed path, at the stop event

The samples are stamped ``stop time - duration + wall_time`` (unix seconds) on ``wall_time``, and
with the stop event's ``event`` sequence number.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from workbench.recording.scene_spec import SceneSpec

PATH_COLOR = (30, 110, 230)


def log_execution(
    rr: Any, out: Any, execution: Any, seq: int, stop_time: float, spec: SceneSpec
) -> None:
    """Log a robot run (an :class:`~workbench.session.execution.Execution`) to ``out``.

    Parameters
    ----------
    rr : the ``rerun`` module;  out : its recording stream
    seq : the stop event's sequence number;  stop_time : its unix time (s)
    spec : the scene (how the task's outputs become 3D points)
    """
    stamps = stop_time - execution.duration + np.asarray(execution.wall_time, dtype=float)
    indexes = [
        rr.TimeColumn("wall_time", timestamp=stamps),
        rr.TimeColumn("event", sequence=np.full(stamps.shape, int(seq))),
    ]
    confidence = np.where(np.isfinite(execution.confidence), execution.confidence, np.nan)
    scalars = {
        "robot/phase": execution.phase,
        "robot/waiting": execution.waiting.astype(float),
        "robot/log10_precision": confidence,
        "robot/threshold": np.full(stamps.shape, float(execution.threshold)),
    }
    for path, values in scalars.items():
        out.send_columns(path, indexes=indexes, columns=rr.Scalars.columns(scalars=values))
    xyz = spec.position(np.asarray(execution.position, dtype=float))
    points = rr.Points3D.columns(positions=xyz).partition([1] * len(xyz))
    out.send_columns("world/robot", indexes=indexes, columns=points)
    out.log("world/robot/path", rr.LineStrips3D([xyz], colors=PATH_COLOR, radii=0.004))

