"""Fit a TP-GMM on the bundled dust-sweeping demonstrations and reproduce the movement with a frame
hidden: the model regresses over the frames it sees, and its precision says where it is unsure.

    python examples/01_fit_and_reproduce.py
"""

import numpy as np

from workbench import io
from workbench.model import TPGMM

demoset = io.load_dataset()  # the bundled set; its task says how the frames move
task = demoset.task
model = TPGMM(n_components=task.default_n_components).fit(demoset.demos)
print(f"fitted K = {model.n_components} on {demoset.n_demos} demonstrations in {model.n_iter_} iterations")

t = task.times()
hidden = task.movable_frames[-1]
for available in ({}, {hidden: False}):  # every frame seen, then one frame never seen
    frames = task.task_parameters(task.default_poses, t, available)
    rep = model.reproduce(t, frames)
    seen = [name for name, flag in zip(task.frame_names, rep.available.any(axis=0), strict=True) if flag]
    print(f"seen {', '.join(seen)}: ends at {np.round(rep.mean[-1], 3).tolist()}, "
          f"log precision {rep.log_precision.min():.1f} .. {rep.log_precision.max():.1f}")
