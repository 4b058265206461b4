"""Cross-validate in the Model panel: the page draws held-out log-likelihood and RMSE against K
with error bars, and the best K."""

from __future__ import annotations

import numpy as np
import pytest
from browser_driver import FIT_TIMEOUT, WorkbenchPage

pytestmark = pytest.mark.browser

CROSSVAL_TITLE = "Held-out log-likelihood and RMSE"


def test_cross_validate_draws_heldout_loglik_and_rmse_with_error_bars(tab: WorkbenchPage) -> None:
    assert tab.plot(CROSSVAL_TITLE) is None
    tab.set_number("Model", "BIC to K", 4)
    tab.click("Model", "Cross-validate")
    plot = tab.wait_plot(CROSSVAL_TITLE, lambda p: "best K =" in p["title"], "the cross-validation plot",
                         timeout=FIT_TIMEOUT)
    best = int(plot["title"].rsplit("=", 1)[1])
    x, curve, low, high, rmse, rmse_low, rmse_high, marker = plot["data"]
    assert sorted(set(x.tolist())) == [2, 3, 4]
    # an error bar at each K: the lower and upper series leave the curve there, around it
    middle = slice(1, None, 3)
    assert np.all(low[middle] <= curve[middle]) and np.all(high[middle] >= curve[middle])
    np.testing.assert_allclose(high[middle] - curve[middle], curve[middle] - low[middle])
    assert np.all(rmse[middle] > 0) and np.all(rmse_high[middle] >= rmse_low[middle])
    assert best == int(x[middle][np.argmax(curve[middle])])  # the highest held-out log-likelihood
    assert x[np.argmax(marker)] == best
    assert f"best K = {best}" in tab.status()
    event = tab.wait_event("cross_validate_model_size", lambda a: a["k_range"] == [2, 3, 4])
    assert event["args"]["folds"] == "loo"
    assert tab.folder("Model").get_by_role("button", name=f"Use K = {best} (held-out)").is_visible()
