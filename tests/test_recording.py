"""Recording a real Session to events.jsonl + session.rrd, reading the .rrd back with rerun's own
reader, replaying it, listing sessions, concurrent sessions, and the CLI."""

from __future__ import annotations

import json
import threading
from pathlib import Path

import numpy as np
import pytest
from rerun.chunk import RrdReader

from workbench import cli, recording
from workbench.io import save_dataset
from workbench.session import MODEL_CACHE, Session
from workbench.tasks.dust import generate_dataset


@pytest.fixture(scope="module")
def dataset(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("data") / "dust.npz"
    return save_dataset(path, generate_dataset(6, seed=3))


def script(session: Session) -> list[dict]:
    """A user's session; returns the state after each event (poses, observed, settings)."""
    states = []

    def snap():
        states.append({"poses": session.poses, "settings": session.settings})

    for i in range(6):
        session.move_frame("dust_1", x=0.45 + 0.02 * i, y=0.2 - 0.01 * i)
        snap()
    session.set_time(3.0)
    snap()
    session.set_observed("dust_2", False)
    snap()
    session.set_observation_window("dust_pan", 2.0, 8.0)
    snap()
    session.set_confidence_threshold(session.confidence_threshold + 2.0)
    snap()
    session.refit(n_components=4)
    snap()
    session.move_frame("dust_pan", yaw=3.0)
    snap()
    session.set_observed("dust_2", True)
    snap()
    session.set_time(7.5)
    snap()
    return states


def chunks(path: Path):
    reader = RrdReader(path)
    return reader.stream(store=reader.recordings()[0]).to_chunks()


def rows(path: Path, entity: str, component: str = "Scalars:scalars"):
    """(event seq (N,), time s (N,) or None, values list) of one entity's temporal rows."""
    seq, time, values = [], [], []
    for chunk in chunks(path):
        if chunk.entity_path != entity or chunk.is_static:
            continue
        batch = chunk.to_record_batch()
        names = batch.schema.names
        col = next((n for n in names if n == component or n.endswith(component)), None)
        if col is None:
            continue
        keep = np.array([v is not None for v in batch.column(col).to_pylist()], dtype=bool)
        seq.append(batch.column("event").to_numpy()[keep])
        if "time" in names:
            time.append(batch.column("time").to_numpy().astype("int64")[keep] / 1e9)
        values.extend(v for v in batch.column(col).to_pylist() if v is not None)
    order = np.argsort(np.concatenate(seq), kind="stable")
    seq = np.concatenate(seq)[order]
    time = np.concatenate(time)[order] if time else None
    return seq, time, [values[i] for i in order]


@pytest.fixture(scope="module")
def live(dataset, tmp_path_factory):
    """A recorded scripted session: (session, folder, states)."""
    sessions_dir = tmp_path_factory.mktemp("sessions")
    session = Session(dataset=dataset)
    folder = recording.record(session, sessions_dir)
    states = script(session)
    recording.stop_recording(folder)
    return session, folder, states


def test_events_jsonl_holds_header_every_event_and_footer(live, dataset):
    session, folder, _ = live
    lines = [json.loads(line) for line in (folder / "events.jsonl").read_text().splitlines()]
    header, events, footer = lines[0], lines[1:-1], lines[-1]
    assert header["kind"] == "header" and header["format_version"] == recording.FORMAT_VERSION
    assert header["dataset"]["path"] == str(dataset.resolve())
    assert header["dataset"]["sha256"] == recording.file_sha256(dataset)
    assert header["settings"]["n_components"] == 6
    assert header["initial_state"]["observed"] == {n: True for n in session.frame_names}
    assert footer["kind"] == "footer" and footer["n_events"] == len(session.events)
    assert [(e["seq"], e["time"], e["name"], e["args"]) for e in events] == [
        (e.seq, e.time, e.name, e.args) for e in session.events
    ]
    assert folder.parent.name != folder.name and folder.name.endswith(header["session_id"])


def test_rrd_holds_the_entities_and_the_session_outputs(live):
    session, folder, _ = live
    rrd = folder / "session.rrd"
    reader = RrdReader(rrd)
    assert reader.blueprints(), "the default blueprint is in the file"
    reader.store()  # a cleanly closed recording has its footer/manifest
    entities = {c.entity_path for c in chunks(rrd)}
    for entity in (
        "/world/demos", "/world/frames", "/world/frames/heading", "/world/gmr",
        "/world/gmr/orientation", "/world/broom", "/world/tube", "/world/cursor", "/plots/importance",
        "/plots/precision/log10", "/plots/precision/threshold", "/plots/confidence_gate",
        "/cursor/importance", "/cursor/log10_precision", "/state/observed", "/events", "/model",
    ):
        assert entity in entities, entity
    last = session.events[-1].seq
    rep = session.reproduction
    # importance per frame over the reproduction's time axis, for the last reproduction logged
    seq, time, values = rows(rrd, "/plots/importance")
    final = seq == seq.max()
    np.testing.assert_array_equal(np.array(values)[final], rep.importance)
    np.testing.assert_allclose(time[final], rep.t, atol=1e-9)
    seq, _, values = rows(rrd, "/plots/precision/log10")
    np.testing.assert_allclose(
        np.concatenate(values)[seq == seq.max()], session.log10_precision, rtol=1e-12
    )
    seq, _, values = rows(rrd, "/plots/confidence_gate")
    np.testing.assert_array_equal(
        np.concatenate(values)[seq == seq.max()], session.confidence_gate.astype(float)
    )
    # the broom at the time slider (t = 7.5 s) after the last event
    n = int(np.searchsorted(rep.t, session.time))
    seq, _, values = rows(rrd, "/cursor/importance")
    assert seq[-1] == last
    np.testing.assert_array_equal(values[-1], rep.importance[n])
    # frame poses as logged after the last move
    seq, _, values = rows(rrd, "/world/frames", "Points3D:positions")
    xy = np.array(values[-1])[:, :2]
    np.testing.assert_allclose(xy, [session.poses[f][:2] for f in session.frame_names], rtol=1e-6)
    # one text-log line per event plus "recording started"
    seq, _, values = rows(rrd, "/events", "TextLog:text")
    assert list(seq) == [-1] + [e.seq for e in session.events]
    assert values[1][0].startswith("#0 move_frame")
    # the model parameters as markdown: logged at the start and after the refit (K = 4)
    seq, _, values = rows(rrd, "/model", "TextDocument:text")
    refit = next(e.seq for e in session.events if e.name == "refit")
    assert list(seq) == [-1, refit]
    assert "`n_components` = 4" in values[-1][0] and "## Priors" in values[-1][0]
    assert str(np.round(session.model.priors_[0], 4))[:5] in values[-1][0]


def test_replay_reproduces_the_live_outputs(live, tmp_path):
    session, folder, _ = live
    out = tmp_path / "replay.rrd"
    MODEL_CACHE.clear()  # the replay refits: fitting is deterministic, not a shared model object
    again = recording.replay(folder, rrd=out)
    assert again.model is not session.model
    a, b = session.reproduction, again.reproduction
    for name in ("t", "mean", "covariance", "weights", "importance", "log_precision"):
        np.testing.assert_allclose(getattr(b, name), getattr(a, name), rtol=0, atol=1e-12)
    np.testing.assert_array_equal(again.confidence_gate, session.confidence_gate)
    assert again.poses == session.poses and again.observed == session.observed
    assert again.windows == session.windows and again.settings == session.settings
    assert again.time == session.time
    assert [(e.name, e.args) for e in again.events] == [(e.name, e.args) for e in session.events]
    # the regenerated recording holds the same series as the live one, event for event
    for entity in ("/plots/importance", "/plots/precision/log10", "/cursor/importance"):
        live_rows, replay_rows = rows(folder / "session.rrd", entity), rows(out, entity)
        np.testing.assert_array_equal(live_rows[0], replay_rows[0])
        np.testing.assert_array_equal(np.array(live_rows[2]), np.array(replay_rows[2]))
    assert rows(out, "/events", "TextLog:text")[2] == rows(
        folder / "session.rrd", "/events", "TextLog:text"
    )[2]


def test_replay_until_stops_after_that_event(live):
    session, folder, states = live
    refit = next(e.seq for e in session.events if e.name == "refit")
    again = recording.replay(folder, until=refit - 1)
    assert len(again.events) == refit
    assert again.settings == states[refit - 1]["settings"] and again.settings["n_components"] == 6
    assert again.poses == states[refit - 1]["poses"]


def test_list_sessions_reports_a_clean_session(live, dataset):
    session, folder, _ = live
    (info,) = recording.list_sessions(folder.parent)
    assert info.path == folder and info.complete and info.torn_line is None
    assert info.n_events == len(session.events)
    assert info.dataset == str(dataset.resolve())
    assert 0.0 <= info.duration < 120.0
    assert info.start.tzinfo is not None


def test_cli_sessions_and_replay(live, tmp_path, capsys):
    session, folder, _ = live
    assert cli.main(["sessions", "--sessions-dir", str(folder.parent)]) == 0
    out = capsys.readouterr().out
    assert folder.name in out and "dust.npz" in out and "yes" in out
    target = tmp_path / "cli.rrd"
    code = cli.main(
        ["replay", folder.name, "--sessions-dir", str(folder.parent), "--rrd", str(target)]
    )
    assert code == 0 and target.is_file()
    assert f"replayed {len(session.events)} of {len(session.events)} events" in capsys.readouterr().out


def test_record_without_rrd_and_recorder_close_is_idempotent(dataset, tmp_path):
    session = Session(dataset=dataset)
    folder = recording.record(session, tmp_path, rrd=False)
    session.set_time(1.0)
    recorder = recording.recorder_for(session)
    assert recorder is not None and recorder.folder == folder
    recorder.close()
    recorder.close()
    session.set_time(2.0)  # after close: not recorded
    assert not (folder / "session.rrd").exists()
    log = recording.read_events(folder)
    assert log.complete and [e["args"] for _, e in log.events] == [{"t": 1.0}]
    assert recording.recorder_for(folder) is None


def test_a_session_recorded_mid_way_replays_from_its_recorded_state(dataset, tmp_path):
    session = Session(dataset=dataset)
    session.move_frame("dust_2", x=0.7, y=0.1, yaw=-2.0)
    session.set_observed("dust_1", False)
    session.set_time(4.0)
    folder = recording.record(session, tmp_path)
    session.move_frame("dust_pan", x=0.5)
    recording.stop_recording(session)
    again = recording.replay(folder)
    assert again.poses == session.poses and again.observed == session.observed
    np.testing.assert_allclose(again.reproduction.mean, session.reproduction.mean, atol=1e-12)


def test_concurrent_sessions_write_separate_folders(dataset, tmp_path):
    sessions = [Session(dataset=dataset) for _ in range(3)]
    folders = [recording.record(s, tmp_path) for s in sessions]
    assert len(set(folders)) == 3
    barrier = threading.Barrier(3)

    def drag(session: Session, frame: str) -> None:
        barrier.wait()
        for i in range(15):
            session.move_frame(frame, x=0.4 + 0.01 * i)

    frames = ("dust_1", "dust_2", "dust_pan")
    threads = [threading.Thread(target=drag, args=pair) for pair in zip(sessions, frames, strict=True)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    for session in sessions:
        recording.stop_recording(session)
    for folder, frame in zip(folders, frames, strict=True):
        log = recording.read_events(folder)
        assert log.complete
        assert [e["seq"] for _, e in log.events] == list(range(15))
        assert {e["args"]["name"] for _, e in log.events} == {frame}
        seq, _, _ = rows(folder / "session.rrd", "/plots/importance")
        assert set(seq) == set(range(-1, 15))
    assert [i.path for i in recording.list_sessions(tmp_path)] == sorted(folders)


def test_loaded_demonstrations_are_hashed_and_checked_on_replay(dataset, tmp_path):
    other = save_dataset(tmp_path / "other.npz", generate_dataset(5, seed=11))
    session = Session(dataset=dataset)
    folder = recording.record(session, tmp_path / "sessions")
    session.load_demonstrations(str(other))
    session.move_frame("dust_1", x=0.5)
    recording.stop_recording(folder)
    line = recording.read_events(folder).events[0]
    assert line[1]["dataset"]["sha256"] == recording.file_sha256(other)
    again = recording.replay(folder)
    assert again.dataset_path == str(other.resolve())
    np.testing.assert_allclose(again.reproduction.mean, session.reproduction.mean, atol=1e-12)
    save_dataset(other, generate_dataset(5, seed=12))
    with pytest.raises(ValueError, match=r"line 2: dataset .*other.npz changed"):
        recording.replay(folder)
