"""``workbench demos | fit``: make demonstration sets and fit TP-GMMs (``reproduce`` is in
:mod:`workbench.commands.reproduce`)."""

from __future__ import annotations

import argparse
import sys
import time
import warnings
from pathlib import Path

import numpy as np

from workbench.commands import importing
from workbench.commands.arguments import assignment, k_range, numbers
from workbench.commands.arguments import setting_help as _help
from workbench.model.settings import SETTINGS, default


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add ``demos`` and ``fit``."""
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
    fit.add_argument("-k", "--n-components", type=int, help=_help("n_components", "default: the task's"))
    fit.add_argument("--reg", type=float, default=default("reg"), help=_help("reg"))
    fit.add_argument("--e-step", choices=SETTINGS["e_step"].choices, default=default("e_step"),
                     help=_help("e_step"))
    fit.add_argument("--max-iter", type=int, default=default("max_iter"), help=_help("max_iter"))
    fit.add_argument("--tol", type=float, default=default("tol"), help=_help("tol"))
    fit.add_argument("--stopping", choices=SETTINGS["stopping"].choices, default=default("stopping"),
                     help=_help("stopping") + "; pbdlib reproduces pbdlib's runs")
    fit.add_argument("--time-scale", type=float, default=1.0, help="time factor for .mat input (pbdlib: 0.1)")
    fit.add_argument("--bic", metavar="A:B", help="fit K = A..B (inclusive) and report the BIC of each")
    fit.add_argument("--out", type=Path, help="save the (best) model here (.npz, with a .json sidecar)")
    fit.add_argument("--fill-gaps", action="store_true",
                     help="fill each frame's unseen steps (held, growing uncertainty) before training; "
                     "default off: the paper drops them")
    fit.set_defaults(func=run_fit)


# -- parsing helpers -----------------------------------------------------------------------------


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
        frame, window = assignment(rest, "--occlude")
        t0, t1 = numbers(window, 2, f"--occlude {item}")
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
    from workbench.tasks.registry import demonstrator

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
        occlusions = demonstrator(args.task).default_occlusions
    demoset = demonstrator(args.task).generate(args.n, args.seed, occlusions)
    if args.out is not None:
        path = io.save_dataset(args.out, demoset)
        print(f"wrote {path} and {io.sidecar_path(path).name}")
    _print_demoset(demoset, f"seed {args.seed}")
    if args.out is None:
        print("(not saved; give --out PATH.npz to write the set)")
    return 0


# -- fit -----------------------------------------------------------------------------------------


def _default_k(demoset) -> int:
    """The task's default K (stored or inferred), else the spec's smallest."""
    from workbench.tasks.planar import with_task

    try:
        return int(with_task(demoset).task.default_n_components)
    except ValueError:
        return int(SETTINGS["n_components"].bounds.low)


def _task_description(demoset) -> dict | None:
    """The demonstrations' task as JSON (stored or inferred), saved with the model so that
    ``reproduce`` and ``execute`` need only the model file; None when no task can be inferred."""
    from workbench.tasks.planar import with_task

    try:
        return with_task(demoset).task.to_json()
    except ValueError:
        return None


def _fit_meta(demoset, dataset_label: str, dataset_path: Path | None) -> dict:
    times = np.concatenate([demo.data[:, 0] for demo in demoset.demos])
    return {
        "task": _task_description(demoset),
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


def _fit_bic(demos, ks: list[int], settings: dict, start: float):
    """Fit K = ``ks`` (``--bic``), print the BIC of each and return the best model."""
    from workbench.model import select_n_components

    _progress(f"fitting K = {ks[0]}..{ks[-1]} ({len(ks)} models)")
    done = []

    def progress(k: int, bic: float) -> None:
        done.append(k)
        _progress(f"  [{len(done)}/{len(ks)}] K = {k}: BIC {bic:.1f} ({time.perf_counter() - start:.2f} s)")

    iterations = _iteration_printer(start)
    selection = select_n_components(
        demos, ks, progress=progress,
        fit_progress=lambda k, iteration, ll: iterations(iteration, ll, k), **settings,
    )
    print("   K          BIC")
    for k, bic in zip(selection.k, selection.bic, strict=True):
        mark = "  <- best" if k == selection.best_k else ""
        print(f"  {k:2d} {bic:12.1f}{mark}")
    return selection.best_model


def _relevance_line(model, frame_names) -> str:
    """The frames' peak importance over the training demonstrations, and those that never matter."""
    from workbench.model.candidates import never_matter

    peaks = ", ".join(f"{n} {r:.2f}" for n, r in zip(frame_names, model.frame_relevance_, strict=True))
    never = never_matter(model.frame_relevance_, frame_names)
    return f"frame relevance (peak importance): {peaks}; never matter: {', '.join(never) or 'none'}"


def run_fit(args: argparse.Namespace) -> int:
    from workbench import io
    from workbench.model import TPGMM
    from workbench.session.memory import position_data_dims, training_demos

    if args.out is not None and Path(args.out).suffix != ".npz":
        raise ValueError(f"--out {args.out}: the file name must end in .npz (a .json sidecar goes beside it)")
    demoset = io.load_dataset(args.dataset, time_scale=args.time_scale)
    if args.n_components is None and args.bic is None:
        args.n_components = _default_k(demoset)
    label = str(args.dataset) if args.dataset is not None else f"bundled {io.bundled_dataset_path().name}"
    # the dataset keeps only what was seen
    demos = training_demos(demoset.demos, args.fill_gaps, position_data_dims(demoset.task))
    n_points = sum(demo.n_steps for demo in demos)
    settings = dict(
        reg=args.reg, e_step=args.e_step, max_iter=args.max_iter, tol=args.tol, stopping=args.stopping,
        random_state=default("random_state"),
    )
    print(
        f"dataset: {label}: {len(demos)} demonstrations, N = {n_points} points, P = {demoset.n_frames}, "
        f"D = {demoset.dim - 1}"
    )
    start = time.perf_counter()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        if args.bic is not None:
            model = _fit_bic(demos, k_range(args.bic, "--bic"), settings, start)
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
    print(_relevance_line(model, demoset.frame_names))
    if args.out is not None:
        meta = _fit_meta(demoset, label, args.dataset)
        meta["fit_seconds"], meta["fill_gaps"] = elapsed, bool(args.fill_gaps)
        path = io.save_model(args.out, model, meta)
        print(f"wrote {path} and {io.sidecar_path(path).name}")
    return 0
