"""Session.cross_validate_model_size: the table of the model layer, on the fit worker (with its
progress) or on a sweep executor, an event that replays, and the Model panel drawing it."""

from __future__ import annotations

import multiprocessing
from concurrent.futures import ProcessPoolExecutor, ThreadPoolExecutor

import numpy as np
import pytest

from workbench import io
from workbench.model import cross_validate
from workbench.server import plots
from workbench.server.panels.crossval import describe_folds, folds_for
from workbench.session import Session
from workbench.session.progress import ProgressProcessPool, SweepProgress


@pytest.fixture(scope="module")
def expected():
    """The table of the model layer itself, with the Session's default settings."""
    s = Session()
    settings = s.settings
    return cross_validate(
        io.load_dataset().demos, [2, 3], folds=3, reg=settings["reg"], e_step=settings["e_step"],
        random_state=settings["random_state"],
    )


def test_the_session_table_is_the_model_layers_and_the_model_stays(expected):
    s = Session()
    model, settings = s.model, s.settings
    messages = []
    table = s.cross_validate_model_size([3, 2, 3], folds=3, progress=messages.append)
    assert table == expected and s.cross_validation is table
    assert s.model is model and s.settings == settings  # nothing refitted
    assert [e.name for e in s.events] == ["cross_validate_model_size"]
    assert s.events[-1].args == {"k_range": [2, 3], "folds": 3}
    assert messages == [SweepProgress(i, 8, (2, 3)) for i in range(1, 9)]
    assert messages[-1].describe() == "Cross-validating K = 2..3: 8 of 8 fits done"


def test_on_the_fit_worker_the_progress_comes_back_from_its_process(expected):
    pool = ProgressProcessPool(max_workers=1, mp_context=multiprocessing.get_context("spawn"))
    try:
        s = Session(fit_executor=pool)
        messages = []
        table = s.cross_validate_model_size([2, 3], folds=3, progress=messages.append)
    finally:
        pool.shutdown()
    assert table == expected
    assert len(table.workers) == 1 and table.workers != cross_validate_here_workers()
    assert [m.done for m in messages] == list(range(1, 9))  # every message before it returned


def cross_validate_here_workers() -> tuple[str, ...]:
    import os
    import socket

    return (f"{socket.gethostname()}:{os.getpid()}",)


@pytest.mark.parametrize("kind", ["threads", "processes"])
def test_a_sweep_executor_runs_the_fits(kind, expected):
    make = ThreadPoolExecutor if kind == "threads" else ProcessPoolExecutor
    with make(2) as executor:
        s = Session()
        s.sweep_executor = executor
        done = []
        table = s.cross_validate_model_size([2, 3], folds=3, progress=lambda m: done.append(m.done))
    assert table == expected and sorted(done) == list(range(1, 9))
    if kind == "processes":
        assert len(table.workers) == 2 and not set(table.workers) & set(cross_validate_here_workers())


def test_replaying_the_event_gives_the_same_table(expected):
    s = Session()
    s.apply("cross_validate_model_size", {"k_range": [2, 3], "folds": 3})
    assert s.cross_validation == expected


def test_a_new_dataset_forgets_the_table(tmp_path):
    s = Session()
    s.cross_validate_model_size([2], folds=2)
    s.load_demonstrations(io.bundled_dataset_path())
    assert s.cross_validation is None


@pytest.mark.parametrize("args, message", [
    (dict(k_range=[0, 2]), "between 1 and"),
    (dict(k_range="2:5"), "sequence of integers"),
    (dict(k_range=[2], folds="half"), '"loo" or a number of folds'),
    (dict(k_range=[2], folds=9), "need 2 to 6 folds"),
    (dict(k_range=[2], folds=True), '"loo" or a number of folds'),
])
def test_bad_arguments_are_refused(args, message):
    s = Session()
    with pytest.raises(ValueError, match=message):
        s.cross_validate_model_size(**args)
    assert s.cross_validation is None and not s.events


def test_the_panel_picks_loo_for_small_sets_and_words_the_folds():
    assert folds_for(6) == "loo" and folds_for(10) == "loo" and folds_for(11) == 5
    assert describe_folds(((0,), (1,), (2,))) == "leaving each of the 3 demonstrations out in turn"
    assert describe_folds(((0, 2), (1,))) == "over 2 folds of the demonstrations"


def test_the_plot_has_error_bars_of_one_sd_at_each_k():
    k, ll, ll_sd = [2, 3, 4], [-5.0, -2.0, -3.0], [1.0, 0.5, 2.0]
    rmse, rmse_sd = [0.3, 0.2, 0.25], [0.1, 0.0, 0.05]
    data, series, scales = plots.crossval_plot(k, ll, ll_sd, rmse, rmse_sd, chosen=3)
    x, curve, low, high, rmse_curve, rmse_low, rmse_high, marker = data
    assert len(series) == len(data) and all(len(a) == 9 for a in data)
    np.testing.assert_array_equal(x, [2, 2, 2, 3, 3, 3, 4, 4, 4])
    np.testing.assert_array_equal(curve, np.repeat(ll, 3))
    # the bars: the error series leave the curve at the middle sample of each K only
    np.testing.assert_array_equal(low, [-5, -6, -5, -2, -2.5, -2, -3, -5, -3])
    np.testing.assert_array_equal(high, [-5, -4, -5, -2, -1.5, -2, -3, -1, -3])
    np.testing.assert_allclose(rmse_high - rmse_curve, [0, 0.1, 0, 0, 0, 0, 0, 0.05, 0])
    np.testing.assert_allclose(rmse_curve - rmse_low, [0, 0.1, 0, 0, 0, 0, 0, 0.05, 0])
    np.testing.assert_array_equal(marker, [-1, -1, -1, -1, 2, -1, -1, -1, -1])
    assert [s.get("scale") for s in series[1:]] == ["loglik"] * 3 + ["rmse"] * 3 + ["marker"]
    assert scales["x"]["range"] == (1.5, 4.5)
