"""What a drag no longer recomputes: each frame's transform kept per pose (only the moved frame's
is computed again), the task parameters of a Task's frames built without re-checking what cannot
fail, and cached outputs found current without comparing revisions when nothing changed. Each is
compared with the result built from scratch (a task with nothing kept, the checked constructor)
or with values computed by hand."""

from __future__ import annotations

import math
import pickle
import threading

import numpy as np
import pytest

from workbench.model.data import TaskParameters, broadcast_over_steps
from workbench.session import Part, Session, Store
from workbench.session.derived import Derived
from workbench.tasks import kept_frames as task_module
from workbench.tasks.angles import nearest_angle_branch


def fresh(task):
    """A copy of ``task`` that keeps no frame transform (pickling drops them)."""
    copy = pickle.loads(pickle.dumps(task))
    assert copy._frame_cache == {}
    return copy


def from_scratch(session: Session, available: np.ndarray) -> TaskParameters:
    """The task parameters of the session's poses, by the mapping form of the availability on a
    task that keeps nothing (the path of every caller before the kept transforms)."""
    flags = dict(zip(session.frame_names, available.T, strict=True))
    return fresh(session.task).task_parameters(
        session.state.poses, session.grid, available=flags, reference_yaws=session.reference_yaws)


def assert_same(a: TaskParameters, b: TaskParameters) -> None:
    for name in ("A", "b", "available"):
        x, y = getattr(a, name), getattr(b, name)
        assert x.shape == y.shape and np.array_equal(x, y), name
        assert not x.flags.writeable and broadcast_over_steps(x) == broadcast_over_steps(y), name
    assert (a.pose_covariance is None) == (b.pose_covariance is None)
    if a.pose_covariance is not None:
        assert np.array_equal(a.pose_covariance, b.pose_covariance)


def by_hand(task, poses, reference) -> tuple[np.ndarray, np.ndarray]:
    """``A = G(yaw) S``, ``b = c + x e_x + y e_y + yaw e_heading`` (the task module's docstring),
    yaw on the branch nearest the reference modulo the frame's symmetry."""
    d = task.dim
    ix, iy = 1 + task.position_dims[0], 1 + task.position_dims[1]
    A, b = [], []
    for spec in task.frames:
        x, y, yaw = poses[spec.name]
        yaw = nearest_angle_branch(yaw, reference.get(spec.name, task.default_poses[spec.name][2]),
                                   spec.symmetry_period)
        G = np.eye(d)
        c, s = math.cos(yaw), math.sin(yaw)
        G[ix, ix], G[ix, iy], G[iy, ix], G[iy, iy] = c, -s, s, c
        S = np.eye(d) if spec.shape is None else np.array(spec.shape, dtype=float)
        offset = np.zeros(d) if spec.offset is None else np.array(spec.offset, dtype=float)
        offset[ix] += x
        offset[iy] += y
        if task.heading_dim is not None:
            offset[1 + task.heading_dim] += yaw
        A.append(G @ S)
        b.append(offset)
    return np.array(A), np.array(b)


def random_step(session: Session, rng: np.random.Generator) -> None:
    """One of the events that change the frames, with arguments a user could give (a refused one
    changes nothing)."""
    names = session.movable_frames
    name = names[rng.integers(len(names))]
    kind = rng.integers(6)
    (x0, x1), (y0, y1) = session.task.workspace
    try:
        if kind <= 1:
            session.move_frame(name, x=rng.uniform(x0, x1), y=rng.uniform(y0, y1), yaw=rng.uniform(-4, 4))
        elif kind == 2:
            session.set_observed(name, bool(rng.integers(2)))
        elif kind == 3:
            t0, t1 = session.time_range
            a, b = np.sort(rng.uniform(t0, t1, 2))
            session.set_observation_window(name, float(a), float(b) if b > a else t1)
        elif kind == 4:
            session.set_remember(name, bool(rng.integers(2)))
        elif session.undoable is not None:
            session.undo()
    except ValueError:
        pass


def test_kept_transforms_give_the_task_parameters_built_from_scratch_after_any_sequence():
    session = Session()
    rng = np.random.default_rng(7)
    for _ in range(60):
        random_step(session, rng)
        available = session.current_availability()
        assert_same(session.task_parameters(session.grid, available), from_scratch(session, available))
        memory = session.memory
        if not memory.held.any():  # the reproduction's frames are the observed ones
            assert_same(memory.task, from_scratch(session, available))
        A, b = by_hand(session.task, session.state.poses, session.reference_yaws)
        kept = session.task_parameters(session.grid[:1])
        assert np.allclose(kept.A[0], A, atol=1e-15) and np.allclose(kept.b[0], b, atol=1e-15)
    # a replay of the events gives the same frames and the same reproduction
    replayed = Session()
    for event in session.events:
        replayed.apply(event.name, event.args)
    assert_same(replayed.memory.task, session.memory.task)
    assert np.array_equal(replayed.reproduction.mean, session.reproduction.mean)


def test_a_drag_computes_only_the_moved_frames_transform(monkeypatch):
    session = Session()
    session.task_parameters(session.grid)
    computed = []
    original = type(session.task).frame_transform

    def counted(self, name, pose):
        computed.append(name)
        return original(self, name, pose)

    monkeypatch.setattr(type(session.task), "frame_transform", counted)
    session.move_frame("dust_1", x=0.41, y=-0.07, yaw=0.3)
    session.reproduction  # noqa: B018
    assert computed == ["dust_1"]


def test_what_is_kept_is_bounded_and_a_refused_pose_is_refused_every_time():
    task = fresh(Session().task)
    grid = task.times()
    poses = dict(task.default_poses)
    for k in range(task_module.FRAME_CACHE + 10):
        poses["dust_1"] = (0.3 + 1e-4 * k, 0.0, 0.0)
        task.task_parameters(poses, grid)
        assert len(task._frame_cache) <= task_module.FRAME_CACHE
    for _ in range(2):
        with pytest.raises(ValueError, match="must be finite"):
            task.task_parameters({**poses, "dust_1": (math.nan, 0.0, 0.0)}, grid)
        with pytest.raises(ValueError, match="robot frame is fixed at"):
            task.task_parameters({**poses, "robot": (0.1, 0.0, 0.0)}, grid)


def test_an_availability_array_is_checked_as_the_mapping_is():
    task = fresh(Session().task)
    grid, poses = task.times(), dict(task.default_poses)
    T, P = len(grid), len(task.frames)
    with pytest.raises(ValueError, match=r"\(T, P\)|boolean array"):
        task.task_parameters(poses, grid, available=np.ones((T, P - 1), dtype=bool))
    with pytest.raises(ValueError, match="boolean array"):
        task.task_parameters(poses, grid, available=np.ones((T, P)))
    hidden = np.ones((T, P), dtype=bool)
    hidden[3, task.frame_names.index("robot")] = False
    with pytest.raises(ValueError, match="robot frame is fixed and always observed"):
        task.task_parameters(poses, grid, available=hidden)
    given = np.ones((T, P), dtype=bool)
    given[:, 2] = False
    result = task.task_parameters(poses, grid, available=given)
    given[:, 2] = True  # the caller's array changed afterwards: the parameters keep their own copy
    assert not result.available[:, 2].any()


def test_the_fast_construction_equals_the_checked_constructor_and_refuses_the_same():
    rng = np.random.default_rng(3)
    T, P, d = 40, 3, 4
    A = rng.normal(size=(P, d, d)) + 3 * np.eye(d)
    b = rng.normal(size=(P, d))
    available = rng.random((T, P)) < 0.6
    available[:, 0] = True
    fast = TaskParameters._of_invertible_frames(A, b, available, T)
    assert_same(fast, TaskParameters(A, b, available, n_steps=T))
    for layout in (np.asfortranarray(A), A.transpose(0, 2, 1), A[:, ::-1], np.asfortranarray(b.T).T):
        frames = (layout, b) if layout.ndim == 3 else (A, layout)
        result = TaskParameters._of_invertible_frames(*frames, available, T)
        checked = TaskParameters(*frames, available, n_steps=T)
        assert_same(result, checked)
        assert result.A.strides == checked.A.strides and result.b.strides == checked.b.strides
    A[0, 0, 0] = b[0, 0] = 99.0
    available[:] = False  # the inputs changed afterwards: the parameters are copies
    assert fast.A[5, 0, 0, 0] != 99.0 and fast.b[5, 0, 0] != 99.0 and fast.available[:, 0].all()
    empty = np.ones((T, P), dtype=bool)
    empty[7] = False
    with pytest.raises(ValueError, match=r"step 7 has no observed frame \(1 such steps\)"):
        TaskParameters._of_invertible_frames(A, b, empty, T)
    nan_b = b.copy()
    nan_b[1, 2] = np.nan
    seen = np.ones((T, P), dtype=bool)
    with pytest.raises(ValueError, match="b has a non-finite value at step 0, frame 1"):
        TaskParameters._of_invertible_frames(A, nan_b, seen, T)
    seen[:, 1] = False  # unobserved: the NaN becomes 0, as the checked constructor does
    assert_same(TaskParameters._of_invertible_frames(A, nan_b, seen, T), TaskParameters(A, nan_b, seen, T))
    assert TaskParameters._of_invertible_frames(A, nan_b, seen, T).b[0, 1, 2] == 0.0


def test_an_output_found_current_with_nothing_changed_still_reports_its_reads():
    store = Store({"a": Part("a", group="frames"), "c": Part("c", group="time")}, {"a": 1, "c": 0.0})
    cache = Derived(store, threading.RLock())
    runs = {"inner": 0, "outer": 0}

    def inner():
        runs["inner"] += 1
        return store.a * 10

    def outer():
        runs["outer"] += 1
        return cache.get("inner", inner) + store.c

    assert cache.get("inner", inner) == 10 and cache.get("inner", inner) == 10 and runs["inner"] == 1
    assert cache.get("outer", outer) == 10.0 and runs == {"inner": 1, "outer": 1}
    assert cache.reads("outer") == ("a", "c")  # inner's reads, though found current at once
    store.set(a=2)
    assert cache.get("outer", outer) == 20.0 and runs == {"inner": 2, "outer": 2}
    store.set(c=1.0)  # the clock moved; inner's revisions are still current
    assert cache.get("outer", outer) == 21.0 and runs == {"inner": 2, "outer": 3}
    assert cache.get("inner", inner) == 20 and runs["inner"] == 2


def test_each_frames_gaussians_are_its_frame_at_its_pose_after_moves_and_a_refit():
    session = Session()
    gaussians = session.frame_gaussians
    for step in range(6):
        if step == 3:
            session.refit(n_components=4)
        name = session.movable_frames[step % len(session.movable_frames)]
        session.move_frame(name, x=0.35 + 0.05 * step, y=-0.2 + 0.03 * step, yaw=0.4 * step)
        before, gaussians = gaussians, session.frame_gaussians
        frames = from_scratch(session, np.ones((len(session.grid), len(session.frame_names)), dtype=bool))
        model = session.model
        for j, frame in enumerate(session.frame_names):
            A, b = frames.A[0, j], frames.b[0, j]
            for k in range(model.n_components):  # A mu_k + b and A Sigma_k A^T, component by component
                mean = A @ model.means_[j][k] + b
                cov = A @ model.covariances_[j][k] @ A.T
                np.testing.assert_allclose(gaussians[frame].means[k], mean[1:], rtol=0, atol=1e-12)
                np.testing.assert_allclose(gaussians[frame].covariances[k], cov[1:, 1:], rtol=0, atol=1e-12)
            if frame != name and step != 3 and frame in before:  # not moved, same model: kept as it was
                assert gaussians[frame] is before[frame]


def test_comparing_only_the_parts_set_since_agrees_with_comparing_them_all():
    parts = {"a": Part("a", group="frames"), "b": Part("b", group="frames"), "c": Part("c", undo=False),
             "d": Part("d", compared=False), "e": Part("e", identity=True)}
    store = Store(parts, {"a": 0, "b": (0,), "c": 0, "d": 0, "e": None})
    rng = np.random.default_rng(11)
    shared = [1, 2]
    for _ in range(300):
        before, clock = store.snapshot(), store.clock
        for _ in range(rng.integers(0, 3)):  # up to two sets, sometimes back to the value before
            name = "abcde"[rng.integers(5)]
            value = shared if name == "e" and rng.random() < 0.5 else (
                [1, 2] if name == "e" else int(rng.integers(3)) if name != "b" else (int(rng.integers(2)),))
            store.set(**{name: value})
        now = store.snapshot()
        assert store.same_for_undo(before, now, since=clock) == store.same_for_undo(before, now)


def test_a_drag_back_to_where_it_started_leaves_nothing_to_undo():
    session = Session()
    start = session.poses["dust_1"]
    session.move_frame("dust_1", x=0.5)
    assert session.undoable == "move_frame"
    session.undo()
    session.move_frame("dust_1", x=start[0], y=start[1], yaw=start[2])  # where it is: no change
    assert session.undoable is None and session.poses["dust_1"] == start
