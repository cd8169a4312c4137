"""The canonical frame where the waypoints do not fix it (issue 19, item 8): equal principal moments."""

from __future__ import annotations

import numpy as np
import pytest

from ocon_env import path as P


def _random_rotation(rng) -> np.ndarray:
    return P.rotation_matrix(P.quaternion_rotation_vector(rng.normal(size=4)))


def _assert_proper_frame(c: P.Canonical, w: np.ndarray) -> None:
    """Finite, orthonormal, right-handed, and an exact similarity of the waypoints."""
    assert np.isfinite(c.axes).all() and np.isfinite(c.points).all()
    np.testing.assert_allclose(c.axes.T @ c.axes, np.eye(3), atol=1e-14)
    assert abs(np.linalg.det(c.axes) - 1.0) <= 1e-14
    np.testing.assert_allclose(c.points_to_world(c.points), w, atol=1e-13 * max(1.0, np.abs(w).max()))
    assert np.all(np.diff(c.moments) <= 0) and abs(c.moments.sum() - 1.0) <= 1e-14


def _line(rng, direction, n: int = 6) -> np.ndarray:
    d = np.asarray(direction, dtype=float)
    return rng.uniform(-2, 3, n)[:, None] * d / np.linalg.norm(d) + rng.normal(0, 3, 3)


def _hexagon(rot: np.ndarray, radius: float = 2.0, centre=(1.0, -2.0, 0.5)) -> np.ndarray:
    ang = np.arange(6) * np.pi / 3
    flat = np.column_stack([np.cos(ang), np.sin(ang), np.zeros(6)]) * radius
    return flat @ rot.T + np.asarray(centre)


@pytest.mark.parametrize(
    "direction",
    [(1, 0, 0), (0, 1, 0), (0, 0, 1), (1, 0, 1), (1, 1, 1), (0.3, -0.2, 0.93), (-0.7, 0.1, 0.05)],
)
def test_collinear_waypoints_give_a_defined_frame_and_say_so(direction):
    rng = np.random.default_rng(0)
    w = _line(rng, direction)
    c = P.canonicalize(w)
    _assert_proper_frame(c, w)
    assert c.degenerate and c.collinear
    assert c.equal_moments == ((1, 2),)
    assert "collinear" in c.degeneracy
    np.testing.assert_allclose(c.points[:, 1:], 0.0, atol=1e-14)  # the points lie on axis 1
    d = np.asarray(direction, dtype=float) / np.linalg.norm(direction)
    assert abs(abs(c.axes[:, 0] @ d) - 1.0) <= 1e-14
    # the axes across the line come from the world axes, not from the eigensolver's round-off: the
    # waypoints moved by 1e-15 give the same frame (eigh's own basis of the null space turns freely)
    for _ in range(5):
        moved = P.canonicalize(w + rng.normal(size=w.shape) * 1e-15 * np.abs(w).max())
        np.testing.assert_allclose(moved.axes, c.axes, atol=1e-9)
        assert moved.equal_moments == ((1, 2),)


def test_the_axes_across_a_line_are_the_documented_world_projections():
    rng = np.random.default_rng(1)
    horizontal = P.canonicalize(_line(rng, (1, 2, 0)))  # |u_z| <= 0.9: world z projected across the line
    np.testing.assert_allclose(horizontal.axes[:, 1], [0, 0, 1], atol=1e-14)
    vertical = P.canonicalize(_line(rng, (0.1, 0, 1)))  # |u_z| > 0.9: world x instead
    u = vertical.axes[:, 0]
    across = np.array([1.0, 0, 0]) - u[0] * u
    np.testing.assert_allclose(vertical.axes[:, 1], across / np.linalg.norm(across), atol=1e-14)


def test_two_waypoints_are_a_line():
    c = P.canonicalize(np.array([[0.0, 0, 0], [1.0, 0, 0]]))
    assert c.collinear and c.equal_moments == ((1, 2),) and c.free_signs == (0,)
    np.testing.assert_allclose(c.points[:, 0], [1, -1], atol=1e-15)  # the first point's side is +


def test_a_regular_hexagon_gives_a_defined_frame_and_says_so():
    rng = np.random.default_rng(2)
    level = P.canonicalize(_hexagon(np.eye(3)))
    np.testing.assert_allclose(level.axes, np.eye(3), atol=1e-15)  # a level polygon keeps the world axes
    for _ in range(20):
        rot = _random_rotation(rng)
        w = _hexagon(rot)
        c = P.canonicalize(w)
        _assert_proper_frame(c, w)
        assert c.degenerate and not c.collinear
        assert c.equal_moments == ((0, 1),)
        assert "moments 1 and 2 are equal" in c.degeneracy
        assert abs(abs(c.axes[:, 2] @ rot[:, 2]) - 1.0) <= 1e-14  # axis 3 is the plane's normal
        np.testing.assert_allclose(c.points[:, 2], 0.0, atol=1e-14)
        moved = P.canonicalize(w + rng.normal(size=w.shape) * 1e-15 * np.abs(w).max())
        np.testing.assert_allclose(moved.axes, c.axes, atol=1e-9)


def test_equal_moments_off_a_plane_sign_the_normal_by_its_third_moment():
    # a regular hexagon with its centre lifted: moments 1 and 2 still equal, the set is not planar
    rng = np.random.default_rng(3)
    rot = _random_rotation(rng)
    w = np.vstack([_hexagon(np.eye(3), centre=(0.0, 0.0, 0.0)), [[0.0, 0.0, 1.5]]]) @ rot.T
    c = P.canonicalize(w)
    _assert_proper_frame(c, w)
    assert c.equal_moments == ((0, 1),)
    assert np.mean(c.points[:, 2] ** 3) > 0


def test_isotropic_waypoints_keep_the_world_axes():
    octahedron = np.vstack([np.eye(3), -np.eye(3)]) * 3.0 + [1.0, 2.0, 3.0]
    c = P.canonicalize(octahedron)
    _assert_proper_frame(c, octahedron)
    assert c.equal_moments == ((0, 1), (1, 2)) and c.degenerate
    np.testing.assert_array_equal(c.axes, np.eye(3))
    assert "three principal moments" in c.degeneracy


def test_generic_waypoints_are_not_degenerate():
    rng = np.random.default_rng(4)
    for n in (3, 5, 6, 8, 20):
        w = rng.normal(size=(n, 3)) * [3.0, 1.0, 0.3] + rng.normal(0, 5, 3)
        c = P.canonicalize(w)
        _assert_proper_frame(c, w)
        assert not c.degenerate and c.equal_moments == () and c.free_signs == () and c.degeneracy == ""
        assert not c.collinear
        np.testing.assert_allclose(np.var(c.points, axis=0), c.moments, atol=1e-14)
        assert np.all(np.mean(c.points[:, :2] ** 3, 0) > 0)


def test_a_symmetric_set_has_a_free_sign_but_distinct_moments():
    w = np.array([[2.0, 1, 0.3], [-2.0, 1, 0.3], [2.0, -1, -0.3], [-2.0, -1, -0.3], [0.5, 0.2, 0.9], [-0.5, 0.2, 0.9]])
    c = P.canonicalize(w)  # symmetric under x -> -x: the first axis has a zero third moment
    _assert_proper_frame(c, w)
    assert c.equal_moments == () and 0 in c.free_signs and c.degenerate
    assert "symmetric about a plane" in c.degeneracy
