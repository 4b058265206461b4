"""A remembered frame in the browser (issue 23): ticking "remember" and unticking "observed" puts
the frame's ghost, its uncertainty circle and the paper's dashed path into the page's scene."""

from __future__ import annotations

import numpy as np
import pytest
from browser_driver import WorkbenchPage, wait_until

pytestmark = pytest.mark.browser

_NODE_JS = """(name) => {
  const node = window.__viserSceneTree.getState()[name];
  if (!node) return null;
  const props = node.message.props;
  const ref = window.__viserMutable.nodeRefFromName[name];
  return {visible: ref ? ref.visible : null, opacity: props.opacity ?? null,
          points: props.points ? Array.from(props.points) : null};
}"""


def _node(tab: WorkbenchPage, name: str) -> dict | None:
    return tab.page.evaluate(_NODE_JS, name)


def test_remember_then_unobserved_shows_the_ghost_and_its_circle(tab: WorkbenchPage) -> None:
    remember = tab.checkbox("dust_1", "remember")
    assert not remember.is_checked()  # off by default: the paper
    remember.check()
    tab.wait_event("set_remember", lambda a: a == {"name": "dust_1", "flag": True})
    tab.checkbox("dust_1", "observed").uncheck()
    tab.wait_event("set_observed", lambda a: a == {"name": "dust_1", "flag": False})
    tab.click("Playback", "Play")  # time goes on: the uncertainty grows
    tab.wait_event("play")
    ghost = wait_until(lambda: (n := _node(tab, "/ghosts/dust_1")) and n["visible"] and n,
                       "the ghost of dust_1 to be shown")
    assert ghost["visible"]
    shape = _node(tab, "/ghosts/dust_1/shape")
    assert shape is not None and 0 < shape["opacity"] < 0.35
    assert tab.scene_label("/ghosts/dust_1/label") == "dust_1 (remembered)"
    def radius() -> np.ndarray | None:
        ring = _node(tab, "/ghosts/dust_1/uncertainty")
        if not ring or not ring["points"]:
            return None
        r = np.linalg.norm(np.asarray(ring["points"], dtype=float).reshape(-1, 3)[:, :2], axis=1)
        return r if r.min() > 0 else None

    first = wait_until(lambda: (r := radius()) is not None and [r], "the uncertainty circle of dust_1")[0]
    assert np.ptp(first) < 1e-3 * first.max()  # a circle about the ghost's origin
    wait_until(lambda: (r := radius()) is not None and r.min() > 1.05 * first.max(),
               "the uncertainty circle to grow while the time goes on")
    dropped = wait_until(lambda: (n := _node(tab, "/reproduction/dropped")) and n["visible"] and n,
                         "the paper's dashed path")
    assert dropped["visible"]
