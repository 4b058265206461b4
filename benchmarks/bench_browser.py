"""In a real browser: time from an input change to the updated importance plot.

Starts ``workbench serve`` on a free loopback port and opens it in headless Debian Chromium. For
each change the clock starts in the page at the DOM ``input`` event of the field (what the
person's typing or click produces) and stops when the page's "Frame importance" uPlot chart has
drawn data whose values differ from before the change (its ``draw`` hook after ``setData``):
browser -> websocket -> server (Session, GMR, plot data) -> websocket -> React -> uPlot.
Two kinds of change, ``--changes`` each (20):

* ``yaw``: typing a new yaw for dust 1 in its numeric field (move_frame, new reproduction);
* ``observed``: ticking / unticking dust 2's "observed" box (set_observed).

Prints p50 / p95 / max in milliseconds. Software WebGL (SwiftShader) on a 2-core machine is
slow at drawing the 3D scene, which competes with the page for the CPU; numbers on a machine
with a GPU are lower. Usage::

    .venv/bin/python benchmarks/bench_browser.py [--changes 20]
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests" / "browser"))

from browser_driver import (  # noqa: E402
    IMPORTANCE_TITLE,
    VIEWPORT,
    WorkbenchPage,
    WorkbenchServer,
    launch_chromium,
    require_playwright,
)

# Installs the probe: ``window.__bench.arm()`` before a change; ``__bench.elapsed()`` is the time
# from the next DOM input event to the next draw of the importance chart with new data.
PROBE_JS = """(title) => {
  const find = () => Object.values(window.__viserTestpoints.uplots).map(e => e.chart)
    .find(c => (c.root.querySelector('.u-title') || {}).textContent?.startsWith(title));
  const b = window.__bench = {start: null, end: null, before: null, chart: null};
  const changed = (data) => data !== b.before && data.some((a, k) => k > 0 && (
    a.length !== b.before[k].length || a.some((v, i) => v !== b.before[k][i])));
  const hook = (u) => {
    if (b.start !== null && b.end === null && changed(u.data)) b.end = performance.now();
  };
  b.install = () => {
    const chart = find();
    if (chart !== b.chart) {  // (re)attach if the chart was rebuilt
      chart.hooks.draw = chart.hooks.draw || [];
      chart.hooks.draw.push(hook);
      b.chart = chart;
    }
  };
  b.arm = () => { b.install(); b.start = null; b.end = null; b.before = b.chart.data; };
  b.elapsed = () => (b.start !== null && b.end !== null) ? b.end - b.start : null;
  document.addEventListener('input', () => { if (b.start === null) b.start = performance.now(); },
                            true);
  b.install();
}"""


def measure(tab: WorkbenchPage, change, n: int, pause: float) -> np.ndarray:
    """``n`` latencies (ms) of ``change(i)``, each from its input event to the new plot."""
    out = []
    for i in range(n):
        tab.page.evaluate("() => window.__bench.arm()")
        change(i)
        tab.page.wait_for_function("() => window.__bench.elapsed() !== null", timeout=30_000)
        out.append(tab.page.evaluate("() => window.__bench.elapsed()"))
        time.sleep(pause)  # let the page settle (no backlog from the previous change)
    return np.asarray(out, dtype=float)


def report(name: str, ms: np.ndarray) -> None:
    p50, p95 = np.percentile(ms, [50, 95])
    print(f"{name:>9}: n={len(ms)}  p50 {p50:7.1f} ms  p95 {p95:7.1f} ms  "
          f"min {ms.min():7.1f}  max {ms.max():7.1f}")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--changes", type=int, default=20, help="changes of each kind (20)")
    parser.add_argument("--pause", type=float, default=0.3, help="seconds between changes")
    args = parser.parse_args(argv)
    print(f"load average before: {' '.join(f'{v:.2f}' for v in os.getloadavg())} "
          f"on {os.cpu_count()} CPUs")
    with tempfile.TemporaryDirectory() as tmp, WorkbenchServer(Path(tmp) / "sessions") as server:
        with require_playwright()() as playwright:
            browser = launch_chromium(playwright)
            context = browser.new_context(viewport=VIEWPORT)
            tab = WorkbenchPage(context.new_page(), server).open()
            tab.dismiss_notifications()
            tab.page.evaluate(PROBE_JS, IMPORTANCE_TITLE)
            yaw = tab.folder("dust_1").get_by_label("yaw [deg]", exact=True)
            observed = tab.checkbox("dust_2", "observed")
            measure(tab, lambda i: yaw.fill(str(10 + i)), 2, args.pause)  # warm-up

            def type_yaw(i: int) -> None:
                yaw.fill(str(20 + 3 * i))

            def toggle(i: int) -> None:
                observed.set_checked(i % 2 == 1)

            yaw_ms = measure(tab, type_yaw, args.changes, args.pause)
            toggle_ms = measure(tab, toggle, args.changes, args.pause)
            context.close()
            browser.close()
    print(f"input change -> updated importance plot, in the browser ({VIEWPORT['width']}x"
          f"{VIEWPORT['height']}, headless Chromium, software WebGL):")
    report("yaw", yaw_ms)
    report("observed", toggle_ms)
    report("all", np.concatenate([yaw_ms, toggle_ms]))
    print(f"load average after: {' '.join(f'{v:.2f}' for v in os.getloadavg())}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
