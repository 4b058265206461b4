"""Recording a real Session to events.jsonl + session.rrd, reading the .rrd back with rerun's own
reader, replaying it, listing sessions, concurrent sessions, and the CLI."""

from __future__ import annotations

import json
import math
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from _two_frames import two_frame_demos
from rerun.chunk import RrdReader

from workbench import cli, recording
from workbench.io import save_dataset
from workbench.session import MODEL_CACHE, Session
from workbench.tasks.demoset import DemoSet
from workbench.tasks.dust import TASK, generate_dataset
from workbench.tasks.planar import with_task


def script(session: Session) -> list[dict]:
    """A user's session; returns the state after each event (poses, observed, settings, the
    reproduction and the gate)."""
    states = []

    def snap():
        states.append({
            "poses": session.poses, "settings": session.settings,
            "observed": session.observed, "rep": session.reproduction,
            "gate": np.array(session.confidence_gate), "time": session.time,
        })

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


FULL_SEQS = [-1, 5, 7, 9, 10, 11, 12]
"""Where the live recording of :func:`script` holds the full outputs (the recorder's full interval
set to infinity): the start, the last event of each drag that changed the outputs (5: the last
move, before the set_time; 9: the threshold after the window; 11: the pan's move) and every other
event (7 and 12 set_observed, 10 refit); the set_time events change no output."""


def chunks(path: Path):
    reader = RrdReader(path)
    return reader.stream(store=reader.recordings()[0]).to_chunks()


def rows(path: Path, entity: str, component: str = "Scalars:scalars"):
    """(event seq (N,), time s (N,) or None, values list) of one entity's temporal rows, in the
    order they were logged within each event."""
    seq, time, values, order = [], [], [], []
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
        row_ids = batch.column("rerun.controls.RowId").to_pylist()  # time-ordered ids
        order.append([r for r, k in zip(row_ids, keep, strict=True) if k])
        if "time" in names:
            time.append(batch.column("time").to_numpy().astype("int64")[keep] / 1e9)
        values.extend(v for v in batch.column(col).to_pylist() if v is not None)
    if not seq:
        return np.zeros(0, int), None, []
    row_ids = [o for part in order for o in part]
    rank = np.argsort(np.argsort(np.array(row_ids, dtype=object)))
    index = np.lexsort((rank, np.concatenate(seq)))
    seq = np.concatenate(seq)[index]
    time = np.concatenate(time)[index] if time else None
    return seq, time, [values[i] for i in index]


def last_per_event(path: Path, entity: str, component: str) -> dict[int, object]:
    """{event seq: the value logged last at that event} (latest-at on the event timeline)."""
    seq, _, values = rows(path, entity, component)
    return {int(k): v for k, v in zip(seq, values, strict=True)}


def latest_at(values: dict[int, object], seq: int):
    """What the viewer shows at event ``seq``: the last value logged at or before it."""
    return values[max(k for k in values if k <= seq)]


@pytest.fixture(scope="module")
def dataset(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("data") / "dust.npz"
    return save_dataset(path, generate_dataset(6, seed=3))


@pytest.fixture(scope="module")
def live(dataset, tmp_path_factory):
    """A recorded scripted session: (session, folder, states)."""
    sessions_dir = tmp_path_factory.mktemp("sessions")
    session = Session(dataset=dataset)
    folder = recording.record(session, sessions_dir, full_interval=math.inf)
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
    assert header["settings"]["n_components"] == TASK.default_n_components
    assert header["initial_state"]["observed"] == {n: True for n in session.frame_names}
    assert footer["kind"] == "footer" and footer["n_events"] == len(session.events)
    assert [(e["seq"], e["time"], e["name"], e["args"]) for e in events] == [
        (e.seq, e.time, e.name, e.args) for e in session.events
    ]
    assert folder.parent.name != folder.name and folder.name.endswith(header["session_id"])


def test_rrd_holds_the_scene_the_plots_and_the_blueprint(live):
    session, folder, _ = live
    rrd = folder / "session.rrd"
    reader = RrdReader(rrd)
    assert reader.blueprints(), "the default blueprint is in the file"
    reader.store()  # a cleanly closed recording has its footer/manifest
    entities = {c.entity_path for c in chunks(rrd)}
    expected = {
        "/world/table", "/world/demos", "/world/gmr", "/world/gmr/ticks", "/world/tube",
        "/world/tool", "/world/tool/part_0", "/world/cursor", "/plots/importance/curves",
        "/plots/importance/axes", "/plots/precision/curve", "/plots/precision/threshold",
        "/plots/precision/gated", "/plots/precision/axes", "/cursor/importance",
        "/cursor/log10_precision", "/state/observed", "/events", "/model",
        "/world/frames/robot/shape", "/world/frames/dust_pan/shape", "/world/frames/dust_1/shape",
        "/world/frames/dust_1/outline", "/world/frames/dust_2/label",
    }
    assert expected <= entities, sorted(expected - entities)


def test_every_event_has_a_log_line_saying_what_it_changed(live):
    session, folder, _ = live
    seq, _, values = rows(folder / "session.rrd", "/events", "TextLog:text")
    assert list(seq) == [-1] + [e.seq for e in session.events]
    text = [v[0] for v in values]
    assert text[0].startswith("recording started")
    # dust_1 starts at yaw 0.4 rad = 22.9 deg; the script moves it to (0.45, 0.20), then (0.47, 0.19)
    assert text[1] == "#0 move_frame: dust_1 moved to (0.45, 0.20), yaw 23 deg"
    assert text[2] == "#1 move_frame: dust_1 moved to (0.47, 0.19), yaw 23 deg"
    assert text[7] == "#6 set_time: time slider at 3.00 s"
    assert text[8].startswith("#7 set_observed: dust_2 not observed")
    assert text[9].startswith("#8 set_observation_window: dust_pan observed from 2.00 s to 8.00 s")
    assert text[12].startswith("#11 move_frame: dust_pan moved to (0.45, -0.38), yaw 172 deg")
    assert text[13].startswith("#12 set_observed: dust_2 observed")


def test_live_rrd_holds_the_full_outputs_at_each_drag_end_and_every_other_event(live):
    session, folder, _ = live
    rrd = folder / "session.rrd"
    for entity, component in (("/world/tube", "Ellipsoids3D:centers"),
                              ("/plots/importance/curves", "LineStrips2D:strips"),
                              ("/plots/precision/curve", "LineStrips2D:strips")):
        seq, _, _ = rows(rrd, entity, component)
        assert sorted(set(seq)) == FULL_SEQS, entity
    # the trajectory goes at every event that changed it, compact (25 points) inside a drag
    trajectory = rows(rrd, "/world/gmr", "LineStrips3D:strips")
    changed = [k for k in range(len(session.events)) if session.events[k].name != "set_time"]
    assert sorted(set(trajectory[0])) == [-1] + changed
    sizes = {int(k): len(v[0]) for k, v in zip(trajectory[0], trajectory[2], strict=True)}
    assert sizes[0] == 25 and sizes[5] == len(session.t) and sizes[7] == len(session.t)


def _yaw(quaternion) -> float:
    x, y, z, w = quaternion
    assert abs(x) < 1e-6 and abs(y) < 1e-6  # a rotation about z only
    return 2.0 * math.atan2(z, w)


def _wrapped(angle: np.ndarray) -> np.ndarray:
    return (np.asarray(angle) + np.pi) % (2 * np.pi) - np.pi


def check_values_at(rrd: Path, states: list[dict], seqs: list[int], session: Session) -> None:
    """The recording's trajectory, tube, broom playback, curves and frames at events ``seqs``
    equal the session's state after those events (``states``), computed here from the
    reproduction directly."""
    tube = last_per_event(rrd, "/world/tube", "Ellipsoids3D:centers")
    half = last_per_event(rrd, "/world/tube", "Ellipsoids3D:half_sizes")
    gmr = last_per_event(rrd, "/world/gmr", "LineStrips3D:strips")
    curves = last_per_event(rrd, "/plots/importance/curves", "LineStrips2D:strips")
    gated = last_per_event(rrd, "/plots/precision/gated", "LineStrips2D:strips")
    broom_seq, broom_t, broom_xyz = rows(rrd, "/world/tool", "Transform3D:translation")
    _, _, broom_q = rows(rrd, "/world/tool", "Transform3D:quaternion")
    for seq in seqs:
        rep = states[seq]["rep"]
        mean, cov = np.asarray(rep.mean), np.asarray(rep.covariance)
        step = len(rep.t) // recording.TUBE_ELLIPSOIDS
        np.testing.assert_allclose(tube[seq], mean[::step, :3], atol=1e-6)
        axes = np.sort(np.sqrt(np.linalg.eigvalsh(cov[::step, :3, :3])), axis=1)
        np.testing.assert_allclose(np.sort(half[seq], axis=1), axes, rtol=1e-4, atol=1e-7)
        np.testing.assert_allclose(gmr[seq][0], mean[:, :3], atol=1e-6)
        # importance curves: x = time (s), y = -importance * 5 (half the 10 s span, y down)
        for j, strip in enumerate(curves[seq]):
            np.testing.assert_allclose(np.array(strip)[:, 0], rep.t, atol=1e-5)
            np.testing.assert_allclose(np.array(strip)[:, 1], -5.0 * rep.importance[:, j],
                                       atol=1e-5)
        # the gate: one span per run of gated steps, from its first to its last step
        gate = states[seq]["gate"]
        logged = [(s[0][0], s[1][0]) for s in gated.get(seq, [])]
        expected = [(rep.t[i], rep.t[j]) for i, j in _runs(gate)]
        np.testing.assert_allclose(np.reshape(logged, (-1, 2)), np.reshape(expected, (-1, 2)),
                                   atol=1e-5)
        # the broom playback of this event, along the reproduction's time axis
        mine = broom_seq == seq
        np.testing.assert_allclose(broom_t[mine], rep.t, atol=1e-6)
        np.testing.assert_allclose(np.array(broom_xyz)[mine][:, 0], mean[:, :3], atol=1e-6)
        yaws = np.array([_yaw(q[0]) for q, m in zip(broom_q, mine, strict=True) if m])
        np.testing.assert_allclose(_wrapped(yaws - mean[:, 3]), 0.0, atol=1e-5)
    # frames: their transform at every event, and the observed flags
    for name in session.frame_names:
        moves = last_per_event(rrd, f"/world/frames/{name}", "Transform3D:translation")
        turns = last_per_event(rrd, f"/world/frames/{name}", "Transform3D:quaternion")
        for seq, state in enumerate(states):
            x, y, yaw = state["poses"][name]
            np.testing.assert_allclose(latest_at(moves, seq), [[x, y, 0.0]], atol=1e-6)
            turned = _yaw(latest_at(turns, seq)[0]) - yaw
            assert _wrapped(turned) == pytest.approx(0.0, abs=1e-6)
    observed = last_per_event(rrd, "/state/observed", "Scalars:scalars")
    labels = last_per_event(rrd, "/world/frames/dust_2/label", "Points3D:labels")
    for seq, state in enumerate(states):
        flags = [float(state["observed"][n]) for n in session.frame_names]
        assert list(latest_at(observed, seq)) == flags
        hidden = not state["observed"]["dust_2"]
        assert latest_at(labels, seq) == ["dust_2 (hidden)" if hidden else "dust_2"]


def _runs(flags: np.ndarray) -> list[tuple[int, int]]:
    """(first, last) index of each run of true flags, by a plain loop."""
    out, start = [], None
    for i, flag in enumerate(list(flags) + [False]):
        if flag and start is None:
            start = i
        elif not flag and start is not None:
            out.append((start, i - 1))
            start = None
    return out


def test_live_rrd_values_at_the_full_events(live):
    session, folder, states = live
    check_values_at(folder / "session.rrd", states, [s for s in FULL_SEQS if s >= 0], session)
    # the time slider after the last event (t = 7.5 s): the tool there and the values there
    rep = session.reproduction
    n = int(np.searchsorted(rep.t, session.time))
    cursor = last_per_event(folder / "session.rrd", "/world/cursor", "Points3D:positions")
    np.testing.assert_allclose(latest_at(cursor, len(states) - 1), [rep.mean[n, :3]], atol=1e-6)
    importance = last_per_event(folder / "session.rrd", "/cursor/importance", "Scalars:scalars")
    np.testing.assert_array_equal(latest_at(importance, len(states) - 1), rep.importance[n])


def test_model_text_is_logged_at_the_start_and_after_the_refit(live):
    session, folder, _ = live
    seq, _, values = rows(folder / "session.rrd", "/model", "TextDocument:text")
    refit = next(e.seq for e in session.events if e.name == "refit")
    assert list(seq) == [-1, refit]
    assert "`n_components` = 4" in values[-1][0] and "## Priors" in values[-1][0]
    assert str(np.round(session.model.priors_[0], 4))[:5] in values[-1][0]


def test_replay_reproduces_the_live_outputs(live, tmp_path):
    session, folder, states = live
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
    # the regenerated recording holds every event at full detail, and the same log lines
    seq, _, _ = rows(out, "/world/tube", "Ellipsoids3D:centers")
    changed = [e.seq for e in session.events if e.name != "set_time"]  # set_time changes none
    assert sorted(set(seq)) == [-1] + changed
    check_values_at(out, states, changed, session)
    assert rows(out, "/events", "TextLog:text")[2] == rows(
        folder / "session.rrd", "/events", "TextLog:text"
    )[2]


def test_replay_until_stops_after_that_event(live):
    session, folder, states = live
    refit = next(e.seq for e in session.events if e.name == "refit")
    again = recording.replay(folder, until=refit - 1)
    assert len(again.events) == refit
    assert again.settings == states[refit - 1]["settings"]
    assert again.settings["n_components"] == TASK.default_n_components
    assert again.poses == states[refit - 1]["poses"]


def test_list_sessions_reports_a_clean_session(live, dataset):
    session, folder, _ = live
    (info,) = recording.list_sessions(folder.parent)
    assert info.path == folder and info.complete and info.torn_line is None
    assert info.n_events == len(session.events)
    assert info.dataset == str(dataset.resolve())
    assert 0.0 <= info.duration < 120.0
    assert info.start.tzinfo is not None


def test_list_sessions_orders_by_recorded_start_not_by_folder_name(tmp_path):
    first = recording.record(Session(), tmp_path, rrd=False)
    time.sleep(0.01)  # distinct start times (the header keeps sub-second ones)
    second = recording.record(Session(), tmp_path, rrd=False)
    for session_folder in (first, second):
        recording.stop_recording(session_folder)
    early, late = tmp_path / "b-early", tmp_path / "a-late"  # names sort the other way round
    first.rename(early)
    second.rename(late)
    (tmp_path / "z-broken").mkdir()
    (tmp_path / "z-broken" / "events.jsonl").write_text("not json\n")
    infos = recording.list_sessions(tmp_path)
    assert [i.path.name for i in infos] == ["b-early", "a-late", "z-broken"]
    assert infos[-1].error is not None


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
        seq, _, _ = rows(folder / "session.rrd", "/events", "TextLog:text")
        assert list(seq) == list(range(-1, 15))
    assert sorted(i.path for i in recording.list_sessions(tmp_path)) == sorted(folders)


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


@pytest.mark.filterwarnings("ignore:RRD file has no footer")
def test_a_drag_logs_every_event_and_its_full_outputs_when_it_stops(dataset, tmp_path):
    """The live recorder as `workbench serve` runs it (threaded, full outputs at most once a
    second): a drag of 30 back-to-back moves, then the user lets go."""
    session = Session(dataset=dataset)
    folder = recording.record(session, tmp_path)
    recorder = recording.recorder_for(folder)
    for i in range(30):
        session.move_frame("dust_1", x=0.45 + 0.005 * i, y=0.2)
    last = session.events[-1].seq
    # No more events: the background logger settles the drag's full outputs on its own. The
    # test notes when (reading session.rrd while it is written would race the writer), then
    # reads the file only once the recording is closed.
    logger, settled = recorder.logger, threading.Event()
    settle = logger.settle

    def settle_and_note() -> None:
        settle()
        if not logger.pending:
            settled.set()

    logger.settle = settle_and_note
    assert settled.wait(60), "the drag's end never got its full outputs"
    recording.stop_recording(folder)
    assert recording.read_events(folder).footer["n_events"] == 30
    rrd = folder / "session.rrd"
    seq, _, _ = rows(rrd, "/events", "TextLog:text")
    assert list(seq) == [-1] + list(range(30))
    tube_seqs = sorted(set(rows(rrd, "/world/tube", "Ellipsoids3D:centers")[0]))
    assert tube_seqs[-1] == last and len(tube_seqs) < 10  # a few, not one per move
    rep = session.reproduction
    broom = rows(rrd, "/world/tool", "Transform3D:translation")
    np.testing.assert_allclose(np.array(broom[2])[broom[0] == last][:, 0], rep.mean[:, :3],
                               atol=1e-6)


def test_a_task_without_a_table_draws_its_workspace_and_2d_outputs(tmp_path):
    """A planar task inferred from data ([t, x, y], two frames): the workspace rectangle instead
    of the table, the trajectory at the surface height, plain frame glyphs."""
    demoset = with_task(DemoSet(two_frame_demos(seed=2), ("start", "end"), ("x1", "x2"), ("", "")))
    path = save_dataset(tmp_path / "planar.npz", demoset)
    session = Session(dataset=path, n_components=3)
    task = session.task
    assert not task.has_table
    folder = recording.record(session, tmp_path / "sessions", full_interval=math.inf)
    x, y, yaw = session.poses["end"]
    session.move_frame("end", x=x + 0.1, y=y, yaw=yaw)
    recording.stop_recording(folder)
    rrd = folder / "session.rrd"
    entities = {c.entity_path for c in chunks(rrd)}
    assert "/world/workspace" in entities and "/world/table" not in entities
    static = [c for c in chunks(rrd) if c.entity_path == "/world/workspace"]
    (strip,) = static[0].to_record_batch().column("LineStrips3D:strips").to_pylist()[0]
    (x0, x1), (y0, y1) = task.workspace
    h = task.surface_height
    assert np.array(strip) == pytest.approx(np.array(
        [[x0, y0, h], [x1, y0, h], [x1, y1, h], [x0, y1, h], [x0, y0, h]]), abs=1e-6)
    gmr = last_per_event(rrd, "/world/gmr", "LineStrips3D:strips")
    mean = session.reproduction.mean
    expected = np.column_stack([mean[:, 0], mean[:, 1], np.full(len(mean), h)])
    np.testing.assert_allclose(gmr[0][0], expected, atol=1e-6)
    assert "/world/frames/end/axis" in entities and "/world/tool/part_0" in entities


def test_the_rerun_logging_waits_its_turn_and_the_events_do_not(dataset, tmp_path):
    """``wait_turn`` (the server's: until no view is redrawing) is called on the logging thread
    before each batch; while it waits, events.jsonl is still written as the Session goes, and
    session.rrd catches up with every event once it returns."""
    session = Session(dataset=dataset)
    gate, callers = threading.Event(), []

    def wait_turn() -> None:
        callers.append(threading.current_thread().name)
        gate.wait(30.0)

    folder = recording.record(session, tmp_path, wait_turn=wait_turn)
    for k in range(5):
        session.set_time(0.5 + 0.1 * k)
    assert len(recording.read_events(folder).events) == 5  # written while the logger waits
    gate.set()
    recording.stop_recording(folder)
    assert callers and all(name.startswith("rerun-") for name in callers)
    seq, _, _ = rows(folder / "session.rrd", "/events", "TextLog:text")
    assert list(seq) == [-1, *(e.seq for e in session.events)]


def test_the_server_records_with_the_logging_waiting_for_the_redraws(dataset, tmp_path):
    from workbench.commands import serve

    hook = serve.recording_hook(str(tmp_path))
    recorded = hook(Session(dataset=dataset))
    try:
        assert recording.recorder_for(recorded.folder)._wait_turn is serve._between_redraws
    finally:
        recorded.close()


def test_a_wait_turn_that_fails_is_dropped_and_the_recording_goes_on(dataset, tmp_path, caplog):
    session = Session(dataset=dataset)
    calls = []

    def broken() -> None:
        calls.append(1)
        raise RuntimeError("no scheduler")

    folder = recording.record(session, tmp_path, wait_turn=broken)
    for k in range(3):
        session.set_time(0.5 + 0.1 * k)
        recording.wait_recording(folder)
    recording.stop_recording(folder)
    assert calls == [1] and "wait_turn failed" in caplog.text
    seq, _, _ = rows(folder / "session.rrd", "/events", "TextLog:text")
    assert list(seq) == [-1, *(e.seq for e in session.events)]
