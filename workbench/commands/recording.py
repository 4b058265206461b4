"""``workbench replay SESSION`` and ``workbench sessions``: recorded sessions on disk."""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
from pathlib import Path

DEFAULT_SESSIONS_DIR = "sessions"


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``replay`` and ``sessions`` sub-commands."""
    _add_replay(subparsers)
    _add_sessions(subparsers)


def _add_replay(subparsers: argparse._SubParsersAction) -> None:
    replay = subparsers.add_parser(
        "replay",
        help="re-run a recorded session and regenerate its rerun recording",
        description=(
            "Re-run SESSION's events.jsonl through a fresh headless Session (the dataset must be "
            "the one recorded, checked by sha256). With --rrd, write a regenerated rerun "
            "recording; events.jsonl is never modified."
        ),
    )
    replay.add_argument(
        "session", metavar="SESSION", help="session folder name (in --sessions-dir) or its path"
    )
    replay.add_argument(
        "--sessions-dir",
        default=DEFAULT_SESSIONS_DIR,
        help="directory holding the sessions; SESSION must lie inside it (default: %(default)s)",
    )
    replay.add_argument(
        "--rrd",
        metavar="OUT",
        nargs="?",
        const="",
        default=None,
        help="write the regenerated recording to OUT (.rrd); without OUT: SESSION/replay.rrd, "
        "regenerated each time",
    )
    replay.add_argument(
        "--until", metavar="SEQ", type=int, default=None, help="stop after the event with this seq"
    )
    replay.add_argument(
        "--overwrite",
        action="store_true",
        help="allow --rrd to replace an existing file (even the session's own session.rrd)",
    )
    replay.add_argument(
        "--spawn",
        action="store_true",
        help="open the regenerated recording in the rerun viewer (needs a display)",
    )
    replay.set_defaults(func=run_replay)


def _add_sessions(subparsers: argparse._SubParsersAction) -> None:
    sessions = subparsers.add_parser(
        "sessions",
        help="list recorded sessions, or prune the oldest",
        description=(
            "List recorded sessions: start, duration, events, dataset, complete or not. With "
            "--prune, remove the oldest session folders (--older-than, --keep-size; without "
            "either: --older-than 30d). A session being recorded and a folder whose events.jsonl "
            "cannot be read are never removed."
        ),
    )
    sessions.add_argument(
        "--sessions-dir",
        default=DEFAULT_SESSIONS_DIR,
        help="directory holding the sessions (default: %(default)s)",
    )
    sessions.add_argument("--prune", action="store_true", help="remove the oldest sessions")
    sessions.add_argument(
        "--older-than", metavar="AGE", default=None,
        help="with --prune: remove sessions started more than AGE ago (30d, 12h, 2w, 90min)",
    )
    sessions.add_argument(
        "--keep-size", metavar="SIZE", default=None,
        help="with --prune: then remove the oldest until all sessions take at most SIZE "
        "(2GB, 500MiB)",
    )
    sessions.add_argument(
        "--dry-run", action="store_true", help="with --prune: say what would go, remove nothing"
    )
    sessions.set_defaults(func=run_sessions)


def run_replay(args: argparse.Namespace) -> int:
    from workbench.recording import read_events, replay, resolve_session

    folder = resolve_session(args.session, args.sessions_dir)
    if args.spawn and sys.platform.startswith("linux") and not (
        os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")
    ):
        raise ValueError(
            "--spawn needs a display (no DISPLAY or WAYLAND_DISPLAY); write the recording with "
            "--rrd and open it where one can run: rerun OUT.rrd"
        )
    rrd = args.rrd
    if rrd == "" or (rrd is None and args.spawn):
        rrd = str(folder / "replay.rrd")
        if Path(rrd).exists() and not args.overwrite:
            Path(rrd).unlink()  # our own default output: regenerate it
    log = read_events(folder)
    if log.torn_line is not None:
        print(
            f"note: {log.path} line {log.torn_line} is incomplete (the process was killed, or the "
            f"disk filled up, while writing it); replaying the {len(log.events)} complete events",
            file=sys.stderr,
        )
    session = replay(
        folder, rrd=rrd, until=args.until, sessions_dir=args.sessions_dir, overwrite=args.overwrite
    )
    n = len(session.events)
    state = "complete" if log.complete else "incomplete (no footer: not closed cleanly)"
    print(f"replayed {n} of {len(log.events)} events of {folder.name} ({state})")
    if rrd is not None:
        print(f"wrote {rrd}")
    if args.spawn:
        subprocess.Popen(  # noqa: S603 - our own interpreter and file
            [sys.executable, "-m", "rerun", str(rrd)], start_new_session=True
        )
        print("opened the rerun viewer")
    return 0


def _duration(seconds: float) -> str:
    minutes, secs = divmod(int(round(seconds)), 60)
    hours, minutes = divmod(minutes, 60)
    return f"{hours:d}:{minutes:02d}:{secs:02d}"


def run_prune(args: argparse.Namespace) -> int:
    from workbench.recording.retention import parse_age, parse_size, prune, size_text

    older = parse_age(args.older_than) if args.older_than is not None else None
    keep = parse_size(args.keep_size) if args.keep_size is not None else None
    if older is None and keep is None:
        older = parse_age("30d")
    result = prune(args.sessions_dir, older_than=older, keep_size=keep, dry_run=args.dry_run)
    verb = "would remove" if args.dry_run else "removed"
    for entry in result.removed:
        print(f"{verb} {entry.info.path.name}  {size_text(entry.size)}  ({entry.reason})")
    for entry in result.kept:
        print(f"kept {entry.info.path.name}  {size_text(entry.size)}  ({entry.reason})")
    for entry in result.left_alone:
        print(f"left alone {entry.info.path.name}  {size_text(entry.size)}  ({entry.reason})")
    freed = sum(e.size for e in result.removed)
    print(f"{verb} {len(result.removed)} sessions ({size_text(freed)}), kept "
          f"{len(result.kept) + len(result.left_alone)} ({size_text(result.kept_size)})")
    return 0


def run_sessions(args: argparse.Namespace) -> int:
    from workbench.recording import list_sessions

    if args.prune:
        return run_prune(args)
    if args.older_than is not None or args.keep_size is not None or args.dry_run:
        raise ValueError("--older-than, --keep-size and --dry-run go with --prune")
    infos = list_sessions(args.sessions_dir)
    if not infos:
        print(f"no sessions in {args.sessions_dir}")
        return 0
    rows = [("SESSION", "START (UTC)", "DURATION", "EVENTS", "DATASET", "COMPLETE")]
    for info in infos:
        if info.error is not None:
            rows.append((info.path.name, "-", "-", "-", "-", f"unreadable: {info.error}"))
            continue
        complete = "yes" if info.complete else "no"
        if info.torn_line is not None:
            complete += f" (torn line {info.torn_line})"
        rows.append(
            (
                info.path.name,
                info.start.strftime("%Y-%m-%d %H:%M:%S") if info.start else "-",
                _duration(info.duration),
                str(info.n_events),
                Path(info.dataset).name if info.dataset else "bundled",
                complete,
            )
        )
    widths = [max(len(row[i]) for row in rows) for i in range(len(rows[0]) - 1)]
    for row in rows:
        print("  ".join(cell.ljust(w) for cell, w in zip(row, widths, strict=False)) + "  " + row[-1])
    return 0
