"""Bad input to replay and the session list: clear ValueErrors naming the line or path."""

from __future__ import annotations

import json
import re
import shutil
from pathlib import Path

import pytest

from workbench import cli, recording
from workbench.io import save_dataset
from workbench.session import Session
from workbench.tasks.dust import generate_dataset


@pytest.fixture(scope="module")
def original(tmp_path_factory):
    """A recorded session (folder) and its dataset, recorded once; tests copy it."""
    root = tmp_path_factory.mktemp("orig")
    dataset = save_dataset(root / "dust.npz", generate_dataset(6, seed=7))
    session = Session(dataset=dataset)
    folder = recording.record(session, root / "sessions")
    session.move_frame("dust_1", x=0.5, y=0.0)
    session.set_observed("dust_2", False)
    session.set_time(2.0)
    recording.stop_recording(folder)
    return folder, dataset


@pytest.fixture
def copy(original, tmp_path):
    """A fresh copy of the recorded session and its dataset: (sessions_dir, folder, dataset)."""
    folder, dataset = original
    data = tmp_path / "data"
    data.mkdir()
    new_dataset = Path(shutil.copy2(dataset, data / dataset.name))
    shutil.copy2(dataset.with_suffix(".json"), data / dataset.with_suffix(".json").name)
    sessions_dir = tmp_path / "sessions"
    target = Path(shutil.copytree(folder, sessions_dir / folder.name))
    lines = (target / "events.jsonl").read_text().splitlines()
    header = json.loads(lines[0])
    header["dataset"]["path"] = str(new_dataset)
    lines[0] = json.dumps(header)
    (target / "events.jsonl").write_text("\n".join(lines) + "\n")
    return sessions_dir, target, new_dataset


def _edit(folder: Path, fn) -> None:
    path = folder / "events.jsonl"
    lines = path.read_text().splitlines()
    path.write_text("\n".join(fn(lines)) + "\n")


def test_the_copy_replays(copy):
    sessions_dir, folder, _ = copy
    session = recording.replay(folder.name, sessions_dir=sessions_dir)
    assert session.observed["dust_2"] is False and session.time == 2.0


def test_corrupt_line_is_named(copy):
    _, folder, _ = copy
    _edit(folder, lambda lines: [*lines[:2], '{"seq": 1, "time": 1.0, "na', *lines[3:]])
    with pytest.raises(ValueError, match=r"events.jsonl line 3 is corrupt"):
        recording.replay(folder)
    with pytest.raises(ValueError, match="line 3 is corrupt"):
        recording.read_events(folder)


def test_torn_last_line_is_tolerated_and_reported(copy):
    _, folder, _ = copy
    path = folder / "events.jsonl"
    lines = path.read_text().splitlines()[:-1]  # drop the footer: a killed session
    path.write_text("\n".join(lines) + '\n{"seq": 3, "time": 17')
    log = recording.read_events(folder)
    assert log.torn_line == len(lines) + 1 and not log.complete and len(log.events) == 3
    (info,) = recording.list_sessions(folder.parent)
    assert info.torn_line == len(lines) + 1 and not info.complete
    assert len(recording.replay(folder).events) == 3


def test_empty_or_headerless_file(copy):
    _, folder, _ = copy
    (folder / "events.jsonl").write_text("")
    with pytest.raises(ValueError, match="empty"):
        recording.read_events(folder)
    (folder / "events.jsonl").write_text('{"seq": 0, "time": 1, "name": "reset", "args": {}}\n')
    with pytest.raises(ValueError, match="line 1 is not a tpgmm-workbench-session header"):
        recording.read_events(folder)


def test_unknown_event_name_is_named_with_its_line(copy):
    _, folder, _ = copy
    _edit(folder, lambda lines: [lines[0], lines[1].replace("move_frame", "teleport"), *lines[2:]])
    with pytest.raises(ValueError, match=r"line 2: unknown event name 'teleport'"):
        recording.replay(folder)


def test_out_of_order_seq_is_refused(copy):
    _, folder, _ = copy
    _edit(folder, lambda lines: [lines[0], lines[2], lines[1], *lines[3:]])
    with pytest.raises(ValueError, match=r"line 3: seq 0 does not follow 1"):
        recording.read_events(folder)


def test_event_refused_on_replay_names_its_line(copy):
    _, folder, _ = copy

    def off_table(lines):
        event = json.loads(lines[1])
        event["args"]["x"] = 99.0
        return [lines[0], json.dumps(event), *lines[2:]]

    _edit(folder, off_table)
    with pytest.raises(ValueError, match=r"line 2: event #0 move_frame was refused on replay"):
        recording.replay(folder)


def test_missing_dataset(copy):
    _, folder, dataset = copy
    dataset.unlink()
    with pytest.raises(ValueError, match=r"dataset .*dust.npz is missing"):
        recording.replay(folder)


def test_changed_dataset(copy):
    _, folder, dataset = copy
    save_dataset(dataset, generate_dataset(6, seed=8))
    with pytest.raises(ValueError, match="changed since the session was recorded"):
        recording.replay(folder)


def test_session_path_outside_the_sessions_directory(copy, tmp_path):
    sessions_dir, folder, _ = copy
    elsewhere = Path(shutil.copytree(folder, tmp_path / "elsewhere" / folder.name))
    with pytest.raises(ValueError, match="outside the sessions directory"):
        recording.replay(elsewhere, sessions_dir=sessions_dir)
    with pytest.raises(ValueError, match="outside the sessions directory"):
        recording.replay(f"../elsewhere/{folder.name}", sessions_dir=sessions_dir)
    with pytest.raises(ValueError, match="does not exist"):
        recording.replay("nope", sessions_dir=sessions_dir)


def test_rrd_output_never_replaces_the_events_or_an_existing_file(copy):
    _, folder, _ = copy
    events = (folder / "events.jsonl").read_bytes()
    with pytest.raises(ValueError, match="must be a new .rrd file"):
        recording.replay(folder, rrd=folder / "events.jsonl", overwrite=True)
    with pytest.raises(ValueError, match="exists; pass --overwrite"):
        recording.replay(folder, rrd=folder / "session.rrd")
    assert (folder / "events.jsonl").read_bytes() == events
    recording.replay(folder, rrd=folder / "session.rrd", overwrite=True)
    assert (folder / "events.jsonl").read_bytes() == events


def test_until_an_unknown_seq(copy):
    _, folder, _ = copy
    with pytest.raises(ValueError, match=r"--until 99: no event with that seq .*\(seqs: 0\.\.2\)"):
        recording.replay(folder, until=99)


def test_cli_prints_the_error_and_exits_2(copy, capsys):
    sessions_dir, folder, dataset = copy
    dataset.unlink()
    code = cli.main(["replay", folder.name, "--sessions-dir", str(sessions_dir)])
    assert code == 2
    assert "workbench replay: error:" in capsys.readouterr().err
    assert cli.main(["sessions", "--sessions-dir", str(sessions_dir / "missing")]) == 2


def test_sessions_lists_an_unreadable_session_without_failing(copy, capsys):
    sessions_dir, folder, _ = copy
    (folder / "events.jsonl").write_text("not json\n")
    (info,) = recording.list_sessions(sessions_dir)
    assert info.error is not None and "line 1 is corrupt" in info.error
    assert cli.main(["sessions", "--sessions-dir", str(sessions_dir)]) == 0
    assert "unreadable" in capsys.readouterr().out


def test_cli_rrd_without_a_value_regenerates_replay_rrd(copy, capsys):
    sessions_dir, folder, _ = copy
    for _ in range(2):  # the default output is regenerated, never session.rrd
        assert cli.main(["replay", folder.name, "--sessions-dir", str(sessions_dir), "--rrd"]) == 0
        assert f"wrote {folder / 'replay.rrd'}" in capsys.readouterr().out
    assert (folder / "session.rrd").stat().st_size > 0


def test_cli_spawn_without_a_display(copy, capsys, monkeypatch):
    sessions_dir, folder, _ = copy
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    code = cli.main(["replay", folder.name, "--sessions-dir", str(sessions_dir), "--spawn"])
    assert code == 2 and "--spawn needs a display" in capsys.readouterr().err


def _set(folder: Path, number: int, key: str, value) -> None:
    """Hand-edit line ``number`` (1-based) of events.jsonl: ``obj[key] = value``."""

    def edit(lines):
        obj = json.loads(lines[number - 1])
        obj[key] = value
        return [*lines[: number - 1], json.dumps(obj), *lines[number:]]

    _edit(folder, edit)


@pytest.mark.parametrize("value", ["noon", None, True, [1.0]])
def test_an_event_time_that_is_not_a_number_is_named_with_its_line(copy, capsys, value):
    sessions_dir, folder, _ = copy
    _set(folder, 3, "time", value)
    message = rf"events.jsonl line 3: the event's 'time' must be a finite number .*got {value!r}"
    with pytest.raises(ValueError, match=message.replace("[", r"\[")):
        recording.read_events(folder)
    with pytest.raises(ValueError, match="line 3: the event's 'time'"):
        recording.replay(folder)
    (info,) = recording.list_sessions(sessions_dir)
    assert info.error is not None and "line 3: the event's 'time'" in info.error
    assert cli.main(["sessions", "--sessions-dir", str(sessions_dir)]) == 0
    assert "unreadable" in capsys.readouterr().out


def test_non_finite_times_in_the_header_and_footer_are_named(copy):
    _, folder, _ = copy
    original = (folder / "events.jsonl").read_text()
    _set(folder, 1, "started", "yesterday")
    with pytest.raises(ValueError, match=r"line 1: the header's 'started' must be a finite number"):
        recording.read_events(folder)
    n = len(original.splitlines())
    (folder / "events.jsonl").write_text(original)
    _set(folder, n, "closed", "later")
    with pytest.raises(ValueError, match=rf"line {n}: the footer's 'closed' must be a finite number"):
        recording.read_events(folder)
    # json.loads accepts the non-standard NaN/Infinity tokens: they are refused too
    lines = original.splitlines()
    lines[1], n_subs = re.subn(r'"time": ?[0-9.e+]+', '"time": NaN', lines[1])
    assert n_subs == 1
    (folder / "events.jsonl").write_text("\n".join(lines) + "\n")
    with pytest.raises(ValueError, match=r"line 2: the event's 'time' must be a finite number"):
        recording.read_events(folder)


def test_one_bad_folder_does_not_hide_the_other_sessions(copy, capsys):
    sessions_dir, folder, _ = copy
    bad = [Path(shutil.copytree(folder, sessions_dir / f"{folder.name}-{i}")) for i in range(3)]
    _set(bad[0], 2, "time", "noon")
    _set(bad[1], 1, "dataset", "not an object")
    _set(bad[2], 1, "started", 1e300)  # a finite number, but no date
    infos = {info.path: info for info in recording.list_sessions(sessions_dir)}
    assert infos[folder].error is None and infos[folder].complete
    assert "line 2: the event's 'time'" in infos[bad[0]].error
    assert "line 1: 'dataset' must be an object" in infos[bad[1]].error
    assert str(bad[2] / "events.jsonl") in infos[bad[2]].error
    assert cli.main(["sessions", "--sessions-dir", str(sessions_dir)]) == 0
    out = capsys.readouterr().out.splitlines()
    good_row = next(line for line in out if line.startswith(folder.name + " "))
    assert good_row.rstrip().endswith("yes")
    for path in bad:
        row = next(line for line in out if line.startswith(path.name + " "))
        assert "unreadable: " in row and str(path / "events.jsonl") in row
