"""The rerun plots name their series in a legend row above the plot, never on the curves (rerun
draws a strip's label at its middle: the frames' names piled up mid-plot, #29)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from _rrd import static_components
from test_recording import last_per_event, latest_at

from workbench import recording
from workbench.recording.rerun_plots import PlotBox
from workbench.session import Session


@pytest.fixture(scope="module")
def rrd(tmp_path_factory) -> tuple[Path, Session]:
    session = Session()
    folder = recording.record(session, tmp_path_factory.mktemp("sessions"))
    session.set_confidence_threshold(session.confidence_threshold + 3.0)
    session.move_frame("dust_1", x=0.5)
    recording.stop_recording(folder)
    return folder / "session.rrd", session


def test_the_importance_curves_carry_no_labels_and_a_static_legend_names_them(rrd) -> None:
    path, session = rrd
    names = list(session.frame_names)
    static = static_components(path)
    assert static[("/plots/importance/legend", "Points2D:labels")] == names
    positions = np.array(static[("/plots/importance/legend", "Points2D:positions")])
    box = PlotBox(*session.time_range, 0.0, 1.0)
    assert positions.shape == (len(names), 2)
    assert np.all(positions[:, 1] < -box.height)  # above the plot's top (the y axis points down)
    assert np.all(np.diff(positions[:, 0]) > 0) and positions[-1, 0] < box.t1  # a row, inside
    assert len(static[("/plots/importance/legend", "Points2D:colors")]) == len(names)
    assert last_per_event(path, "/plots/importance/curves", "LineStrips2D:labels") == {}
    assert last_per_event(path, "/plots/importance/curves", "LineStrips2D:strips")


def test_the_threshold_is_named_at_its_right_end_not_mid_line(rrd) -> None:
    path, session = rrd
    assert last_per_event(path, "/plots/precision/threshold", "LineStrips2D:labels") == {}
    labels = last_per_event(path, "/plots/precision/threshold/label", "Points2D:labels")
    places = last_per_event(path, "/plots/precision/threshold/label", "Points2D:positions")
    lines = last_per_event(path, "/plots/precision/threshold", "LineStrips2D:strips")
    last = max(labels)
    assert latest_at(labels, last) == ["threshold"]
    (x, y), = latest_at(places, last)
    end = latest_at(lines, last)[0][-1]  # the line's right end
    t0, t1 = session.time_range
    assert x > t0 + 0.75 * (t1 - t0)  # by the right end
    assert y < end[1] and abs(y - end[1]) < 0.1 * (t1 - t0)  # just above the line


def test_the_legend_row_fits_the_plots_bounds_and_leaves_room_per_name() -> None:
    from workbench.recording.rerun_plots import legend

    box = PlotBox(0.0, 10.0, 0.0, 1.0)
    (x0, x1), (y0, y1) = box.bounds()
    for n in (1, 4, 8):
        places = legend(box, n)
        assert np.all((places[:, 0] > x0) & (places[:, 0] < x1) & (places[:, 1] > y0))
        assert np.all(places[:, 1] < -box.height)  # above the plot, below the view's top
        if n > 1:
            assert np.diff(places[:, 0]).min() >= min(2.0, 8.0 / n) - 1e-6  # s apart (span 10 s)
    assert legend(box, 8)[0, 0] > 1.0  # right of the unit label at the top-left corner
