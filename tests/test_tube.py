"""The flow tube never twists (parallel-transported rings) and refuses covariances it cannot draw."""

from __future__ import annotations

import numpy as np
import pytest

from workbench.tube import flow_tube, tube_faces, tube_vertices

RADIUS = 0.02
RING = 16


def _ring_jumps(mean: np.ndarray) -> np.ndarray:
    """Distance of each vertex to the same vertex of the next ring, for a round tube of RADIUS."""
    cov = np.broadcast_to(RADIUS**2 * np.eye(3), (len(mean), 3, 3))
    rings = flow_tube(mean, cov, ring=RING).vertices.reshape(len(mean), RING, 3)
    return np.linalg.norm(np.diff(rings, axis=0), axis=2)


def _quarter_circle(n: int = 200) -> np.ndarray:
    """Horizontal to vertical in the x-z plane: the tangent's z crosses 0.95 at s = 1.25 rad."""
    s = np.linspace(0.0, np.pi / 2, n)
    return np.column_stack([np.sin(s), np.zeros(n), 1.0 - np.cos(s)])


def _steepening_helix(n: int = 300) -> np.ndarray:
    """A helix whose climb steepens from flat to almost vertical (|t_z| from 0 to 0.99)."""
    s = np.linspace(0.0, 4 * np.pi, n)
    climb = np.cumsum(np.linspace(0.0, 7.0, n)) * (s[1] - s[0])
    return np.column_stack([np.cos(s), np.sin(s), climb])


@pytest.mark.parametrize("path", [_quarter_circle, _steepening_helix])
def test_no_ring_to_ring_jump_where_the_tangent_crosses_tz_0_95_issue_0_041_vs_0_010(path):
    """Issue 13: the "up" vector switched at |t_z| = 0.95, a vertex jump of 0.041 against a median
    of 0.010 for a tube of radius 0.02 (the ring turned half a turn)."""
    mean = path()
    tangent_z = np.abs(np.gradient(mean, axis=0)[:, 2] / np.linalg.norm(np.gradient(mean, axis=0), axis=1))
    assert tangent_z.min() < 0.95 < tangent_z.max()
    jumps = _ring_jumps(mean)
    step = np.linalg.norm(np.diff(mean, axis=0), axis=1)
    # a twist-free ring moves each vertex by the step of the centreline plus a little turning;
    # the old half turn moved them by 2 * RADIUS more
    excess = jumps - step[:, None]
    assert excess.max() < 0.25 * RADIUS, f"vertex jump {excess.max():.4f} beyond the step (was 0.031)"
    if path is _quarter_circle:  # uniform steps: the issue's measure
        assert jumps.max() < 1.5 * np.median(jumps), (
            f"jump {jumps.max():.4f} vs median {np.median(jumps):.4f}"
        )


def _first_axes_and_tangents(mean: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The unit direction of each ring's vertex 0 from its centre (a round tube of RADIUS), and the
    path's unit tangents (central differences)."""
    rings = flow_tube(mean, np.broadcast_to(RADIUS**2 * np.eye(3), (len(mean), 3, 3)), ring=RING)
    axes = rings.vertices.reshape(len(mean), RING, 3)[:, 0] - mean
    tangent = np.gradient(mean, axis=0)
    return (axes / np.linalg.norm(axes, axis=1, keepdims=True),
            tangent / np.linalg.norm(tangent, axis=1, keepdims=True))


def test_rings_turn_with_the_path_but_never_about_it():
    """Rotation-minimising: the in-plane axes change only as much as the tangent does."""
    axes, tangent = _first_axes_and_tangents(_steepening_helix())
    turn = np.arccos(np.clip(np.sum(tangent[1:] * tangent[:-1], axis=1), -1, 1))
    axis_turn = np.arccos(np.clip(np.sum(axes[1:] * axes[:-1], axis=1), -1, 1))
    assert np.all(axis_turn <= turn + 1e-9)


def test_a_path_that_reverses_keeps_a_closed_finite_tube():
    mean = np.column_stack([np.r_[np.linspace(0, 1, 20), np.linspace(1, 0, 20)], np.zeros(40), np.zeros(40)])
    mesh = flow_tube(mean, np.broadcast_to(1e-4 * np.eye(3), (40, 3, 3)))
    assert np.all(np.isfinite(mesh.vertices)) and mesh.is_watertight


@pytest.mark.parametrize(
    ("broken", "message"),
    [
        (lambda c: c.__setitem__((5, 0, 0), np.nan), "step 5 is not finite"),
        (
            lambda c: c.__setitem__((7, slice(None), slice(None)), np.diag([1e-4, 1e-4, 0.0])),
            "step 7 is not symmetric positive definite",
        ),
        (
            lambda c: c.__setitem__((3, slice(None), slice(None)), np.diag([1e-4, -1e-4, 1e-4])),
            "step 3 is not symmetric positive definite",
        ),
    ],
    ids=["nan", "flat", "negative"],
)
def test_non_finite_or_non_positive_definite_covariance_is_a_value_error(broken, message):
    """Before: a NaN covariance gave NaN rings, a flat one flat rings, silently."""
    mean = _quarter_circle(20)
    cov = np.tile(1e-4 * np.eye(3), (20, 1, 1))
    broken(cov)
    with pytest.raises(ValueError, match=message):
        flow_tube(mean, cov)
    with pytest.raises(ValueError, match="step 2 is not finite"):
        flow_tube(np.where(np.arange(20)[:, None] == 2, np.inf, mean), np.tile(1e-4 * np.eye(3), (20, 1, 1)))


def test_smallest_eigenvalue_bound_is_a_lower_bound_and_refuses_indefinite_matrices():
    """The cheap SPD check against numpy's eigenvalues: never above the smallest eigenvalue,
    -inf exactly where a matrix is not positive definite."""
    from workbench.tube import _smallest_eigenvalue_bound

    rng = np.random.default_rng(3)
    factors = rng.normal(size=(500, 3, 3))
    spd = factors @ np.swapaxes(factors, 1, 2) + 1e-6 * np.eye(3)
    shifted = spd - rng.uniform(0, 3, size=(500, 1, 1)) * np.eye(3)  # some indefinite
    matrices = np.concatenate([spd, shifted])
    exact = np.linalg.eigvalsh(matrices)[:, 0]
    bound = _smallest_eigenvalue_bound(matrices)
    definite = exact > 0
    assert definite.sum() > 500 and (~definite).sum() > 100
    assert np.all(bound[definite] <= exact[definite] * (1 + 1e-9))
    assert np.all(bound[definite] > 0) and np.all(bound[~definite] == -np.inf)


def test_a_nearly_flat_covariance_that_the_bound_cannot_decide_is_checked_exactly():
    """One eigenvalue 1e-13 of the largest: below the tube's 1e-12 limit, though the leading
    minors are positive; and 2e-12, above it, where the cheap bound (det / trace^2 = 5e-13 of
    the largest) is too loose to pass and the exact eigenvalue decides."""
    mean = _quarter_circle(20)
    cov = np.tile(1e-4 * np.eye(3), (20, 1, 1))
    cov[4] = np.diag([1e-4, 1e-4, 1e-17])
    with pytest.raises(ValueError, match="step 4 is not symmetric positive definite"):
        flow_tube(mean, cov)
    cov[4] = np.diag([1e-4, 1e-4, 2e-16])  # 2e-12 of the largest: a (very thin) tube
    assert np.isfinite(flow_tube(mean, cov).vertices).all()


def _transport_step_by_step(tangent: np.ndarray, first: np.ndarray) -> np.ndarray:
    """Parallel transport one step at a time: turn the axis by the rotation about ``t_n x t_{n+1}``
    through the angle between them (axis-angle matrix), re-orthogonalise, normalise."""
    axes = [first]
    for a, b in zip(tangent[:-1], tangent[1:], strict=True):
        k = np.cross(a, b)
        sin, cos = np.linalg.norm(k), float(a @ b)
        u = axes[-1]
        if sin > 1e-12:
            k /= sin
            K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
            u = (np.eye(3) + sin * K + (1 - cos) * K @ K) @ u
        u = u - (u @ b) * b
        axes.append(u / np.linalg.norm(u))
    return np.array(axes)


@pytest.mark.parametrize("path", [_quarter_circle, _steepening_helix])
def test_the_rings_first_axis_is_the_step_by_step_parallel_transport(path):
    """The cumulative-angle transport equals the loop that turns the axis step by step, from +z
    projected on the first ring's plane (the first ring of both paths is not vertical)."""
    axes, tangent = _first_axes_and_tangents(path())
    up = np.array([0.0, 0.0, 1.0])
    first = up - (up @ tangent[0]) * tangent[0]
    expected = _transport_step_by_step(tangent, first / np.linalg.norm(first))
    # the ring's vertex 0 is the Cholesky factor's first column: along the axis for a round tube
    np.testing.assert_allclose(axes, expected, atol=1e-9)


def test_the_closed_form_2x2_cholesky_is_numpy_s():
    from workbench.tube import _cholesky_2x2

    rng = np.random.default_rng(5)
    factors = rng.normal(size=(300, 2, 2))
    spd = factors @ np.swapaxes(factors, 1, 2) + 1e-9 * np.eye(2)
    spd[:5] = np.diag([1e-10, 3.0])  # far from round
    np.testing.assert_allclose(_cholesky_2x2(spd), np.linalg.cholesky(spd), rtol=1e-10, atol=1e-14)


def test_where_the_path_stands_still_the_rings_face_the_nearest_motion():
    """The first and last steps stand still (a zero central difference): their rings take the
    tangent of the nearest moving step (no NaN from a zero direction), so on this straight path
    they repeat the rings beside them, and the tube stays closed."""
    still, moving = np.zeros((5, 3)), np.cumsum(np.full((20, 3), 0.01), axis=0)
    mean = np.r_[still, moving, np.repeat(moving[-1:], 5, axis=0)]
    mesh = flow_tube(mean, np.broadcast_to(1e-4 * np.eye(3), (30, 3, 3)), ring=RING)
    offsets = mesh.vertices.reshape(30, RING, 3) - mean[:, None, :]
    assert mesh.is_watertight and np.isfinite(offsets).all()
    np.testing.assert_allclose(offsets[:5], np.broadcast_to(offsets[5], (5, RING, 3)), atol=1e-12)
    np.testing.assert_allclose(offsets[25:], np.broadcast_to(offsets[24], (5, RING, 3)), atol=1e-12)


def test_a_tube_of_covariances_known_to_be_valid_skips_only_the_check():
    """``validate=False`` (the Session's tube of a reproduction, whose covariances were
    factorised) gives the same mesh; with the check on, a bad covariance is still refused."""
    mean = _quarter_circle(30)
    rng = np.random.default_rng(4)
    root = 0.01 * rng.normal(size=(30, 3, 3))
    cov = root @ np.swapaxes(root, 1, 2) + 1e-5 * np.eye(3)
    checked, unchecked = flow_tube(mean, cov, ring=8), flow_tube(mean, cov, ring=8, validate=False)
    np.testing.assert_array_equal(unchecked.vertices, checked.vertices)
    np.testing.assert_array_equal(unchecked.faces, checked.faces)
    cov[4] = -cov[4]
    with pytest.raises(ValueError, match="step 4 is not symmetric positive definite"):
        flow_tube(mean, cov, ring=8)


def test_rings_of_any_size_are_evenly_spaced_ellipses():
    """Ring vertices at angles ``2 pi k / ring`` around the centre: with an isotropic covariance
    ``s^2 I`` every vertex is at distance ``n_sigma * s`` from its ring's centre, and the
    cached circle of one ring size does not leak into another."""
    mean = _quarter_circle(10)
    cov = np.tile(4e-4 * np.eye(3), (10, 1, 1))  # s = 0.02
    for ring in (5, 12, 5):
        mesh = flow_tube(mean, cov, ring=ring, n_sigma=2.0)
        offsets = mesh.vertices.reshape(10, ring, 3) - mean[:, None, :]
        np.testing.assert_allclose(np.linalg.norm(offsets, axis=2), 0.04, rtol=1e-12)
        first, second = offsets[:, 0], offsets[:, 1]
        cosine = np.sum(first * second, 1) / (0.04 * 0.04)
        np.testing.assert_allclose(cosine, np.cos(2 * np.pi / ring), rtol=1e-9)


def test_vertices_into_a_reused_buffer_are_the_mesh_s_and_the_faces_shared() -> None:
    """``tube_vertices`` writes the vertices of ``flow_tube``'s mesh into the buffer it is given
    (same shape: the same array back), and ``tube_faces`` are the mesh's triangles."""
    rng = np.random.default_rng(4)
    first, second = [], []
    for out in (first, second):
        mean = np.cumsum(rng.normal(0.0, 0.01, (30, 3)), axis=0) + [0.0, 0.0, 0.5]
        root = rng.normal(0.0, 0.01, (30, 3, 3))
        out.append((mean, root @ np.swapaxes(root, 1, 2) + 1e-5 * np.eye(3)))
    buffer = tube_vertices(*first[0], ring=7)
    np.testing.assert_array_equal(buffer, flow_tube(*first[0], ring=7).vertices)
    again = tube_vertices(*second[0], ring=7, out=buffer)
    assert again is buffer
    mesh = flow_tube(*second[0], ring=7)
    np.testing.assert_array_equal(again, mesh.vertices)
    np.testing.assert_array_equal(tube_faces(30, 7), mesh.faces)
    assert mesh.is_watertight and mesh.is_winding_consistent and mesh.volume > 0
    # each ring on its step's 1-sigma ellipse: in the plane normal to the path, the quadratic form
    # of the projected covariance is 1 (an independent check of what the buffer holds)
    mean, cov = second[0]
    tangent = np.gradient(mean, axis=0)
    tangent /= np.linalg.norm(tangent, axis=1, keepdims=True)
    rings = again.reshape(30, 7, 3) - mean[:, None]
    for n in range(30):
        np.testing.assert_allclose(rings[n] @ tangent[n], 0.0, atol=1e-12)
        basis = np.linalg.svd(np.eye(3) - np.outer(tangent[n], tangent[n]))[0][:, :2]
        coords = rings[n] @ basis
        plane = basis.T @ cov[n] @ basis
        np.testing.assert_allclose(np.einsum("ra,ab,rb->r", coords, np.linalg.inv(plane), coords), 1.0,
                                   rtol=1e-9)
    assert tube_vertices(*second[0], ring=8, out=buffer) is not buffer  # another shape: a new array
    with pytest.raises(ValueError):
        tube_faces(30, 7)[0, 0] = 1  # shared: read-only
