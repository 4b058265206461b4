"""The transform tree of one recording, resolved at many times at once.

Each link ``parent -> child`` is either static (one transform) or a time series. A link is read
at the query times by interpolating its position linearly and slerping its rotation (scipy's
``Slerp``) between the two samples around each time; a chain of links from the world frame to a
frame is composed with batched scipy ``Rotation`` products over all times. A link is observed at
a time when one of its samples lies within ``max_gap`` of it; by default 2.5 of its median
sample periods.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from functools import cached_property

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from workbench.io.bags import LinkSamples

DEFAULT_GAP_PERIODS = 2.5
"""A link is unobserved where its nearest sample is farther than this many median periods."""


@dataclass(frozen=True)
class Link:
    """One link of the tree with its samples sorted by time (repeated stamps keep the last).

    Attributes
    ----------
    parent, child : str
    times : (n,) array, seconds from the tree's origin, strictly increasing
    positions : (n, 3) array, metres;  quaternions : (n, 4) array, ``(x, y, z, w)``
    static : bool, published on ``/tf_static`` (its last transform holds at every time)
    """

    parent: str
    child: str
    times: np.ndarray
    positions: np.ndarray
    quaternions: np.ndarray
    static: bool

    @property
    def period(self) -> float:
        """Median time between samples, seconds (NaN for a static or single-sample link)."""
        if self.static or len(self.times) < 2:
            return float("nan")
        return float(np.median(np.diff(self.times)))

    def default_gap(self) -> float:
        """``DEFAULT_GAP_PERIODS`` median periods (0 for a single-sample dynamic link)."""
        period = self.period
        return 0.0 if np.isnan(period) else DEFAULT_GAP_PERIODS * period

    @cached_property
    def _slerp(self) -> Slerp:
        return Slerp(self.times, Rotation.from_quat(self.quaternions))

    def at(self, t: np.ndarray, gap: float | None = None) -> tuple[np.ndarray, Rotation]:
        """The link's transform at times ``t (T,)``: positions ``(T, 3)`` and rotations ``(T,)``.

        Times before the first or after the last sample take that sample. With ``gap``, a time
        between two samples farther apart than ``gap`` takes the nearer one (nothing is
        interpolated across a tracking gap).
        """
        t = np.asarray(t, dtype=float)
        if self.static or len(self.times) == 1:
            positions = np.broadcast_to(self.positions[-1], (len(t), 3)).copy()
            return positions, Rotation.from_quat(np.tile(self.quaternions[-1], (len(t), 1)))
        s = self.times
        q = np.clip(t, s[0], s[-1])
        if gap is not None:
            i = np.clip(np.searchsorted(s, q, side="right") - 1, 0, len(s) - 2)
            lo, hi = s[i], s[i + 1]
            q = np.where(hi - lo > gap, np.where(q - lo <= hi - q, lo, hi), q)
        positions = np.column_stack([np.interp(q, s, self.positions[:, k]) for k in range(3)])
        return positions, self._slerp(q)

    def nearest_distance(self, t: np.ndarray) -> np.ndarray:
        """``(T,)`` seconds from each time to the nearest sample (0 for a static link)."""
        t = np.asarray(t, dtype=float)
        if self.static:
            return np.zeros(len(t))
        s = self.times
        i = np.searchsorted(s, t)
        left = s[np.clip(i - 1, 0, len(s) - 1)]
        right = s[np.clip(i, 0, len(s) - 1)]
        return np.minimum(np.abs(t - left), np.abs(right - t))


def _link(samples: LinkSamples, origin_ns: int) -> Link:
    order = np.argsort(samples.stamps, kind="stable")
    stamps = samples.stamps[order]
    keep = np.ones(len(stamps), dtype=bool)
    keep[:-1] = stamps[1:] != stamps[:-1]  # equal stamps: the last one published wins
    rows = order[keep]
    quaternions = samples.quaternions[rows]
    norms = np.linalg.norm(quaternions, axis=1)
    finite = np.all(np.isfinite(norms)) and np.all(np.isfinite(samples.translations))
    if not finite or np.any(norms < 1e-9):
        raise ValueError(
            f"link {samples.parent} -> {samples.child}: a transform has a zero or non-finite "
            "quaternion or translation"
        )
    return Link(
        parent=samples.parent,
        child=samples.child,
        times=(samples.stamps[rows] - origin_ns) / 1e9,
        positions=samples.translations[rows],
        quaternions=quaternions / norms[:, None],
        static=samples.static,
    )


def _compose(first: tuple[np.ndarray, Rotation], second: tuple[np.ndarray, Rotation]):
    """``T1 T2`` for batched transforms ``(positions (T, 3), rotations (T,))``."""
    (p1, r1), (p2, r2) = first, second
    return p1 + r1.apply(p2), r1 * r2


def _inverse(transform: tuple[np.ndarray, Rotation]):
    p, r = transform
    inverse = r.inv()
    return -inverse.apply(p), inverse


class TransformTree:
    """The links of one recording, each frame with at most one parent.

    Parameters
    ----------
    samples : sequence of LinkSamples
        From ``workbench.io.bags.read_transforms``.
    source : str
        What the tree was read from (named in every error).
    """

    def __init__(self, samples: Sequence[LinkSamples], source: str) -> None:
        self.source = source
        dynamic = [s.stamps for s in samples if not s.static and len(s.stamps)]
        every = dynamic or [s.stamps for s in samples if len(s.stamps)]
        self.origin_ns = int(min(int(stamps.min()) for stamps in every)) if every else 0
        """Nanosecond stamp of the earliest dynamic sample: time 0 of ``Link.times``."""
        self.links: dict[str, Link] = {}
        for item in samples:
            if item.child in self.links and self.links[item.child].parent != item.parent:
                raise ValueError(
                    f"{source}: frame {item.child!r} has two parents, {self.links[item.child].parent!r} "
                    f"and {item.parent!r}; a transform tree gives each frame one parent"
                )
            self.links[item.child] = _link(item, self.origin_ns)
        self.frames = tuple(sorted({n for link in self.links.values() for n in (link.parent, link.child)}))

    def require(self, name: str, role: str) -> None:
        """Raise a ``ValueError`` naming ``name`` (the ``role`` it was given for) when it is not a
        frame of the tree, listing the frames that are."""
        if name not in self.frames:
            raise ValueError(
                f"{self.source}: {role} {name!r} is not in the transform tree; frames present: "
                f"{', '.join(self.frames)}"
            )

    def _ancestors(self, frame: str) -> list[str]:
        path = [frame]
        while path[-1] in self.links:
            parent = self.links[path[-1]].parent
            if parent in path:
                loop = " -> ".join([*path[path.index(parent):], parent])
                raise ValueError(f"{self.source}: the transform tree has a loop: {loop}")
            path.append(parent)
        return path

    def chain(self, frame: str, world: str) -> list[tuple[Link, bool]]:
        """The links from ``world`` to ``frame``, each with True where it is walked backwards
        (from child to parent: ``world`` lies below the frames' common ancestor).

        Raises a ``ValueError`` naming the missing link when the two are not connected.
        """
        up_frame, up_world = self._ancestors(frame), self._ancestors(world)
        common = next((name for name in up_frame if name in up_world), None)
        if common is None:
            top, top_world = up_frame[-1], up_world[-1]
            below = f" (through {' -> '.join(reversed(up_frame))})" if len(up_frame) > 1 else ""
            raise ValueError(
                f"{self.source}: broken transform tree: {frame!r}{below} does not connect to {world!r}; "
                f"the link to {top!r} from {top_world!r} or a frame below it is missing "
                f"(no transform in the bag has child_frame_id {top!r})"
            )
        backwards = [(self.links[name], True) for name in up_world[: up_world.index(common)]]
        forwards = [(self.links[name], False) for name in reversed(up_frame[: up_frame.index(common)])]
        return backwards + forwards

    def pose(
        self, frame: str, world: str, t: np.ndarray, max_gap: float | None = None, hold_gaps: bool = True
    ) -> tuple[np.ndarray, Rotation]:
        """Pose of ``frame`` in ``world`` at times ``t (T,)``: positions ``(T, 3)``, rotations ``(T,)``.

        With ``hold_gaps``, a dynamic link is not interpolated across a gap wider than its
        ``max_gap`` (default ``Link.default_gap``): such times take the nearer sample.
        """
        t = np.asarray(t, dtype=float)
        pose = (np.zeros((len(t), 3)), Rotation.identity(len(t)))
        for link, backwards in self.chain(frame, world):
            gap = (link.default_gap() if max_gap is None else max_gap) if hold_gaps else None
            step = link.at(t, gap)
            pose = _compose(pose, _inverse(step) if backwards else step)
        return pose

    def observed(self, frame: str, world: str, t: np.ndarray, max_gap: float | None = None) -> np.ndarray:
        """``(T,)`` bool: every dynamic link from ``world`` to ``frame`` has a sample within its
        ``max_gap`` (default ``Link.default_gap``) of each time."""
        t = np.asarray(t, dtype=float)
        seen = np.ones(len(t), dtype=bool)
        for link, _ in self.chain(frame, world):
            if not link.static:
                gap = link.default_gap() if max_gap is None else max_gap
                seen &= link.nearest_distance(t) <= gap * (1 + 1e-9) + 1e-12
        return seen

    def clock(self, frame: str, world: str) -> Link:
        """The dynamic link nearest ``frame`` on its chain from ``world``: its stamps are the
        frame's own sample times (normally the frame's own link)."""
        for link, _ in reversed(self.chain(frame, world)):
            if not link.static:
                return link
        raise ValueError(
            f"{self.source}: {frame!r} never moves: every link from {world!r} to it is static "
            "(on /tf_static), so it has no sample times"
        )
