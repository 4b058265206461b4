"""``workbench demos | fit | reproduce``: make demonstration sets, fit TP-GMMs, reproduce movements."""

from __future__ import annotations

import argparse
import sys
import time
import warnings
from pathlib import Path

import numpy as np

from workbench import __version__
from workbench.commands import importing

REPRODUCTION_FORMAT = "workbench-reproduction"
MIN_STEPS = 2
MAX_STEPS = 100_000
"""Bounds of ``reproduce --steps``: a reproduction holds (T, D, D) covariances and (T, K) weights."""


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add ``demos``, ``fit`` and ``reproduce``."""
    demos = subparsers.add_parser(
        "demos",
        help="generate (or show) a dust-sweeping demonstration set, or record the 3D example's bags",
        description="Generate seeded dust-sweeping demonstrations, or summarise a saved set; "
        "--task pick-place-3d records seeded 3D pick-and-place demonstrations as ROS bags. "
        "`workbench demos --out static/dust_sweep.npz --seed 0 --n 6` regenerates the bundled set.",
    )
    demos.add_argument(
        "-o", "--out", type=Path, help="write the set here (.npz + .json; pick-place-3d: a folder of bags)"
    )
    demos.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    demos.add_argument("--n", type=int, default=6, help="number of demonstrations (default 6)")
    demos.add_argument(
        "--no-occlusions", action="store_true", help="no occluded frames (default: the bundled set's)"
    )
    demos.add_argument(
        "--occlude",
        action="append",
        default=[],
        metavar="M:FRAME=T0,T1",
        help="hide FRAME in demonstration M (from 0) between T0 and T1 seconds; repeatable; "
        "replaces the default occlusions",
    )
    demos.add_argument("--show", type=Path, metavar="DATASET", help="summarise a saved set instead")
    importing.add_demo_arguments(demos)
    demos.set_defaults(func=run_demos)

    fit = subparsers.add_parser(
        "fit",
        help="fit a TP-GMM on a demonstration set",
        description="Fit a TP-GMM (EM over the observed frames) and print a summary; "
        "--bic A:B fits K = A..B and marks the lowest BIC.",
    )
    fit.add_argument("dataset", nargs="?", type=Path, help="dataset .npz or pbdlib .mat (default: bundled)")
    fit.add_argument("-k", "--n-components", type=int, default=6, help="components K (default 6)")
    fit.add_argument("--reg", type=float, default=1e-4, help="covariance regularisation (default 1e-4)")
    fit.add_argument("--e-step", choices=("paper", "frames"), default="paper", help="E-step variant")
    fit.add_argument("--max-iter", type=int, default=100, help="EM iterations at most (default 100)")
    fit.add_argument("--tol", type=float, default=1e-5, help="log-likelihood tolerance (default 1e-5)")
    fit.add_argument(
        "--stopping", choices=("settled", "pbdlib"), default="settled",
        help="settled: stop when the log-likelihood stays within tol for 5 iterations (default); "
        "pbdlib: EM_tensorGMM's rule LL_k - LL_(k-1) < tol, to reproduce pbdlib's runs",
    )
    fit.add_argument("--time-scale", type=float, default=1.0, help="time factor for .mat input (pbdlib: 0.1)")
    fit.add_argument("--bic", metavar="A:B", help="fit K = A..B (inclusive) and report the BIC of each")
    fit.add_argument("--out", type=Path, help="save the (best) model here (.npz, with a .json sidecar)")
    fit.set_defaults(func=run_fit)

    rep = subparsers.add_parser(
        "reproduce",
        help="reproduce a movement for given frame poses and availability",
        description="Reproduce with a saved model (GMR on time over the observed frames) and write "
        "t, mean, covariance, importance, precision, log_precision, available to an .npz.",
    )
    rep.add_argument("model", type=Path, help="model .npz written by `workbench fit --out`")
    rep.add_argument(
        "--pose",
        action="append",
        default=[],
        metavar="FRAME=X,Y,YAW",
        help="frame pose in metres and radians (append 'deg' to YAW for degrees); repeatable; "
        "others keep their nominal pose",
    )
    rep.add_argument("--hide", action="append", default=[], metavar="FRAME", help="frame not observed")
    rep.add_argument(
        "--window",
        action="append",
        default=[],
        metavar="FRAME=T0,T1",
        help="frame observed only between T0 and T1 seconds; repeatable (windows add up)",
    )
    rep.add_argument(
        "--fusion",
        choices=("components", "frames"),
        default="components",
        help="product per component then GMR (paper, default) or GMR per frame then product (pbdlib)",
    )
    rep.add_argument(
        "--covariance",
        choices=("paper", "moment"),
        default="paper",
        help="eq 7's sum phi^2 [...] (default) or the law of total covariance",
    )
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


# -- parsing helpers -----------------------------------------------------------------------------


def _numbers(text: str, count: int, what: str, allow_deg_last: bool = False) -> list[float]:
    parts = [p.strip() for p in text.split(",")]
    if len(parts) != count:
        raise ValueError(f"{what}: expected {count} comma-separated numbers, got {text!r}")
    values = []
    for k, part in enumerate(parts):
        scale = 1.0
        if allow_deg_last and k == count - 1 and part.lower().endswith("deg"):
            part, scale = part[:-3], np.pi / 180.0
        try:
            value = float(part) * scale
        except ValueError:
            raise ValueError(f"{what}: {part!r} is not a number (in {text!r})") from None
        if not np.isfinite(value):
            raise ValueError(f"{what}: {part!r} is not a finite number")
        values.append(value)
    return values


def _assignment(text: str, what: str) -> tuple[str, str]:
    name, sep, value = text.partition("=")
    if not sep or not name.strip():
        raise ValueError(f"{what}: expected NAME=VALUES, got {text!r}")
    return name.strip(), value


def _k_range(text: str) -> list[int]:
    first, sep, last = text.partition(":")
    try:
        a, b = int(first), int(last if sep else first)
    except ValueError:
        raise ValueError(f"--bic: expected A:B with integers, e.g. 2:10, got {text!r}") from None
    if a < 1 or b < a:
        raise ValueError(f"--bic: need 1 <= A <= B, got {text!r}")
    return list(range(a, b + 1))


def _progress(message: str) -> None:
    print(message, file=sys.stderr, flush=True)


PROGRESS_AFTER = 1.0
"""Seconds after which ``workbench fit`` shows the iterations of a fit (then once a second)."""


def _iteration_printer(start: float):
    """A ``TPGMM.fit`` progress callback that prints iteration and log-likelihood to stderr once
    the fit has run for ``PROGRESS_AFTER`` seconds, then at most once a second; a BIC scan also
    passes the ``k`` of the fit."""
    next_print = [start + PROGRESS_AFTER]

    def show(iteration: int, log_likelihood: float, k: int | None = None) -> None:
        now = time.perf_counter()
        if now >= next_print[0]:
            next_print[0] = now + 1.0
            fit = "" if k is None else f"K = {k}, "
            _progress(
                f"  {fit}iteration {iteration}: log-likelihood {log_likelihood:.4f} per point "
                f"({now - start:.1f} s)"
            )

    return show


# -- demos ---------------------------------------------------------------------------------------


def _parse_occlusions(items: list[str], n: int) -> dict[int, list[tuple[str, float, float]]]:
    result: dict[int, list[tuple[str, float, float]]] = {}
    for item in items:
        head, sep, rest = item.partition(":")
        try:
            m = int(head)
        except ValueError:
            m = -1
        if not sep or m < 0:
            raise ValueError(f"--occlude: expected M:FRAME=T0,T1 with M a demonstration index, got {item!r}")
        if m >= n:
            raise ValueError(f"--occlude: demonstration {m} does not exist (--n {n}: 0..{n - 1})")
        frame, window = _assignment(rest, "--occlude")
        t0, t1 = _numbers(window, 2, f"--occlude {item}")
        result.setdefault(m, []).append((frame, t0, t1))
    return result


def _print_demoset(demoset, source: str) -> None:
    lengths = [demo.n_steps for demo in demoset.demos]
    times = np.concatenate([demo.data[:, 0] for demo in demoset.demos])
    print(
        f"{source}: {demoset.n_demos} demonstrations, {sum(lengths)} points "
        f"({min(lengths)}-{max(lengths)} steps, t = {times.min():g}..{times.max():g} s), "
        f"frames {', '.join(demoset.frame_names)}; outputs "
        + ", ".join(
            f"{n} [{u}]" if u else n for n, u in zip(demoset.output_names, demoset.output_units, strict=True)
        )
    )
    hidden = demoset.unobserved_windows()
    n_occluded = 0
    for m, (pose, windows) in enumerate(zip(demoset.poses, hidden, strict=True)):
        poses = "  ".join(
            f"{name} ({p[0]:.3f}, {p[1]:.3f}, {np.degrees(p[2]):.0f} deg)" if len(p) == 3
            else f"{name} ({p[0]:.3f}, {p[1]:.3f}, {p[2]:.3f})"
            for name, p in pose.items()
            if name != "robot"
        )
        occl = "; ".join(
            f"{name} hidden {a:.2f}-{b:.2f} s" for name, spans in windows.items() for a, b in spans
        )
        n_occluded += bool(windows)
        print(f"  demo {m}: {poses or '(no poses)'}" + (f"  | {occl}" if occl else ""))
    print(f"  {n_occluded} of {demoset.n_demos} demonstrations have an occluded frame")


def run_demos(args: argparse.Namespace) -> int:
    from workbench import io
    from workbench.tasks import dust

    if args.task != "dust":
        return importing.run_pick_place_demos(args)
    if args.show is not None:
        if args.out is not None:
            raise ValueError("--show summarises a saved set and --out writes a new one; give one")
        _print_demoset(io.load_dataset(args.show), str(args.show))
        return 0
    if args.seed < 0:
        raise ValueError(f"--seed must be a non-negative integer, got {args.seed}")
    if args.no_occlusions and args.occlude:
        raise ValueError("--no-occlusions and --occlude contradict each other; give one")
    if args.occlude:
        occlusions = _parse_occlusions(args.occlude, args.n)
    elif args.no_occlusions:
        occlusions = None
    else:
        occlusions = dust.DEFAULT_OCCLUSIONS
    demoset = dust.generate_dataset(n=args.n, seed=args.seed, occlusions=occlusions)
    if args.out is not None:
        path = io.save_dataset(args.out, demoset)
        print(f"wrote {path} and {io.sidecar_path(path).name}")
    _print_demoset(demoset, f"seed {args.seed}")
    if args.out is None:
        print("(not saved; give --out PATH.npz to write the set)")
    return 0


# -- fit -----------------------------------------------------------------------------------------


def _fit_meta(demoset, dataset_label: str, dataset_path: Path | None) -> dict:
    times = np.concatenate([demo.data[:, 0] for demo in demoset.demos])
    return {
        "frame_names": list(demoset.frame_names),
        "output_names": list(demoset.output_names),
        "output_units": list(demoset.output_units),
        "reference_yaws": demoset.reference_yaws(),
        "time_range": [float(times.min()), float(times.max())],
        "n_steps": int(np.median([demo.n_steps for demo in demoset.demos])),
        "dataset": dataset_label,
        "dataset_path": None if dataset_path is None else str(Path(dataset_path).resolve()),
        "dataset_meta": demoset.meta,
    }


def run_fit(args: argparse.Namespace) -> int:
    from workbench import io
    from workbench.model import TPGMM, select_n_components

    if args.out is not None and Path(args.out).suffix != ".npz":
        raise ValueError(f"--out {args.out}: the file name must end in .npz (a .json sidecar goes beside it)")
    demoset = io.load_dataset(args.dataset, time_scale=args.time_scale)
    label = str(args.dataset) if args.dataset is not None else f"bundled {io.bundled_dataset_path().name}"
    demos = demoset.demos
    n_points = sum(demo.n_steps for demo in demos)
    settings = dict(
        reg=args.reg, e_step=args.e_step, max_iter=args.max_iter, tol=args.tol, stopping=args.stopping,
        random_state=0,
    )
    print(
        f"dataset: {label}: {len(demos)} demonstrations, N = {n_points} points, P = {demoset.n_frames}, "
        f"D = {demoset.dim - 1}"
    )
    start = time.perf_counter()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        if args.bic is not None:
            ks = _k_range(args.bic)
            _progress(f"fitting K = {ks[0]}..{ks[-1]} ({len(ks)} models)")
            done = []

            def progress(k: int, bic: float) -> None:
                done.append(k)
                _progress(
                    f"  [{len(done)}/{len(ks)}] K = {k}: BIC {bic:.1f} ({time.perf_counter() - start:.2f} s)"
                )

            iterations = _iteration_printer(start)
            selection = select_n_components(
                demos, ks, progress=progress,
                fit_progress=lambda k, iteration, ll: iterations(iteration, ll, k), **settings,
            )
            model = selection.best_model
            print("   K          BIC")
            for k, bic in zip(selection.k, selection.bic, strict=True):
                mark = "  <- best" if k == selection.best_k else ""
                print(f"  {k:2d} {bic:12.1f}{mark}")
        else:
            _progress(f"fitting K = {args.n_components} ...")
            model = TPGMM(n_components=args.n_components, **settings).fit(
                demos, progress=_iteration_printer(start)
            )
    elapsed = time.perf_counter() - start
    for warning in caught:
        _progress(f"warning: {warning.message}")
    print(
        f"K = {model.n_components}: {model.n_iter_} iterations, "
        f"{'converged' if model.converged_ else 'NOT converged'}, "
        f"log-likelihood {model.log_likelihood_:.4f} per point, BIC {model.bic(demos):.1f}, "
        f"time {elapsed:.2f} s"
    )
    if args.out is not None:
        meta = _fit_meta(demoset, label, args.dataset)
        meta["fit_seconds"] = elapsed
        path = io.save_model(args.out, model, meta)
        print(f"wrote {path} and {io.sidecar_path(path).name}")
    return 0


# -- reproduce -----------------------------------------------------------------------------------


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


def _dust_task(
    args: argparse.Namespace, frame_names: list[str], meta: dict, t: np.ndarray, base_poses: dict | None
):
    from workbench.tasks import dust

    poses = dust.default_poses() if not base_poses else dict(base_poses)
    for item in args.pose:
        name, value = _assignment(item, "--pose")
        if name not in frame_names:
            raise ValueError(f"--pose: unknown frame {name!r}; frames are {frame_names}")
        if name == "robot":
            raise ValueError("--pose: the robot frame is fixed at (0, 0, 0)")
        poses[name] = tuple(_numbers(value, 3, f"--pose {item}", allow_deg_last=True))
    available: dict[str, np.ndarray] = {}
    for name in args.hide:
        if name not in frame_names:
            raise ValueError(f"--hide: unknown frame {name!r}; frames are {frame_names}")
        available[name] = np.zeros(len(t), dtype=bool)
    for item in args.window:
        name, value = _assignment(item, "--window")
        if name not in frame_names:
            raise ValueError(f"--window: unknown frame {name!r}; frames are {frame_names}")
        if name in args.hide:
            raise ValueError(f"--window {item}: {name} is also hidden with --hide; give one")
        t0, t1 = _numbers(value, 2, f"--window {item}")
        if t1 < t0:
            raise ValueError(f"--window {item}: T0 must not be after T1")
        inside = (t >= t0) & (t <= t1)
        available[name] = available[name] | inside if name in available else inside
    reference = meta.get("reference_yaws") or None
    task = dust.task_parameters(
        {k: v for k, v in poses.items() if k != "robot"}, t, available, reference_yaws=reference
    )
    return task, {"poses": poses, "hidden": list(args.hide), "windows": list(args.window)}


def run_reproduce(args: argparse.Namespace) -> int:
    from workbench import io
    from workbench.tasks import dust

    out = Path(args.out)
    if out.suffix != ".npz":
        raise ValueError(f"--out {out}: the file name must end in .npz (a .json sidecar goes beside it)")
    model, meta = io.load_model(args.model)
    if args.steps is not None and not MIN_STEPS <= args.steps <= MAX_STEPS:
        raise ValueError(
            f"--steps must be between {MIN_STEPS} and {MAX_STEPS} (at least 2, and at most "
            f"{MAX_STEPS} so that the (T, D, D) covariances fit in memory), got {args.steps}"
        )
    demo, demo_poses = _demonstration(args, meta)
    if demo is not None and args.steps is None:
        t = demo.data[:, 0].copy()
    else:
        t0, t1 = meta.get("time_range", [0.0, dust.DURATION])
        t = np.linspace(float(t0), float(t1), 200 if args.steps is None else args.steps)
    frame_names = list(meta["frame_names"])
    if demo is not None and tuple(frame_names) != dust.FRAME_NAMES:
        raise ValueError("--demo needs a dust-task model (frames with planar poses)")
    if args.task_params is not None:
        if args.pose or args.hide or args.window:
            raise ValueError("--task-params gives the frames; do not combine it with --pose/--hide/--window")
        time_scale = float((meta.get("dataset_meta") or {}).get("time_scale", 1.0))
        tasks = io.load_pbdlib_task_params(args.task_params, t, time_scale=time_scale)
        if not 0 <= args.situation < len(tasks):
            raise ValueError(f"--situation {args.situation}: {args.task_params} has 0..{len(tasks) - 1}")
        task = tasks[args.situation]
        frames = {"task_params": str(args.task_params), "situation": args.situation}
    elif tuple(frame_names) == dust.FRAME_NAMES:
        task, frames = _dust_task(args, frame_names, meta, t, demo_poses)
        if demo is not None:
            frames["demo"] = args.demo
    else:
        raise ValueError(
            f"model {args.model} has frames {frame_names}, not the dust task's; "
            "give its frames with --task-params FILE.mat"
        )
    rep = model.reproduce(t, task, fusion=args.fusion, covariance=args.covariance)
    out.parent.mkdir(parents=True, exist_ok=True)
    with open(out, "wb") as handle:
        np.savez_compressed(
            handle,
            t=rep.t,
            mean=rep.mean,
            covariance=rep.covariance,
            importance=rep.importance,
            precision=rep.precision,
            log_precision=rep.log_precision,
            available=rep.available,
            weights=rep.weights,
        )
    sidecar = {
        "format": REPRODUCTION_FORMAT,
        "format_version": io.FORMAT_VERSION,
        "workbench_version": __version__,
        "model": str(args.model),
        "frame_names": frame_names,
        "output_names": list(meta["output_names"]),
        "output_units": list(meta["output_units"]),
        "fusion": args.fusion,
        "covariance": args.covariance,
        "n_steps": len(t),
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
    _print_reproduction(rep, frame_names, list(meta["output_names"]))
    if demo is not None and np.array_equal(t, demo.data[:, 0]):
        error = rep.mean - demo.data[:, 1:]
        rmse = np.sqrt(np.mean(error**2, axis=0))
        names = list(meta["output_names"])
        print(
            f"  RMSE to demonstration {args.demo}: "
            + ", ".join(f"{n} {v:.4f}" for n, v in zip(names, rmse, strict=True))
            + f"; position {np.sqrt(np.mean(np.sum(error[:, :3] ** 2, axis=1))):.4f}"
        )
    print(f"wrote {out} and {io.sidecar_path(out).name}")
    return 0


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
