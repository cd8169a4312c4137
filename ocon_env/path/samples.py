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
from .kernel import KERNEL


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

    The kernel's sample matrix of each design (``sample_block``, in blocks of _CHUNK designs: blocks keep
    the products small; a whole-batch product is 15x slower, as BLAS threads it on a busy machine) gives
    the G shifted squared distances of every waypoint y as [y, 1] @ it: |p - y|^2 = 2 (that) + |y|^2 + K0.
    Then the argmin (or the ordered dynamic program) and the vertex of the interpolant through
    k - 2 .. k + 2 (:func:`_vertex`).
    """
    grid = _grid(n_samples)
    b, n = y4.shape[:2]
    setup = KERNEL.sample_setup(shape, grid)
    base, shifts = _gather_offsets(min(b, _CHUNK) * n, n_samples)
    parts = []
    for lo in range(0, b, _CHUNK):
        sl = slice(lo, lo + _CHUNK)
        mat = KERNEL.sample_block(setup, sl, grid)  # (m, 4, G)
        m = len(mat)
        sc = np.matmul(y4[sl], mat)  # (m, N, G): the shifted distances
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
    # the sample's squared distance 2 f0 + |y|^2 + K0 is exact to a few ulps of |y|^2 + |p|^2 (a sum of
    # terms of that size): a Newton phase is checked against its sample only where it is not nearer by
    # far more, lim = that - 1e-12 (1 + |y|^2 + the kernel's bound on |p|^2): sample_bound
    lim = ph.y0 * ph.y0
    lim += ph.y1 * ph.y1
    lim += ph.y2 * ph.y2
    lim *= 1.0 - 1e-12
    lim += 2.0 * f0
    kc = KERNEL.sample_bound(shape)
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
    """:func:`_dense`'s search for one design in scalar arithmetic (``c``: its constants, the kernel's
    SHAPE_ROWS[:N_CURVE]; ``ys``: the N waypoints in the base frame): the kernel's 4 x G sample matrix,
    then [y, 1] @ it. Returns (the shifted distances as N lists of G floats, the best sample of each
    waypoint, the shift the kernel's ``sample_bound_one`` reads)."""
    mat, shift = KERNEL.sample_matrix_one(c, _grid(N_SAMPLES))
    sc = np.array(ys) @ mat[:3]
    sc += mat[3]
    ks = (_ordered_indices(sc[None])[0] if ordered else np.argmin(sc, axis=1)).tolist()
    return sc.tolist(), ks, shift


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
