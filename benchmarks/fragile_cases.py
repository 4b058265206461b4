"""The model's fragile cases (issue 24), one figure each: run before and after a change.

``python benchmarks/fragile_cases.py [--only convergence,evidence,...]`` prints, per case, the
figure the issue quotes. It uses only the public API (and the two-frame generator of the tests),
so it also runs against an older checkout (``PYTHONPATH=<checkout>``) for the "before" figures;
a case that the checkout cannot run prints why.
"""

from __future__ import annotations

import argparse
import sys
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from _two_frames import true_movement, two_frame_demos, with_availability  # noqa: E402

from workbench.io import load_dataset  # noqa: E402
from workbench.model import TPGMM, Demonstration, TaskParameters  # noqa: E402


def _quiet_fit(**params):
    def fit(demos):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            return TPGMM(**params).fit(demos)
    return fit


def convergence() -> None:
    """Case 1: TPGMM(n_components=6).fit(load_dataset().demos)."""
    demos = load_dataset().demos
    model = _quiet_fit(n_components=6)(demos)
    last = np.diff(model.log_likelihood_history_)[-1]
    longer = _quiet_fit(n_components=6, max_iter=model.n_iter_ + 30, min_iter=model.n_iter_ + 30)(demos)
    print(f"convergence: stops at iteration {model.n_iter_} (converged_={model.converged_}), last change "
          f"{last:+.3g}, LL {model.log_likelihood_:.5f}; 30 more iterations move LL by "
          f"{abs(longer.log_likelihood_ - model.log_likelihood_):.3g} (tol 1e-5, bound 3e-4)")


def _rmse(rep, truth) -> float:
    return float(np.sqrt(((rep.mean - truth) ** 2).sum(1).mean()))


def evidence_in_demos() -> None:
    """Case 2: an irrelevant frame at a random pose observed throughout one of six demos."""
    worst_importance, ratios = 0.0, []
    for seed in range(3):
        demos = two_frame_demos(seed, n_frames=3)
        masks = [np.column_stack([m.available[:, :2], np.full(m.n_steps, k == 0)])
                 for k, m in enumerate(demos)]
        one = _quiet_fit(n_components=5)(with_availability(demos, masks))
        two = _quiet_fit(n_components=5)([Demonstration(m.data, m.A[:, :2], m.b[:, :2]) for m in demos])
        for held in two_frame_demos(seed + 100, n_demos=3, n_frames=3):
            t = held.data[:, 0]
            truth = true_movement(t, held.A[0], held.b[0])
            rep = one.reproduce(t, held.task)
            base = two.reproduce(t, TaskParameters(held.A[:, :2], held.b[:, :2]))
            worst_importance = max(worst_importance, float(rep.importance[:, 2].max()))
            ratios.append((_rmse(rep, truth), _rmse(base, truth)))
    with_frame, without = np.mean(ratios, axis=0)
    print(f"evidence in demos: importance of the frame seen in 1 of 6 demos {worst_importance:.3f} (<= 0.1); "
          f"held-out RMSE {with_frame:.3f} against {without:.3f} without the frame "
          f"({with_frame / without:.2f} x, <= 1.2)")


def _seen_at_one_step(demos):
    masks = []
    for k, demo in enumerate(demos):
        available = demo.available.copy()
        available[:, 2] = False
        if k == 0:
            available[50, 2] = True
        masks.append(available)
    return with_availability(demos, masks)


def time_weights() -> None:
    """Case 3: a frame observed at one step of one demonstration, visible at reproduction; with
    item 2's demonstration count (default) and without it (min_demonstrations=1), so that the
    figure is the time weights' own."""
    for params in ({}, {"min_demonstrations": 1}):
        moved = {"components": 0.0, "frames": 0.0}
        weights = 0.0
        for seed in range(3):
            model = _quiet_fit(n_components=5, **params)(_seen_at_one_step(two_frame_demos(seed, n_frames=3)))
            demo = two_frame_demos(seed + 100, n_demos=1, n_frames=3)[0]
            t = demo.data[:, 0]
            hidden = demo.available.copy()
            hidden[:, 2] = False
            for fusion in moved:
                seen = model.reproduce(t, demo.task, fusion=fusion)
                unseen = model.reproduce(t, TaskParameters(demo.A, demo.b, hidden), fusion=fusion)
                moved[fusion] = max(moved[fusion], float(np.abs(seen.mean - unseen.mean).max()))
                if fusion == "frames":
                    weights = max(weights, float(np.abs(seen.weights - unseen.weights).max()))
        label = ", ".join(f"{k}={v}" for k, v in params.items()) or "default min_demonstrations"
        print(f"time weights ({label}): the one-step frame moves the reproduction by "
              f"{moved['components']:.4f} (components) / {moved['frames']:.4f} (frames fusion) (< 0.05), "
              f"the frames fusion's time weights by {weights:.4f} (equal mean over 3 frames: ~0.33)")


def relative_reg() -> None:
    """Case 4: reg_mode="relative", one fixed frame, 6 demos x 20 steps, K = 10."""
    rng = np.random.default_rng(0)
    t = np.linspace(0.0, 1.0, 20)
    demos = [Demonstration(np.column_stack([t, np.sin(3 * t) + 0.05 * rng.standard_normal(20)]),
                           np.eye(2)[None], np.zeros((1, 2))) for _ in range(6)]
    for reg in (1e-4, 0.1):
        try:
            model = _quiet_fit(n_components=10, reg_mode="relative", reg=reg)(demos)
            result = f"fits, smallest eigenvalue {np.linalg.eigvalsh(model.covariances_).min():.3g}"
        except ValueError as error:
            result = f"{type(error).__name__}: {str(error)[:90]}"
        print(f"relative reg (reg={reg:g}): {result}")


def sampling() -> None:
    """Case 5: cross-time covariances of sample() under a 90 degree world rotation."""
    demos = two_frame_demos(3)
    model = _quiet_fit(n_components=4)(demos)
    held = two_frame_demos(77, n_demos=1)[0]
    t, task = held.data[:, 0], held.task
    R = np.array([[0.0, -1.0], [1.0, 0.0]])
    turn = np.eye(3)
    turn[1:, 1:] = R
    turned = TaskParameters(turn @ task.A, task.b @ turn.T, task.available)
    steps = [10, 45, 80]

    def cross(task_, seed):
        draws = model.sample(20000, t, task_, random_state=seed)[:, steps]
        centred = draws - draws.mean(0)
        return np.einsum("kad,kbe->abde", centred, centred) / len(draws)

    base, rotated = cross(task, 1), R.T @ cross(turned, 2) @ R
    scale = np.sqrt(np.einsum("abdd->a", base))[:, None]
    worst = np.abs(rotated - base) / (scale * scale.T)[..., None, None]
    print(f"sampling: cross-time covariances change by {worst.max():.3f} under a 90 degree turn "
          "(normalised; sampling error ~0.01)")


def nan_placeholders() -> None:
    """Case 6: NaN in A and b where a frame is unobserved."""
    demo = next(m for m in load_dataset().demos if not m.available.all())
    A, b = np.array(demo.A), np.array(demo.b)
    hidden = ~demo.available
    A[hidden], b[hidden] = np.nan, np.nan
    results = []
    for kind in (Demonstration, TaskParameters):
        try:
            args = (demo.data, A, b) if kind is Demonstration else (A, b)
            made = kind(*args, demo.available)
            results.append(f"{kind.__name__} accepted (finite: {bool(np.all(np.isfinite(made.A)))})")
        except ValueError as error:
            results.append(f"{kind.__name__}: {error}")
    print(f"NaN placeholders ({int(hidden.sum())} hidden steps): " + "; ".join(results))


CASES = {
    "convergence": convergence, "evidence": evidence_in_demos, "time": time_weights,
    "relative": relative_reg, "sampling": sampling, "nan": nan_placeholders,
}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--only", default=",".join(CASES), help=f"comma-separated of {', '.join(CASES)}")
    args = parser.parse_args()
    for name in args.only.split(","):
        try:
            CASES[name]()
        except Exception as error:  # an older checkout may lack what a case needs
            print(f"{name}: cannot run here ({type(error).__name__}: {error})")


if __name__ == "__main__":
    main()
