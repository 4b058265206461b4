"""A long drag recorded live: its per-event rows go to rerun as columns
(workbench.recording.rerun_columns), and the rrd must hold exactly what logging them one by one
did: every event's log line, the dragged frame's pose at every event, the compact trajectory at
every event and the full outputs after them at the drag's end."""

from __future__ import annotations

import math

import numpy as np
from test_recording import _yaw, last_per_event, rows

from workbench import recording
from workbench.recording.rerun_columns import MAX_ROWS
from workbench.recording.rerun_log import STREAM_TRAJECTORY_STEPS
from workbench.session import Session


def test_every_event_of_a_long_drag_is_in_the_rrd_at_its_own_event(tmp_path):
    session = Session()
    folder = recording.record(session, tmp_path / "sessions")
    n = 2 * MAX_ROWS + 7  # sent when full (twice) and at the drag's end
    poses, compact = [], []
    for i in range(n):
        session.move_frame("dust_1", x=0.4 + 0.01 * i, y=0.2 - 0.005 * i, yaw=0.3 + 0.02 * i)
        poses.append(session.poses["dust_1"])
        mean = session.reproduction.mean
        steps = np.unique(np.linspace(0, len(mean) - 1, STREAM_TRAJECTORY_STEPS).astype(int))
        compact.append(session.task.position(mean[steps]))
    session.set_observed("dust_2", False)  # not streamed: ends the drag
    recording.stop_recording(folder)
    rrd = folder / "session.rrd"

    seq, _, text = rows(rrd, "/events", "TextLog:text")
    assert list(seq) == [-1, *range(n + 1)]
    assert text[1][0] == "#0 move_frame: dust_1 moved to (0.40, 0.20), yaw 17 deg"
    assert text[n][0].startswith(f"#{n - 1} move_frame: dust_1 moved to ({0.4 + 0.01 * (n - 1):.2f}, ")

    seq, _, translation = rows(rrd, "/world/frames/dust_1", "Transform3D:translation")
    _, _, quaternion = rows(rrd, "/world/frames/dust_1", "Transform3D:quaternion")
    moved = seq >= 0
    assert list(seq[moved]) == list(range(n))
    for k, (x, y, yaw) in enumerate(poses):
        (xyz,), (wxyz,) = np.array(translation)[moved][k], np.array(quaternion)[moved][k]
        np.testing.assert_allclose(xyz[:2], [x, y], atol=1e-6)
        assert math.isclose(_yaw(wxyz), yaw, abs_tol=1e-6)

    gmr = rows(rrd, "/world/gmr", "LineStrips3D:strips")
    by_event: dict[int, list] = {}
    for k, strips in zip(gmr[0], gmr[2], strict=True):
        by_event.setdefault(int(k), []).append(np.array(strips[0]))
    for k in range(n):
        np.testing.assert_allclose(by_event[k][0], compact[k], atol=1e-5)
    # the drag's last event holds its full trajectory after the compact one (latest-at: full)
    last = last_per_event(rrd, "/world/gmr", "LineStrips3D:strips")
    assert len(last[n - 1][0]) == len(session.t)
    assert [len(s) for s in by_event[n - 1]] == [STREAM_TRAJECTORY_STEPS, len(session.t)]


def test_wall_time_of_column_rows_is_the_events_time(tmp_path):
    """The rows sent as columns carry the event's wall time, as a logged row does."""
    from rerun.chunk import RrdReader

    session = Session()
    folder = recording.record(session, tmp_path / "sessions")
    for i in range(5):
        session.move_frame("dust_2", x=0.5 + 0.01 * i, y=-0.2, yaw=0.1)
    recording.stop_recording(folder)
    wanted = {e.seq: e.time for e in session.events}
    reader = RrdReader(folder / "session.rrd")
    seen = {}
    for chunk in reader.stream(store=reader.recordings()[0]).to_chunks():
        if chunk.entity_path != "/world/frames/dust_2" or chunk.is_static:
            continue
        batch = chunk.to_record_batch()
        if "wall_time" not in batch.schema.names:
            continue
        stamps = batch.column("wall_time").to_numpy().astype("int64") / 1e9  # ns since the epoch
        seen.update(zip(batch.column("event").to_pylist(), stamps, strict=True))
    assert sorted(k for k in seen if k >= 0) == list(range(5))
    for k in range(5):
        assert abs(seen[k] - wanted[k]) < 1e-3
