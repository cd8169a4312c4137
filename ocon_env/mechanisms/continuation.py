"""Forward kinematics of any single-loop nR linkage by continuation, batched over linkages.

A mobile over-constrained loop's configurations form closed curves in the n-torus of joint angles
(the solution set of the 12 closure equations ``T_1 ... T_n = I``, rank n - 1 on the curve). With no
closed form (Bricard 6R, DESIGN.md section 11) the motion is traced here: arc-length continuation
with the tangent from the null space of the closure Jacobian, a Gauss-Newton corrector on the
augmented system ``[J; t^T]`` back onto the curve, and step control that rejects a step whose
corrector moves far or whose tangent turns sharply (so a step never jumps to another assembly
branch). Turning points of the input joint are ordinary points of the arc length.

Jacobian: turning joint j by d theta rotates everything after it about axis j (direction z_{j-1}
through o_{j-1}, frame j - 1 in frame 0), so d F_n / d theta_j moves F_n's rotation columns by
z x r and its origin by z x (p - o): exact, no differences.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

TWO_PI = 2.0 * np.pi
CLOSE_TOL = 1e-13  # corrector / polish target on max |F_n - I|: ~100 ulps of O(1) entries, below the 1e-12 contract
STEP_MAX = 0.25  # arc-length step cap (radians in joint space): ~25 points on a radian of curve at worst
STEP_MIN = 1e-5  # below this a step is stuck (a bifurcation or a cusp): the trace is reported failed
STEP_START = 0.05
TURN_COS = np.cos(0.25)  # successive tangents within 0.25 rad: a jump to another branch turns far more
MAX_STEPS = 6000


def _frames(dh: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Frames F_0 .. F_n (..., n + 1, 3, 4) of the chain: the D-H product of base.chain_frames, in 3 x 4
    affine blocks and without its input checks (this is the solver's inner loop; callers pass finite arrays)."""
    ct, st = np.cos(q), np.sin(q)
    a, ca, sa, d = dh[..., 0], np.cos(dh[..., 1]), np.sin(dh[..., 1]), dh[..., 2]
    shape = np.broadcast_shapes(ct.shape, a.shape)
    t = np.zeros(shape + (3, 4))
    t[..., 0, 0], t[..., 0, 1], t[..., 0, 2], t[..., 0, 3] = ct, -st * ca, st * sa, a * ct
    t[..., 1, 0], t[..., 1, 1], t[..., 1, 2], t[..., 1, 3] = st, ct * ca, -ct * sa, a * st
    t[..., 2, 1], t[..., 2, 2], t[..., 2, 3] = sa, ca, d
    n = shape[-1]
    out = np.empty(shape[:-1] + (n + 1, 3, 4))
    out[..., 0, :, :] = np.eye(4)[:3]
    for k in range(n):
        prev = out[..., k, :, :]
        nxt = prev[..., :3] @ t[..., k, :, :]
        nxt[..., 3] += prev[..., 3]
        out[..., k + 1, :, :] = nxt
    return out


def _cross(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """u x v over the last axis (np.cross's checks cost more than the arithmetic on small batches)."""
    u0, u1, u2 = u[..., 0], u[..., 1], u[..., 2]
    v0, v1, v2 = v[..., 0], v[..., 1], v[..., 2]
    return np.stack([u1 * v2 - u2 * v1, u2 * v0 - u0 * v2, u0 * v1 - u1 * v0], -1)


def closure(dh: np.ndarray, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Loop residual (..., 12) = entries of F_n - I (rows 0..2) and its exact Jacobian (..., 12, n)."""
    f = _frames(dh, q)  # (..., n + 1, 3, 4)
    return _residual(f), _jacobian(f)


def _residual(f: np.ndarray) -> np.ndarray:
    end = f[..., -1, :, :]  # (..., 3, 4)
    return (end - np.eye(4)[:3]).reshape(end.shape[:-2] + (12,))


def _jacobian(f: np.ndarray) -> np.ndarray:
    end = f[..., -1, :, :]  # (..., 3, 4)
    z = f[..., :-1, :, 2]  # (..., n, 3): axis j direction
    o = f[..., :-1, :, 3]  # (..., n, 3): a point of axis j
    rot = np.broadcast_to(end[..., None, :, :3], o.shape[:-1] + (3, 3))
    cols = np.concatenate([rot, (end[..., None, :, 3] - o)[..., None]], -1)  # (..., n, 3, 4): R | p - o
    dend = _cross(z[..., :, None, :], np.swapaxes(cols, -1, -2))  # (..., n, 4, 3): z x column
    jac = np.swapaxes(dend, -1, -2).reshape(dend.shape[:-2] + (12,))  # (..., n, 12)
    return np.swapaxes(jac, -1, -2)


def residual_max(dh: np.ndarray, q: np.ndarray) -> np.ndarray:
    """max |F_n - I| (...): the plain D-H product's loop residual."""
    return np.abs(closure(dh, q)[0]).max(-1)


def tangent(jac: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unit null vector (..., n) of the closure Jacobian (..., 12, n) and its singular values (..., n)."""
    _, s, vt = np.linalg.svd(jac)
    return vt[..., -1, :], s


def _solve(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    # a relative damping of 1e-14 keeps a rank-deficient system (an exact solution, a turning point)
    # solvable while moving a well-posed step by ~1e-14 of itself, far below the corrector's own error
    damp = 1e-14 * np.einsum("...ii->...", a)[..., None, None] / a.shape[-1] + 1e-300
    return np.linalg.solve(a + damp * np.eye(a.shape[-1]), b[..., None])[..., 0]


def find_start(dh: np.ndarray, guesses: np.ndarray, *, iters: int = 60) -> tuple[np.ndarray, np.ndarray]:
    """A configuration on a one-dimensional branch of each loop, from the first guess that reaches one.

    Levenberg-Marquardt with lambda = |r|^2 (quadratic on non-isolated solution sets, as a moving loop's
    are) from each guess (G, n) in order; a result counts when it closes to ``CLOSE_TOL`` and the
    Jacobian has rank n - 1 there (the solution set is a curve: sigma_{n-1} / sigma_1 > 1e-6, while an
    isolated assembly has rank n).

    Args:
        dh: (B, n, 3) D-H rows; guesses: (G, n) joint angles tried in order.

    Returns:
        (q (B, n) wrapped to (-pi, pi], found (B,)); rows not found hold NaN.
    """
    b, n = dh.shape[0], dh.shape[1]
    out = np.full((b, n), np.nan)
    found = np.zeros(b, dtype=bool)
    eye = np.eye(n)
    for g in guesses:
        todo = np.flatnonzero(~found)
        if not len(todo):
            break
        q = np.broadcast_to(g, (len(todo), n)).copy()
        d = dh[todo]
        for _ in range(iters):
            r, jac = closure(d, q)
            if np.abs(r).max() <= 0.1 * CLOSE_TOL:  # every loop of the batch closed: stop early
                break
            jt = np.swapaxes(jac, -1, -2)
            lam = np.einsum("bi,bi->b", r, r)[:, None, None] * eye
            q = q - _solve(jt @ jac + lam, np.einsum("bni,bi->bn", jt, r))
        r, jac = closure(d, q)
        _, s = tangent(jac)
        ok = (np.abs(r).max(-1) <= CLOSE_TOL) & (s[:, -2] > 1e-6 * s[:, 0]) & (s[:, -1] < 1e-9 * s[:, 0])
        out[todo[ok]] = np.angle(np.exp(1j * q[ok]))
        found[todo[ok]] = True
    return out, found


def correct(dh, q, t, *, iters: int = 6, fixed: int | None = None, want_jacobian: bool = True):
    """Gauss-Newton onto the curve: with ``t`` (..., n) on the plane through q normal to t (pseudo-arc
    length), else (``fixed``: a joint index) with that joint held. Stops when every loop closes to
    ``CLOSE_TOL`` (quadratic: from 1e-3 off the curve that is three steps). Returns (q, residual max,
    closure Jacobian at q, or None without ``want_jacobian``)."""
    jac = None
    for k in range(iters + 1):
        f = _frames(dh, q)
        r = _residual(f)
        res = np.abs(r).max(-1)
        if k == iters or np.all(res <= CLOSE_TOL):
            jac = _jacobian(f) if want_jacobian else None
            break
        jac = _jacobian(f)
        if fixed is not None:
            jac = jac.copy()
            jac[..., fixed] = 0.0
            extra = np.zeros_like(q)
            extra[..., fixed] = 1.0  # the held joint's row: its step is 0
        else:
            extra = t
        jt = np.swapaxes(jac, -1, -2)
        a = jt @ jac + extra[..., :, None] * extra[..., None, :]
        q = q - _solve(a, np.einsum("...ni,...i->...n", jt, r))
    return q, res, jac


@dataclass
class Cycle:
    """One traced closed branch of a loop's motion.

    Attributes:
        q: (K + 1, n) unwrapped joint angles along the curve, q[K] = q[0] + 2 pi * winding (the cycle closed).
        s: (K + 1,) arc length (joint-space radians) from q[0].
        winding: (n,) integer turns of each joint over one cycle (a joint turns fully where it is not 0).
        ok: whether the trace closed.
        tangent: (K + 1, n) unit tangent at each point, in the direction of travel.
    """

    q: np.ndarray
    s: np.ndarray
    winding: np.ndarray
    ok: bool
    tangent: np.ndarray


def trace_cycles(dh: np.ndarray, q0: np.ndarray, *, progress: bool = False) -> list[Cycle]:
    """Trace the branch through q0 of each loop until it closes, batched: dh (B, n, 3), q0 (B, n) on the curve.

    Each loop keeps its own step. The orientation of the first tangent is fixed by its largest entry
    being positive (deterministic); every later tangent keeps the sign of its predecessor's (through
    turning points of any joint). A step is accepted when its corrector reaches ``CLOSE_TOL`` in at most
    6 iterations, moved less than half the step, and the tangent turned by less than 0.25 rad; otherwise it is
    halved. The cycle closes when the point returns within one step of q0 (mod 2 pi) with the tangent
    aligned, after at least 4 steps.
    """
    dh = np.asarray(dh, dtype=np.float64)
    b, n = q0.shape
    q, _, jac = correct(dh, np.asarray(q0, dtype=np.float64), np.zeros((b, n)), fixed=0)  # polish the start
    t, _ = tangent(jac)
    t *= np.sign(np.take_along_axis(t, np.abs(t).argmax(-1)[:, None], -1))
    t_start, q_start = t.copy(), q.copy()
    h = np.full(b, STEP_START)
    rec_i, rec_q, rec_t = [np.arange(b)], [q.copy()], [t.copy()]  # accepted points, in order, of every loop
    active = np.ones(b, dtype=bool)
    ok = np.zeros(b, dtype=bool)
    steps = np.zeros(b, dtype=int)
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=b, desc="continuation", unit="loop")
    for _ in range(20 * MAX_STEPS):
        idx = np.flatnonzero(active)
        if not len(idx):
            break
        qa, ta, ha, da = q[idx], t[idx], h[idx], dh[idx]
        pred = qa + ha[:, None] * ta
        qn, res, jac = correct(da, pred, ta)
        # the new tangent solves (J^T J + t t^T) v = t: v = null vector / (t . null vector), so it is the
        # null direction already oriented along t (no SVD, no sign flip through turning points)
        jt = np.swapaxes(jac, -1, -2)
        tn = _solve(jt @ jac + ta[:, :, None] * ta[:, None, :], ta)
        tn /= np.linalg.norm(tn, axis=-1, keepdims=True)
        dot = np.einsum("bn,bn->b", tn, ta)
        moved = np.linalg.norm(qn - pred, axis=-1)
        good = (res <= CLOSE_TOL) & (moved <= 0.5 * ha) & (dot >= TURN_COS) & np.isfinite(res)
        gi = idx[good]
        q[gi], t[gi] = qn[good], tn[good]
        rec_i.append(gi)
        rec_q.append(qn[good])
        rec_t.append(tn[good])
        steps[gi] += 1
        h[gi] = np.minimum(ha[good] * np.where(moved[good] < 0.05 * ha[good], 1.5, 1.0), STEP_MAX)
        h[idx[~good]] *= 0.5
        # closed: back within one step of the start (mod 2 pi), moving the same way, after a few steps
        back = q[idx] - q_start[idx]
        wrapped = back - TWO_PI * np.round(back / TWO_PI)
        near = (np.linalg.norm(wrapped, axis=-1) <= h[idx]) & (np.einsum("bn,bn->b", t[idx], t_start[idx]) > 0.9)
        done = good & near & (steps[idx] >= 4)
        di = idx[done]
        if len(di):  # the start itself, unwrapped, within one step: the curve is closed exactly
            rec_i.append(di)
            rec_q.append(q_start[di] + TWO_PI * np.round((q[di] - q_start[di]) / TWO_PI))
            rec_t.append(t_start[di])
            ok[di] = True
        stuck = (h[idx] < STEP_MIN) | (steps[idx] >= MAX_STEPS)
        finished = done | stuck
        active[idx[finished]] = False
        if bar is not None and finished.any():
            bar.update(int(finished.sum()))
    if bar is not None:
        bar.close()
    who = np.concatenate(rec_i)
    order = np.argsort(who, kind="stable")  # each loop's points in the order they were accepted
    qs, ts = np.concatenate(rec_q)[order], np.concatenate(rec_t)[order]
    bounds = np.searchsorted(who[order], np.arange(b + 1))
    out = []
    for i in range(b):
        qq, tt = qs[bounds[i] : bounds[i + 1]], ts[bounds[i] : bounds[i + 1]]
        arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(qq, axis=0), axis=-1))])
        wind = np.round((qq[-1] - qq[0]) / TWO_PI).astype(int) if ok[i] else np.zeros(n, dtype=int)
        out.append(Cycle(qq, arc, wind, bool(ok[i]), tt))
    return out
