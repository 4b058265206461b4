"""``workbench reproduce``: reproduce a movement with a saved model, for frame poses and
availability given on the command line (the model file carries its task) or a pbdlib
``taskParams.mat``."""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from workbench import __version__
from workbench.commands.arguments import (
    add_pose_argument,
    assignment,
    check_hidden,
    frame_poses,
    numbers,
    setting_help,
)
from workbench.model.settings import SETTINGS

REPRODUCTION_FORMAT = "workbench-reproduction"
MIN_STEPS = 2
MAX_STEPS = 100_000
"""Bounds of ``reproduce --steps``: a reproduction holds (T, D, D) covariances and (T, K) weights."""
DEFAULT_STEPS = 200


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add ``reproduce``."""
    rep = subparsers.add_parser(
        "reproduce",
        help="reproduce a movement for given frame poses and availability",
        description="Reproduce with a saved model (GMR on time over the observed frames) and write "
        "t, mean, covariance, importance, precision, log_precision, available to an .npz.",
    )
    rep.add_argument("model", type=Path, help="model .npz written by `workbench fit --out`")
    _add_frame_arguments(rep)
    for name in ("fusion", "covariance"):
        spec = SETTINGS[name]
        rep.add_argument(f"--{name}", choices=spec.choices, default=spec.default, help=setting_help(name))
    rep.add_argument(
        "--steps", type=int, help="time steps, 2..100000 (default 200, or the demonstration's)"
    )
    rep.add_argument(
        "--demo",
        type=int,
        metavar="M",
        help="start from the frame poses of training demonstration M (from 0) and report the RMSE to it",
    )
    rep.add_argument(
        "--dataset",
        type=Path,
        help="dataset of --demo (default: the one the model was fitted on)",
    )
    rep.add_argument(
        "--task-params",
        type=Path,
        metavar="MAT",
        help="for models of pbdlib data: take the frames from a taskParams.mat file",
    )
    rep.add_argument("--situation", type=int, default=0, help="situation index in --task-params (from 0)")
    rep.add_argument("--out", type=Path, required=True, help="output .npz (with a .json sidecar)")
    rep.set_defaults(func=run_reproduce)


def _add_frame_arguments(rep: argparse.ArgumentParser) -> None:
    """``--pose``, ``--hide``, ``--window``: the frames of the reproduction."""
    add_pose_argument(rep)
    rep.add_argument("--hide", action="append", default=[], metavar="FRAME", help="frame not observed")
    rep.add_argument(
        "--window",
        action="append",
        default=[],
        metavar="FRAME=T0,T1",
        help="frame observed only between T0 and T1 seconds; repeatable (windows add up)",
    )


def model_task(meta: dict, dataset: Path | None = None):
    """The model's task: the one its file carries, else (older files) its dataset's, read from
    ``dataset`` or the path the model was fitted on."""
    from workbench import io
    from workbench.session.fitting import load_demoset

    task = io.model_task(meta) if dataset is None else None
    if task is not None:
        return task
    path = dataset if dataset is not None else meta.get("dataset_path")
    if path is None:
        raise ValueError("the model file carries no task and names no dataset; refit it with `workbench fit`")
    time_scale = float((meta.get("dataset_meta") or {}).get("time_scale", 1.0))
    task = load_demoset(path, time_scale)[1].task
    if list(task.frame_names) != list(meta["frame_names"]):
        raise ValueError(
            f"the dataset's frames {list(task.frame_names)} are not the model's "
            f"{list(meta['frame_names'])}; give the model's dataset with --dataset"
        )
    return task


def _demonstration(args: argparse.Namespace, meta: dict):
    """The training demonstration ``--demo M`` and its poses, or (None, None)."""
    from workbench import io

    if args.demo is None:
        if args.dataset is not None:
            raise ValueError("--dataset is only used with --demo M")
        return None, None
    path = args.dataset if args.dataset is not None else meta.get("dataset_path")
    demoset = io.load_dataset(path, time_scale=float((meta.get("dataset_meta") or {}).get("time_scale", 1.0)))
    if not 0 <= args.demo < demoset.n_demos:
        raise ValueError(f"--demo {args.demo}: the dataset has demonstrations 0..{demoset.n_demos - 1}")
    if list(demoset.frame_names) != list(meta["frame_names"]):
        raise ValueError(
            f"--demo: the dataset's frames {list(demoset.frame_names)} are not the model's "
            f"{list(meta['frame_names'])}"
        )
    return demoset.demos[args.demo], demoset.poses[args.demo]


def _availability(args: argparse.Namespace, task, t: np.ndarray) -> dict[str, np.ndarray]:
    """Per frame, where it is observed: never for ``--hide``, inside its ``--window`` spans."""
    check_hidden(args.hide, task)
    available: dict[str, np.ndarray] = {name: np.zeros(len(t), dtype=bool) for name in args.hide}
    for item in args.window:
        name, value = assignment(item, "--window")
        task.frame(name)  # ValueError naming the frames if unknown
        if name in args.hide:
            raise ValueError(f"--window {item}: {name} is also hidden with --hide; give one")
        t0, t1 = numbers(value, 2, f"--window {item}")
        if t1 < t0:
            raise ValueError(f"--window {item}: T0 must not be after T1")
        inside = (t >= t0) & (t <= t1)
        available[name] = available[name] | inside if name in available else inside
    return available


def _task_frames(args: argparse.Namespace, task, meta: dict, t: np.ndarray, start: dict | None):
    """The task parameters of the reproduction and what the sidecar says of them."""
    poses = frame_poses(args.pose, task, start)
    available = _availability(args, task, t)
    reference = meta.get("reference_yaws") or None
    frames = task.task_parameters(poses, t, available, reference_yaws=reference)
    return frames, {"poses": poses, "hidden": list(args.hide), "windows": list(args.window)}


def _pbdlib_frames(args: argparse.Namespace, meta: dict, t: np.ndarray):
    from workbench import io

    if args.pose or args.hide or args.window:
        raise ValueError("--task-params gives the frames; do not combine it with --pose/--hide/--window")
    time_scale = float((meta.get("dataset_meta") or {}).get("time_scale", 1.0))
    tasks = io.load_pbdlib_task_params(args.task_params, t, time_scale=time_scale)
    if not 0 <= args.situation < len(tasks):
        raise ValueError(f"--situation {args.situation}: {args.task_params} has 0..{len(tasks) - 1}")
    return tasks[args.situation], {"task_params": str(args.task_params), "situation": args.situation}


def _times(args: argparse.Namespace, meta: dict, task, demo) -> np.ndarray:
    if args.steps is not None and not MIN_STEPS <= args.steps <= MAX_STEPS:
        raise ValueError(
            f"--steps must be between {MIN_STEPS} and {MAX_STEPS} (at least 2, and at most "
            f"{MAX_STEPS} so that the (T, D, D) covariances fit in memory), got {args.steps}"
        )
    if demo is not None and args.steps is None:
        return demo.data[:, 0].copy()
    t0, t1 = meta.get("time_range") or task.time_range
    return np.linspace(float(t0), float(t1), DEFAULT_STEPS if args.steps is None else args.steps)


def run_reproduce(args: argparse.Namespace) -> int:
    from workbench import io

    out = Path(args.out)
    if out.suffix != ".npz":
        raise ValueError(f"--out {out}: the file name must end in .npz (a .json sidecar goes beside it)")
    model, meta = io.load_model(args.model)
    task = None if args.task_params is not None else model_task(meta)
    demo, demo_poses = _demonstration(args, meta)
    t = _times(args, meta, task, demo)
    if task is None:
        frames_at, frames = _pbdlib_frames(args, meta, t)
    else:
        frames_at, frames = _task_frames(args, task, meta, t, demo_poses)
        if demo is not None:
            frames["demo"] = args.demo
    rep = model.reproduce(t, frames_at, fusion=args.fusion, covariance=args.covariance)
    _write(out, rep, args, meta, frames)
    frame_names = list(meta["frame_names"])
    _print_reproduction(rep, frame_names, list(meta["output_names"]))
    if demo is not None and np.array_equal(t, demo.data[:, 0]):
        error = rep.mean - demo.data[:, 1:]
        rmse = np.sqrt(np.mean(error**2, axis=0))
        names = list(meta["output_names"])
        position = list(task.position_dims)
        print(
            f"  RMSE to demonstration {args.demo}: "
            + ", ".join(f"{n} {v:.4f}" for n, v in zip(names, rmse, strict=True))
            + f"; position {np.sqrt(np.mean(np.sum(error[:, position] ** 2, axis=1))):.4f}"
        )
    print(f"wrote {out} and {io.sidecar_path(out).name}")
    return 0


def _write(out: Path, rep, args: argparse.Namespace, meta: dict, frames: dict) -> None:
    """The reproduction's ``.npz`` and its sidecar."""
    from workbench import io

    out.parent.mkdir(parents=True, exist_ok=True)
    with open(out, "wb") as handle:
        np.savez_compressed(
            handle, t=rep.t, mean=rep.mean, covariance=rep.covariance, importance=rep.importance,
            precision=rep.precision, log_precision=rep.log_precision, available=rep.available,
            weights=rep.weights,
        )
    sidecar = {
        "format": REPRODUCTION_FORMAT,
        "format_version": io.FORMAT_VERSION,
        "workbench_version": __version__,
        "model": str(args.model),
        "frame_names": list(meta["frame_names"]),
        "output_names": list(meta["output_names"]),
        "output_units": list(meta["output_units"]),
        "fusion": args.fusion,
        "covariance": args.covariance,
        "n_steps": len(rep.t),
        "arrays": {
            "t": "(T,) s",
            "mean": "(T, D)",
            "covariance": "(T, D, D)",
            "importance": "(T, P), eqs 8-10",
            "precision": "(T,) |Sigma_hat^-1| (may be inf; see log_precision)",
            "log_precision": "(T,)",
            "available": "(T, P) bool",
            "weights": "(T, K) phi_i of eq 7",
        },
        **frames,
    }
    io.write_sidecar(out, sidecar)


def _print_reproduction(rep, frame_names: list[str], output_names: list[str]) -> None:
    observed = rep.available.any(axis=0)
    print(
        f"reproduced {len(rep.t)} steps, t = {rep.t[0]:g}..{rep.t[-1]:g}; observed frames: "
        + ", ".join(name for name, seen in zip(frame_names, observed, strict=True) if seen)
    )
    start = ", ".join(f"{n}={v:.3f}" for n, v in zip(output_names, rep.mean[0], strict=True))
    end = ", ".join(f"{n}={v:.3f}" for n, v in zip(output_names, rep.mean[-1], strict=True))
    print(f"  start {start}\n  end   {end}")
    peaks = []
    for j, name in enumerate(frame_names):
        if observed[j]:
            n = int(np.argmax(rep.importance[:, j]))
            peaks.append(f"{name} {rep.importance[n, j]:.2f} at t={rep.t[n]:.2f}")
    print("  peak importance: " + "; ".join(peaks))
    lp = rep.log_precision
    print(f"  log precision: min {lp.min():.1f}, mean {lp.mean():.1f}, max {lp.max():.1f}")
