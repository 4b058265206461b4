"""What a recorded drag no longer does, with the files it writes unchanged: ``events.jsonl``'s
lines are the standard library's JSON of each event (one converter pass, one encoder made once),
and the precision plot's axes and threshold line are logged only when they change, so that what
the viewer shows at every event (latest-at) is still the axes and line of that event's values."""

from __future__ import annotations

import enum
import json
import math
from collections import OrderedDict
from pathlib import Path

import numpy as np
import pytest
from test_recording import last_per_event, latest_at, rows

from workbench import recording
from workbench.io import files
from workbench.recording.rerun_plots import PlotBox, axes, value_range
from workbench.session import Session


class Colour(enum.IntEnum):
    RED = 1


VALUES = [
    None, True, False, 0, -3, 2**70, 1.5, -0.0, 1e300, "dust_1", "", "é",
    (1, 2.5, "a"), [1, [2, (3, None)]], {"a": 1, "b": (0.1, 0.2)}, {1: "one", 2.5: "x", None: 0, False: 1},
    OrderedDict(x=1.0), Colour.RED, np.float64(0.25), np.int64(7), np.bool_(True), np.arange(3),
    np.array([[1.5, 2.0]]), Path("a/b.npz"), {"nested": {"deep": [np.float32(0.5), Path("c")]}},
]


@pytest.mark.parametrize("value", VALUES, ids=range(len(VALUES)))
def test_to_json_gives_what_its_general_path_gives(value):
    fast = files.to_json(value)
    general = files._to_json_other(value)
    assert fast == general and type(fast) is type(general)
    assert json.dumps(fast) == json.dumps(general)


@pytest.mark.parametrize("bad", [math.nan, math.inf, [1.0, -math.inf], {"x": (math.nan,)}, {1, 2}, object(),
                                 np.float64("nan")])
def test_to_json_refuses_what_it_refused(bad):
    with pytest.raises(ValueError, match="non-finite|cannot store"):
        files.to_json(bad)
    with pytest.raises(ValueError, match="non-finite|cannot store"):
        files._to_json_other(bad)


def test_events_jsonl_lines_are_the_standard_json_of_each_event(tmp_path):
    session = Session()
    folder = recording.record(session, tmp_path / "sessions", rrd=False)
    for i in range(5):
        session.move_frame("dust_1", x=0.4 + 0.013 * i, y=-0.1, yaw=0.2 * i)
    session.set_observed("dust_2", False)
    session.set_observation_window("dust_pan", 1.0, 6.5)
    session.set_confidence_threshold(12.25)
    session.set_time(2.5)
    session.undo()
    recording.stop_recording(folder)
    lines = (folder / "events.jsonl").read_bytes().split(b"\n")
    assert lines[-1] == b""
    events = lines[1:-2]  # between the header and the footer
    assert len(events) == len(session.events)
    for line, event in zip(events, session.events, strict=True):
        expected = {"seq": event.seq, "time": event.time, "name": event.name, "args": dict(event.args)}
        assert line == json.dumps(expected, allow_nan=False, separators=(",", ":")).encode()
    header = json.loads(lines[0])
    assert header["kind"] == "header" and lines[0] == json.dumps(header, separators=(",", ":")).encode()


def test_the_precision_axes_and_threshold_shown_at_every_event_are_that_events(tmp_path):
    session = Session()
    folder = recording.record(session, tmp_path / "sessions", full_interval=0.0)  # full at every event
    states = []
    for i in range(8):  # small moves: the axes' round range rarely changes
        session.move_frame("dust_1", x=0.45 + 0.004 * i, y=-0.05, yaw=0.1)
        states.append((session.reproduction, session.confidence_threshold))
    session.set_confidence_threshold(session.confidence_threshold + 4.0)
    states.append((session.reproduction, session.confidence_threshold))
    session.move_frame("dust_2", x=0.9, y=-0.5)  # far: other values
    states.append((session.reproduction, session.confidence_threshold))
    recording.stop_recording(folder)
    rrd = folder / "session.rrd"
    frame = last_per_event(rrd, "/plots/precision/axes", "LineStrips2D:strips")
    labels = last_per_event(rrd, "/plots/precision/axes/labels", "Points2D:labels")
    line = last_per_event(rrd, "/plots/precision/threshold", "LineStrips2D:strips")
    curve_seqs = set(rows(rrd, "/plots/precision/curve", "LineStrips2D:strips")[0])
    assert set(range(len(states))) <= curve_seqs  # the curve at every event
    assert len(frame) < len(curve_seqs)  # the axes not: only when they changed
    for seq, (rep, threshold) in enumerate(states):
        log10 = np.asarray(rep.log_precision) / math.log(10.0)
        box = PlotBox(*session.time_range, *value_range(log10, threshold))
        strips, _, names = axes(box, "log10 |Σ⁻¹|")
        shown = latest_at(frame, seq)
        assert len(shown) == len(strips)
        for got, want in zip(shown, strips, strict=True):
            np.testing.assert_allclose(np.array(got), want, atol=1e-5)
        assert latest_at(labels, seq) == names
        t = np.asarray(rep.t)
        np.testing.assert_allclose(np.array(latest_at(line, seq)[0]),
                                   box.points(t[[0, -1]], np.full(2, threshold)), atol=1e-5)
