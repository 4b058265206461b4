"""Changing K and pressing Refit refits the model; Compute BIC draws the BIC curve."""

from __future__ import annotations

import re

import numpy as np
import pytest
from browser_driver import BIC_TITLE, FIT_TIMEOUT, IMPORTANCE_TITLE, WorkbenchPage, wait_until

from workbench.tasks import dust

pytestmark = pytest.mark.browser
K = str(dust.TASK.default_n_components)  # the served dust data's

FIT_INFO = re.compile(r"K = (\d+), (\d+) EM iterations \((converged|not converged)\), "
                      r"log-likelihood (-?[\d.]+) per point, BIC (-?[\d,]+)")


def _fit_info(tab: WorkbenchPage) -> re.Match | None:
    return FIT_INFO.search(tab.folder("Model").inner_text())


def test_refit_with_a_new_k_updates_the_fit_readout_and_the_plots(tab: WorkbenchPage) -> None:
    first = _fit_info(tab)
    assert first is not None and first.group(1) == K, tab.folder("Model").inner_text()
    importance = tab.importance()

    tab.set_number("Model", "K", 3)
    assert _fit_info(tab).group(1) == K  # typing K alone does not refit
    tab.click("Model", "Refit")
    info = wait_until(lambda: (m := _fit_info(tab)) and m.group(1) == "3" and m,
                      "K = 3 in the fit readout", timeout=FIT_TIMEOUT)
    assert float(info.group(4)) != pytest.approx(float(first.group(4)))
    assert info.group(5) != first.group(5)  # the BIC readout is the new model's
    assert tab.folder("Model").get_by_role("button", name="Refit").is_enabled()
    assert tab.status() == "Status: Ready."
    wait_until(
        lambda: np.abs(tab.importance()["dust_1"] - importance["dust_1"]).max() > 1e-3,
        "the importance plot to show the new model",
    )
    event = tab.wait_event("refit", lambda a: a["n_components"] == 3)
    assert event["args"]["e_step"] == "paper"

    # The BIC over a K range: the plot appears with one point per K and the best K marked.
    assert tab.plot(BIC_TITLE) is None
    tab.click("Model", "Compute BIC")
    plot = tab.wait_plot(BIC_TITLE, lambda p: p["title"].startswith("BIC, best K ="),
                         "the BIC plot", timeout=FIT_TIMEOUT)
    best = int(plot["title"].rsplit("=", 1)[1])
    k, bic = plot["data"][0], plot["data"][1]
    ks = sorted(set(k.tolist()))
    assert ks == list(range(2, 11)), ks
    assert np.isfinite(bic).all()
    at_k = {int(kk): b for kk, b in zip(k, bic, strict=True) if kk == int(kk)}
    assert best == min(at_k, key=at_k.get)
    assert plot["labels"][-1] == f"best K = {best}"
    assert f"best K = {best}" in tab.status()
    # A best K at the end of the range: the page says the BIC may fall further, widen the range.
    assert ("still falling" in tab.status()) == (best == ks[-1]), tab.status()
    assert _fit_info(tab).group(1) == "3"  # computing the BIC does not change the model
    assert tab.plot(IMPORTANCE_TITLE) is not None
