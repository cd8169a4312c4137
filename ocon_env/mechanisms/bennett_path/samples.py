"""Bennett's sample matrices: the squared distances from waypoints to a design's curve on a grid of theta1, trig-free.

The curve point is m = alpha + beta b1 + gamma b2 in the rotating frame (cos theta2 = 1 - 2 b1,
sin theta2 = D b2 in m = k + M (cos theta2, sin theta2), :mod:`.curve`), p = Rz(theta1) m, and
|p - y|^2 - |y|^2 - K0 = 2 (-y.p + a12 m0) = 2 (C + weights . features) with
-y.p + a12 m0 = (a12 - y0 c1 - y1 s1) m0 + (y0 s1 - y1 c1) m1 - y2 m2 and C = al0 a12 - al2 y2.
C and the weights are linear in [y, 1], so the G shifted distances of every waypoint are
[y, 1] @ (the design's 4 x G sample matrix), itself two 2-D products with exact tables
(:func:`sample_tables`). ``grid`` is the scorer's table of sample angles (attributes theta, c1, s1,
ch2, sh2: cos and sin of theta1 and the squares of the half-angle ones).
"""

from __future__ import annotations

import numpy as np

from ..rows import Rows


def _grid_features(grid) -> tuple[np.ndarray, np.ndarray]:
    """The design-independent factors of the 8 sample features: [c1, s1] (2, G) and
    h = [ch2, ch2 c1, ch2 s1, s1, s1 c1, s1 s1] (6, G); the features are [c1, s1, inv * h] with
    inv = 1 / g, g = D^2 sin^2(theta1/2) + cos^2(theta1/2), b1 = inv ch2 and b2 = inv s1 (so
    cos theta2 = 1 - 2 b1 and sin theta2 = D b2: trig-free, from the grid's tables)."""
    if grid.theta.size not in _GRID_FEATURES:
        cs = np.stack([grid.c1, grid.s1])
        h = np.stack([grid.ch2, grid.ch2 * grid.c1, grid.ch2 * grid.s1, grid.s1, grid.s1 * grid.c1, grid.s1 * grid.s1])
        _GRID_FEATURES[grid.theta.size] = (cs, h)
    return _GRID_FEATURES[grid.theta.size]


_GRID_FEATURES: dict = {}

# The sample matrix of a design from its 12 coefficient numbers (:func:`sample_setup`)
# v = [al0, al1, al2, al0 a12 | A, ca u1, sa u1, A a12, u1 D, ca A D, sa A D, u1 D a12]: entries
# (v index, row, feature, factor), rows [y0, y1, y2, 1], features [c1, s1, 1 | inv h] (the 1 adds the
# constant C = al0 a12 - al2 y2). One nonzero entry per (v, row), so the tables below are exact.
_WEIGHTS = (
    (0, 0, 0, -1.0), (0, 1, 1, -1.0), (1, 1, 0, -1.0), (1, 0, 1, 1.0), (2, 2, 2, -1.0), (3, 3, 2, 1.0),
    (4, 0, 4, 2.0), (4, 1, 5, 2.0), (5, 1, 4, 2.0), (5, 0, 5, -2.0), (6, 2, 3, 2.0), (7, 3, 3, -2.0),
    (8, 0, 7, 1.0), (8, 1, 8, 1.0), (9, 1, 7, -1.0), (9, 0, 8, 1.0), (10, 2, 6, -1.0), (11, 3, 6, -1.0),
)  # fmt: skip
_TABLES: dict = {}


def sample_tables(grid) -> tuple[np.ndarray, np.ndarray]:
    """(T_cs (4, 4 G), T_h (8, 4 G)): the design's 4 x G sample matrix is v[:4] @ T_cs + inv * (v[4:] @ T_h)."""
    g = grid.theta.size
    if g not in _TABLES:
        cs, h = _grid_features(grid)
        feats = np.concatenate([cs, np.ones((1, g)), h])
        tab = np.zeros((12, 4, g))
        for v, row, k, factor in _WEIGHTS:
            tab[v, row] += factor * feats[k]
        _TABLES[g] = (tab[:4].reshape(4, 4 * g), tab[4:].reshape(8, 4 * g))
    return _TABLES[g]


def sample_setup(shape: Rows, grid) -> tuple:
    """What :func:`sample_block` reads for a batch of designs (``shape``: :func:`.curve.shape`'s rows):
    the 12 coefficient numbers of each design (B, 12), its D^2 (B,) and the grid's tables."""
    b = shape.rows.shape[1]
    a12, big_a, u1, d, ca, sa = shape.a12, shape.big_a, shape.u1, shape.d, shape.ca, shape.sa
    v = np.empty((12, b))
    al0, al1, al2, al0a, big_a_, cu, su, aa, ud, cad, sad, uda = v
    np.add(a12, big_a, out=al0)
    np.multiply(ca, u1, out=cu)
    np.add(cu, shape.k1, out=al1)
    np.multiply(sa, u1, out=su)
    np.add(su, shape.k2, out=al2)
    np.multiply(al0, a12, out=al0a)
    big_a_[...] = big_a
    np.multiply(big_a, a12, out=aa)
    np.multiply(u1, d, out=ud)
    np.multiply(ca * big_a, d, out=cad)
    np.multiply(sa * big_a, d, out=sad)
    np.multiply(ud, a12, out=uda)
    return v.T, shape.d2, sample_tables(grid)


def sample_block(setup: tuple, sl: slice, grid) -> np.ndarray:
    """The sample matrices (m, 4, G) of the designs ``sl`` of :func:`sample_setup`'s batch: for a waypoint y
    of design i, [y, 1] @ out[i] is (|p - y|^2 - |y|^2 - K0) / 2 at the G samples (module docstring)."""
    vt, d2, (t_cs, t_h) = setup
    g = grid.theta.size
    inv = np.multiply.outer(d2[sl], grid.sh2)  # (m, G)
    inv += grid.ch2  # >= cos^2(theta1 / 2) > 1e-33 on the grid
    np.reciprocal(inv, out=inv)
    m = len(inv)
    mat = np.matmul(vt[sl, 4:], t_h).reshape(m, 4, g)
    mat *= inv[:, None, :]
    mat += np.matmul(vt[sl, :4], t_cs).reshape(m, 4, g)
    return mat


def sample_bound(shape: Rows) -> np.ndarray:
    """K0 - 1e-12 (1 + kk) (B,): a sample's squared distance is 2 (its entry of [y, 1] @ the sample matrix)
    + |y|^2 + K0, exact to a few ulps of |y|^2 + kk (a sum of terms of that size), so the scorer checks
    a refined phase against its sample only where it is not nearer than that minus 1e-12 (1 + |y|^2 + kk)."""
    return shape.k0 - 1e-12 * (1.0 + shape.kk)


def sample_matrix_one(c: tuple, grid) -> tuple:
    """The sample matrix of one design in scalar arithmetic (``c``: :func:`.curve.shape_one`'s first N_CURVE
    constants): (mat (4, G), shift), with [y, 1] @ mat the shifted distances less the constant
    C = al0 a12 - al2 y2, which :func:`sample_bound_one` adds back (shift = (al0, al2))."""
    d2, d, _, big_a, u1, a12, ca, sa, k1, k2, _ = c
    cs, h = _grid_features(grid)
    al0, al1, al2 = a12 + big_a, ca * u1 + k1, sa * u1 + k2
    be0, be1, be2 = -2.0 * big_a, -2.0 * ca * u1, -2.0 * sa * u1
    ga0, ga1, ga2 = -u1 * d, ca * big_a * d, sa * big_a * d
    coef_cs = np.array([[-al0, al1], [-al1, -al0], [0.0, 0.0], [0.0, 0.0]])
    coef_h = np.array(
        [
            [0.0, -be0, be1, 0.0, -ga0, ga1],
            [0.0, -be1, -be0, 0.0, -ga1, -ga0],
            [-be2, 0.0, 0.0, -ga2, 0.0, 0.0],
            [be0 * a12, 0.0, 0.0, ga0 * a12, 0.0, 0.0],
        ]
    )
    inv = 1.0 / (d2 * grid.sh2 + grid.ch2)  # >= cos^2(theta1 / 2) > 1e-33 on the grid: no floor needed
    mat = coef_h @ h
    mat *= inv
    mat += coef_cs @ cs
    return mat, (al0, al2)


def sample_bound_one(sh: tuple, shift: tuple, f0: float, y: tuple, yy: float) -> float:
    """:func:`sample_bound` of one waypoint, in scalar arithmetic, with the sample's squared distance: the
    distance above which a refined phase is checked against its sample (``sh``: all of
    :func:`.curve.shape_one`; ``shift``: :func:`sample_matrix_one`'s; f0 the sample's entry, y the
    waypoint in the base frame, yy = |y|^2)."""
    al0, al2 = shift
    a12, k0, kk = sh[5], sh[-2], sh[-1]
    return 2.0 * (f0 + (al0 * a12 - al2 * y[2])) + yy + k0 - 1e-12 * (1.0 + yy + kk)
