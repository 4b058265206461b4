"""Demonstrations and task parameters: validated containers of frames ``(A, b)`` and availability.

Conventions (DESIGN.md): a data point is ``xi = [t, x_1..x_D]`` of dimension ``d = D + 1``;
a frame ``j`` at step ``n`` is ``(A[n, j], b[n, j])`` acting on the whole ``xi``; global to local is
``solve(A, xi - b)``; ``available[n, j]`` is True where frame ``j`` is observed at step ``n``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

MAX_CONDITION = 1e12
"""A frame whose ``A`` has a condition number above this is treated as singular."""


def _broadcast_frames(
    A: np.ndarray, b: np.ndarray, available: np.ndarray | None, n_steps: int | None, what: str,
    invertible: bool = False,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Validate and broadcast ``A``, ``b``, ``available`` to ``(T, P, d, d)``, ``(T, P, d)``, ``(T, P)``.

    The results are read-only copies: changing the caller's arrays later cannot bypass the checks.
    ``invertible=True`` skips the condition numbers of ``A`` (the caller has bounded them).
    """
    A = _owned(A, float)
    b = _owned(b, float)
    if A.ndim == 3:
        if n_steps is None:
            raise ValueError(
                f"{what}: A of shape {A.shape} needs a number of time steps; pass A (T, P, d, d)"
            )
        A = np.broadcast_to(A, (n_steps, *A.shape))
    if A.ndim != 4 or A.shape[-1] != A.shape[-2]:
        raise ValueError(f"{what}: A must have shape (T, P, d, d) or (P, d, d), got {A.shape}")
    T, P, d, _ = A.shape
    if n_steps is not None and T != n_steps:
        raise ValueError(f"{what}: A has {T} time steps but the data has {n_steps}")
    if P < 1:
        raise ValueError(f"{what}: at least one frame is needed, got A of shape {A.shape}")
    if b.ndim == 2:
        b = np.broadcast_to(b, (T, *b.shape))
    if b.shape != (T, P, d):
        raise ValueError(f"{what}: b must have shape {(T, P, d)} or {(P, d)}, got {b.shape}")
    if available is None:
        available = np.ones((T, P), dtype=bool)
    else:
        available = _owned(available, None)
        if available.dtype != bool:
            if not np.all(np.isin(available, (0, 1))):
                raise ValueError(f"{what}: available must be boolean (True where a frame is observed)")
            available = available.astype(bool)
        if available.ndim == 1:
            available = np.broadcast_to(available, (T, *available.shape))
        if available.shape != (T, P):
            raise ValueError(f"{what}: available must have shape {(T, P)} or {(P,)}, got {available.shape}")
    A = _finite_where_observed(A, available, np.eye(d), f"{what}: A")
    b = _finite_where_observed(b, available, np.zeros(d), f"{what}: b")
    _check_every_step_observed(available, what)
    if not invertible:
        _check_invertible(A, available, what)
    return _read_only(A), _read_only(b), _read_only(available)


def _check_every_step_observed(available: np.ndarray, what: str) -> None:
    """Raise unless every step of ``available (T, P)`` has an observed frame."""
    empty = ~available.any(axis=1)
    if empty.any():
        n = int(np.flatnonzero(empty)[0])
        raise ValueError(
            f"{what}: step {n} has no observed frame ({int(empty.sum())} such steps); "
            "at least one frame (e.g. the fixed robot frame) must be observed at every step"
        )


def _finite_constant_frames(A, b, available, n_steps: int | None) -> bool:
    """Whether ``A (P, d, d)``, ``b (P, d)`` are finite float arrays and ``available`` a
    ``(n_steps, P)`` bool array: then :func:`_broadcast_frames` would only broadcast them and
    check that every step has an observed frame (the fast path of a Task's frames)."""
    if not (isinstance(A, np.ndarray) and isinstance(b, np.ndarray) and isinstance(available, np.ndarray)):
        return False
    if n_steps is None or A.dtype != float or b.dtype != float or available.dtype != bool or A.ndim != 3:
        return False
    P, d = A.shape[0], A.shape[-1]
    # a finite sum means finite entries (an inf or a NaN makes it inf or NaN; an overflow of
    # finite entries only takes the slow path)
    return (
        P >= 1 and A.shape == (P, d, d) and b.shape == (P, d) and available.shape == (n_steps, P)
        and math.isfinite(A.sum()) and math.isfinite(b.sum())
    )


def _steps_of(array: np.ndarray, n_steps: int) -> np.ndarray:
    """A read-only view of ``array`` as ``(n_steps, *array.shape)``, the same
    memory at every step (stride 0: ``np.broadcast_to``'s result, without its overhead)."""
    if not (array.flags.c_contiguous or array.flags.f_contiguous):  # (a copy of a strided view)
        return np.broadcast_to(array, (n_steps, *array.shape))
    view = np.ndarray((n_steps, *array.shape), dtype=array.dtype, buffer=array, strides=(0, *array.strides))
    view.flags.writeable = False
    return view


def _finite_where_observed(
    array: np.ndarray, available: np.ndarray, fill: np.ndarray, what: str
) -> np.ndarray:
    """``array (T, P, ...)`` (an ``A`` or ``b``) checked finite where ``available (T, P)``, with the
    non-finite values of unobserved frames (NaN or inf: a tracker's "lost") replaced by ``fill``
    (the identity or 0), so that nothing downstream ever meets them. Raises where observed."""
    entry_axes = tuple(range(2, array.ndim))
    if broadcast_over_steps(array):  # one set of frames for every step: check each frame once
        finite = np.isfinite(array[0]).all(axis=tuple(a - 1 for a in entry_axes))  # (P,)
        bad = available & ~finite[None]
    else:
        finite = np.isfinite(array).all(axis=entry_axes)  # (T, P)
        bad = available & ~finite
    if bad.any():
        n, j = np.argwhere(bad)[0]
        raise ValueError(
            f"{what} has a non-finite value at step {n}, frame {j}, where the frame is observed; "
            f"give its pose there, or mark it unobserved (available[{n}, {j}] = False)"
        )
    if np.all(finite):
        return array
    if broadcast_over_steps(array):
        base = np.where(finite.reshape(-1, *([1] * len(entry_axes))), array[0], fill)
        return np.broadcast_to(base, array.shape)
    return np.where(finite.reshape(*finite.shape, *([1] * len(entry_axes))), array, fill)


def broadcast_over_steps(array: np.ndarray) -> bool:
    """Whether ``array (T, ...)`` is one step broadcast over all ``T > 1`` of them (stride 0)."""
    return array.shape[0] > 1 and array.strides[0] == 0


def _distinct_steps(array: np.ndarray) -> np.ndarray:
    """``array (T, ...)`` itself, or its first step where it is one step broadcast over all of
    them: the checks then look at each value once, not ``T`` times."""
    return array[:1] if broadcast_over_steps(array) else array


def _owned(array, dtype) -> np.ndarray:
    """A private copy of ``array`` (never a view of the caller's memory)."""
    return np.array(array, dtype=dtype, copy=True)


def _read_only(array: np.ndarray) -> np.ndarray:
    """``array`` made read-only (broadcast views of a private copy already are)."""
    if array.flags.writeable:
        array.setflags(write=False)
    return array


def constant_runs(keys: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Runs of equal consecutive rows of ``keys (N, m)``: first row of each run, run of each row."""
    change = np.ones(keys.shape[0], dtype=bool)
    change[1:] = np.any(keys[1:] != keys[:-1], axis=1)
    return np.flatnonzero(change), np.cumsum(change) - 1


def _check_invertible(A: np.ndarray, available: np.ndarray, what: str) -> None:
    """Raise if an observed frame's ``A`` has a condition number (``np.linalg.cond``) above
    ``MAX_CONDITION``; checks the first step of each run of equal frames only, for speed."""
    T, P, d, _ = A.shape
    if broadcast_over_steps(A):  # one set of frames at every step: each frame once
        seen = available.any(axis=0)
        frames = np.where(seen[:, None, None], A[0], np.eye(d))[None]
        steps = np.argmax(available, axis=0)[None]  # (1, P): where each frame is first observed
    else:  # frames are piecewise constant in time: the first step of each run of equal frames
        keys = np.where(available[..., None, None], A, np.eye(d)).reshape(T, -1)
        first, _ = constant_runs(keys)
        frames = keys[first].reshape(-1, P, d, d)
        steps = np.broadcast_to(first[:, None], (len(first), P))
    candidate = _condition_bound(frames) > MAX_CONDITION
    if not candidate.any():
        return
    cond = np.full(candidate.shape, 1.0)
    cond[candidate] = np.linalg.cond(frames[candidate])
    bad = ~np.isfinite(cond) | (cond > MAX_CONDITION)
    if bad.any():
        run, j = np.argwhere(bad)[0]
        n = int(steps[run, j])
        raise ValueError(
            f"{what}: A is singular (condition number {cond[run, j]:.3g}) at step {n}, frame {j}; "
            "a frame's A must be invertible (e.g. a rotation or a scaled reflection)"
        )


def _condition_bound(A: np.ndarray) -> np.ndarray:
    """An upper bound of ``np.linalg.cond(A)`` of frames ``(..., d, d)`` from ``det`` and the
    Frobenius norm alone (inf where singular): ``sigma_max <= |A|_F`` and
    ``sigma_min >= |det A| ((d - 1) / |A|_F^2)^((d - 1) / 2)`` (Guggenheimer, Edelman and Johnson,
    1995). One batched LU instead of an SVD per frame; only frames above the threshold get an SVD.
    """
    d = A.shape[-1]
    sign, logabsdet = np.linalg.slogdet(A)
    squared_norm = np.einsum("...ij,...ij->...", A, A)
    with np.errstate(divide="ignore", invalid="ignore"):
        log_bound = (
            0.5 * np.log(squared_norm)
            + 0.5 * (d - 1) * np.log(squared_norm / max(d - 1, 1))
            - logabsdet
        )
        return np.where(sign != 0, np.exp(np.minimum(log_bound, 700.0)), np.inf)


def _pose_covariances(
    pose_covariance, available: np.ndarray, dim: int, what: str
) -> np.ndarray | None:
    """Validate ``pose_covariance`` (``(T, P, d, d)``, ``(P, d, d)`` or ``(d, d)``) against
    ``available (T, P)``: finite everywhere (unlike ``A`` and ``b``, which may be NaN where a frame
    is not seen: a covariance is never a placeholder), symmetric and positive semi-definite where
    the frame is observed, set to zero where it is not. None, or zero everywhere, is None (the
    paper's exactly known frames).
    """
    if pose_covariance is None:
        return None
    T, P = available.shape
    cov = np.array(pose_covariance, dtype=float)
    d = dim
    if cov.ndim not in (2, 3, 4) or cov.shape[-2:] != (d, d) or cov.shape[:-2] not in ((T, P), (P,), ()):
        raise ValueError(
            f"{what}: pose_covariance must have shape (T, P, d, d) = {(T, P, d, d)}, (P, d, d) or (d, d), "
            f"got {cov.shape}"
        )
    cov = np.array(np.broadcast_to(cov, (T, P, d, d)))
    bad = ~np.isfinite(cov).all(axis=(-2, -1))
    if bad.any():  # also where the frame is not observed: a NaN there is a mistake upstream, not a gap
        n, j = np.argwhere(bad)[0]
        where = "where the frame is observed" if available[n, j] else "where the frame is not observed"
        raise ValueError(
            f"{what}: pose_covariance has a non-finite value at step {n}, frame {j}, {where}; give a "
            "finite covariance (0 where the frame is not observed or its pose is known)"
        )
    cov[~available] = 0.0
    if np.any(cov[..., 0, :] != 0.0) or np.any(cov[..., :, 0] != 0.0):
        raise ValueError(
            f"{what}: pose_covariance must be 0 in its first row and column: time (coordinate 0) is "
            "known exactly; give the covariance of the frame origin's position"
        )
    used = np.flatnonzero(np.any(cov.reshape(T * P, -1) != 0.0, axis=1))
    if not len(used):
        return None
    matrices = cov.reshape(T * P, d, d)[used]
    scale = np.abs(matrices).max(axis=(-2, -1))
    asymmetric = np.abs(matrices - np.swapaxes(matrices, -1, -2)).max(axis=(-2, -1)) > 1e-9 * scale
    negative = np.linalg.eigvalsh(matrices)[:, 0] < -1e-9 * scale
    if (asymmetric | negative).any():
        n, j = divmod(int(used[np.flatnonzero(asymmetric | negative)[0]]), P)
        raise ValueError(
            f"{what}: pose_covariance at step {n}, frame {j} is not a covariance (symmetric positive "
            "semi-definite); give the covariance of the frame origin's position in global coordinates"
        )
    return _read_only(cov)


@dataclass(frozen=True, init=False)
class TaskParameters:
    """The frames of one reproduction: ``A (T, P, d, d)``, ``b (T, P, d)``, ``available (T, P)``,
    read-only copies of the arrays given.

    ``pose_covariance (T, P, d, d)`` or None: the covariance of each frame origin's position in
    global coordinates where the pose is an estimate (``workbench.model.fill_gaps``), zero where it
    is known; None (also for one given as zero everywhere) is the paper's exactly known frames.
    """

    A: np.ndarray
    b: np.ndarray
    available: np.ndarray
    pose_covariance: np.ndarray | None

    def __init__(
        self,
        A: np.ndarray,
        b: np.ndarray,
        available: np.ndarray | None = None,
        n_steps: int | None = None,
        pose_covariance: np.ndarray | None = None,
    ) -> None:
        """``A`` may be ``(P, d, d)`` and ``b`` ``(P, d)`` when ``n_steps`` is given;
        ``pose_covariance`` may be ``(T, P, d, d)``, ``(P, d, d)`` or ``(d, d)``."""
        A, b, available = _broadcast_frames(A, b, available, n_steps, "task parameters")
        object.__setattr__(self, "A", A)
        object.__setattr__(self, "b", b)
        object.__setattr__(self, "available", available)
        pose_covariance = _pose_covariances(pose_covariance, available, A.shape[-1], "task parameters")
        object.__setattr__(self, "pose_covariance", pose_covariance)

    @classmethod
    def _of_invertible_frames(
        cls, A: np.ndarray, b: np.ndarray, available: np.ndarray, n_steps: int
    ) -> TaskParameters:
        """As the constructor, for frames ``A (P, d, d)`` whose condition numbers the caller has
        bounded (a ``Task``'s: a rotation times a shape it checked once); every other check runs."""
        if _finite_constant_frames(A, b, available, n_steps):  # the checks that can fail, only
            if not available.any(axis=1).all():
                _check_every_step_observed(available, "task parameters")
            return cls._validated(
                _steps_of(_owned(A, float), n_steps), _steps_of(_owned(b, float), n_steps),
                _read_only(_owned(available, bool)),
            )
        return cls._validated(*_broadcast_frames(A, b, available, n_steps, "task parameters", True))

    @classmethod
    def _validated(
        cls, A: np.ndarray, b: np.ndarray, available: np.ndarray, pose_covariance: np.ndarray | None = None
    ) -> TaskParameters:
        """Task parameters from arrays that are already validated and read-only (no copy)."""
        task = object.__new__(cls)
        object.__setattr__(task, "A", A)
        object.__setattr__(task, "b", b)
        object.__setattr__(task, "available", available)
        object.__setattr__(task, "pose_covariance", pose_covariance)
        return task

    @property
    def n_steps(self) -> int:
        return self.A.shape[0]

    @property
    def n_frames(self) -> int:
        return self.A.shape[1]

    @property
    def dim(self) -> int:
        return self.A.shape[2]


@dataclass(frozen=True, init=False)
class Demonstration:
    """One demonstration: ``data (T, d)`` with column 0 the time, and its frames (read-only
    copies of the arrays given, so that later changes to them cannot bypass the validation).

    Parameters
    ----------
    data : (T, d) array
    A : (T, P, d, d) or (P, d, d) array
    b : (T, P, d) or (P, d) array
    available : (T, P) or (P,) bool array, default all True
    pose_covariance : (T, P, d, d), (P, d, d) or (d, d) array, or None: as in ``TaskParameters``
    """

    data: np.ndarray
    A: np.ndarray
    b: np.ndarray
    available: np.ndarray
    pose_covariance: np.ndarray | None

    def __init__(
        self,
        data: np.ndarray,
        A: np.ndarray,
        b: np.ndarray,
        available: np.ndarray | None = None,
        name: str = "demonstration",
        pose_covariance: np.ndarray | None = None,
    ) -> None:
        data = _owned(data, float)
        if data.ndim != 2 or data.shape[1] < 2 or data.shape[0] < 1:
            raise ValueError(
                f"{name}: data must have shape (T, d) with d >= 2 (time first), got {data.shape}"
            )
        if not np.all(np.isfinite(data)):
            n = int(np.flatnonzero(~np.isfinite(data).all(axis=1))[0])
            raise ValueError(f"{name}: data has a non-finite value at step {n}")
        if np.ndim(A) >= 2 and np.shape(A)[-1] != data.shape[1]:
            raise ValueError(f"{name}: data has dimension {data.shape[1]} but A acts on {np.shape(A)[-1]}")
        A, b, available = _broadcast_frames(A, b, available, data.shape[0], name)
        object.__setattr__(self, "data", _read_only(data))
        object.__setattr__(self, "A", A)
        object.__setattr__(self, "b", b)
        object.__setattr__(self, "available", available)
        pose_covariance = _pose_covariances(pose_covariance, available, A.shape[-1], name)
        object.__setattr__(self, "pose_covariance", pose_covariance)

    @classmethod
    def _validated(
        cls, data: np.ndarray, A: np.ndarray, b: np.ndarray, available: np.ndarray,
        pose_covariance: np.ndarray | None = None,
    ) -> Demonstration:
        """A demonstration from arrays that are already validated and read-only (no copy)."""
        demo = object.__new__(cls)
        for name, value in (("data", data), ("A", A), ("b", b), ("available", available)):
            object.__setattr__(demo, name, value)
        object.__setattr__(demo, "pose_covariance", pose_covariance)
        return demo

    @property
    def n_steps(self) -> int:
        return self.data.shape[0]

    @property
    def n_frames(self) -> int:
        return self.A.shape[1]

    @property
    def dim(self) -> int:
        return self.data.shape[1]

    @property
    def task(self) -> TaskParameters:
        """The task parameters of this demonstration (for reproducing it)."""
        return TaskParameters._validated(self.A, self.b, self.available, self.pose_covariance)

    def local(self) -> np.ndarray:
        """The data seen from each frame, ``solve(A, xi - b)``: shape ``(T, P, d)``."""
        diff = self.data[:, None, :] - self.b
        return np.linalg.solve(self.A, diff[..., None])[..., 0]


def stack(demos: Sequence[Demonstration]) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Concatenate demonstrations.

    Returns ``data (N, d)``, ``A (N, P, d, d)``, ``b (N, P, d)``, ``available (N, P)``.
    """
    if isinstance(demos, Demonstration):
        demos = [demos]
    demos = list(demos)
    if not demos:
        raise ValueError("no demonstrations given; pass a non-empty sequence of Demonstration")
    for m, demo in enumerate(demos):
        if not isinstance(demo, Demonstration):
            raise ValueError(f"item {m} is a {type(demo).__name__}, not a Demonstration")
    shapes = {(demo.n_frames, demo.dim) for demo in demos}
    if len(shapes) > 1:
        raise ValueError(
            f"demonstrations disagree on (frames, dimension): {sorted(shapes)}; all must have the same"
        )
    return (
        np.concatenate([demo.data for demo in demos]),
        np.concatenate([demo.A for demo in demos]),
        np.concatenate([demo.b for demo in demos]),
        np.concatenate([demo.available for demo in demos]),
    )
