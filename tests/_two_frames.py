"""Two-frame planar problems: the movement starts along a curve fixed in frame 0 (the start frame)
and ends along a curve fixed in frame 1 (the end frame). Seeded, for the evidence tests."""

from __future__ import annotations

import numpy as np

from workbench.model import Demonstration

START, END = 0, 1


def _planar_frame(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """A frame on ``xi = [t, x, y]`` that leaves time alone: a random rotation and position."""
    angle = rng.uniform(-np.pi, np.pi)
    A = np.eye(3)
    A[1:, 1:] = [[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]]
    b = np.array([0.0, *rng.uniform(-1.0, 1.0, size=2)])
    return A, b


def _blend(t: np.ndarray) -> np.ndarray:
    """Smooth step from 0 (t <= 0.3) to 1 (t >= 0.7)."""
    s = np.clip((t - 0.3) / 0.4, 0.0, 1.0)
    return s * s * (3.0 - 2.0 * s)


def true_movement(t: np.ndarray, A: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The noise-free ``(x, y)`` of the movement for frames ``A (P, 3, 3)``, ``b (P, 3)``: ``(T, 2)``."""
    start_local = 0.4 * np.column_stack([t, 0.5 * np.sin(np.pi * t)])
    end_local = 0.4 * np.column_stack([t - 1.0, 0.3 * np.sin(2.0 * np.pi * (1.0 - t))])
    start = start_local @ A[START, 1:, 1:].T + b[START, 1:]
    end = end_local @ A[END, 1:, 1:].T + b[END, 1:]
    s = _blend(t)[:, None]
    return (1.0 - s) * start + s * end


def two_frame_demos(
    seed: int, n_demos: int = 6, n_steps: int = 100, n_frames: int = 2, noise: float = 0.005
) -> list[Demonstration]:
    """``n_demos`` demonstrations with every frame observed; frames beyond the second are
    irrelevant random frames (the movement does not depend on them)."""
    rng = np.random.default_rng(seed)
    t = np.linspace(0.0, 1.0, n_steps)
    demos = []
    for _ in range(n_demos):
        frames = [_planar_frame(rng) for _ in range(n_frames)]
        A = np.stack([f[0] for f in frames])
        b = np.stack([f[1] for f in frames])
        xy = true_movement(t, A, b) + noise * rng.normal(size=(n_steps, 2))
        demos.append(Demonstration(np.column_stack([t, xy]), A, b))
    return demos


def with_availability(demos: list[Demonstration], available: list[np.ndarray]) -> list[Demonstration]:
    """The same demonstrations with other availability masks ``(T, P)``."""
    return [Demonstration(m.data, m.A, m.b, a) for m, a in zip(demos, available, strict=True)]


def start_frame_seen_until(demos: list[Demonstration], t_seen: float) -> list[Demonstration]:
    """The start frame observed only while ``t < t_seen``."""
    masks = []
    for m in demos:
        mask = m.available.copy()
        mask[m.data[:, 0] >= t_seen, START] = False
        masks.append(mask)
    return with_availability(demos, masks)
