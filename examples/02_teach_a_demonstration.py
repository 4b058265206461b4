"""Teach a demonstration through the Session API: move a frame, record a movement there (here the
model's own reproduction, nudged) and add it; the model is refitted on the larger set.

    python examples/02_teach_a_demonstration.py
"""

import tempfile
from pathlib import Path

import numpy as np

from workbench.session import Session

session = Session()  # the bundled demonstrations, the task's default K
name = session.movable_frames[0]
x, y, yaw = session.poses[name]
session.move_frame(name, x=x + 0.05, y=y)  # the frame where the new demonstration is taught
samples = np.column_stack([session.t, session.reproduction.mean])
samples[:, 1] += 0.01 * np.sin(np.linspace(0.0, np.pi, len(samples)))  # a slightly different path
before = session.demoset.n_demos
session.add_demonstration(samples)
print(f"taught with {name} at ({x + 0.05:.2f}, {y:.2f}): {before} -> {session.demoset.n_demos} "
      f"demonstrations, K = {session.model.n_components}, {session.model.n_iter_} EM iterations")
with tempfile.TemporaryDirectory() as folder:
    path = session.save_dataset(Path(folder) / "taught.npz")
    print(f"saved the set as {Path(path).name} (+ .json)")
