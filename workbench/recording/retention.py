"""Retention of the sessions directory: remove the oldest session folders by age or total size.

Never removed: a session being recorded (its ``events.jsonl`` is locked by a live recorder, in
this process or another), and a folder whose ``events.jsonl`` cannot be read (listed, left alone:
it may be a session someone wants to rescue). Folders without ``events.jsonl`` are not sessions
and are not looked at.
"""

from __future__ import annotations

import math
import os
import re
import shutil
import time as _time
from dataclasses import dataclass, field
from pathlib import Path

from workbench.recording.catalog import SessionInfo, list_sessions
from workbench.recording.events import is_recording

_SIZE_UNITS = {"": 1, "b": 1, "k": 1000, "kb": 1000, "kib": 1024, "m": 1000**2, "mb": 1000**2,
               "mib": 1024**2, "g": 1000**3, "gb": 1000**3, "gib": 1024**3, "t": 1000**4,
               "tb": 1000**4, "tib": 1024**4}
_AGE_UNITS = {"s": 1, "m": 60, "min": 60, "h": 3600, "d": 86400, "w": 7 * 86400}


def parse_size(text: str) -> int:
    """Bytes of a size such as ``"2GB"``, ``"500MiB"``, ``"100M"`` or ``"4096"``."""
    match = re.fullmatch(r"\s*([0-9]*\.?[0-9]+)\s*([a-zA-Z]*)\s*", str(text))
    unit = match.group(2).lower() if match else None
    if match is None or unit not in _SIZE_UNITS:
        raise ValueError(f"size {text!r} is not understood; write it like 2GB, 500MiB or 100M")
    return int(float(match.group(1)) * _SIZE_UNITS[unit])


def parse_age(text: str) -> float:
    """Seconds of an age such as ``"30d"``, ``"12h"``, ``"2w"``, ``"90min"`` or ``"45s"``."""
    match = re.fullmatch(r"\s*([0-9]*\.?[0-9]+)\s*([a-zA-Z]+)\s*", str(text))
    unit = match.group(2).lower() if match else None
    if match is None or unit not in _AGE_UNITS:
        raise ValueError(f"age {text!r} is not understood; write it like 30d, 12h, 2w or 90min")
    return float(match.group(1)) * _AGE_UNITS[unit]


def folder_size(folder: Path) -> int:
    """Bytes of the files under ``folder`` (files that vanish meanwhile count 0)."""
    total = 0
    for root, _, files in os.walk(folder):
        for name in files:
            try:
                total += os.lstat(os.path.join(root, name)).st_size
            except OSError:
                pass
    return total


@dataclass(frozen=True)
class Entry:
    """One session folder seen by :func:`prune`: its info, size and why it went or stayed."""

    info: SessionInfo
    size: int
    reason: str


@dataclass
class PruneResult:
    removed: list[Entry] = field(default_factory=list)
    kept: list[Entry] = field(default_factory=list)
    left_alone: list[Entry] = field(default_factory=list)
    """Unreadable folders: listed, never deleted."""

    @property
    def kept_size(self) -> int:
        return sum(e.size for e in self.kept + self.left_alone)


def prune(
    sessions_dir: str | os.PathLike,
    *,
    older_than: float | None = None,
    keep_size: int | None = None,
    now: float | None = None,
    dry_run: bool = False,
) -> PruneResult:
    """Remove the oldest session folders of ``sessions_dir``.

    Parameters
    ----------
    older_than : seconds, optional
        Remove the sessions that started more than this long ago.
    keep_size : bytes, optional
        Then remove the oldest remaining sessions until all folders together (unreadable and
        recording ones included) take at most this much.
    now : unix time the ages are counted from (default: now)
    dry_run : say what would be removed, remove nothing

    Returns
    -------
    PruneResult
        Oldest first in each list.
    """
    if older_than is not None and (not math.isfinite(older_than) or older_than < 0):
        raise ValueError(f"older_than must be a non-negative number of seconds, got {older_than}")
    if keep_size is not None and keep_size < 0:
        raise ValueError(f"keep_size must be a non-negative number of bytes, got {keep_size}")
    now = _time.time() if now is None else now
    result = PruneResult()
    candidates: list[Entry] = []
    for info in sorted(list_sessions(sessions_dir), key=_age_order):
        size = folder_size(info.path)
        if info.error is not None:
            result.left_alone.append(Entry(info, size, f"unreadable, left alone: {info.error}"))
        elif is_recording(info.path):
            result.kept.append(Entry(info, size, "being recorded"))
        else:
            candidates.append(Entry(info, size, ""))
    total = sum(e.size for e in candidates) + result.kept_size
    survivors = []
    for entry in candidates:  # oldest first
        started = entry.info.start.timestamp() if entry.info.start else now
        if older_than is not None and now - started > older_than:
            reason = f"older than {_age_text(older_than)}"
        elif keep_size is not None and total > keep_size:
            reason = f"sessions took {_size_text(total)} > {_size_text(keep_size)}"
        else:
            survivors.append(entry)
            continue
        if not dry_run:
            shutil.rmtree(entry.info.path)
        total -= entry.size
        result.removed.append(Entry(entry.info, entry.size, reason))
    result.kept.extend(Entry(e.info, e.size, "kept") for e in survivors)
    result.kept.sort(key=lambda e: _age_order(e.info))
    return result


def _age_order(info: SessionInfo) -> tuple:
    """Oldest first by the recorded start time (folder names share a second), then by name."""
    return (info.start is None, info.start.timestamp() if info.start else 0.0, info.path.name)


def _size_text(n: int) -> str:
    for unit, factor in (("GB", 1e9), ("MB", 1e6), ("kB", 1e3)):
        if n >= factor:
            return f"{n / factor:.1f} {unit}"
    return f"{n} B"


def _age_text(seconds: float) -> str:
    for unit, factor in (("d", 86400), ("h", 3600), ("min", 60)):
        if seconds >= factor:
            return f"{seconds / factor:g}{unit}"
    return f"{seconds:g}s"


def size_text(n: int) -> str:
    """``n`` bytes for people: ``"1.2 GB"``."""
    return _size_text(n)


def prune_on_start(sessions_dir: str | os.PathLike, max_size: int) -> PruneResult | None:
    """Before a new session starts: remove the oldest sessions beyond ``max_size`` bytes, print
    one line per removed folder. A failure is printed, not raised (the new session still opens)."""
    if not Path(sessions_dir).is_dir():
        return None
    try:
        result = prune(sessions_dir, keep_size=max_size)
    except (OSError, ValueError) as error:
        print(f"workbench: could not prune {sessions_dir}: {error}", flush=True)
        return None
    for entry in result.removed:
        print(f"workbench: removed session {entry.info.path.name} ({size_text(entry.size)}; "
              f"--max-sessions-size {size_text(max_size)})", flush=True)
    return result
