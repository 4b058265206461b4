"""``workbench select``: choose K (and reg) by cross-validation over held-out demonstrations."""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path
from typing import TextIO

import numpy as np

from workbench.commands.arguments import k_range
from workbench.commands.arguments import setting_help as _help
from workbench.model.settings import SETTINGS, default


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add ``select``."""
    parser = subparsers.add_parser(
        "select",
        help="choose K by cross-validation over held-out demonstrations (locally or on a cluster)",
        description="Fit a TP-GMM for each K (and reg) on all but the held-out demonstrations of each "
        "fold, score the held-out ones (mean log-likelihood per point, reproduction RMSE from their "
        "own frames) and print the table with the BIC on all data; the best K has the highest "
        "held-out log-likelihood. --executor sends the fits to worker processes or a Dask cluster.",
    )
    parser.add_argument("dataset", nargs="?", type=Path,
                        help="dataset .npz or pbdlib .mat (default: bundled)")
    parser.add_argument("--k", default="2:10", metavar="A:B", help="K = A..B inclusive (default 2:10)")
    parser.add_argument("--reg", metavar="R[,R...]",
                        help=f"regularisation value(s) to compare (default {default('reg')})")
    parser.add_argument("--cv", default="loo", metavar="loo|N",
                        help="leave one demonstration out (default) or N folds (shuffled by --seed)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the N-fold split (default 0)")
    parser.add_argument(
        "--executor", default="local", metavar="SPEC",
        help="local (in this process, default), processes[:N] (N worker processes, default one per "
        "CPU) or dask://HOST:PORT (a Dask scheduler; needs the [cluster] extra)",
    )
    parser.add_argument("--timeout", type=float, default=10.0,
                        help="seconds to wait for a Dask scheduler and its first worker (default 10)")
    parser.add_argument("--e-step", choices=SETTINGS["e_step"].choices, default=default("e_step"),
                        help=_help("e_step"))
    parser.add_argument("--max-iter", type=int, default=default("max_iter"), help=_help("max_iter"))
    parser.add_argument("--tol", type=float, default=default("tol"), help=_help("tol"))
    parser.add_argument("--time-scale", type=float, default=1.0,
                        help="time factor for .mat input (pbdlib: 0.1)")
    parser.add_argument("--json", type=Path, metavar="OUT", help="also write the table as JSON here")
    parser.set_defaults(func=run)


def folds(text: str, n_demos: int) -> str | int:
    """``"loo"`` or a fold count between 2 and the number of demonstrations."""
    if text == "loo":
        return text
    try:
        count = int(text)
    except ValueError:
        raise ValueError(f"--cv: expected loo or a number of folds, got {text!r}") from None
    if not 2 <= count <= n_demos:
        raise ValueError(
            f"--cv {text}: the dataset has {n_demos} demonstrations, so 2 to {n_demos} folds "
            "(each holds out at least one); use a smaller --cv or --cv loo"
        )
    return count


def regs(text: str | None) -> list[float] | None:
    if text is None:
        return None
    try:
        return [float(part) for part in text.split(",")]
    except ValueError:
        raise ValueError(
            f"--reg: expected numbers separated by commas, e.g. 1e-4,1e-3, got {text!r}"
        ) from None


class ProgressBar:
    """``progress(done, total)`` as a bar on a terminal (redrawn in place), or as a line at every
    tenth of the work otherwise (logs stay short)."""

    def __init__(self, stream: TextIO | None = None, width: int = 30) -> None:
        self.stream, self.width = sys.stderr if stream is None else stream, width
        self.tty = bool(getattr(stream, "isatty", lambda: False)())
        self.start, self._shown = time.perf_counter(), -1

    def __call__(self, done: int, total: int) -> None:
        tenth = 10 * done // total
        if not self.tty and tenth == self._shown:
            return
        self._shown = tenth
        filled = self.width * done // total
        line = (f"[{'#' * filled}{'.' * (self.width - filled)}] {done}/{total} fits "
                f"({time.perf_counter() - self.start:.1f} s)")
        end = "\n" if not self.tty or done == total else ""
        print(("\r" if self.tty else "") + line, end=end, file=self.stream, flush=True)


def print_table(table, show_reg: bool) -> None:
    """The rows, the best setting and the lowest BIC."""
    head = "   K" + ("         reg" if show_reg else "")
    print(f"{head}   held-out LL/point (sd)        RMSE (sd)            BIC")
    best = table.best_index
    for i, row in enumerate(table.rows):
        reg = f"  {row.reg:10.3g}" if show_reg else ""
        mark = "  <- best" if i == best else ""
        print(f"  {row.n_components:2d}{reg}   {row.heldout_loglik:10.4f} ({row.heldout_loglik_sd:7.4f})   "
              f"{row.rmse:8.4f} ({row.rmse_sd:.4f})   {row.bic:12.1f}{mark}")
    chosen = table.best
    lowest_bic = table.rows[int(np.argmin(table.column("bic")))]
    reg = f", reg = {chosen.reg:g}" if show_reg else ""
    print(f"best K = {chosen.n_components}{reg} (held-out log-likelihood {chosen.heldout_loglik:.4f} per "
          f"point, RMSE {chosen.rmse:.4f}); lowest BIC at K = {lowest_bic.n_components}")


def run(args: argparse.Namespace) -> int:
    from workbench import io
    from workbench.cluster import open_sweep_executor
    from workbench.model import cross_validate

    ks = k_range(args.k, "--k")
    reg = regs(args.reg)
    if args.json is not None and not args.json.parent.is_dir():
        raise ValueError(f"--json {args.json}: the folder {args.json.parent} does not exist")
    demoset = io.load_dataset(args.dataset, time_scale=args.time_scale)
    demos = demoset.demos
    fold_spec = folds(args.cv, len(demos))
    label = str(args.dataset) if args.dataset is not None else f"bundled {io.bundled_dataset_path().name}"
    n_points = sum(demo.n_steps for demo in demos)
    with open_sweep_executor(args.executor, args.timeout) as sweep:
        print(f"dataset: {label}: {len(demos)} demonstrations, N = {n_points} points; K = {ks[0]}..{ks[-1]}, "
              f"{'leave one out' if fold_spec == 'loo' else f'{fold_spec} folds'}, executor {sweep.label}",
              flush=True)
        start = time.perf_counter()
        table = cross_validate(
            demos, ks, folds=fold_spec, reg=reg, executor=sweep.executor, seed=args.seed,
            progress=ProgressBar(), e_step=args.e_step, max_iter=args.max_iter, tol=args.tol,
        )
        elapsed = time.perf_counter() - start
        table = dataclasses.replace(table, executor=sweep.label)
    print_table(table, show_reg=len({row.reg for row in table.rows}) > 1)
    print(f"{len(table.scores)} fits in {elapsed:.2f} s on {len(table.workers)} worker process"
          f"{'es' if len(table.workers) > 1 else ''}: {', '.join(table.workers)}")
    if table.warnings:
        print(f"{len(table.warnings)} warnings, e.g. {table.warnings[0]}", file=sys.stderr)
    if args.json is not None:
        shape = {**table.to_dict(), "dataset": label, "seconds": elapsed}
        try:
            args.json.write_text(json.dumps(shape, indent=2) + "\n")
        except OSError as error:
            raise ValueError(f"--json {args.json}: cannot write it ({error.strerror or error})") from None
        print(f"wrote {args.json}")
    return 0
