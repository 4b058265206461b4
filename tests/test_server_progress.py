"""A running fit shows its progress: a real viser server whose fits run in a worker process (as
under ``workbench serve``), a real websocket client recording what the browser would receive."""

from __future__ import annotations

import pytest
from _waiting import wait_until
from test_server import Connection, running_app

from workbench.session import Session
from workbench.tasks import dust


@pytest.fixture(scope="module")
def app():
    # No shared model cache: every refit here really fits, and leaves no model for other tests.
    with running_app(make_session=lambda: Session(use_cache=False), fit_in_subprocess=True) as application:
        yield application


def texts_sent(conn: Connection, handle) -> list[str]:
    """Every value the client received for ``handle`` (a GUI element), in order."""
    uuid = handle._impl.uuid
    return [
        str(value)
        for message in conn.client.messages("GuiUpdateMessage") if message["uuid"] == uuid
        for value in message["updates"].values()
    ]



def test_refit_shows_its_iterations_then_the_readout(conn: Connection) -> None:
    view, s = conn.view, conn.session
    assert not view.model.progress_info.visible
    view.model.k_field.text.value = "9"
    view.model.refit_button.value = True  # click
    conn.settle(lambda: s.model.n_components == 9, timeout=60)
    assert conn.client.wait_for(
        lambda: any("Fitting K = 9: iteration " in t for t in texts_sent(conn, view.model.progress_info))
    ), "the Model panel never showed an iteration of the fit"
    shown = [t for t in texts_sent(conn, view.model.progress_info) if "iteration" in t]
    assert all("log-likelihood " in t and " per point" in t for t in shown)
    assert any("Fitting K = 9: iteration " in t for t in texts_sent(conn, view.status))
    # Done: the progress line is gone, the readout tells the new fit, the status line is free.
    assert not view.model.progress_info.visible
    assert f"K = 9, {s.model.n_iter_} EM iterations" in view.model.fit_info.content
    assert view.status.content.endswith("Ready.")
    assert [e.name for e in s.events] == ["refit"]  # progress is not an event


def test_a_bic_scan_shows_each_k_while_frames_stay_draggable(conn: Connection) -> None:
    view, s = conn.view, conn.session
    assert view.model.k_from.enter("2") and view.model.k_to.enter("12")
    view.model.bic_button.value = True
    assert conn.client.wait_for(
        lambda: any("Computing BIC: K = " in t for t in texts_sent(conn, view.model.progress_info)),
        timeout=60,
    ), "the BIC scan never showed its progress"
    # A drag while the scan runs is answered at once (the fits run in the worker process).
    conn.drag("dust_1", (0.55, 0.2, 0.0), 0.4)
    assert wait_until(lambda: s.poses["dust_1"][0] == pytest.approx(0.55))
    conn.settle(lambda: s.model_selection is not None, timeout=120)
    shown = [t for t in texts_sent(conn, view.model.progress_info) if "Computing BIC" in t]
    assert all(" of 2..12" in t for t in shown)
    assert not view.model.progress_info.visible and view.model.use_k_button.visible
    assert s.model.n_components == dust.TASK.default_n_components  # a scan does not change the model
