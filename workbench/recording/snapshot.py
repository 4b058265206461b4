"""Snapshots of a Session taken on the calling thread, for the rerun logger; the model as text."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from workbench.recording.scene_spec import SceneSpec, scene_spec

if TYPE_CHECKING:
    from workbench.session import Session

_MODEL_EVENTS = frozenset({"refit", "reset", "load_demonstrations", "select_model_size"})
"""Events after which the model text is taken again even if the model object is the same."""


@dataclass(frozen=True)
class Snapshot:
    """What the rerun logger needs from one event, taken on the calling thread.

    ``reproduction``/``gate``/``model_text``/``demos``/``spec`` are ``None`` when unchanged since the
    previous snapshot, so the logger skips them (cheap set_time / drag events). ``demos`` are the
    demonstrations' outputs ``(T, D)`` each; ``spec`` says how to draw the task.
    """

    seq: int
    time: float
    name: str
    args: dict
    frame_names: tuple[str, ...]
    poses: dict
    observed: dict
    windows: dict
    cursor: float
    threshold: float | None
    reproduction: Any = None
    gate: np.ndarray | None = None
    model_text: str | None = None
    demos: tuple[np.ndarray, ...] | None = None
    execution: Any = None  # the robot run a stop_robot event recorded (Session.last_execution)
    spec: SceneSpec | None = None


def model_text(session: Session) -> str:
    """Markdown of the session's model settings and fitted parameters."""
    lines = ["# TP-GMM model", "", "## Settings", ""]
    for key, value in session.settings.items():
        lines.append(f"- `{key}` = {value!r}")
    model = session.model
    names = list(session.frame_names)
    lines += ["", "## Fit", ""]
    for attr in ("n_iter_", "converged_", "log_likelihood_"):
        lines.append(f"- `{attr}` = {getattr(model, attr)!r}")
    with np.printoptions(precision=4, suppress=True, linewidth=120):
        lines += ["", "## Priors", "", f"    {np.asarray(model.priors_)}", ""]
        means = np.asarray(model.means_)
        covs = np.asarray(model.covariances_)
        for j in range(means.shape[0]):
            name = names[j] if j < len(names) else str(j)
            lines += [f"## Frame `{name}`", "", "means (K, d):", ""]
            lines += ["    " + row for row in str(means[j]).splitlines()]
            std = np.sqrt(np.clip(np.diagonal(covs[j], axis1=-2, axis2=-1), 0.0, None))
            lines += ["", "standard deviations (K, d):", ""]
            lines += ["    " + row for row in str(std).splitlines()]
            lines.append("")
    return "\n".join(lines)


class SnapshotTaker:
    """Builds :class:`Snapshot` s of a session, detecting which outputs changed."""

    def __init__(self) -> None:
        self._reproduction: Any = None
        self._gate: np.ndarray | None = None
        self._model: Any = None
        self._demoset: Any = None

    def take(self, seq: int, time: float, name: str, args: dict, session: Session) -> Snapshot:
        rep = session.reproduction
        gate = np.asarray(session.confidence_gate, dtype=bool)  # (the session's is a copy already)
        rep_changed = rep is not self._reproduction
        gate_changed = self._gate is None or not np.array_equal(gate, self._gate)
        model = session.model
        model_changed = (
            self._reproduction is None or model is not self._model or name in _MODEL_EVENTS
        )
        demoset = session.demoset
        demos = spec = None
        if demoset is not self._demoset:
            demos = tuple(np.array(d.data, dtype=float)[:, 1:] for d in demoset.demos)
            spec = scene_spec(session)
        self._reproduction, self._gate, self._model, self._demoset = rep, gate, model, demoset
        return Snapshot(
            seq=int(seq),
            time=float(time),
            name=name,
            args=dict(args),
            frame_names=tuple(session.frame_names),
            poses={k: tuple(map(float, v)) for k, v in session.poses.items()},
            observed={k: bool(v) for k, v in session.observed.items()},
            windows={k: tuple(v) for k, v in session.windows.items()},
            cursor=float(session.time),
            threshold=float(session.confidence_threshold),
            reproduction=rep if rep_changed else None,
            gate=gate if gate_changed else None,
            model_text=model_text(session) if model_changed else None,
            demos=demos,
            execution=getattr(session, "last_execution", None) if name == "stop_robot" else None,
            spec=spec,
        )
