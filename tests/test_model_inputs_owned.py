"""Demonstration and TaskParameters own read-only copies of their arrays (issue 13, item 6)."""

from __future__ import annotations

import numpy as np
import pytest
from _problems import random_demos

from workbench.model import TPGMM, Demonstration, TaskParameters


def test_changing_the_callers_arrays_after_construction_changes_nothing_issue_nan_priors():
    """Before: Demonstration shared memory with the caller's arrays; a change after construction
    bypassed validation and fit returned NaN priors without an error."""
    source = random_demos(0, n_demos=2, n_steps=30)
    arrays = [(m.data.copy(), m.A.copy(), m.b.copy(), m.available.copy()) for m in source]
    demos = [Demonstration(*a) for a in arrays]
    before = TPGMM(n_components=3).fit(demos).priors_
    for data, A, b, available in arrays:
        data[:] = np.nan
        A[:] = 0.0
        b[:] = np.inf
        available[:] = False
    after = TPGMM(n_components=3).fit(demos).priors_
    np.testing.assert_array_equal(after, before)
    assert np.all(np.isfinite(after))


@pytest.mark.parametrize("name", ["data", "A", "b", "available"])
def test_demonstration_arrays_are_read_only(name):
    demo = random_demos(1, n_demos=1, n_steps=10)[0]
    with pytest.raises(ValueError, match="read-only"):
        getattr(demo, name)[0] = 0


@pytest.mark.parametrize("name", ["A", "b", "available"])
def test_task_parameters_own_read_only_copies(name):
    demo = random_demos(2, n_demos=1, n_steps=10)[0]
    A, b, available = demo.A.copy(), demo.b.copy(), demo.available.copy()
    task = TaskParameters(A, b, available)
    kept = getattr(task, name).copy()
    {"A": A, "b": b, "available": available}[name][:] = 0
    np.testing.assert_array_equal(getattr(task, name), kept)
    with pytest.raises(ValueError, match="read-only"):
        getattr(task, name)[0] = 0
    frames = demo.A[0].copy()
    constant = TaskParameters(frames, demo.b[0], n_steps=5)  # (P, d, d) broadcast over the steps
    frames[:] = 7.0
    assert not np.any(constant.A == 7.0)
