"""Model panel: K, reg, E-step, fusion, covariance, Refit, the fit readout and the BIC scan."""

from __future__ import annotations

from typing import Any

import viser

from workbench.server import plots
from workbench.server.panels import Drawn
from workbench.server.panels.plots import PLOT_LEGEND, PLOT_PADDING
from workbench.session import COVARIANCES, E_STEPS, FUSIONS, MAX_COMPONENTS


def bic_range_note(ks: list[int], best_k: int) -> str:
    """A warning when the best ``K`` of a BIC scan lies at an end of the scanned range (the true
    minimum may lie outside it), else ``""``.

    Parameters
    ----------
    ks : the scanned K values, increasing; best_k : the K with the lowest BIC
    """
    if len(ks) < 2:
        return f"Only K = {best_k} was tried: widen the K range to compare."
    if best_k == ks[-1]:
        if ks[-1] >= MAX_COMPONENTS:
            return (
                f"The BIC is still falling at K = {best_k}, the largest K the workbench fits."
            )
        return (
            f"The BIC is still falling at K = {best_k}, the end of the range: widen the K range "
            "(raise its end) to find the minimum."
        )
    if best_k == ks[0] and ks[0] > 1:
        return (
            f"The BIC is still falling towards K = {best_k}, the start of the range: lower the "
            "range's start to find the minimum."
        )
    return ""


def fit_info(session: Any) -> str:
    """The fit readout: K, EM iterations, convergence, log-likelihood, BIC, training set size."""
    with session.lock:  # the model and its BIC of the same fit
        model, bic = session.model, session.bic
        n_demos = session.demoset.n_demos
    return (
        f"K = {model.n_components}, {model.n_iter_} EM iterations "
        f"({'converged' if model.converged_ else 'not converged'}), "
        f"log-likelihood {model.log_likelihood_:.3f} per point, "
        f"BIC {bic:,.0f} (lower is better), {n_demos} demonstrations"
    )


class ModelPanel:
    """Model settings; Refit and Compute BIC run in the background through the view."""

    def __init__(self, view: Any) -> None:
        gui, s = view.client.gui, view.session
        self.view = view
        self._drawn = Drawn()
        settings = s.settings
        with gui.add_folder("Model", expand_by_default=False):
            self.k_field = gui.add_number(
                "K", settings["n_components"], min=1, max=MAX_COMPONENTS, step=1
            )
            self.reg_field = gui.add_number("reg", settings["reg"], min=1e-8, max=1.0, step=1e-5)
            self.e_step_field = gui.add_dropdown(
                "E-step", E_STEPS, initial_value=settings["e_step"]
            )
            self.fusion_field = gui.add_dropdown(
                "fusion", FUSIONS, initial_value=settings["fusion"]
            )
            self.fusion_field.on_update(view.guarded(self._on_reproduce_setting))
            self.covariance_field = gui.add_dropdown(
                "covariance", COVARIANCES, initial_value=settings["covariance"]
            )
            self.covariance_field.on_update(view.guarded(self._on_reproduce_setting))
            self.refit_button = gui.add_button("Refit", icon=viser.Icon.REPEAT)
            self.refit_button.on_click(view.guarded(self._on_refit))
            self.fit_info = gui.add_markdown(fit_info(s))
            self.k_range = gui.add_multi_slider(
                "BIC K range", min=1, max=MAX_COMPONENTS, step=1, initial_value=(2, 10),
                min_range=1,
            )
            self.bic_button = gui.add_button("Compute BIC", icon=viser.Icon.CHART_LINE)
            self.bic_button.on_click(view.guarded(self._on_bic))
            k = settings["n_components"]
            data, series, scales = plots.bic_plot([k - 0.5, k + 0.5], [0.0, 0.0], k)
            self.bic_plot = gui.add_uplot(
                data, series, scales=scales, axes=plots.BIC_AXES,
                title="BIC (press Compute BIC)", aspect=1.6, padding=PLOT_PADDING,
                legend=PLOT_LEGEND, visible=False,
            )
            self.bic_info = gui.add_markdown("", visible=False)
        view.busy_buttons.extend([self.refit_button, self.bic_button])

    def draw(self, view: Any, force: bool) -> None:
        s = view.session
        v = s.versions
        if self._drawn.changed("model", (v.dataset, v.model), force):
            settings = s.settings
            view.sync(self.k_field, settings["n_components"])
            view.sync(self.reg_field, settings["reg"])
            view.sync(self.e_step_field, settings["e_step"])
            view.sync(self.fusion_field, settings["fusion"])
            view.sync(self.covariance_field, settings["covariance"])
            self.fit_info.content = fit_info(s)
        selection = s.model_selection
        if self._drawn.changed("selection", id(selection)):
            self._draw_bic(selection)

    def _draw_bic(self, selection: Any) -> None:
        if selection is None:
            self.bic_plot.visible = False
            self.bic_info.visible = False
            return
        data, series, scales = plots.bic_plot(selection.k, selection.bic, selection.best_k)
        self.bic_plot.series = series
        self.bic_plot.scales = scales
        self.bic_plot.data = data
        self.bic_plot.title = f"BIC, best K = {selection.best_k}"
        self.bic_plot.visible = True
        note = bic_range_note(selection.k, selection.best_k)
        self.bic_info.content = f"**{note}**" if note else (
            f"The BIC is lowest at K = {selection.best_k}, inside the range "
            f"{selection.k[0]}..{selection.k[-1]}."
        )
        self.bic_info.visible = True

    def _on_reproduce_setting(self, _event: Any) -> None:
        self.view.session.refit(
            fusion=self.fusion_field.value, covariance=self.covariance_field.value
        )
        self.view.request_render()

    def _on_refit(self, _event: Any) -> None:
        # Only the fit settings: fusion and covariance apply as soon as their dropdowns change
        # (also while this fit runs), and this refit must not undo such a change when it lands.
        settings = dict(
            n_components=int(round(float(self.k_field.value))),
            reg=float(self.reg_field.value),
            e_step=self.e_step_field.value,
        )
        self.view.run_background(
            f"Fitting K={settings['n_components']}...", lambda: self.view.session.refit(**settings)
        )

    def _on_bic(self, _event: Any) -> None:
        k0, k1 = (int(v) for v in self.k_range.value)

        def job() -> str:
            selection = self.view.session.select_model_size(range(k0, k1 + 1))
            best = selection.best_k
            note = bic_range_note(selection.k, best)
            return (
                f"BIC computed: best K = {best} (set K = {best} and press Refit to use it)."
                + (f" {note}" if note else "")
            )

        self.view.run_background(f"Computing BIC for K = {k0}..{k1}...", job)
