"""Where the conformance data from pbdlib-matlab lives (``../shared/data/pbdlib``, beside the repo)."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

PBDLIB = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "pbdlib"


def pbdlib_file(name: str) -> Path:
    """A pbdlib data file; fails in CI (``CI=true``) when missing, skips elsewhere, with the reason."""
    path = PBDLIB / name
    if not path.exists():
        if os.environ.get("CI") == "true":
            pytest.fail(f"pbdlib data {path} is missing in CI (it comes with ../shared/data/pbdlib)")
        pytest.skip(f"pbdlib data {path} not found (it lives in ../shared/data/pbdlib)")
    return path
