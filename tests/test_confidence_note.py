"""The gate threshold is called the user's only when the user set it (#29): a refit changes the
model's default, and the threshold nobody set is still not "Your threshold"."""

from __future__ import annotations

from workbench.server.panels.confidence import threshold_note
from workbench.session import Session


def test_a_refit_does_not_make_the_startup_threshold_the_users():
    s = Session()
    startup = s.confidence_threshold
    assert not s.threshold_set_by_user
    s.refit(n_components=s.task.default_n_components - 1)
    assert s.confidence_threshold == startup != s.default_confidence_threshold
    note = threshold_note(s.threshold_set_by_user, s.confidence_threshold, s.default_confidence_threshold)
    assert not note.startswith("Your threshold") and "before the refit" in note
    s.set_confidence_threshold(startup)  # the same value, now set by the user
    assert s.threshold_set_by_user
    assert threshold_note(True, startup, s.default_confidence_threshold).startswith("Your threshold")
    s.reset(all=True)
    assert not s.threshold_set_by_user and s.confidence_threshold == s.default_confidence_threshold
    assert threshold_note(False, s.confidence_threshold, s.default_confidence_threshold).startswith(
        "Default threshold: one decade")


def test_the_training_list_says_when_a_frame_was_missing():
    from workbench.server.panels.teach import demonstrations_markdown

    s = Session()
    text = demonstrations_markdown(s.demonstrations)
    for info, windows in zip(s.demonstrations, s.demoset.unobserved_windows(), strict=True):
        line = next(x for x in text.splitlines() if x.startswith(f"- {info.index + 1}:"))
        for name, spans in windows.items():  # the bundled set hides frames for parts of demos
            assert f"missing {name} at " + ", ".join(f"{a:.1f}-{b:.1f} s" for a, b in spans) in line
            assert name not in line.split("; missing")[0]  # not also listed as seen
    assert any(windows for windows in s.demoset.unobserved_windows())


def test_not_seen_is_a_strip_and_gated_the_full_height_on_the_precision_plot():
    import numpy as np

    from workbench.server.plots import UNSEEN_STRIP, precision_plot

    t = np.linspace(0.0, 1.0, 11)
    hidden = t > 0.5
    _, series, scales = precision_plot(t, np.full(11, 12.0), hidden, 11.0, 0.0,
                                       unseen={"dust_1": hidden}, colors={"dust_1": (220, 40, 40)})
    by_label = {s["label"]: s for s in series}
    gated, strip = by_label["gated"], by_label["dust_1 not seen"]
    assert scales[gated["scale"]]["range"] == (0.0, 1.0)  # a value of 1 fills the plot's height
    low, high = scales[strip["scale"]]["range"]
    assert (1.0 - low) / (high - low) == UNSEEN_STRIP <= 0.1  # a value of 1 fills the bottom 8 %
