"""A running robot sends what a person can see, at a bounded rate (#29: in a browser without a
GPU, one full redraw of path and plots per control step starved the user's clicks): the robot's
pose at most every TOOL_PERIOD, its path and plots at most every RUN_REDRAW_PERIOD, and the final
state always. Upper bounds only: a slower machine sends less, never more."""

from __future__ import annotations

import time

from test_server import Connection, running_app

from workbench.server.panels.robot import RUN_REDRAW_PERIOD, TOOL_PERIOD


def test_a_run_sends_its_pose_path_and_plots_at_bounded_rates():
    with running_app() as app:
        conn = Connection(app)
        robot = conn.view.robot
        n0 = len(conn.client.messages())
        started = time.monotonic()
        robot.run_button.value = True
        deadline = started + 120
        while not (robot.run is not None and not robot.running and robot.run.finished):
            assert time.monotonic() < deadline, "the run did not end"
            time.sleep(0.05)
        conn.settle()
        elapsed = time.monotonic() - started
        sent = conn.client.messages()[n0:]
        steps = len(robot.run.result().wall_time)
        poses = [m for m in sent if m["type"] == "SetPositionMessage" and m["name"] == "/tool"]
        paths = [m for m in sent if m["type"] == "SceneNodeUpdateMessage" and m["name"] == "/robot/path"
                 and "points" in m["updates"]]
        assert steps > 100  # a whole run at 20 Hz
        assert 5 <= len(poses) <= elapsed / TOOL_PERIOD + 3 < steps
        assert 2 <= len(paths) <= elapsed / RUN_REDRAW_PERIOD + 3
        # The final state is drawn: one segment per control step.
        assert robot.path.points.shape == (steps - 1, 2, 3)
        conn.close()


def test_the_robot_plots_label_their_axes():
    with running_app() as app:
        conn = Connection(app)
        titles = ("Robot: phase over wall time (waiting shaded)", "Robot: log10 precision at the next step")

        def plots() -> dict:
            return {m["props"]["title"]: m["props"] for m in conn.client.messages("GuiUplotMessage")}

        assert conn.client.wait_for(lambda: set(titles) <= set(plots()))
        for title in titles:
            x_axis, y_axis = plots()[title]["axes"]
            assert x_axis["label"] == "wall time [s]" and y_axis["label"]
        conn.close()
