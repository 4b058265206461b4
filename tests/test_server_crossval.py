"""The Model panel's "Cross-validate": a real viser server and websocket client; the sweep runs on
the fit worker process (as under ``workbench serve``) or on a real dask LocalCluster."""

from __future__ import annotations

import os

import numpy as np
import pytest
from test_server import Connection, running_app
from test_server_progress import texts_sent

from workbench.server import plots
from workbench.session import Session
from workbench.tasks import dust


@pytest.fixture(scope="module")
def app():
    with running_app(make_session=lambda: Session(use_cache=False), fit_in_subprocess=True) as application:
        yield application


def click_cross_validate(conn: Connection, k0: int, k1: int) -> None:
    view = conn.view
    assert view.model.k_from.enter(str(k0)) and view.model.k_to.enter(str(k1))
    view.model.crossval.button.value = True  # click
    conn.settle(lambda: conn.session.cross_validation is not None, timeout=120)


def test_cross_validate_plots_heldout_loglik_and_rmse_with_bars_then_uses_the_best_k(conn: Connection):
    view, s = conn.view, conn.session
    section = view.model.crossval
    assert not section.plot.visible and not section.use_k_button.visible
    click_cross_validate(conn, 2, 3)
    table = s.cross_validation
    assert [row.n_components for row in table.rows] == [2, 3] and len(table.folds) == 6  # loo
    assert s.model.n_components == dust.TASK.default_n_components  # the model is not changed
    # the progress came from the fit worker, fit by fit
    shown = [t for t in texts_sent(conn, view.model.progress_info) if "Cross-validating" in t]
    assert shown and all("Cross-validating K = 2..3: " in t and " of 14 fits done" in t for t in shown)
    assert table.workers != (f"{os.uname().nodename}:{os.getpid()}",)
    # the plot: what plots.crossval_plot makes of the table
    conn.settle(lambda: section.plot.visible)
    x, curve, low, high, rmse, *_ = section.plot.data
    want = plots.crossval_plot([2, 3], table.column("heldout_loglik"), table.column("heldout_loglik_sd"),
                               table.column("rmse"), table.column("rmse_sd"), table.best_k)[0]
    for got, expected in zip(section.plot.data, want, strict=True):
        np.testing.assert_array_equal(got, expected)
    np.testing.assert_allclose(high[1::3] - curve[1::3], table.column("heldout_loglik_sd"))
    assert f"best K = {table.best_k}" in section.plot.title
    assert section.info.visible and f"Best K = {table.best_k} on held-out" in section.info.content
    assert "leaving each of the 6 demonstrations out in turn" in section.info.content
    assert view.model.bic_plot is not section.plot  # beside the BIC, not instead of it
    # Use K refits with the best K by held-out log-likelihood
    assert section.use_k_button.label == f"Use K = {table.best_k} (held-out)"
    section.use_k_button.value = True
    conn.settle(lambda: s.model.n_components == table.best_k, timeout=60)
    assert [e.name for e in s.events] == ["cross_validate_model_size", "refit"]


def test_a_refused_sweep_says_why(conn: Connection):
    view, s = conn.view, conn.session
    while s.demoset.n_demos > 1:
        s.remove_demonstration(0)
    conn.settle()
    view.model.crossval.button.value = True
    conn.settle(lambda: "at least 2 demonstrations" in view.status.content, timeout=30)
    assert s.cross_validation is None and not view.model.crossval.plot.visible


def test_a_dask_cluster_runs_the_panels_sweep_on_its_workers():
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(
        n_workers=2, processes=True, threads_per_worker=1, host="127.0.0.1", dashboard_address="127.0.0.1:0"
    ) as cluster, distributed.Client(cluster) as client:
        pids = set(client.run(os.getpid).values())
        with running_app(make_session=lambda: Session(use_cache=False),
                         sweep_executor=client.get_executor()) as application:
            conn = Connection(application)
            try:
                click_cross_validate(conn, 2, 2)
                table = conn.session.cross_validation
            finally:
                conn.close()
    assert {int(w.rsplit(":", 1)[1]) for w in table.workers} <= pids and len(table.scores) == 7
    assert table.executor.startswith("dask tcp://127.0.0.1:")
