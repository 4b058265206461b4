"""Teaching: demonstrations added to (and removed from) a Session's training set, and saving it.

A taught demonstration is a list of samples ``[t, outputs...]`` in the task's output space. It
joins the training set with the frames as they are when it is taught: the current poses as its
task parameters and the current availability (observed flags and observation windows at the
sample times) as its ``available``, so a frame hidden while teaching is missing in that
demonstration -- the paper's setting of frames missing in the demonstrations.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from workbench.model import Demonstration
from workbench.session.checks import integer, number
from workbench.session.journal import operation
from workbench.session.progress import ProgressCallback
from workbench.session.state import Part
from workbench.tasks.demoset import DemoSet

__all__ = ["DemonstrationInfo", "TeachingMixin", "WORKSPACE_SLACK"]

WORKSPACE_SLACK = 0.5
"""A taught position may lie outside the workspace by this fraction of its size, not more."""
ORIGINS_KEY = "origins"
"""``DemoSet.meta`` key listing each demonstration's origin ("dataset" or "taught")."""


@dataclass(frozen=True)
class DemonstrationInfo:
    """One demonstration of the training list.

    Attributes
    ----------
    index : int, position in the training list
    origin : str, ``"dataset"`` (loaded) or ``"taught"`` (added in this or an earlier session)
    n_steps : int
    duration : float, last minus first time stamp
    frames_seen : tuple of str, frames observed at some step
    frames_missing : tuple of str, frames unobserved at some step (a frame hidden while teaching)
    missing_windows : dict name -> list of ``(t_first, t_last)``, when each of
        ``frames_missing`` was not seen (times of the demonstration's steps)
    """

    index: int
    origin: str
    n_steps: int
    duration: float
    frames_seen: tuple[str, ...]
    frames_missing: tuple[str, ...]
    missing_windows: dict = field(default_factory=dict)


def origins_of(demoset: DemoSet) -> list[str]:
    """Each demonstration's origin, from the set's meta (``"dataset"`` where it says nothing)."""
    origins = list(demoset.meta.get(ORIGINS_KEY) or [])
    if len(origins) != demoset.n_demos or not all(o in ("dataset", "taught") for o in origins):
        origins = ["dataset"] * demoset.n_demos
    return origins


def _samples_array(samples: Any, dim: int, output_names: Sequence[str]) -> np.ndarray:
    """``(T_m, dim)`` float array of finite samples with strictly increasing time, or ValueError."""
    if isinstance(samples, str | bytes) or samples is None:
        raise ValueError(f"samples must be a (T, {dim}) array of rows [t, {', '.join(output_names)}]")
    try:
        array = np.array(samples, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(
            f"samples must be numbers in rows [t, {', '.join(output_names)}], got {type(samples).__name__}"
        ) from None
    if array.ndim != 2 or array.shape[1] != dim:
        raise ValueError(
            f"samples must have shape (T, {dim}): rows [t, {', '.join(output_names)}]; "
            f"got shape {array.shape}"
        )
    if len(array) < 2:
        raise ValueError(f"a demonstration needs at least two samples, got {len(array)}")
    if not np.all(np.isfinite(array)):
        row = int(np.argwhere(~np.isfinite(array))[0, 0])
        raise ValueError(f"samples must be finite; row {row} is {array[row].tolist()}")
    steps = np.diff(array[:, 0])
    if np.any(steps <= 0):
        row = int(np.argmax(steps <= 0)) + 1
        raise ValueError(
            f"sample times must be strictly increasing; row {row} has t = {array[row, 0]:g} after "
            f"{array[row - 1, 0]:g}"
        )
    return array


def _taught(args: Mapping) -> str:
    """The words of an ``add_demonstration`` event."""
    samples = args.get("samples") or []
    span = f", {float(samples[-1][0]):.2f} s" if samples and samples[-1] else ""
    hidden = sorted(n for n, flags in (args.get("available") or {}).items() if not all(flags))
    missing = f", {', '.join(hidden)} missing for part of it" if hidden else ""
    return f"a demonstration taught ({len(samples)} steps{span}{missing}); the model refitted"


class TeachingMixin:
    """Operations on the training set."""

    STATE = {
        "training": Part("how the training list was built (see training_record)", recorded="demonstrations",
                         restore="restore_training"),
    }

    @property
    def demonstrations(self) -> list[DemonstrationInfo]:
        """The training list (dataset and taught demonstrations), in order."""
        with self.lock:
            demoset = self.state.demoset
            names = self.frame_names
            infos = []
            windows = demoset.unobserved_windows()
            for m, (demo, origin) in enumerate(zip(demoset.demos, origins_of(demoset), strict=True)):
                seen = demo.available.any(axis=0)
                missing = ~demo.available.all(axis=0)
                t = demo.data[:, 0]
                infos.append(
                    DemonstrationInfo(
                        m,
                        origin,
                        demo.n_steps,
                        float(t[-1] - t[0]),
                        tuple(n for n, s in zip(names, seen, strict=True) if s),
                        tuple(n for n, s in zip(names, missing, strict=True) if s),
                        windows[m],
                    )
                )
            return infos

    @property
    def training_record(self) -> list[dict]:
        """How the training list was built from the loaded dataset, JSON-serialisable: per
        demonstration ``{"dataset": m}`` (the loaded file's demonstration ``m``) or
        ``{"taught": args}`` (the args of its ``add_demonstration`` event). The list always holds
        the surviving dataset demonstrations in file order, then the taught ones in order, so a
        recorder can rebuild it with ``add_demonstration`` and ``remove_demonstration``."""
        return [dict(entry) for entry in self.state.training]

    def restore_training(self, record: list | None) -> None:
        """Rebuild a recorded training list (see :attr:`training_record`) through operations:
        teach the taught demonstrations, then remove the dataset demonstrations that had been
        removed (a replay of a session recorded mid-way)."""
        if record is None or self.training_record == record:
            return
        for entry in record:
            if "taught" in entry:
                self.add_demonstration(**entry["taught"])
        kept = {entry["dataset"] for entry in record if "dataset" in entry}
        for index in sorted((e["dataset"] for e in self.training_record if "dataset" in e), reverse=True):
            if index not in kept:
                self.remove_demonstration(index)

    @operation(undoes="the taught demonstration", text=_taught)
    def add_demonstration(
        self,
        samples: Any,
        poses: Mapping[str, Sequence[float]] | None = None,
        observed: Mapping[str, bool] | None = None,
        windows: Mapping[str, Sequence[float]] | None = None,
        available: Mapping[str, Sequence[bool]] | None = None,
        progress: ProgressCallback | None = None,
    ) -> None:
        """Teach a demonstration and refit the model with the current settings.

        Parameters
        ----------
        samples : (T_m, 1 + D) array-like
            Rows ``[t, outputs...]`` in the task's output space, time strictly increasing.
        poses, observed, windows : optional
            The frames it was taught with; default the current ones (the event records them, so
            that replay rebuilds the same demonstration whatever the state then).
        available : mapping name -> (T_m,) bools, optional
            Where each named frame was observed at each sample, e.g. a frame unticked for part of a
            take recorded in the browser. It replaces that frame's ``observed`` flag (the window
            still applies); frames not named use their flag.
        progress : callable, optional
            Gets the refit's :class:`~workbench.session.progress.FitProgress` after every EM
            iteration (as ``Session.refit``'s); not recorded.

        Refused (``ValueError``, nothing changes, no event): fewer than two samples, non-finite
        values, time not strictly increasing, the wrong number of columns, positions far outside
        the workspace, a step with no observed frame.
        """
        with self.fit_lock:
            with self.lock:
                task = self.task
                array = _samples_array(samples, task.dim, task.output_names)
                self._check_in_workspace(array)
                poses, observed, windows = self._teaching_frames(poses, observed, windows)
                per_sample = self._per_sample_availability(available, len(array))
                available = self._available_at(array[:, 0], observed, windows, per_sample)
                demo = self._taught_demonstration(array, poses, available)
                demoset = self.state.demoset
                new = replace(
                    demoset,
                    demos=[*demoset.demos, demo],
                    poses=[*demoset.poses, dict(poses)],
                    meta={**demoset.meta, ORIGINS_KEY: [*origins_of(demoset), "taught"]},
                )
                args = _teach_args(array, poses, observed, windows, per_sample)
                training = [*self.state.training, {"taught": args}]
            self.swap_demoset(new, "add_demonstration", args, training, progress)

    def _taught_demonstration(
        self, array: np.ndarray, poses: Mapping, available: np.ndarray
    ) -> Demonstration:
        """The Demonstration of samples ``array (T, d)`` taught with the frames at ``poses``,
        observed where ``available (T, P)``; ``ValueError`` saying why it cannot be taught."""
        try:
            frames = self.task.task_parameters(
                poses,
                array[:, 0],
                reference_yaws=self.reference_yaws,
                available=dict(zip(self.frame_names, available.T, strict=True)),
            )
            return Demonstration(
                array, frames.A, frames.b, frames.available,
                name=f"taught demonstration {self.state.demoset.n_demos}",
            )
        except ValueError as error:
            raise ValueError(f"cannot teach this demonstration: {error}") from None

    @operation(undoes="the removal",
               text=lambda a: f"demonstration {int(a['index']) + 1} removed; the model refitted")
    def remove_demonstration(self, index: int, progress: ProgressCallback | None = None) -> None:
        """Remove demonstration ``index`` of the training list and refit (``progress`` as in
        :meth:`add_demonstration`).

        Refused when it would leave no demonstration, or a frame never observed in the whole
        training set (the model needs each frame seen at least once).
        """
        with self.fit_lock:
            with self.lock:
                demoset = self.state.demoset
                index = integer(index, "index")
                if not 0 <= index < demoset.n_demos:
                    raise ValueError(
                        f"no demonstration {index}; the training list has 0..{demoset.n_demos - 1}"
                    )
                if demoset.n_demos == 1:
                    raise ValueError("cannot remove the only demonstration; teach or load another first")
                keep = [m for m in range(demoset.n_demos) if m != index]
                seen = np.zeros(demoset.n_frames, dtype=bool)
                for m in keep:
                    seen |= demoset.demos[m].available.any(axis=0)
                if not seen.all():
                    lost = [n for n, s in zip(self.frame_names, seen, strict=True) if not s]
                    raise ValueError(
                        f"removing demonstration {index} would leave frame(s) {lost} never observed; "
                        "the model needs each frame seen in at least one demonstration"
                    )
                origins = origins_of(demoset)
                new = replace(
                    demoset,
                    demos=[demoset.demos[m] for m in keep],
                    poses=[demoset.poses[m] for m in keep],
                    meta={**demoset.meta, ORIGINS_KEY: [origins[m] for m in keep]},
                )
                training = [entry for m, entry in enumerate(self.state.training) if m != index]
            self.swap_demoset(new, "remove_demonstration", {"index": index}, training, progress)

    def save_dataset(self, path: str | os.PathLike) -> str:
        """Write the training set (with its task) to ``path`` (``.npz`` + ``.json``), readable by
        ``Session(dataset=path)``, ``workbench serve`` and ``workbench fit``. Returns the path.
        Not an event: it changes nothing in the session."""
        from workbench import io

        demoset = self.state.demoset
        try:
            return str(io.save_dataset(path, demoset))
        except OSError as error:
            raise ValueError(f"cannot write the dataset to {os.fspath(path)!r}: {error}") from error

    # -- helpers ---------------------------------------------------------------------------------
    def _check_in_workspace(self, samples: np.ndarray) -> None:
        (x0, x1), (y0, y1) = self.task.workspace
        sx, sy = WORKSPACE_SLACK * (x1 - x0), WORKSPACE_SLACK * (y1 - y0)
        ix, iy = (1 + i for i in self.task.position_dims[:2])
        x, y = samples[:, ix], samples[:, iy]
        outside = (x < x0 - sx) | (x > x1 + sx) | (y < y0 - sy) | (y > y1 + sy)
        if outside.any():
            row = int(np.argmax(outside))
            raise ValueError(
                f"sample {row} at ({x[row]:.3g}, {y[row]:.3g}) is far outside the workspace "
                f"x in [{x0:.3g}, {x1:.3g}], y in [{y0:.3g}, {y1:.3g}]"
            )

    def _teaching_frames(self, poses, observed, windows) -> tuple[dict, dict, dict]:
        """Validated full ``(poses, observed, windows)``: the given ones over the current ones."""
        full_poses, full_observed, full_windows = self.poses, self.observed, self.windows
        for mapping, what in ((poses, "poses"), (observed, "observed"), (windows, "windows")):
            if mapping is not None and not isinstance(mapping, Mapping):
                raise ValueError(f"{what} must map frame names to values, got {mapping!r}")
            unknown = sorted(set(mapping or {}) - set(self.frame_names))
            if unknown:
                raise ValueError(
                    f"{what}: unknown frame(s) {unknown}; the frames are {list(self.frame_names)}"
                )
        for name, pose in (poses or {}).items():
            values = [number(v, f"pose of {name}") for v in pose]
            size = len(self.task.default_poses[name])
            if len(values) != size:
                layout = "(x, y, yaw)" if size == 3 else "(x, y, z, qw, qx, qy, qz)"
                raise ValueError(f"pose of {name!r} must be {layout}, got {pose!r}")
            full_poses[name] = tuple(values)
        for name, value in (observed or {}).items():
            if not isinstance(value, bool | np.bool_):
                raise ValueError(f"observed[{name!r}] must be True or False, got {value!r}")
            full_observed[name] = bool(value)
        for name, window in (windows or {}).items():
            t0, t1 = (number(v, f"window of {name}") for v in window)
            if not t0 <= t1:
                raise ValueError(f"window of {name!r} must have t0 <= t1, got {window!r}")
            full_windows[name] = (t0, t1)
        return full_poses, full_observed, full_windows

    def _per_sample_availability(self, available: Any, n_samples: int) -> dict[str, np.ndarray]:
        """Validated ``{name: (T_m,) bool array}`` of :meth:`add_demonstration`'s ``available``."""
        if available is None:
            return {}
        if not isinstance(available, Mapping):
            raise ValueError(f"available must map frame names to lists of booleans, got {available!r}")
        out = {}
        for name, flags in available.items():
            if name not in self.movable_frames:
                raise ValueError(
                    f"available: {name!r} is not a frame the user may hide; those are "
                    f"{list(self.movable_frames)}"
                )
            values = list(flags) if isinstance(flags, Sequence | np.ndarray) else None
            if values is None or len(values) != n_samples or not all(
                isinstance(v, bool | np.bool_) for v in values
            ):
                raise ValueError(
                    f"available[{name!r}] must be {n_samples} booleans, one per sample, got {flags!r}"
                )
            out[name] = np.array(values, dtype=bool)
        return out

    def _available_at(
        self, t: np.ndarray, observed: Mapping, windows: Mapping, per_sample: Mapping | None = None
    ) -> np.ndarray:
        """``(T_m, P)`` availability at times ``t`` (fixed frames always observed); a frame of
        ``per_sample`` takes its flags per sample instead of its ``observed`` flag."""
        available = self.availability_of({**observed, **(per_sample or {})}, windows, t)
        if not available.any(axis=1).all():
            row = int(np.argmin(available.any(axis=1)))
            raise ValueError(
                f"cannot teach this demonstration: no frame is observed at t = {t[row]:g}; the model "
                "needs one observed frame at every step (tick a frame's 'observed' or widen its window)"
            )
        return available


def _teach_args(array: np.ndarray, poses: Mapping, observed: Mapping, windows: Mapping,
                per_sample: Mapping) -> dict:
    """The ``add_demonstration`` event's arguments: everything replay needs to rebuild it."""
    args = {
        "samples": array.tolist(),
        "poses": {n: list(p) for n, p in poses.items()},
        "observed": dict(observed),
        "windows": {n: list(w) for n, w in windows.items()},
    }
    if per_sample:
        args["available"] = {n: a.tolist() for n, a in per_sample.items()}
    return args
