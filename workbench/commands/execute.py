"""``workbench execute``: run the simulated robot with a saved model, waiting for occluded frames."""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import numpy as np

from workbench import __version__
from workbench.commands.arguments import add_pose_argument, assignment, check_hidden, frame_poses, numbers

EXECUTION_FORMAT = "workbench-execution"


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add ``execute``."""
    run = subparsers.add_parser(
        "execute",
        help="run the simulated robot; it waits while an occluded frame leaves the model unsure",
        description="Simulate the robot executing the reproduction in wall time: the reference is "
        "recomputed at every control step with the frames seen now, and the robot holds while the "
        "confidence (log10 precision) at the next step is below the threshold. Writes wall_time, "
        "phase, position, velocity, reference, confidence, waiting to an .npz (+ .json sidecar).",
    )
    run.add_argument("model", type=Path, help="model .npz written by `workbench fit --out`")
    add_pose_argument(run)
    run.add_argument("--hide", action="append", default=[], metavar="FRAME", help="frame never seen")
    run.add_argument(
        "--occlude",
        action="append",
        default=[],
        metavar="FRAME=W0,W1",
        help="FRAME is not seen from W0 to W1 seconds of wall time (W1 'inf': never again); repeatable",
    )
    run.add_argument("--dt", type=float, default=0.05, help="control step in seconds (default 0.05)")
    run.add_argument(
        "--controller", choices=("lqr", "spring_damper"), default="lqr",
        help="lqr (default): the finite-horizon LQR whose state cost is the GMR precision; "
        "spring_damper: a critically damped spring-damper",
    )
    run.add_argument(
        "--control-cost", type=float, default=1e-2, help="the LQR's control cost r (default 0.01)"
    )
    run.add_argument(
        "--max-duration", type=float, help="stop an unfinished run here (s; default 3x the movement)"
    )
    run.add_argument(
        "--threshold",
        type=float,
        help="confidence threshold on log10 |Sigma^-1| (default: the workbench's, one decade below the "
        "least precise step with every frame seen at its default pose)",
    )
    run.add_argument(
        "--dataset",
        type=Path,
        help="the model's dataset, for its task (default: the task the model file carries, or for "
        "older files the dataset it was fitted on)",
    )
    run.add_argument("--out", type=Path, required=True, help="output .npz (with a .json sidecar)")
    run.set_defaults(func=run_execute)


def _occlusions(items: list[str], frame_names: tuple[str, ...]) -> dict[str, list[tuple[float, float]]]:
    occlusions: dict[str, list[tuple[float, float]]] = {}
    for item in items:
        name, value = assignment(item, "--occlude")
        if name not in frame_names:
            raise ValueError(f"--occlude: unknown frame {name!r}; frames are {list(frame_names)}")
        start, sep, end = value.rpartition(",")
        if sep and end.strip().lower() == "inf":
            (w0,) = numbers(start, 1, f"--occlude {item}")
            w1 = math.inf
        else:
            w0, w1 = numbers(value, 2, f"--occlude {item}")
        if w1 < w0:
            raise ValueError(f"--occlude {item}: W0 must not be after W1")
        occlusions.setdefault(name, []).append((w0, w1))
    return occlusions


def _default_threshold(gmr, task, available: np.ndarray) -> float:
    """The workbench's default: one decade below the least precise step of the default
    reproduction (every frame seen), rounded down to a tenth."""
    from workbench.session.outputs import threshold_below

    return threshold_below(np.array([gmr.evaluate(t, available)[1] for t in task.times()]))


def _output_extent(model, meta: dict, dataset: Path | None) -> np.ndarray:
    """The range ``(D,)`` of the training outputs (the settling tolerance's scale): the model's own
    (``data_min_``, ``data_max_``), else (older files) its dataset's."""
    if dataset is None and hasattr(model, "data_min_"):
        return (model.data_max_ - model.data_min_)[1:]
    from workbench.session.fitting import load_demoset

    path = dataset if dataset is not None else meta.get("dataset_path")
    _, demoset = load_demoset(path, float((meta.get("dataset_meta") or {}).get("time_scale", 1.0)))
    return np.ptp(np.concatenate([demo.data[:, 1:] for demo in demoset.demos]), axis=0)


def run_execute(args: argparse.Namespace) -> int:
    from workbench import io
    from workbench.commands.reproduce import model_task
    from workbench.model.field import ReferenceField
    from workbench.session.execution import (
        DEFAULT_OMEGA,
        SETTLE_FRACTION,
        Availability,
        check_occlusions,
        simulate,
    )

    out = Path(args.out)
    if out.suffix != ".npz":
        raise ValueError(f"--out {out}: the file name must end in .npz (a .json sidecar goes beside it)")
    model, meta = io.load_model(args.model)
    task = model_task(meta, args.dataset)
    poses = frame_poses(args.pose, task)
    check_hidden(args.hide, task)
    occlusions = check_occlusions(
        _occlusions(args.occlude, task.frame_names), task.frame_names, task.movable_frames
    )
    frames = task.task_parameters(poses, task.times()[:1], reference_yaws=meta.get("reference_yaws") or None)
    gmr = ReferenceField(model, frames.A[0], frames.b[0])
    flags = np.array([name not in args.hide for name in task.frame_names])
    threshold = args.threshold
    if threshold is None:
        default_frames = task.task_parameters(
            task.default_poses, task.times()[:1], reference_yaws=meta.get("reference_yaws") or None
        )
        default_gmr = ReferenceField(model, default_frames.A[0], default_frames.b[0])
        threshold = _default_threshold(default_gmr, task, np.ones(len(flags), dtype=bool))
    elif not math.isfinite(threshold):
        raise ValueError(f"--threshold must be a finite number, got {threshold}")
    extent = _output_extent(model, meta, args.dataset)
    everywhere = np.tile([-math.inf, math.inf], (len(flags), 1))
    seen = Availability(flags, np.array([not f.movable for f in task.frames]), everywhere)
    run = simulate(
        gmr, seen, occlusions, frame_names=task.frame_names,
        movable=np.array([f.movable for f in task.frames]), time_range=task.time_range, dt=args.dt,
        max_duration=3.0 * task.duration if args.max_duration is None else args.max_duration,
        threshold=threshold, omega=DEFAULT_OMEGA,
        tolerance=SETTLE_FRACTION * np.where(extent > 0, extent, 1.0),
        controller=args.controller, control_cost=args.control_cost,
    )
    _write(out, run, args, task, poses, occlusions)
    _print_execution(run, task.time_range)
    print(f"wrote {out} and {io.sidecar_path(out).name}")
    return 0


def _write(out: Path, run, args: argparse.Namespace, task, poses: dict, occlusions: dict) -> None:
    """The run's ``.npz`` and its sidecar."""
    from workbench import io

    out.parent.mkdir(parents=True, exist_ok=True)
    with open(out, "wb") as handle:
        np.savez_compressed(handle, **run.arrays())
    io.write_sidecar(out, {
        "format": EXECUTION_FORMAT,
        "format_version": io.FORMAT_VERSION,
        "workbench_version": __version__,
        "model": str(args.model),
        "frame_names": list(task.frame_names),
        "output_names": list(task.output_names),
        "output_units": list(task.output_units),
        "poses": {name: list(pose) for name, pose in poses.items()},
        "hidden": list(args.hide),
        "occlusions": {  # an occlusion that never ends ends at null
            name: [[w0, w1 if math.isfinite(w1) else None] for w0, w1 in spans.tolist()]
            for name, spans in occlusions.items()
        },
        "dt": run.dt,
        "omega": run.omega,
        "controller": run.controller,
        "control_cost": run.control_cost,
        "threshold": run.threshold,
        "completed": run.completed,
        "duration": run.duration,
        "waits": [{"frame": name, "from": w0, "to": w1} for name, (w0, w1) in run.waits],
        "arrays": {
            "wall_time": "(W,) s from the start of the run",
            "phase": "(W,) the model's time input",
            "position": "(W, D) the robot's outputs",
            "velocity": "(W, D)",
            "reference": "(W, D) the command tracked from this sample on",
            "confidence": "(W,) log10 |Sigma_hat^-1| at the next phase (-inf: no frame seen)",
            "waiting": "(W,) bool, the robot holds from this sample on",
            "stiffness": "(W, D, D) the gains Kp applied from this sample on",
            "damping": "(W, D, D) the gains Kv applied from this sample on",
        },
    })


def _print_execution(run, time_range: tuple[float, float]) -> None:
    how = "completed"
    if not run.completed:
        how = f"stopped unfinished at phase {run.phase[-1]:.2f} of {time_range[1]:g}"
    print(
        f"executed in {run.duration:.2f} s of wall time ({len(run.wall_time)} control steps of "
        f"{run.dt:g} s, threshold {run.threshold:g}): {how}"
    )
    if not run.waits:
        print("  never waited")
    for name, (w0, w1) in run.waits:
        print(f"  waited for {name} from {w0:.2f} to {w1:.2f} s ({w1 - w0:.2f} s)")
