"""Pruning the sessions directory: by age, by total size, never the session being recorded nor an
unreadable folder; the CLI's report; ``workbench serve --max-sessions-size``."""

from __future__ import annotations

import json
import os
import time
from pathlib import Path

import pytest

from workbench import cli, recording
from workbench.commands.serve import recording_hook
from workbench.recording.retention import parse_age, parse_size
from workbench.session import Session


def _started(folder: Path) -> float:
    """The start time in the header line, read here without the package's reader."""
    with open(folder / "events.jsonl") as lines:
        return float(json.loads(lines.readline())["started"])


def _size(folder: Path) -> int:
    return sum(p.stat().st_size for p in folder.rglob("*") if p.is_file())


@pytest.fixture(scope="module")
def session() -> Session:
    return Session()


@pytest.fixture
def sessions(tmp_path, session) -> tuple[Path, list[Path]]:
    """Three closed sessions (events only, a few events each; one Session recorded three times
    in a row), oldest first."""
    root = tmp_path / "sessions"
    folders = []
    for i in range(3):
        folder = recording.record(session, root, rrd=False)
        for k in range(3 + 5 * i):  # the later sessions are bigger
            session.set_time(0.5 * k)
        recording.stop_recording(folder)
        folders.append(folder)
        time.sleep(0.01)  # distinct start times
    return root, folders  # oldest first (names within one second are not in time order)


def test_older_than_removes_exactly_the_sessions_started_before(sessions):
    root, folders = sessions
    first, second = _started(folders[0]), _started(folders[1])
    now = second + 100.0
    age = now - (first + second) / 2  # between the ages of the first two: only the first goes
    result = recording.prune(root, older_than=age, now=now)
    assert [e.info.path for e in result.removed] == [folders[0]]
    assert [e.info.path for e in result.kept] == folders[1:]
    assert sorted(root.iterdir()) == sorted(folders[1:])


def test_keep_size_removes_the_oldest_until_the_rest_fits(sessions):
    root, folders = sessions
    keep = _size(folders[1]) + _size(folders[2])  # exactly the two newest fit
    result = recording.prune(root, keep_size=keep)
    assert [e.info.path for e in result.removed] == [folders[0]]
    assert result.removed[0].size == _size(folders[0]) or not folders[0].exists()
    assert sorted(root.iterdir()) == sorted(folders[1:])
    result = recording.prune(root, keep_size=keep - 1)  # one byte less: the older one goes too
    assert [e.info.path for e in result.removed] == [folders[1]]
    assert sorted(root.iterdir()) == folders[2:]


def test_dry_run_removes_nothing(sessions):
    root, folders = sessions
    result = recording.prune(root, keep_size=0, dry_run=True)
    assert [e.info.path for e in result.removed] == folders
    assert sorted(root.iterdir()) == sorted(folders)


def test_the_session_being_recorded_is_never_removed(sessions, session):
    root, folders = sessions
    live = recording.record(session, root, rrd=False)
    session.set_time(1.0)
    assert recording.is_recording(live) and not recording.is_recording(folders[0])
    result = recording.prune(root, keep_size=0, older_than=0.0, now=time.time() + 3600)
    assert [e.info.path for e in result.removed] == folders
    assert [(e.info.path, e.reason) for e in result.kept] == [(live, "being recorded")]
    assert live.is_dir()
    recording.stop_recording(live)
    assert not recording.is_recording(live)
    assert [e.info.path for e in recording.prune(root, keep_size=0).removed] == [live]


def test_a_folder_without_an_event_log_is_not_being_recorded(tmp_path):
    (tmp_path / "empty").mkdir()
    assert not recording.is_recording(tmp_path / "empty")
    assert not recording.is_recording(tmp_path / "no-such-folder")


def test_an_unreadable_folder_is_listed_and_left_alone(sessions, capsys):
    root, folders = sessions
    broken = root / "20000101T000000Z-deadbeef"
    broken.mkdir()
    (broken / "events.jsonl").write_text("this is not a session\n")
    assert cli.main(["sessions", "--sessions-dir", str(root), "--prune", "--keep-size", "0"]) == 0
    out = capsys.readouterr().out
    assert broken.is_dir() and (broken / "events.jsonl").read_text() == "this is not a session\n"
    assert f"left alone {broken.name}" in out and "unreadable" in out
    for folder in folders:
        assert f"removed {folder.name}" in out and not folder.exists()
    assert "removed 3 sessions" in out and "kept 1" in out


def test_cli_prune_reports_what_it_kept_and_defaults_to_30_days(sessions, capsys):
    root, folders = sessions
    assert cli.main(["sessions", "--sessions-dir", str(root), "--prune"]) == 0
    out = capsys.readouterr().out
    for folder in folders:  # all started seconds ago: nothing is older than 30 days
        assert f"kept {folder.name}" in out and folder.is_dir()
    assert "removed 0 sessions" in out and "kept 3" in out


@pytest.mark.parametrize(
    "args, message",
    [
        (["--prune", "--keep-size", "lots"], "size 'lots' is not understood"),
        (["--prune", "--older-than", "30"], "age '30' is not understood"),
        (["--keep-size", "2GB"], "go with --prune"),
    ],
)
def test_cli_prune_refuses_bad_arguments(sessions, capsys, args, message):
    root, _ = sessions
    assert cli.main(["sessions", "--sessions-dir", str(root), *args]) == 2
    assert message in capsys.readouterr().err


def test_sizes_and_ages_are_parsed_by_hand_computed_values():
    assert parse_size("2GB") == 2_000_000_000
    assert parse_size("500MiB") == 500 * 1024 * 1024
    assert parse_size("1.5k") == 1500 and parse_size("4096") == 4096
    assert parse_age("30d") == 30 * 24 * 3600
    assert parse_age("2w") == 14 * 24 * 3600 and parse_age("90min") == 5400.0
    with pytest.raises(ValueError, match="like 2GB"):
        parse_size("-1GB")


def test_serve_max_sessions_size_prunes_the_oldest_as_sessions_start(sessions, capsys, session):
    root, folders = sessions
    keep = _size(folders[2]) + 1  # room for the newest closed session (and the new, empty one)
    hook = recording_hook(str(root), max_size=keep)
    opened = hook(session)
    out = capsys.readouterr().out
    try:
        assert not folders[0].exists() and not folders[1].exists() and folders[2].is_dir()
        assert opened.folder.is_dir() and recording.is_recording(opened.folder)
        assert f"removed session {folders[0].name}" in out
        assert f"removed session {folders[1].name}" in out
        second = hook(Session())  # the first one is being recorded: it stays
        assert opened.folder.is_dir() and second.folder.is_dir()
        second.close()
    finally:
        opened.close()
    assert os.path.isdir(opened.folder)
