"""Model panel: K, reg (typed fields: Enter checks them, Refit applies them), E-step, fusion,
covariance, Refit, the fit readout with a "needs Refit" mark, the progress of a running fit, and
the BIC scan with its K range fields and a "Use K = N" button, and beside it the cross-validation
over held-out demonstrations (:mod:`workbench.server.panels.crossval`)."""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any

import viser

from workbench.server import plots
from workbench.server.memory_view import add_fill_gaps_switch
from workbench.server.panels import Drawn, PanelSpec, hints
from workbench.server.panels.crossval import CrossValidationSection
from workbench.server.panels.fields import TypedField
from workbench.server.panels.plots import PLOT_LEGEND, PLOT_PADDING
from workbench.session import COVARIANCES, E_STEPS, FUSIONS, MAX_COMPONENTS
from workbench.session.limits import input_limits
from workbench.session.progress import FitProgress

PROGRESS_PERIOD = 0.2
"""Seconds between two progress lines of a running fit (at most 5 updates a second)."""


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
        never = session.frames_that_never_matter()
    never_line = f"\nFrames that never matter: {', '.join(never)}" if never else ""
    return (
        f"Fitted: K = {model.n_components}, {model.n_iter_} EM iterations "
        f"({'converged' if model.converged_ else 'not converged'}), "
        f"log-likelihood {model.log_likelihood_:.3f} per point, "
        f"BIC {bic:,.0f} (lower is better), {n_demos} demonstrations{never_line}"
    )


class ModelPanel:
    """Model settings; Refit and Compute BIC run in the background through the view."""

    def __init__(self, view: Any) -> None:
        gui, s = view.client.gui, view.session
        self.view = view
        self._drawn = Drawn()
        self._selection = None  # the model selection drawn (the BIC plot starts hidden)
        settings = s.settings
        limits = input_limits(s)
        self.best_k: int | None = None
        with gui.add_folder("Model", expand_by_default=False):
            self.k_field = TypedField(
                gui, "K", settings["n_components"], limits["n_components"],
                lambda _v: self._mark_stale(), view.refuse, hint=hints.K, on_edit=self._mark_stale,
            )
            self.reg_field = TypedField(
                gui, "reg", settings["reg"], limits["reg"], lambda _v: self._mark_stale(), view.refuse,
                hint=hints.REG, on_edit=self._mark_stale,
            )
            self.e_step_field = gui.add_dropdown(
                "E-step", E_STEPS, initial_value=settings["e_step"], hint=hints.E_STEP
            )
            self.e_step_field.on_update(view.guarded(lambda _e: self._mark_stale()))
            self.fusion_field = gui.add_dropdown(
                "fusion", FUSIONS, initial_value=settings["fusion"], hint=hints.FUSION
            )
            self.fusion_field.on_update(view.guarded(self._on_reproduce_setting))
            self.covariance_field = gui.add_dropdown(
                "covariance", COVARIANCES, initial_value=settings["covariance"],
                hint=hints.COVARIANCE,
            )
            self.covariance_field.on_update(view.guarded(self._on_reproduce_setting))
            self.refit_button = gui.add_button("Refit", icon=viser.Icon.REPEAT, hint=hints.REFIT)
            self.refit_button.on_click(view.guarded(lambda _e: self.refit()))
            self.fill_gaps = add_fill_gaps_switch(gui, view, self)
            self.stale_info = gui.add_markdown("", visible=False)
            self.fit_info = gui.add_markdown(fit_info(s))
            self.progress_info = gui.add_markdown("", visible=False)
            self._add_bic_section(gui, view, limits, settings["n_components"])
            self.crossval = CrossValidationSection(view, self)
        view.busy_buttons.extend([self.refit_button, self.bic_button, self.use_k_button])

    def _add_bic_section(self, gui: Any, view: Any, limits: dict, k: int) -> None:
        """The BIC scan: its K range (slider and typed ends), Compute BIC, the plot and Use K."""
        self.k_range = gui.add_multi_slider(
            "BIC K range", min=1, max=MAX_COMPONENTS, step=1, initial_value=(2, 10),
            min_range=1, hint=hints.BIC,
        )
        self.k_range.on_update(view.guarded(lambda _e: self._show_k_range()))
        self.k_from = TypedField(
            gui, "BIC from K", 2, limits["bic_k"], lambda v: self._set_k_range(k0=v),
            view.refuse, hint="First K of the BIC scan.",
        )
        self.k_to = TypedField(
            gui, "BIC to K", 10, limits["bic_k"], lambda v: self._set_k_range(k1=v),
            view.refuse, hint="Last K of the BIC scan.",
        )
        self.bic_button = gui.add_button("Compute BIC", icon=viser.Icon.CHART_LINE,
                                         hint=hints.BIC)
        self.bic_button.on_click(view.guarded(self._on_bic))
        data, series, scales = plots.bic_plot([k - 0.5, k + 0.5], [0.0, 0.0], k)
        self.bic_plot = gui.add_uplot(
            data, series, scales=scales, axes=plots.BIC_AXES,
            title="BIC (press Compute BIC)", aspect=1.6, padding=PLOT_PADDING,
            legend=PLOT_LEGEND, visible=False,
        )
        self.bic_info = gui.add_markdown("", visible=False)
        self.use_k_button = gui.add_button("Use K", icon=viser.Icon.CHECK, visible=False)
        self.use_k_button.on_click(view.guarded(self._on_use_k))

    def draw(self, view: Any, force: bool) -> None:
        s = view.session
        v = s.versions
        if self._drawn.changed("model", (v.dataset, v.model), force):
            settings = s.settings
            self.k_field.show(settings["n_components"])
            self.reg_field.show(settings["reg"])
            view.sync(self.e_step_field, settings["e_step"])
            view.sync(self.fusion_field, settings["fusion"])
            view.sync(self.covariance_field, settings["covariance"])
            view.sync(self.fill_gaps, s.fill_gaps_before_training)
            self.fit_info.content = fit_info(s)
            self._mark_stale()
        selection = s.model_selection
        if selection is not self._selection:
            self._selection = selection
            self._draw_bic(selection)
        self.crossval.draw(view, force)

    # -- refit --------------------------------------------------------------------------------
    def typed_settings(self) -> dict[str, Any] | None:
        """K, reg and E-step as typed (None, with the field marked, if one is invalid)."""
        k, reg = self.k_field.check(), self.reg_field.check()
        if k is None or reg is None:
            return None
        return dict(n_components=int(k), reg=float(reg), e_step=self.e_step_field.value)

    def refit(self) -> None:
        """Refit with the typed K, reg and the E-step (Refit, or Enter in K or reg)."""
        # Only the fit settings: fusion and covariance apply as soon as their dropdowns change
        # (also while this fit runs), and this refit must not undo such a change when it lands.
        settings = self.typed_settings()
        if settings is None:
            return

        def job() -> None:
            with self.showing_progress() as progress:
                self.view.session.refit(progress=progress, **settings)

        self.view.run_background(f"Fitting K={settings['n_components']}...", job)

    @contextmanager
    def showing_progress(self) -> Iterator[Callable[[FitProgress], None]]:
        """A Session ``progress`` callback that shows the running fit in the panel and the status
        line (the first iteration at once, then at most every :data:`PROGRESS_PERIOD` s); the
        progress line is hidden again when the block ends (the fit readout then tells)."""
        last_shown: list[float] = []

        def show(message: FitProgress) -> None:
            now = time.monotonic()
            if self.view.closed:
                return
            # Throttle the iterations; a scan's BIC of each K (at most 20) always shows.
            if message.bic is None and last_shown and now - last_shown[0] < PROGRESS_PERIOD:
                return
            last_shown[:] = [now]
            text = message.describe()
            self.progress_info.content = text
            self.progress_info.visible = True
            self.view.show_progress(f"{text}...")

        try:
            yield show
        finally:
            if not self.view.closed:
                self.progress_info.visible = False

    def _mark_stale(self) -> None:
        """Say so when the fields differ from the fitted model's settings (Refit needed)."""
        current = self.view.session.settings
        typed = {
            "K": (self.k_field.value, current["n_components"]),
            "reg": (self.reg_field.value, current["reg"]),
            "E-step": (self.e_step_field.value, current["e_step"]),
        }
        changed = [f"{name} {new}" for name, (new, old) in typed.items() if new is not None
                   and new != old]
        self.stale_info.visible = bool(changed)
        self.stale_info.content = (
            f"**Needs Refit:** {', '.join(changed)} typed; the model shown has K = "
            f"{current['n_components']}, reg = {current['reg']:g}, E-step {current['e_step']}."
            if changed else ""
        )

    def _on_reproduce_setting(self, _event: Any) -> None:
        self.view.session.refit(
            fusion=self.fusion_field.value, covariance=self.covariance_field.value
        )
        self.view.request_render()

    # -- BIC ----------------------------------------------------------------------------------
    def _show_k_range(self) -> None:
        k0, k1 = (int(v) for v in self.k_range.value)
        self.k_from.show(k0)
        self.k_to.show(k1)

    def _set_k_range(self, k0: int | None = None, k1: int | None = None) -> None:
        old0, old1 = (int(v) for v in self.k_range.value)
        k0, k1 = old0 if k0 is None else int(k0), old1 if k1 is None else int(k1)
        if k0 > k1:
            raise ValueError(f"the BIC range needs from K <= to K, got {k0} > {k1}")
        self.view.sync(self.k_range, (k0, k1))

    def _on_bic(self, _event: Any) -> None:
        k0, k1 = (int(v) for v in self.k_range.value)

        def job() -> str:
            with self.showing_progress() as progress:
                selection = self.view.session.select_model_size(range(k0, k1 + 1), progress)
            best = selection.best_k
            note = bic_range_note(selection.k, best)
            return f"BIC computed: best K = {best}." + (f" {note}" if note else "")

        self.view.run_background(f"Computing BIC for K = {k0}..{k1}...", job)

    def _on_use_k(self, _event: Any) -> None:
        if self.best_k is None:
            return
        self.k_field.show(self.best_k)
        self.refit()

    def _draw_bic(self, selection: Any) -> None:
        if selection is None:
            self.best_k = None
            for handle in (self.bic_plot, self.bic_info, self.use_k_button):
                handle.visible = False
            return
        best = self.best_k = int(selection.best_k)
        data, series, scales = plots.bic_plot(selection.k, selection.bic, best)
        self.bic_plot.series = series
        self.bic_plot.scales = scales
        self.bic_plot.data = data
        self.bic_plot.title = f"BIC, best K = {best}"
        self.bic_plot.visible = True
        note = bic_range_note(selection.k, best)
        self.bic_info.content = f"**{note}**" if note else (
            f"The BIC is lowest at K = {best}, inside the range "
            f"{selection.k[0]}..{selection.k[-1]}."
        )
        self.bic_info.visible = True
        self.use_k_button.label = f"Use K = {best}"
        self.use_k_button.visible = True


PANEL = PanelSpec("model", 50, ModelPanel)
