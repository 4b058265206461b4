"""A recorded session opened in rerun's real web viewer (``rerun --web-viewer``) in headless
Chromium: the viewer draws the scene and the plots (scripts/rerun_screenshot.py does the same to
make docs/rerun-session.png)."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest

pytestmark = pytest.mark.browser

ROOT = Path(__file__).resolve().parents[2]


def _script():
    spec = importlib.util.spec_from_file_location("rerun_screenshot",
                                                  ROOT / "scripts" / "rerun_screenshot.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _share(pixels: np.ndarray, color: tuple[int, int, int], tolerance: int = 12) -> float:
    """The fraction of ``pixels (H, W, 3)`` within ``tolerance`` of ``color`` in every channel."""
    close = np.all(np.abs(pixels.astype(int) - np.array(color)) <= tolerance, axis=-1)
    return float(close.mean())


def test_the_web_viewer_draws_the_table_the_frames_and_the_curves(browser, tmp_path):
    from PIL import Image

    from workbench.recording.rerun_scene import TABLE_COLOR

    def missing(out: Path) -> list[str]:
        """What the screenshot ``out`` does not show yet."""
        pixels = np.asarray(Image.open(out).convert("RGB"))
        height, width, _ = pixels.shape
        scene = pixels[: int(0.75 * height), : int(0.55 * width)]
        plots = pixels[: int(0.6 * height), int(0.55 * width):]
        checks = {
            # the table seen from above and behind the robot covers a good part of the 3D view
            "no table in the 3D view": _share(scene, TABLE_COLOR) > 0.05,
            # the pan (blue) and dust_1 (red, lit: darker) on it, and their importance curves
            "no dust pan in the 3D view": _share(scene, (0, 0, 255), 40) > 0.002,
            "no dust_1 in the 3D view": _share(scene, (255, 0, 0), 60) > 0.0001,
            "no dust_1 importance curve": _share(plots, (255, 0, 0), 60) > 0.0005,
            "no dust_pan importance curve": _share(plots, (0, 0, 255), 60) > 0.0005,
        }
        return [what for what, seen in checks.items() if not seen]

    script = _script()
    rrd = script.record_demo_session(tmp_path / "sessions")
    out = script.screenshot(rrd, tmp_path / "rerun.png", settle=10.0, browser=browser,
                            drawn=lambda path: not missing(path))
    assert not missing(out), missing(out)
