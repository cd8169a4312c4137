"""ocon_env.path_shapes: letter outlines on a cylinder and a helix arc, the path-shapes targets."""

import numpy as np
import pytest

from ocon_env import path as P
from ocon_env import path_shapes as S


@pytest.fixture(scope="module")
def targets():
    return S.shape_targets()


def _spread_ratio(points: np.ndarray) -> float:
    sv = np.linalg.svd(points - points.mean(0), compute_uv=False)
    return float(sv[-1] / sv[0])


def test_default_names(targets):
    assert list(targets) == ["A", "C", "S", "L", "helix"]


@pytest.mark.parametrize("name", S.DEFAULT_SHAPES)
def test_shape(targets, name):
    assert targets[name].shape == (20, 3)


@pytest.mark.parametrize("name", S.DEFAULT_SHAPES)
def test_finite(targets, name):
    assert np.all(np.isfinite(targets[name]))


@pytest.mark.parametrize("name", S.DEFAULT_SHAPES)
def test_points_distinct(targets, name):
    w = targets[name]
    d = np.linalg.norm(w[:, None] - w[None], axis=-1)
    np.fill_diagonal(d, np.inf)
    assert d.min() > 1e-2 * float(P.waypoint_radius(w))


@pytest.mark.parametrize("name", S.DEFAULT_SHAPES)
def test_spatial(targets, name):
    assert _spread_ratio(targets[name]) > 0.05  # measured 0.11-0.16; a planar set gives 0


def test_deterministic(targets):
    again = S.shape_targets()
    assert all(np.array_equal(targets[k], again[k]) for k in targets)


def test_n_points():
    assert S.shape_targets(("B", "helix"), n_points=7)["B"].shape == (7, 3)


def test_letter_on_its_cylinder():
    w = S.letter("S", 50)
    lo, hi = S.outline("S").min(0), S.outline("S").max(0)
    r = (hi[0] - lo[0]) / (hi[1] - lo[1]) / S.WRAP_ANGLE
    np.testing.assert_allclose(w[:, 0] ** 2 + (w[:, 2] + r) ** 2, r**2, rtol=1e-12)


def test_letter_height_one():
    w = S.letter("L", 400)  # dense: the resampled points come within 1e-2 of the contour's extremes
    assert np.ptp(w[:, 1]) == pytest.approx(1.0, abs=1e-2)


def test_outer_contour_of_a_letter_with_a_hole():
    height = np.ptp(S.outline("A")[:, 1])  # the outer contour spans the cap height, the inner triangle less
    assert height == pytest.approx(np.ptp(S.outline("L")[:, 1]))


def test_resample_even_arc_length():
    square = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
    np.testing.assert_allclose(S.resample_closed(square, 8)[:3], [[0, 0], [0.5, 0], [1, 0]])


def test_helix_on_its_helix():
    w = S.helix_arc(10, turns=0.5, radius=2.0, pitch=3.0)
    np.testing.assert_allclose(np.hypot(w[:, 0], w[:, 1]), 2.0)


def test_helix_ends():
    w = S.helix_arc(10, turns=0.5, radius=2.0, pitch=3.0)
    np.testing.assert_allclose(w[-1], [-2.0, 0.0, 1.5], atol=1e-12)


def test_scorer_accepts_a_target(targets):
    fit = P.fit(np.r_[0.3, 1.0, np.zeros(10)], targets["C"]).fit
    assert np.isfinite(fit)


@pytest.mark.parametrize("bad", ["a", "AB", "", "1", "é"])
def test_unknown_letter(bad):
    with pytest.raises(ValueError, match="one capital letter A-Z"):
        S.letter(bad)


def test_unknown_shape():
    with pytest.raises(ValueError, match="unknown shape 'spiral'"):
        S.shape_targets(("A", "spiral"))


@pytest.mark.parametrize("n", [2, 0, 3.5])
def test_bad_n_points(n):
    with pytest.raises(ValueError, match="n_points must be an integer >= 3"):
        S.letter("A", n)


def test_bad_helix_pitch():
    with pytest.raises(ValueError, match="pitch must be a finite number > 0"):
        S.helix_arc(pitch=0.0)
