"""Run the simulated robot: it tracks the reproduction and waits while an occluded frame leaves the
model unsure (its precision below the gate), then carries on once the frame is seen again.

    python examples/03_run_the_robot.py
"""

from workbench.session import Session

session = Session()
frame = session.movable_frames[1]  # the first dust area
t0, t1 = session.time_range
run = session.execute(occlusions={frame: [(0.1 * t1, 0.6 * t1)]})  # wall-time window it is unseen
print(f"{'completed' if run.completed else 'stopped'} in {run.duration:.2f} s of wall time "
      f"(the movement takes {t1 - t0:g} s)")
for name, (w0, w1) in run.waits:
    print(f"  waited for {name} from {w0:.2f} to {w1:.2f} s")
if not run.waits:
    print("  never waited")
