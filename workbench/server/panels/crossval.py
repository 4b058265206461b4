"""The Model panel's cross-validation: "Cross-validate" over the K range of the BIC scan, the
held-out log-likelihood and RMSE against K with error bars (one standard deviation over the
folds) beside the BIC, and a "Use K = N" button for the best K by held-out log-likelihood."""

from __future__ import annotations

from typing import Any

import viser

from workbench.server import plots
from workbench.server.panels.plots import PLOT_LEGEND, PLOT_PADDING

HINT = (
    "Cross-validate: for each K of the range, fit on all demonstrations but some, and score the "
    "held-out ones (their log-likelihood per point, and the RMSE of their reproduction from their "
    "own frames). Higher held-out log-likelihood is better: it tells how well the model fits "
    "scenes it has not seen. Runs in the background (on a cluster with serve --executor)."
)
MAX_LOO_DEMOS = 10
"""Up to this many demonstrations, each fold leaves one out; with more, 5 folds."""


def folds_for(n_demos: int) -> str | int:
    """``"loo"`` for a small set, else 5 folds (fewer fits for large sets)."""
    return "loo" if n_demos <= MAX_LOO_DEMOS else 5


def describe_folds(folds: tuple[tuple[int, ...], ...]) -> str:
    if all(len(fold) == 1 for fold in folds):
        return f"leaving each of the {len(folds)} demonstrations out in turn"
    return f"over {len(folds)} folds of the demonstrations"


class CrossValidationSection:
    """Widgets of the cross-validation, built inside the Model folder by the Model panel."""

    def __init__(self, view: Any, panel: Any) -> None:
        gui = view.client.gui
        self.view, self.panel = view, panel
        self.best_k: int | None = None
        self._table = None
        self.button = gui.add_button("Cross-validate", icon=viser.Icon.CHART_DOTS, hint=HINT)
        self.button.on_click(view.guarded(self._on_click))
        data, series, scales = plots.crossval_plot([1, 2], [0.0, 0.0], [0.0, 0.0], [0.0, 0.0], [0.0, 0.0], 1)
        self.plot = gui.add_uplot(
            data, series, scales=scales, axes=plots.CROSSVAL_AXES,
            title="Held-out demonstrations (press Cross-validate)", aspect=1.4, padding=PLOT_PADDING,
            legend=PLOT_LEGEND, visible=False,
        )
        self.info = gui.add_markdown("", visible=False)
        self.use_k_button = gui.add_button("Use K", icon=viser.Icon.CHECK, visible=False)
        self.use_k_button.on_click(view.guarded(self._on_use_k))
        view.busy_buttons.extend([self.button, self.use_k_button])

    def draw(self, view: Any, force: bool) -> None:
        table = view.session.cross_validation
        if table is not self._table or force:
            self._table = table
            self._draw(table)

    def _on_click(self, _event: Any) -> None:
        k0, k1 = (int(v) for v in self.panel.k_range.value)
        session = self.view.session
        folds = folds_for(session.demoset.n_demos)

        def job() -> str:
            with self.panel.showing_progress() as progress:
                table = session.cross_validate_model_size(range(k0, k1 + 1), folds, progress)
            return f"Cross-validated: best K = {table.best_k} on held-out demonstrations."

        self.view.run_background(f"Cross-validating K = {k0}..{k1}...", job)

    def _on_use_k(self, _event: Any) -> None:
        if self.best_k is None:
            return
        self.panel.k_field.show(self.best_k)
        self.panel.refit()

    def _draw(self, table: Any) -> None:
        if table is None:
            self.best_k = None
            for handle in (self.plot, self.info, self.use_k_button):
                handle.visible = False
            return
        best = self.best_k = int(table.best_k)
        data, series, scales = plots.crossval_plot(
            table.column("n_components"), table.column("heldout_loglik"),
            table.column("heldout_loglik_sd"), table.column("rmse"), table.column("rmse_sd"), best,
        )
        self.plot.series = series
        self.plot.scales = scales
        self.plot.data = data
        self.plot.title = f"Held-out log-likelihood and RMSE, best K = {best}"
        self.plot.visible = True
        row = table.best
        self.info.content = (
            f"Best K = {best} on held-out demonstrations ({describe_folds(table.folds)}): "
            f"log-likelihood {row.heldout_loglik:.3f} ± {row.heldout_loglik_sd:.3f} per point, "
            f"RMSE {row.rmse:.4f} ± {row.rmse_sd:.4f}. Bars: one standard deviation over the folds."
        )
        self.info.visible = True
        self.use_k_button.label = f"Use K = {best} (held-out)"
        self.use_k_button.visible = True
