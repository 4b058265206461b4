"""``workbench serve``: the interactive workbench in the browser (viser), one Session per tab."""

from __future__ import annotations

import argparse
import os
import signal
import sys
import threading
from collections.abc import Callable
from typing import Any


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add ``serve``."""
    parser = subparsers.add_parser(
        "serve",
        help="open the interactive workbench (viser) in the browser",
        description=(
            "Serve the TP-GMM workbench: move the task's frames (the dust pan and dust areas of "
            "the bundled task, or the frames of your own dataset), hide frames or limit when "
            "they are observed, teach demonstrations with the mouse, and watch the reproduction, "
            "its flow tube, the frames' importance and the precision update live. Each browser "
            "tab gets its own session, recorded under --sessions-dir unless --no-record."
        ),
    )
    parser.add_argument(
        "dataset", nargs="?", default=None, metavar="DATASET",
        help="demonstrations: a dataset .npz (with its .json) or a pbdlib-matlab .mat "
        "(default: the bundled dust-sweeping set)",
    )
    parser.add_argument(
        "--time-scale", type=float, default=1.0,
        help="multiply the time of a .mat import by this (pbdlib's demo_TPGMR01 uses 0.1)",
    )
    parser.add_argument(
        "--host", default="127.0.0.1",
        help="address to bind (default 127.0.0.1, this machine only; 0.0.0.0 exposes it)",
    )
    parser.add_argument("--port", type=int, default=8080, help="port (default 8080, 0 = any free)")
    _add_recording_arguments(parser)
    parser.add_argument(
        "-k", "--n-components", type=int, default=None,
        help="number of Gaussians K (default: the task's own)",
    )
    parser.add_argument(
        "--workers", type=int, default=1, metavar="N",
        help="spread the tabs over N server processes behind the one port (default 1; use up to "
        "the number of cores when many tabs are open at once; with at least N cores, each "
        "worker runs on its own, as with --cpu)",
    )
    parser.add_argument(
        "--cpu", type=int, default=None, metavar="K",
        help="run this server on CPU K only (Linux; its fits may still use every CPU); what "
        "--workers gives each worker",
    )
    parser.add_argument(
        "--executor", default="local", metavar="SPEC",
        help="where the Model panel's cross-validation runs its fits: local (the fit worker, "
        "default), processes[:N] or dask://HOST:PORT (a Dask scheduler; needs the [cluster] extra)",
    )
    parser.set_defaults(func=run)


def _add_recording_arguments(parser: argparse.ArgumentParser) -> None:
    """Where and how the sessions are recorded, and how long a dropped tab's session waits."""
    parser.add_argument(
        "--sessions-dir", default="sessions",
        help="where each tab's session is recorded (default ./sessions)",
    )
    parser.add_argument(
        "--no-record", action="store_true", help="do not record sessions (events.jsonl, .rrd)"
    )
    parser.add_argument(
        "--max-sessions-size", metavar="SIZE", default=None,
        help="as each new session starts, remove the oldest sessions beyond SIZE in all (e.g. 2GB; "
        f"default: none on 127.0.0.1, {PUBLIC_MAX_SESSIONS_SIZE} on any other --host, where any "
        "client could otherwise fill the disk)",
    )
    parser.add_argument(
        "--resume-grace", type=float, default=None, metavar="S",
        help="seconds a tab's session waits for it after its connection dropped (a reconnect or "
        "a reload within that time gets it back; default 300; 0 = never)",
    )


PUBLIC_MAX_SESSIONS_SIZE = "2GB"
"""The sessions' size limit on a non-loopback ``--host``, unless ``--max-sessions-size`` says."""
RECORDING_WAIT = 0.25
"""Seconds a recording's rerun logging waits at most for the views to finish their redraws."""


def _between_redraws() -> None:
    """Let the rerun logging of a recording wait for a moment when no view is redrawing (see
    ``CoalescingScheduler.wait_quiet``): drags are answered first, logging follows in the gaps."""
    from workbench.server.coalesce import shared_scheduler

    shared_scheduler().wait_quiet(RECORDING_WAIT)


def _continue_session(session: Any, folder: Any) -> int:
    from workbench import recording

    return recording.continue_session(session, folder)


def recording_hook(sessions_dir: str, max_size: int | None = None) -> Callable[[Any], Any]:
    """``on_session`` hook that records each Session under ``sessions_dir``.

    The returned hook gives back an object whose ``close()`` stops that Session's recording and
    whose ``set_failure_callback(f)`` has ``f(message)`` called if recording stops on an error.
    With ``max_size`` (bytes), the oldest sessions beyond it are removed as each one starts.
    """
    from workbench import recording

    class _Recording:
        def __init__(self, session: Any) -> None:
            self.session = session
            self.failure: str | None = None
            """Why this session is not recorded (the folder could not be written), else None."""
            if max_size is not None:
                recording.prune_on_start(sessions_dir, max_size)
            try:
                self.folder = recording.record(
                    session, sessions_dir=sessions_dir, wait_turn=_between_redraws
                )
            except OSError as error:  # the tab works on, unrecorded, and says so
                self.folder = None
                self.failure = (f"recording off: cannot write {sessions_dir} "
                                f"({error.strerror or error})")
                print(f"workbench: {self.failure}", file=sys.stderr, flush=True)

        def set_failure_callback(self, callback: Callable[[str], Any]) -> None:
            recorder = None if self.folder is None else recording.recorder_for(self.folder)
            if recorder is not None:
                recorder.set_failure_callback(callback)

        def close(self) -> None:
            if self.folder is not None:
                recording.stop_recording(self.session)

    return _Recording


def check_sessions_dir(sessions_dir: str) -> None:
    """Refuse, in one line, a sessions folder that cannot be created or written (a read-only
    place, or a file of that name), before any tab opens."""
    import tempfile

    path = os.path.abspath(sessions_dir)
    try:
        os.makedirs(path, exist_ok=True)
        with tempfile.TemporaryFile(dir=path):
            pass
    except OSError as error:
        raise ValueError(
            f"cannot record sessions under {path} ({error.strerror or error}); give a folder "
            "you can write with --sessions-dir DIR, or --no-record"
        ) from None


def _check_arguments(args: argparse.Namespace) -> None:
    """Refuse bad arguments in one line each, before anything starts."""
    if not 0 <= args.port <= 65535:
        raise ValueError(f"--port must be between 0 and 65535, got {args.port}")
    dataset = args.dataset
    if dataset is not None and not os.path.isfile(dataset):
        raise ValueError(
            f"no dataset at {dataset!r}; give a dataset .npz or a pbdlib .mat, or omit it"
        )

    if not 1 <= args.workers <= 64:
        raise ValueError(f"--workers must be between 1 and 64, got {args.workers}")
    if args.resume_grace is not None and not 0 <= args.resume_grace <= 86400:
        raise ValueError(f"--resume-grace must be 0 to 86400 seconds, got {args.resume_grace}")
    from workbench.server.binding import check_bindable

    check_bindable(args.host, args.port)
    if not args.no_record:
        check_sessions_dir(args.sessions_dir)


def run(args: argparse.Namespace) -> int:
    """Start the server and block until Ctrl-C (SIGINT) or SIGTERM."""
    _check_arguments(args)
    dataset = args.dataset
    front = os.environ.get("WORKBENCH_EXIT_WITH_PARENT")
    if front:  # a --workers child: its front's pid
        from workbench.lifeline import exit_with_parent

        exit_with_parent(parent=int(front))
    if args.workers > 1:
        if args.cpu is not None:
            raise ValueError("--cpu is for one server process; --workers N puts each worker on "
                             "its own CPU already (leave --cpu out)")
        return _run_workers(args)
    if args.cpu is not None:
        from workbench.server import affinity

        affinity.pin(args.cpu)  # before any thread of the server starts: they all inherit it

    import viser

    from workbench.server import WorkbenchApp, is_loopback
    from workbench.server.app import quiet_closed_connection_warnings
    from workbench.session import Session

    # Fit once before serving: validates the arguments and warms the shared model cache, so
    # every browser tab opens instantly.
    def make_session() -> Session:
        return Session(
            dataset=dataset, n_components=args.n_components, time_scale=args.time_scale
        )

    task = make_session().task

    from workbench.cluster import open_sweep_executor

    sweep = open_sweep_executor(args.executor)  # a bad spec or no scheduler: one line, before serving

    max_size = _max_sessions_size(args)
    hook = None if args.no_record else recording_hook(args.sessions_dir, max_size)
    if not is_loopback(args.host):
        print(
            f"workbench serve: warning: binding {args.host!r} makes the workbench reachable from "
            "other machines, without authentication; use --host 127.0.0.1 to keep it local",
            file=sys.stderr,
        )
    quiet_closed_connection_warnings()
    server = viser.ViserServer(host=args.host, port=args.port, label="TP-GMM workbench",
                               verbose=False)
    from workbench.server.resume import GRACE

    app = WorkbenchApp(
        server, make_session, on_session=hook, fit_in_subprocess=True, task=task,
        save_dir=args.sessions_dir, sweep_executor=sweep.executor,
        resume_grace=GRACE if args.resume_grace is None else args.resume_grace,
        continue_from=None if hook is None else _continue_session,
    )
    _announce(args, server.get_port(), recorded=hook is not None)
    _serve_until_stopped(app, server, sweep)
    return 0


def _announce(args: argparse.Namespace, port: int, recorded: bool) -> None:
    shown = "127.0.0.1" if args.host in ("0.0.0.0", "::", "") else args.host
    print(f"workbench: serving on http://{shown}:{port} (Ctrl-C to stop)", flush=True)
    if recorded:
        print(f"workbench: recording sessions under {os.path.abspath(args.sessions_dir)}",
              flush=True)


def _serve_until_stopped(app: Any, server: Any, sweep: Any) -> None:
    """Block until SIGINT or SIGTERM, then close the app, the server and the sweep executor."""
    stop = threading.Event()
    previous = {}

    def on_signal(signum: int, _frame: Any) -> None:
        stop.set()

    for sig in (signal.SIGINT, signal.SIGTERM):
        previous[sig] = signal.signal(sig, on_signal)
    try:
        while not stop.wait(0.5):
            pass
    finally:
        print("workbench: shutting down", flush=True)
        app.close()
        server.stop()
        sweep.close()
        for sig, handler in previous.items():
            signal.signal(sig, handler)


def _max_sessions_size(args: argparse.Namespace) -> int | None:
    """``--max-sessions-size`` in bytes; on a non-loopback host, where any client can open
    sessions, :data:`PUBLIC_MAX_SESSIONS_SIZE` unless it was given."""
    from workbench.recording.retention import parse_size

    size = _max_sessions_text(args)
    return None if size is None else parse_size(size)


def _max_sessions_text(args: argparse.Namespace) -> str | None:
    from workbench.server import is_loopback

    size = args.max_sessions_size
    if size is None and not args.no_record and not is_loopback(args.host):
        size = PUBLIC_MAX_SESSIONS_SIZE
        print(f"workbench serve: keeping at most {size} of sessions (any client can open one); "
              "set --max-sessions-size to change it", file=sys.stderr)
    return size


def _run_workers(args: argparse.Namespace) -> int:
    """``--workers N``: N ordinary servers behind a forwarding front (workbench.server.workers)."""
    from workbench.server import is_loopback
    from workbench.server.workers import serve_workers

    serve_args = ["--sessions-dir", args.sessions_dir, "--time-scale", str(args.time_scale)]
    if args.dataset is not None:
        serve_args.insert(0, os.path.abspath(args.dataset))
    if args.no_record:
        serve_args.append("--no-record")
    if args.n_components is not None:
        serve_args += ["-k", str(args.n_components)]
    if args.executor != "local":
        serve_args += ["--executor", args.executor]
    if args.resume_grace is not None:
        serve_args += ["--resume-grace", str(args.resume_grace)]
    max_size = _max_sessions_text(args)  # each worker prunes the one shared folder
    if max_size is not None:
        serve_args += ["--max-sessions-size", max_size]
    if not is_loopback(args.host):
        print(
            f"workbench serve: warning: binding {args.host!r} makes the workbench reachable from "
            "other machines, without authentication; use --host 127.0.0.1 to keep it local",
            file=sys.stderr,
        )
    return serve_workers(args.host, args.port, args.workers, serve_args)
