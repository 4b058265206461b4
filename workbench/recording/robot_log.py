"""The rerun side of a robot run: its samples on the ``wall_time`` timeline.

Logged once per ``stop_robot`` event from the run rebuilt by the Session
(:attr:`Session.last_execution <workbench.session.robot.ExecutionMixin.last_execution>`):

- ``robot/phase``, ``robot/waiting`` (1 while it waits), ``robot/log10_precision``,
  ``robot/threshold`` and ``robot/log10_stiffness`` (``log10 |Kp|``): scalars, one row per
  control step
- ``robot/gains``: the gains applied from each step on, ``stiffness`` and ``damping`` (``Kp``,
  ``Kv``, ``D x D`` row-major), one row per control step
- ``robot/controller``: a text line at the stop event (the controller and its ``r``)
- ``world/robot/push``: an arrow per push, from where the robot was kicked along the kick (the
  displacement it would make in ``PUSH_ARROW`` seconds)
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
PUSH_COLOR = (230, 60, 30)
PUSH_ARROW = 0.2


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
    if len(execution.stiffness) == len(stamps):
        log_kp = execution.log_det_stiffness
        scalars["robot/log10_stiffness"] = np.where(np.isfinite(log_kp), log_kp, np.nan)
    for path, values in scalars.items():
        out.send_columns(path, indexes=indexes, columns=rr.Scalars.columns(scalars=values))
    if len(execution.stiffness) == len(stamps):
        size = int(np.prod(execution.stiffness.shape[1:]))
        gains = rr.AnyValues.columns(
            stiffness=execution.stiffness.reshape(-1), damping=execution.damping.reshape(-1)
        ).partition([size] * len(stamps))
        out.send_columns("robot/gains", indexes=indexes, columns=gains)
    out.log("robot/controller", rr.TextLog(
        f"controller {execution.controller}"
        + (f" (control cost r = {execution.control_cost:g})" if execution.controller == "lqr" else
           f" (omega = {execution.omega:g} rad/s)")
    ))
    _log_pushes(rr, out, execution, spec, stop_time, seq)
    xyz = spec.position(np.asarray(execution.position, dtype=float))
    points = rr.Points3D.columns(positions=xyz).partition([1] * len(xyz))
    out.send_columns("world/robot", indexes=indexes, columns=points)
    out.log("world/robot/path", rr.LineStrips3D([xyz], colors=PATH_COLOR, radii=0.004))



def _log_pushes(rr: Any, out: Any, execution: Any, spec: SceneSpec, stop_time: float, seq: int) -> None:
    """One arrow per push at its sample's time: from the robot's position along the kick."""
    rows = [(wall, kick) for wall, kick in execution.pushes
            if 0 <= int(round(wall / execution.dt)) < len(execution.position)]
    if not rows:
        return
    here = np.array([execution.position[int(round(wall / execution.dt))] for wall, _ in rows])
    kicks = np.array([kick for _, kick in rows], dtype=float)
    start, end = spec.position(here), spec.position(here + PUSH_ARROW * kicks)
    stamps = stop_time - execution.duration + np.array([wall for wall, _ in rows])
    indexes = [
        rr.TimeColumn("wall_time", timestamp=stamps),
        rr.TimeColumn("event", sequence=np.full(len(rows), int(seq))),
    ]
    arrows = rr.Arrows3D.columns(
        origins=start, vectors=end - start, colors=np.tile(PUSH_COLOR, (len(rows), 1))
    ).partition([1] * len(rows))
    out.send_columns("world/robot/push", indexes=indexes, columns=arrows)
