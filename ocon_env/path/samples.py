"""The dense search of the nearest-point scorer: theta1 sampled on a uniform grid, trig-free.

For each waypoint the squared distances to the 64 samples of a design's curve come from one small
matmul per block of designs (:func:`_dense`), then the minimum of the quartic through the best
sample and its four neighbours (:func:`_vertex`); with ``timing="ordered"`` a dynamic program over
the samples (:func:`_ordered_indices`) takes the place of the argmin.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .constants import _TWO_PI, N_SAMPLES
from .curve import _Rows


@dataclass(frozen=True)
class _Grid:
    """Sample angles and their trig tables (float64): cos, sin of theta and squares of the half-angle ones."""

    theta: np.ndarray
    c1: np.ndarray
    s1: np.ndarray
    ch: np.ndarray
    sh: np.ndarray
    ch2: np.ndarray
    sh2: np.ndarray


_GRIDS: dict = {}


def _grid(n: int) -> _Grid:
    if n not in _GRIDS:
        th = _TWO_PI * np.arange(n) / n
        ch, sh = np.cos(0.5 * th), np.sin(0.5 * th)
        _GRIDS[n] = _Grid(th, np.cos(th), np.sin(th), ch, sh, ch * ch, sh * sh)
    return _GRIDS[n]


def _grid_features(grid: _Grid) -> tuple[np.ndarray, np.ndarray]:
    """The design-independent factors of the 8 sample features of :func:`_dense`: [c1, s1] (2, G) and
    h = [ch2, ch2 c1, ch2 s1, s1, s1 c1, s1 s1] (6, G); the features are [c1, s1, inv * h] with
    inv = 1 / g, g = D^2 sin^2(theta1/2) + cos^2(theta1/2), b1 = inv ch2 and b2 = inv s1 (so
    cos theta2 = 1 - 2 b1 and sin theta2 = D b2: trig-free, from the grid's tables)."""
    if grid.theta.size not in _GRID_FEATURES:
        cs = np.stack([grid.c1, grid.s1])
        h = np.stack([grid.ch2, grid.ch2 * grid.c1, grid.ch2 * grid.s1, grid.s1, grid.s1 * grid.c1, grid.s1 * grid.s1])
        _GRID_FEATURES[grid.theta.size] = (cs, h)
    return _GRID_FEATURES[grid.theta.size]


_GRID_FEATURES: dict = {}

# The sample matrix of a design (:func:`_dense`) from its 12 coefficient numbers
# v = [al0, al1, al2, al0 a12 | A, ca u1, sa u1, A a12, u1 D, ca A D, sa A D, u1 D a12]: entries
# (v index, row, feature, factor), rows [y0, y1, y2, 1], features [c1, s1, 1 | inv h] (the 1 adds the
# constant C = al0 a12 - al2 y2). One nonzero entry per (v, row), so the tables below are exact.
_WEIGHTS = (
    (0, 0, 0, -1.0), (0, 1, 1, -1.0), (1, 1, 0, -1.0), (1, 0, 1, 1.0), (2, 2, 2, -1.0), (3, 3, 2, 1.0),
    (4, 0, 4, 2.0), (4, 1, 5, 2.0), (5, 1, 4, 2.0), (5, 0, 5, -2.0), (6, 2, 3, 2.0), (7, 3, 3, -2.0),
    (8, 0, 7, 1.0), (8, 1, 8, 1.0), (9, 1, 7, -1.0), (9, 0, 8, 1.0), (10, 2, 6, -1.0), (11, 3, 6, -1.0),
)  # fmt: skip
_TABLES: dict = {}


def _sample_tables(grid: _Grid) -> tuple[np.ndarray, np.ndarray]:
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


_GATHER: dict = {}


def _gather_offsets(m: int, g: int) -> tuple[np.ndarray, np.ndarray]:
    """(flat offsets of rows (m, 1), shifts -2 .. 2): the samples k - 2 .. k + 2 of m rows of G samples."""
    key = (m, g)
    if key not in _GATHER:
        if len(_GATHER) > 256:
            _GATHER.clear()
        _GATHER[key] = ((np.arange(m) * g)[:, None], np.arange(-2, 3))
    return _GATHER[key]


# The samples k - 2 .. k + 2 -> the curvature, half the slope, and the derivatives q', q'', q''' of the
# quartic through them, q''''/2, q'''/2 and q''''/6, at k (the interpolant of :func:`_vertex`): one matmul
_VERTEX = np.array(
    [
        [0.0, 1.0, -2.0, 1.0, 0.0],
        [0.0, 0.5, 0.0, -0.5, 0.0],
        [1.0 / 12.0, -8.0 / 12.0, 0.0, 8.0 / 12.0, -1.0 / 12.0],
        [-1.0 / 12.0, 16.0 / 12.0, -30.0 / 12.0, 16.0 / 12.0, -1.0 / 12.0],
        [-0.5, 1.0, 0.0, -1.0, 0.5],
        [0.5, -2.0, 3.0, -2.0, 0.5],
        [-0.25, 0.5, 0.0, -0.5, 0.25],
        [1.0 / 6.0, -4.0 / 6.0, 1.0, -4.0 / 6.0, 1.0 / 6.0],
    ]
).T


_CHUNK = 256  # designs per block of the dense search: its (B, 64, N) temporaries stay in L2


def _dense(shape: _Rows, y4: np.ndarray, ph: _Rows, n_samples: int, ordered: bool):
    """Sample index k (M,), offset (cells) of the interpolated minimum, and the bound above which a
    Newton phase's squared distance is checked against its sample's (M,).

    The curve point is m = alpha + beta b1 + gamma b2 in the rotating frame (cos theta2 = 1 - 2 b1,
    sin theta2 = D b2 in m = k + M (cos theta2, sin theta2)), p = Rz(theta1) m, and
    |p - y|^2 - |y|^2 - K0 = 2 (-y.p + a12 m0) = 2 (C + weights . features) with
    -y.p + a12 m0 = (a12 - y0 c1 - y1 s1) m0 + (y0 s1 - y1 c1) m1 - y2 m2 and C = al0 a12 - al2 y2.
    C and the weights are linear in [y, 1], so the G shifted distances of every waypoint are
    [y, 1] @ (the design's 4 x G sample matrix), itself two 2-D products with exact tables
    (:func:`_sample_tables`) in blocks of _CHUNK designs (blocks keep them small: a whole-batch product is
    15x slower, as BLAS threads it on a busy machine); argmin (or the ordered dynamic program), then the
    vertex of the interpolant through k - 2 .. k + 2 (:func:`_vertex`).
    """
    grid = _grid(n_samples)
    t_cs, t_h = _sample_tables(grid)
    b, n = y4.shape[:2]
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
    vt = v.T
    base, shifts = _gather_offsets(min(b, _CHUNK) * n, n_samples)
    parts = []
    for lo in range(0, b, _CHUNK):
        sl = slice(lo, lo + _CHUNK)
        inv = np.multiply.outer(shape.d2[sl], grid.sh2)  # (m, G)
        inv += grid.ch2  # >= cos^2(theta1 / 2) > 1e-33 on the grid
        np.reciprocal(inv, out=inv)
        m = len(inv)
        mat = np.matmul(vt[sl, 4:], t_h).reshape(m, 4, n_samples)
        mat *= inv[:, None, :]
        mat += np.matmul(vt[sl, :4], t_cs).reshape(m, 4, n_samples)
        sc = np.matmul(y4[sl], mat)  # (m, N, G): the shifted distances plus C
        k = _ordered_indices(sc) if ordered else np.argmin(sc, axis=-1)
        idx = k.reshape(-1, 1) + shifts
        if n_samples & (n_samples - 1):
            idx %= n_samples
        else:  # a power of two: the wrap is a mask
            idx &= n_samples - 1
        idx += base[: m * n]
        near = sc.reshape(-1)[idx]
        parts.append((k.reshape(-1), near[:, 2], _vertex(near)))  # per block: no matmul big enough to thread
    k, f0, off = parts[0] if len(parts) == 1 else (np.concatenate(p) for p in zip(*parts, strict=True))
    # the sample's squared distance 2 (f0 + C) + |y|^2 + K0 is exact to a few ulps of |y|^2 + |p|^2 (a
    # sum of terms of that size): a Newton phase is checked against its sample only where it is not
    # nearer by far more, lim = that - 1e-12 (1 + |y|^2 + kk)
    lim = ph.y0 * ph.y0
    lim += ph.y1 * ph.y1
    lim += ph.y2 * ph.y2
    lim *= 1.0 - 1e-12
    lim += 2.0 * f0
    kc = shape.k0 - 1e-12 * (1.0 + shape.kk)
    lim += kc if b == 1 else np.repeat(kc, n)
    return k, off, lim


def _vertex(near: np.ndarray) -> np.ndarray:
    """Offset (in sample cells, |.| <= 1/2) of the minimum near sample k, from the samples (M, 5) at k - 2 .. k + 2.

    The vertex of the parabola through k - 1, k, k + 1 (0 where it opens downward), then one
    Newton step on the quartic through all five (where it is convex): the start then lies about
    5e-6 rad from the nearest point instead of 7e-4 (medians, 4096 x 8 random phases), so the two
    Newton steps on theta1 end in the quadratic regime and 4 % of the phases need a third, not 48 %
    (a second step on the quartic gains nothing measurable).
    """
    # q(x) = f0 + a x + b x^2 / 2 + c x^3 / 6 + d x^4 / 24 interpolates the five samples
    curv, half_slope, qa, qb, qc, qd2, qc2, qd6 = np.matmul(_VERTEX.T, near.T)  # (8, M): contiguous rows
    x = np.maximum(curv, 1e-30)
    np.divide(half_slope, x, out=x)
    np.minimum(x, 0.5, out=x)
    np.maximum(x, -0.5, out=x)
    x[curv <= 0.0] = 0.0
    qpp = qd2 * x
    qpp += qc
    qpp *= x
    qpp += qb
    qp = qd6 * x
    qp += qc2
    qp *= x
    qp += qb
    qp *= x
    qp += qa
    convex = qpp > 0.0
    qpp[~convex] = 1.0
    np.divide(qp, qpp, out=qp)
    np.subtract(x, qp, out=qp)
    np.minimum(qp, 0.5, out=qp)
    np.maximum(qp, -0.5, out=qp)
    return np.where(convex, qp, x)


def _samples_one(c: tuple, ys: list, ordered: bool) -> tuple:
    """:func:`_dense`'s search for one design in scalar arithmetic (``c``: its constants, _SHAPE_ROWS[:_N_CURVE];
    ``ys``: the N waypoints in the base frame): the 4 x G sample matrix, then [y, 1] @ it. Returns (the
    shifted distances as N lists of G floats, the best sample of each waypoint, al0, al2: the constant
    C = al0 a12 - al2 y2 of the shift)."""
    d2, d, _, big_a, u1, a12, ca, sa, k1, k2, _ = c
    grid = _grid(N_SAMPLES)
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
    sc = np.array(ys) @ mat[:3]
    sc += mat[3]
    ks = (_ordered_indices(sc[None])[0] if ordered else np.argmin(sc, axis=1)).tolist()
    return sc.tolist(), ks, al0, al2


def _vertex_one(row: list, k: int, mask) -> tuple:
    """:func:`_vertex` of one waypoint in scalar arithmetic, from its shifted distances ``row`` (G floats)
    and best sample k; ``mask`` is G - 1 where G is a power of two (the wrap as a mask), else None.
    Returns (the sample's shifted distance, the offset in sample cells)."""
    if mask is None:
        g = len(row)
        fm2, fm1, f0, fp1, fp2 = (row[(k + i) % g] for i in (-2, -1, 0, 1, 2))
    else:
        fm2, fm1, f0, fp1, fp2 = (
            row[(k - 2) & mask],
            row[(k - 1) & mask],
            row[k],
            row[(k + 1) & mask],
            row[(k + 2) & mask],
        )
    curv = fm1 - 2.0 * f0 + fp1
    xo = 0.0
    if curv > 0.0:
        xo = 0.5 * (fm1 - fp1) / (curv if curv > 1e-30 else 1e-30)
        xo = -0.5 if xo < -0.5 else (0.5 if xo > 0.5 else xo)
    qb = (16.0 * (fm1 + fp1) - 30.0 * f0 - fm2 - fp2) / 12.0
    qc = 0.5 * (fp2 - fm2) + (fm1 - fp1)
    qd = fm2 + fp2 - 4.0 * (fm1 + fp1) + 6.0 * f0
    qpp = qb + xo * (qc + 0.5 * qd * xo)
    if qpp > 0.0:
        qa = (fm2 - fp2 + 8.0 * (fp1 - fm1)) / 12.0
        qp = qa + xo * (qb + xo * (0.5 * qc + qd * xo / 6.0))
        xo -= qp / qpp
        xo = -0.5 if xo < -0.5 else (0.5 if xo > 0.5 else xo)
    return f0, xo


def _ordered_indices(d2: np.ndarray) -> np.ndarray:
    """Sample indices (B, N) minimizing sum_j d2[:, j, k_j] over cyclically monotone k (either direction).

    Forward: unwrapped k_0 <= k_1 <= ... <= k_{N-1} < k_0 + G. Equivalently some rotation of the
    waypoint order, r, r + 1, ..., N - 1, 0, ..., r - 1, has non-decreasing k, strictly increasing
    from waypoint N - 1 to waypoint 0 (the wrap of the unwrapped sequence falls before waypoint r).
    Backward: the same on the reversed waypoint order. Dynamic programming with prefix minima over
    all N rotations and both directions at once, O(N^2 G) per design.
    """
    b, n, g = d2.shape
    pos = (np.arange(n)[:, None] + np.arange(n)) % n  # (rotation, step) -> position in the visiting order
    dd = np.concatenate([d2, d2[:, ::-1]])  # (2B, N, G): forward, then backward, in visiting order
    rows = np.arange(2 * b)
    c = dd[:, pos[:, 0]]  # (2B, rotation, G)
    costs = [c]
    for t in range(1, n):
        pm = np.minimum.accumulate(c, axis=-1)
        r = n - t  # the rotation whose step t reaches position 0 again: strictly after the last one
        pm[:, r, 1:] = pm[:, r, :-1].copy()
        pm[:, r, 0] = np.inf
        c = dd[:, pos[:, t]] + pm
        costs.append(c)
    flat = c.reshape(2 * b, -1)
    arg = np.argmin(flat, axis=1)
    cost = flat[rows, arg]
    rot, k = np.divmod(arg, g)
    visit = np.empty((2 * b, n), dtype=np.intp)  # the sample of each position in the visiting order
    samples = np.arange(g)
    for t in range(n - 1, -1, -1):
        visit[rows, pos[rot, t]] = k
        if t:
            last = k - (rot == n - t)  # the predecessor's sample is at most this
            prev = np.where(samples <= last[:, None], costs[t - 1][rows, rot], np.inf)
            k = np.argmin(prev, axis=1)
    better = cost[b:] < cost[:b]  # the backward direction where strictly cheaper
    return np.where(better[:, None], visit[b:, ::-1], visit[:b])
