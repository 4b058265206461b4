"""Replay: re-run a recorded ``events.jsonl`` through a fresh headless Session, optionally writing
a regenerated ``.rrd``; the dataset is checked against the recorded hashes first."""

from __future__ import annotations

import inspect
import os
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

from workbench.io import to_json
from workbench.recording.catalog import resolve_session
from workbench.recording.events import EventLog, read_events, session_state
from workbench.recording.provenance import demoset_sha256, file_sha256
from workbench.recording.rerun_log import RerunLogger
from workbench.recording.scene_spec import scene_spec
from workbench.recording.snapshot import SnapshotTaker
from workbench.session import Session


def _check_dataset(record_: Mapping, where: str) -> Path | None:
    path = record_.get("path")
    if path is None:
        return None
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"{where}: dataset {path} is missing; restore it to replay this session")
    digest = file_sha256(path)
    if record_.get("sha256") and digest != record_["sha256"]:
        raise ValueError(
            f"{where}: dataset {path} changed since the session was recorded "
            f"(sha256 {digest[:12]}… != recorded {str(record_['sha256'])[:12]}…)"
        )
    sidecar = path.with_suffix(".json")
    if record_.get("sidecar_sha256") and (
        not sidecar.is_file() or file_sha256(sidecar) != record_["sidecar_sha256"]
    ):
        raise ValueError(f"{where}: dataset sidecar {sidecar} is missing or changed")
    return path


def _check_content(session: Any, record_: Mapping, where: str) -> None:
    expected = record_.get("data_sha256")
    if expected and demoset_sha256(getattr(session, "loaded_demoset", session.demoset)) != expected:
        name = record_.get("path") or "the bundled dataset"
        raise ValueError(
            f"{where}: the demonstrations of {name} differ from the recorded ones "
            f"(content sha256 mismatch); replay needs the dataset the session was recorded with"
        )


def _session_kwargs(session_cls: type, settings: Mapping) -> dict:
    params = inspect.signature(session_cls).parameters
    if any(p.kind is p.VAR_KEYWORD for p in params.values()):
        return dict(settings)
    return {k: v for k, v in settings.items() if k in params and k != "dataset"}


def _restore_state(session: Any, state: Mapping) -> None:
    """Bring a fresh session to a recorded ``initial_state`` (sessions recorded mid-way): each
    recorded part that its own operation restores (the demonstrations, "fill gaps") through it,
    then the others in one ``restore_state``. Keys this version does not know are ignored."""
    current = session_state(session)
    state = {k: v for k, v in to_json(state).items() if k in current and current[k] != v}
    if not state:
        return
    restorers = {p.recorded: p.restore for p in session.state.parts.values() if p.recorded}
    for key, value in state.items():
        if restorers[key] is not None:
            getattr(session, restorers[key])(value)
    rest = {k: v for k, v in state.items() if restorers[k] is None}
    if rest:
        session.restore_state(rest)
    restored = {k: v for k, v in session_state(session).items() if k in state}
    if restored != state:
        differ = sorted(k for k in restored if restored[k] != state.get(k))
        raise ValueError(f"could not restore the recorded initial state on replay ({differ} differ)")


def apply_events(
    session: Any, log: EventLog, *, until: int | None = None,
    on_event: Callable[[int, dict], None] | None = None,
) -> None:
    """Apply the events of ``log`` to ``session`` in order (through ``Session.apply``), each
    refusal a ValueError naming its line; ``on_event(line number, event)`` after each one."""
    where = str(log.path)
    for number, event in log.events:
        args = event["args"]
        if event["name"] == "reset" and "all" not in args:
            args = {**args, "all": True}  # logs from before "Reset all": reset was always all
        if event["name"] == "load_demonstrations" and event.get("dataset"):
            path = _check_dataset(event["dataset"], f"{where} line {number}")
            args = {**args, "path": str(path)}  # the recorded absolute path
        try:
            session.apply(event["name"], args)
        except ValueError as error:
            raise ValueError(
                f"{where} line {number}: event #{event['seq']} {event['name']} was refused on "
                f"replay: {error}"
            ) from None
        if event["name"] == "load_demonstrations":
            _check_content(session, event.get("dataset") or {}, f"{where} line {number}")
        if on_event is not None:
            on_event(number, event)
        if until is not None and event["seq"] == until:
            break


def continue_session(session: Any, folder: str | os.PathLike) -> int:
    """Bring a fresh ``session`` to where the recorded session in ``folder`` ended, by applying
    its events (they become this session's events, so its own recording holds them too).

    Returns
    -------
    The number of events applied.

    Raises
    ------
    ValueError
        If ``session`` already has events of its own, the recorded session started from other
        demonstrations or settings, or an event is refused.
    """
    if session.events:
        raise ValueError("this session has changed since it started; the previous one can only "
                         "be resumed into a fresh session (Reset all does not make it fresh)")
    log = read_events(folder)
    where = f"{log.path} line 1"
    recorded, current = log.header.get("settings", {}), to_json(dict(session.settings))
    if recorded != current:
        raise ValueError(f"{where}: the previous session started with other settings "
                         f"({recorded}, this one {current})")
    _check_content(session, log.header.get("dataset") or {}, where)
    if log.header.get("prior_events"):
        _restore_state(session, log.header.get("initial_state", {}))
    apply_events(session, log)
    return len(log.events)


def _check_until(log: Any, until: int | None, where: str) -> None:
    """``ValueError`` unless ``until`` is None or the seq of one of the log's events."""
    if until is not None and not any(e["seq"] == until for _, e in log.events):
        seqs = [e["seq"] for _, e in log.events]
        span = f"{seqs[0]}..{seqs[-1]}" if seqs else "none"
        raise ValueError(f"--until {until}: no event with that seq in {where} (seqs: {span})")


def _replay_output(rrd: str | os.PathLike, events_path: Path, overwrite: bool) -> Path:
    """The checked path of a regenerated recording: a new ``.rrd`` (or ``overwrite``)."""
    out = Path(rrd).resolve()
    if out == events_path.resolve() or out.suffix != ".rrd":
        raise ValueError(f"--rrd {rrd}: the output must be a new .rrd file, not {out.name}")
    if out.exists() and not overwrite:
        raise ValueError(f"--rrd {rrd}: {out} exists; pass --overwrite to replace it")
    out.parent.mkdir(parents=True, exist_ok=True)
    return out


def _replay_logger(out: Path, log: Any, folder: Path, session: Any, snapshots: Any) -> Any:
    """A fresh rerun recording at ``out`` (every event at full detail), started with the state
    the replay starts from."""
    if out.exists():
        out.unlink()
    rid = f"{log.header.get('session_id', folder.name)}-replay"
    logger = RerunLogger(out, rid, spec=scene_spec(session))
    logger.log(snapshots.take(-1, float(log.header.get("started", 0.0)), "record", {}, session))
    return logger


def replay(
    folder: str | os.PathLike,
    rrd: str | os.PathLike | None = None,
    until: int | None = None,
    *,
    sessions_dir: str | os.PathLike | None = None,
    overwrite: bool = False,
    progress: Callable[[int, dict], None] | None = None,
) -> Any:
    """Re-run a recorded session through a fresh headless Session.

    Parameters
    ----------
    folder : path
        The session folder (or, with ``sessions_dir``, its name there).
    rrd : path, optional
        Write a regenerated rerun recording there. It never touches ``events.jsonl``; writing onto
        an existing file (including the session's own ``session.rrd``) needs ``overwrite=True``.
    until : int, optional
        Stop after the event with this sequence number (inclusive).
    sessions_dir : path, optional
        If given, ``folder`` must lie inside it.
    overwrite : bool
        Allow replacing an existing ``rrd`` file.

    Returns
    -------
    Session
        In the state after the last replayed event. Its ``events`` are the replayed ones (with
        new wall times), preceded, for a session recorded mid-way, by the operations that restored
        the recorded initial state.
    """
    folder = resolve_session(folder, sessions_dir)
    log = read_events(folder)
    where = str(log.path)
    _check_until(log, until, where)
    dataset = _check_dataset(log.header.get("dataset") or {}, f"{where} line 1")
    out = None if rrd is None else _replay_output(rrd, log.path, overwrite)
    time_scale = float((log.header.get("dataset") or {}).get("time_scale", 1.0))
    session = Session(
        dataset=dataset, time_scale=time_scale, **_session_kwargs(Session, log.header.get("settings", {}))
    )
    _check_content(session, log.header.get("dataset") or {}, f"{where} line 1")
    if log.header.get("prior_events"):
        _restore_state(session, log.header.get("initial_state", {}))
    snapshots = SnapshotTaker()
    logger = None if out is None else _replay_logger(out, log, folder, session, snapshots)
    def on_event(number: int, event: dict) -> None:
        if logger is not None:
            logger.log(snapshots.take(event["seq"], event["time"], event["name"], event["args"], session))
        if progress is not None:
            progress(number, event)

    try:
        apply_events(session, log, until=until, on_event=on_event)
    finally:
        if logger is not None:
            logger.close()
    return session
