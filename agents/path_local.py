"""Local refinement for path synthesis: Gate-1-safe coordinates, the LM objective, ``lm``, ``lm_batch``, ``refine``.

Levenberg-Marquardt on the scorer's residuals / rho in a parametrization that never leaves Gate 1, so it never
stalls at an infeasibility wall:

    a12 = sigmoid(u),  alpha12 = asin(c sin v)  or  pi - asin(c sin v),  c = min(1, a12 / a23),

which reaches every feasible (a12, alpha12) (|sin alpha12| <= a12 / a23, DESIGN.md section 2) on one of
the two branches (the twins). For a12 >= a23 the two arcs meet at alpha12 = +-pi/2, where each branch
folds back (alpha12 = asin(sin v) turns round at v = +-pi/2): ``lm_batch`` lets a row cross there to the twin branch (:class:`_FoldCrossing`);
scipy's ``lm`` keeps its start's branch. The other ten coordinates are the design vector's own (log scale, coupler
point, rotation vector, translation). The phases are projected out: at each design the scorer puts every
waypoint at its nearest curve point, and the Jacobian is the scorer's d residuals / d design there with the
component along each waypoint's curve tangent removed (Kaufman's variable projection: the phase terms
vanish in the gradient at the nearest points).

Two solvers on that one objective:

* ``lm``: ``scipy.optimize.least_squares`` (MINPACK) from one start (:func:`solve_lm`);
* ``lm_batch``: the same damped Gauss-Newton run on many (problem, start) rows at once in numpy
  (:func:`lm_batch`): one batched scorer call per iteration for all active rows, damped steps from the
  SVD of each row's column-scaled Jacobian (MINPACK's ``x_scale="jac"``), per-row damping (Nielsen's
  update, or MINPACK's step bound), accept/reject on the gain ratio, per-row convergence.

:func:`refine` refines one or several starts of one problem with either and returns the distinct
solutions, best first: the helper a prior calls.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ocon_env import path as P

from .path_synthesis import SUCCESS_FIT, PathSolution, distinct_solutions, make_solution

_INSIDE = 1.0 - 1e-9  # relative margin inside Gate 1: covers sin(pi - x)'s rounding at a12 >= 1e-6
_A12_MIN = 1e-6
FREE_WORLD = np.arange(12)
"""Coordinates that move in frame "world": all twelve."""
FREE_BASE = np.array([0, 1, 3, 4, 5])
"""Coordinates that move in frame "base": the shape and the coupler point (the scorer ignores the pose)."""


def free_coordinates(frame: str) -> np.ndarray:
    return FREE_WORLD if frame == "world" else FREE_BASE


# -- the Gate-1-safe parametrization ----------------------------------------------------------------------


def shape_terms(u, v) -> tuple:
    """(a12, c, dc/da12, g = c sin v) of the Gate-1-safe coordinates, for arrays: the one formula."""
    a12 = np.clip(1.0 / (1.0 + np.exp(-np.clip(u, -700.0, 700.0))), _A12_MIN, 1.0 - _A12_MIN)
    a23 = 1.0 - a12
    below = a12 < a23
    # strictly inside Gate 1 where it binds (a12 < a23), whatever the rounding; for a12 >= a23 every alpha12
    # is feasible, and c = 1 lets the two arcs meet at +-pi/2 with no gap to cross (see _FoldCrossing)
    c = np.where(below, a12 / a23 * _INSIDE, 1.0)
    dc = np.where(below, _INSIDE / a23**2, 0.0)
    return a12, c, dc, np.clip(c * np.sin(v), -1.0, 1.0)


def _alpha12(g, principal):
    """alpha12 on the principal arc (cos >= 0) or its twin pi - alpha12."""
    return np.where(principal, np.arcsin(g), np.pi - np.arcsin(g))


def design_vectors(z, branch, *, jacobian: bool = False):
    """Design vectors x (..., 12) of Gate-1-safe coordinates z (..., 12) on ``branch`` (...) (0: the
    principal arc of alpha12, 1: its twin); with ``jacobian``, also d(a12, alpha12)/d(u, v) (..., 2, 2)
    (the only block of dx/dz that differs from the identity)."""
    z = np.asarray(z, dtype=np.float64)
    principal = np.asarray(branch) == 0
    u, v = z[..., 0], z[..., 1]
    a12, c, dc, g = shape_terms(u, v)
    x = z.copy()
    x[..., 0], x[..., 1] = a12, _alpha12(g, principal)
    if not jacobian:
        return x
    da = a12 * (1.0 - a12)
    root = np.sqrt(np.maximum(1.0 - g * g, 1e-24))
    sign = np.where(principal, 1.0, -1.0)
    jac = np.zeros(z.shape[:-1] + (2, 2))
    jac[..., 0, 0] = da
    jac[..., 1, 0] = sign * np.sin(v) * dc * da / root
    jac[..., 1, 1] = sign * c * np.cos(v) / root
    return x, jac


def coordinates(x) -> tuple[np.ndarray, np.ndarray]:
    """Gate-1-safe coordinates z (..., 12) and branch (...) of design vectors x (..., 12) (inverse of
    :func:`design_vectors`; a start outside Gate 1 lands on the nearest feasible twist)."""
    x = np.asarray(x, dtype=np.float64)
    a12 = np.clip(x[..., 0], 1e-9, 1.0 - 1e-9)
    c = np.where(a12 < 1.0 - a12, a12 / (1.0 - a12) * _INSIDE, 1.0)
    branch = (np.cos(x[..., 1]) < 0.0).astype(np.int64)
    z = x.copy()
    z[..., 0] = np.log(a12 / (1.0 - a12))
    z[..., 1] = np.arcsin(np.clip(np.sin(x[..., 1]) / c, -1.0, 1.0))
    return z, branch


def _coordinates(x: np.ndarray) -> tuple[np.ndarray, int]:
    """One design vector (12,) -> (z (12,), branch)."""
    z, branch = coordinates(x)
    return z, int(branch)


def _design_vector(z: np.ndarray, branch: int) -> tuple[np.ndarray, np.ndarray]:
    """One coordinate vector -> (x (12,), dx/dz (12, 12))."""
    x, jac = design_vectors(z, branch, jacobian=True)
    dxdz = np.eye(12)
    dxdz[:2, :2] = jac
    return x, dxdz


def _projected(jx: np.ndarray, jt: np.ndarray, timing: str) -> np.ndarray:
    """Kaufman's variable-projection Jacobian, rows (..., 3N, 12): d residual / d design with the component
    along the phase direction removed (moving the design along it is absorbed by the phase).

    ``jx`` (..., N, 3, 12) and ``jt`` (..., N, 3) from ``P.fit(..., jacobian=True)``: per waypoint its own
    tangent, or (timed) one shared phase column over all 3N residuals."""
    lead = jx.shape[:-3]
    if timing == "timed":
        col = jt.reshape(lead + (-1,))
        col = col / np.maximum(np.linalg.norm(col, axis=-1, keepdims=True), 1e-300)
        flat = jx.reshape(lead + (-1, 12))
        return flat - col[..., :, None] * np.einsum("...k,...kj->...j", col, flat)[..., None, :]
    t = jt / np.maximum(np.linalg.norm(jt, axis=-1, keepdims=True), 1e-300)
    along = np.einsum("...ni,...nij->...nj", t, jx)
    return (jx - t[..., :, None] * along[..., None, :]).reshape(lead + (-1, 12))


def _fit_rows(x: np.ndarray, w: np.ndarray, timing: str, frame: str, delta):
    """``P.fit(x, w, ..., jacobian=True)`` for designs x (M, 12) that LM proposed (absurd ones included):
    (residuals (M, N, 3), jacobian (M, N, 3, 12), jacobian_theta (M, N, 3), ok (M,)). A design whose
    scoring overflows (an arithmetic error, or non-finite output) is not ok and gets zeros; the batch
    is retried one design at a time only when the batched call raises."""
    with np.errstate(all="ignore"):
        try:
            res = P.fit(x, w, timing, frame, delta=delta, jacobian=True)
            out = (res.residuals, res.jacobian, res.jacobian_theta)
        except ArithmeticError:
            if len(x) == 1:
                n = w.shape[-2]
                return np.zeros((1, n, 3)), np.zeros((1, n, 3, 12)), np.ones((1, n, 3)), np.zeros(1, dtype=bool)
            rows = [_fit_rows(x[i : i + 1], w[i : i + 1], timing, frame, None if delta is None else delta[i : i + 1])
                    for i in range(len(x))]  # fmt: skip
            return tuple(np.concatenate(parts) for parts in zip(*rows, strict=True))
    r, jx, jt = out
    ok = (
        np.all(np.isfinite(r), axis=(1, 2))
        & np.all(np.isfinite(jx), axis=(1, 2, 3))
        & np.all(np.isfinite(jt), axis=(1, 2))
    )
    if not ok.all():
        r, jx = np.where(ok[:, None, None], r, 0.0), np.where(ok[:, None, None, None], jx, 0.0)
        jt = np.where(ok[:, None, None], jt, 1.0)
    return r, jx, jt, ok


# -- the objective (one start, scipy) -------------------------------------------------------------------


class _CapReached(Exception):
    """The run's evaluation cap is spent (raised inside scipy's loop, caught by :func:`lm_one`)."""


class _Objective:
    """Residuals / rho and their Jacobian in Gate-1-safe coordinates, with an exact evaluation count.

    One evaluation gives residuals and Jacobian together; the last point and the best point so far are
    cached (scipy's MINPACK driver asks for the Jacobian at its best point once more at the end, which
    may not be the last one scored), and a new point past ``cap`` evaluations raises :class:`_CapReached`.
    """

    def __init__(self, waypoints, timing, frame, delta, z0, branch, free, cap: float = np.inf):
        self.w, self.timing, self.frame, self.delta = waypoints, timing, frame, delta
        self.z_fixed = z0.copy()  # the coordinates outside ``free`` stay at the start's values
        self.branch, self.free = branch, free  # free: indices of z that move (base frame: shape and q)
        self.rho = float(P.waypoint_radius(waypoints))
        self.cap = cap
        self.nfev = 0
        self._key, self._out = None, None
        self.best_cost, self.best_key, self.best_out, self.best_z = np.inf, None, None, None

    def _eval(self, zf: np.ndarray):
        key = zf.tobytes()
        if key == self._key:
            return self._out
        if key == self.best_key:
            return self.best_out
        if self.nfev >= self.cap:
            raise _CapReached
        z = self.z_fixed.copy()
        z[self.free] = zf
        x, dxdz = _design_vector(z, self.branch)
        delta = None if self.delta is None else np.asarray(self.delta, dtype=np.float64)[None]
        r, jx, jt, ok = _fit_rows(x[None], self.w[None], self.timing, self.frame, delta)
        finite = bool(ok[0])
        if not finite:  # LM tried an absurd design: a residual it will reject
            r = np.full_like(r, 1e6 * self.rho)
        self.nfev += 1
        self._key, self._out = key, (r[0], jx[0], jt[0], dxdz)
        with np.errstate(over="ignore"):  # finite but huge residuals: an infinite cost, never the best
            cost = float(np.sum(r**2)) if finite else np.inf
        if cost < self.best_cost:
            self.best_cost, self.best_key, self.best_out, self.best_z = cost, key, self._out, z
        return self._out

    def residuals(self, zf):
        return self._eval(zf)[0].reshape(-1) / self.rho

    def jacobian(self, zf):
        """:func:`_projected` in the Gate-1-safe coordinates that move, divided by rho."""
        _, jx, jt, dxdz = self._eval(zf)
        flat = _projected(jx, jt, self.timing)
        return (flat @ dxdz)[:, self.free] / self.rho


def lm_one(w, x0, timing, frame, delta, max_nfev: int) -> tuple[np.ndarray, int]:
    """One scipy LM run from design vector x0 (12,); returns (x (12,), evaluations <= max(max_nfev, 1)).

    The end point is MINPACK's, or the best point scored when the cap stops the run inside scipy."""
    from scipy.optimize import least_squares

    z0, branch = _coordinates(np.asarray(x0, dtype=np.float64))
    free = free_coordinates(frame)
    cap = max(int(max_nfev), 1)
    obj = _Objective(w, timing, frame, delta, z0, branch, free, cap)
    m = 3 * len(w)
    method = "lm" if m >= len(free) else "trf"
    z = z0.copy()
    try:
        sol = least_squares(
            obj.residuals, z0[free], jac=obj.jacobian, method=method, xtol=1e-15, ftol=1e-15, gtol=1e-15,
            max_nfev=cap, x_scale="jac",
        )  # fmt: skip
        z[free] = sol.x
    except _CapReached:
        z = obj.best_z.copy()
    except (ValueError, np.linalg.LinAlgError, FloatingPointError):
        if obj.best_z is not None:
            z = obj.best_z.copy()
    return design_vectors(z, branch), obj.nfev


# -- the batched solver ---------------------------------------------------------------------------------

_STATUS = ("running", "converged: fit below fit_stop", "converged: step below xtol",
           "converged: cost reduction below ftol", "stalled: no step left (bound below xtol, or damping above 1e16)", "max_nfev reached",
           "start not finite", "stopped: its problem holds enough solved rows")  # fmt: skip
_LAM_MAX = 1e16  # scaled normal matrix has unit diagonal: a damping this large means no step is left
_LAM_DOWN = 1.0 / 3.0  # Nielsen: the largest cut of the damping after one accepted step


_FACTOR = 100.0  # MINPACK's initial step bound: factor x |D z0|


def _trust_damping(sv: np.ndarray, c: np.ndarray, radius: np.ndarray) -> np.ndarray:
    """Rows' damping lam (M,) for scaled steps y(lam) = V (s c / (s^2 + lam)) (singular values sv (M, k),
    c = U^T (-r)): 0 (Gauss-Newton) where that step fits inside ``radius``, else the lam with
    |y(lam)| = radius within 10 % (MINPACK's lmpar), by Newton's method on 1 / |y(lam)| - 1 / radius
    from lam = 0 (Hebden / More: increasing and concave, so the iterates rise monotonically to the root)."""
    e = sv * sv
    num = (sv * c) ** 2  # |y(lam)|^2 = sum num / (e + lam)^2
    floor = np.maximum(1e-30 * e[:, :1], 1e-300)  # a zero singular value: a finite, too-long step
    lam = np.zeros(len(sv))
    with np.errstate(divide="ignore", invalid="ignore"):
        gn = np.sqrt(np.sum(np.where(sv > 0, c / np.maximum(sv, 1e-300), 0.0) ** 2, axis=1))
    todo = ~(gn <= radius)
    for _ in range(30):
        if not todo.any():
            break
        ee = np.maximum(e[todo] + lam[todo, None], floor[todo])
        ynorm = np.sqrt(np.sum(num[todo] / ee**2, axis=1))
        near = np.abs(ynorm - radius[todo]) <= 0.1 * radius[todo]
        psi = 1.0 / ynorm - 1.0 / radius[todo]
        dpsi = np.sum(num[todo] / ee**3, axis=1) / ynorm**3
        lam[todo] = np.where(near, lam[todo], np.maximum(lam[todo] - psi / np.maximum(dpsi, 1e-300), 0.0))
        rows = np.flatnonzero(todo)
        todo[rows[near]] = False
    return lam


def _svd_rows(Js: np.ndarray):
    """np.linalg.svd row by row; a row LAPACK cannot decompose gets zero singular values (no step)."""
    k = min(Js.shape[1:])
    U = np.zeros(Js.shape[:2] + (k,))
    sv = np.zeros((len(Js), k))
    Vt = np.zeros((len(Js), k, Js.shape[2]))
    for i, Ji in enumerate(Js):
        try:
            U[i], sv[i], Vt[i] = np.linalg.svd(Ji, full_matrices=False)
        except np.linalg.LinAlgError:
            pass
    return U, sv, Vt


@dataclass
class LMBatch:
    """:func:`lm_batch`'s answer for B problems with k starts each.

    Attributes:
        x: (B, k, 12) the end design vectors (frame "base": the pose entries are the starts').
        fit: (B, k) their relative fit, from the last accepted evaluation (inf: the start did not score).
        nfev: (B, k) scorer evaluations per row (each returns residuals and Jacobian together).
        nit: (B, k) iterations (trial steps) per row.
        status: (B, k) index into ``STATUS``.
        best: (B,) index of each problem's best start.
    """

    x: np.ndarray
    fit: np.ndarray
    nfev: np.ndarray
    nit: np.ndarray
    status: np.ndarray
    best: np.ndarray
    STATUS = _STATUS

    @property
    def best_x(self) -> np.ndarray:
        """(B, 12) each problem's best end design."""
        return self.x[np.arange(len(self.best)), self.best]

    @property
    def best_fit(self) -> np.ndarray:
        """(B,) each problem's best fit."""
        return self.fit[np.arange(len(self.best)), self.best]

    def messages(self) -> list[list[str]]:
        return [[_STATUS[s] for s in row] for row in self.status]


_FOLD = 1e-2
"""|cos v| below which a row with a12 >= a23 sits at the fold of its alpha12 arc (alpha12 within about
0.01 rad of +-pi/2), where it may cross to the twin arc."""


_FOLD_LOSS = 4.0
"""A row stopped at the fold crosses when the twin point's cost is at most this factor higher (its fit at
most doubled): the two points are only 2 |pi/2 - |alpha12|| apart, a stuck row has no other move, and
only the twin branch can carry alpha12 on past pi/2 (measured: a row stuck at fit 3.5e-7 whose twin
point scored 3.9e-7, with the solution on the twin side)."""


class _FoldCrossing:
    """Rows at an artificial fold cross to the twin branch (``lm_batch``'s rows, updated in place).

    For a12 >= a23 every alpha12 is feasible, but each branch covers half the circle and folds back at
    alpha12 = +-pi/2 (alpha12 = asin(sin v) turns round at v = +-pi/2: a step past it lowers alpha12 again;
    before c = 1 there, a margin also left a 9e-5 rad gap): a row whose solution lies past the fold crawls
    towards it and never gets through (measured: a third of the unsolved N = 6 problems of the prior + LM ended at
    alpha12 = +-1.57 with fits 1e-5-5e-4 after 10,000 evaluations). The same z on the twin branch is
    alpha12's mirror about +-pi/2, 2 |pi/2 - |alpha12|| away: one evaluation, kept if it scores lower, or,
    for a row that stopped there, at most :data:`_FOLD_LOSS` times higher (a stopped row that crosses runs
    on). A running row tries again only once it is twice as close to the fold as at its last try (``tried``:
    |cos v| then), and a stopped row at most twice (``stuck``), so a row held at the fold costs a few
    evaluations, not one per iteration, and cannot swing between the branches."""

    def __init__(self, rows: int, max_nfev: int, evaluate):
        self.tried = np.full(rows, _FOLD)
        self.stuck = np.zeros(rows, dtype=np.int64)
        self.max_nfev, self.evaluate = max_nfev, evaluate

    def __call__(self, rows, z, branch, cost, J, r, D, status, nfev) -> None:
        near = np.abs(np.cos(z[rows, 1]))
        stopped = status[rows] != 0
        again = np.where(stopped, (near < _FOLD) & (self.stuck[rows] < 2), near < self.tried[rows])
        pick = (z[rows, 0] >= 0.0) & again & (nfev[rows] < self.max_nfev)
        at_fold, stopped = rows[pick], stopped[pick]
        if not at_fold.size:
            return
        self.tried[at_fold] = np.where(stopped, self.tried[at_fold], 0.5 * near[pick])
        self.stuck[at_fold] += stopped
        flipped = 1 - branch[at_fold]
        c_f, J_f, r_f = self.evaluate(at_fold, z[at_fold], flipped)
        nfev[at_fold] += 1
        better = (c_f < cost[at_fold]) | (stopped & (c_f <= _FOLD_LOSS * cost[at_fold]))
        moved = at_fold[better]
        branch[moved] = flipped[better]
        cost[moved], J[moved], r[moved] = c_f[better], J_f[better], r_f[better]
        D[moved] = np.maximum(D[moved], np.linalg.norm(J[moved], axis=1))
        status[moved] = np.where(nfev[moved] >= self.max_nfev, 5, 0)


def lm_batch(
    waypoints,
    x0,
    *,
    timing: str = "free",
    frame: str = "world",
    delta=None,
    max_nfev: int = 2000,
    damping: str = "nielsen",
    lam0: float = 1e-3,
    xtol: float = 1e-15,
    ftol: float = 1e-15,
    fit_stop: float = 1e-15,
    solved_fit: float = SUCCESS_FIT,
    stop_after: int | None = None,
) -> LMBatch:
    """Levenberg-Marquardt on many (problem, start) rows at once, in the Gate-1-safe coordinates.

    Args:
        waypoints: (B, N, 3) (or (N, 3): one problem).
        x0: starting design vectors, (B, k, 12) (or (k, 12) / (12,) with one problem, (B, 12) with k = 1).
        timing, frame, delta: as ``ocon_env.path.fit``; delta (N,) or (B, N).
        max_nfev: evaluations per row (the first, at the start, included).
        damping: "nielsen" (default: a damping factor, Nielsen's update) or "trust" (MINPACK's rule: a bound
            on the scaled step, Gauss-Newton steps whenever they fit inside it).
        lam0: initial damping relative to the scaled normal matrix (unit diagonal), for "nielsen".
            Measured (``python -m agents.path_measure lm``: 200 generated N = 6 problems from the truth +
            2 % / 10 % of each range, scipy's lm solving 179 / 118): "nielsen" solved 183 / 108 (median
            51 / 178 evaluations), "trust" 175 / 102 (median 15 / 122: faster where it converges, lost
            more in curved valleys, where bound-limited steps keep a gain near 0.6 for hundreds of steps).
        xtol: a row stops when its step bound ("trust") or its accepted scaled step ("nielsen") is below
            xtol |D z| (MINPACK's test).
        ftol: ... or when both the actual and predicted cost reductions are below ftol x cost.
        fit_stop: ... or when its fit is at or below this (round-off: 1e-15 of rho).
        stop_after: with a count n, a problem's other rows stop as soon as n of its rows reach a fit of
            ``solved_fit`` (a solver that needs one solution per problem wastes no evaluations on the
            rest of its starts); the solved rows themselves run on to their own stop.

    Each iteration takes the SVD of every active row's column-scaled Jacobian J D^-1 (D: the largest
    column norms seen so far, MINPACK's ``x_scale="jac"``), so the damped step
    y(lam) = V s (U^T (-r)) / (s^2 + lam) (that is (A + lam I) y = -g with A = D^-1 J^T J D^-1) costs no
    squared condition number, and scores all the trial points z + D^-1 y in one batched ``fit`` call. A
    step is accepted when the cost drops and the gain ratio (actual / predicted drop) exceeds 1e-4.
    ``damping="trust"``: lam = 0 (Gauss-Newton) when that step fits inside the row's bound, else the lam
    that puts it on the bound; the bound shrinks (x 0.5, x 0.1 on a blow-up) when the ratio is < 0.25 and
    becomes twice the step when it is >= 0.75 or the step was Gauss-Newton (MINPACK's lmder).
    ``"nielsen"``: lam *= max(1/3, 1 - (2 ratio - 1)^3) on acceptance, else lam *= nu, nu *= 2.

    Returns:
        :class:`LMBatch` (end designs, fits, evaluations, statuses, the best start per problem).
    """
    w = np.asarray(waypoints, dtype=np.float64)
    single = w.ndim == 2
    w = w[None] if single else w
    if w.ndim != 3 or w.shape[-1] != 3:
        raise ValueError(f"waypoints must be (B, N, 3) or (N, 3), got {np.shape(waypoints)}")
    B, n_wp = w.shape[:2]
    x0 = P.as_vectors(x0)
    if x0.ndim == 1 or (x0.ndim == 2 and single):
        x0 = x0.reshape(1, -1, 12)
    elif x0.ndim == 2:
        x0 = x0[:, None]
    if x0.ndim != 3 or x0.shape[0] != B:
        raise ValueError(f"x0 must be (B, k, 12) for B = {B} problems, got {x0.shape}")
    k = x0.shape[1]
    R = B * k
    prob = np.repeat(np.arange(B), k)
    free = free_coordinates(frame)
    rho = P.waypoint_radius(w)[prob]
    if timing == "timed":
        d_rows = np.broadcast_to(np.asarray(delta, dtype=np.float64), (B, n_wp))[prob]
    z, branch = coordinates(x0.reshape(R, 12))
    max_nfev = max(int(max_nfev), 1)

    def evaluate(rows, zr, br=None):
        x, j2 = design_vectors(zr, branch[rows] if br is None else br, jacobian=True)
        # absurd trial designs (overflowing scales) score inf and are rejected
        res_r, res_j, res_t, fit_ok = _fit_rows(
            x, w[prob[rows]], timing, frame, d_rows[rows] if timing == "timed" else None
        )
        with np.errstate(all="ignore"):
            r = res_r.reshape(len(rows), -1) / rho[rows, None]
            jac = _projected(res_j, res_t, timing)  # (rows, 3N, 12)
            jac[..., :2] = jac[..., :2] @ j2
            jac = jac[..., free] / rho[rows, None, None]
            ok = fit_ok & np.all(np.isfinite(r), axis=1) & np.all(np.isfinite(jac), axis=(1, 2))
            r, jac = np.where(ok[:, None], r, 0.0), np.where(ok[:, None, None], jac, 0.0)
            cost = np.where(ok, 0.5 * np.einsum("bk,bk->b", r, r), np.inf)
            return cost, jac, r

    if damping not in ("trust", "nielsen"):
        raise ValueError(f"lm_batch: damping must be 'trust' or 'nielsen', got {damping!r}")
    trust = damping == "trust"
    cross_fold = _FoldCrossing(R, max_nfev, evaluate)
    cost, J, r = evaluate(np.arange(R), z)
    nfev = np.ones(R, dtype=np.int64)
    nit = np.zeros(R, dtype=np.int64)
    norms = np.linalg.norm(J, axis=1)
    D = np.where(norms > 0, norms, 1.0)
    lam = np.full(R, float(lam0))
    nu = np.full(R, 2.0)
    size = np.linalg.norm(D * z[:, free], axis=1)
    radius = np.where(size > 0, _FACTOR * size, _FACTOR)  # MINPACK's initial step bound
    status = np.zeros(R, dtype=np.int64)

    def fit_of(c):  # cost = 0.5 |r / rho|^2 = N fit^2 / 2
        return np.sqrt(2.0 * c / n_wp)

    status[~np.isfinite(cost)] = 6
    status[(status == 0) & (fit_of(cost) <= fit_stop)] = 1
    status[(status == 0) & (nfev >= max_nfev)] = 5
    while True:
        idx = np.flatnonzero(status == 0)
        if idx.size == 0:
            break
        d = D[idx]
        Js = J[idx] / d[:, None, :]  # column-scaled Jacobian (rows, 3N, n)
        gs = np.einsum("bki,bk->bi", Js, r[idx])
        try:
            U, sv, Vt = np.linalg.svd(Js, full_matrices=False)
        except np.linalg.LinAlgError:  # LAPACK did not converge on some row: its step is zero (rejected)
            U, sv, Vt = _svd_rows(Js)
        c = -np.einsum("bki,bk->bi", U, r[idx])  # U^T (-r): Gauss-Newton step V (c / s)
        lam_i = _trust_damping(sv, c, radius[idx]) if trust else lam[idx]
        with np.errstate(divide="ignore", invalid="ignore"):
            coef = np.where(sv > 0, sv * c / (sv * sv + lam_i[:, None]), 0.0)
        y = np.einsum("bij,bi->bj", Vt, coef)
        zt = z[idx].copy()
        zt[:, free] += y / d
        finite = np.all(np.isfinite(zt), axis=1)
        new_cost = np.full(idx.size, np.inf)
        new_J, new_r = np.zeros_like(Js), np.zeros((idx.size, Js.shape[1]))
        if finite.any():
            c_f, J_f, r_f = evaluate(idx[finite], zt[finite])
            new_cost[finite], new_J[finite], new_r[finite] = c_f, J_f, r_f
            nfev[idx[finite]] += 1
        nit[idx] += 1
        pred = 0.5 * np.einsum("bi,bi->b", y, lam_i[:, None] * y - gs)  # cost's drop predicted by the model
        actual = cost[idx] - new_cost
        with np.errstate(invalid="ignore", divide="ignore"):
            gain = np.where(pred > 0, actual / pred, -1.0)
        accept = finite & (actual > 0) & (gain > 1e-4)
        acc, rej = idx[accept], idx[~accept]
        z[acc] = zt[accept]
        cost[acc], J[acc], r[acc] = new_cost[accept], new_J[accept], new_r[accept]
        D[acc] = np.maximum(D[acc], np.linalg.norm(J[acc], axis=1))
        step = np.linalg.norm(y, axis=1)
        size = np.linalg.norm(D[idx] * z[idx][:, free], axis=1)
        if trust:  # MINPACK's bound update: shrink on a poor model, grow on a good one or a Gauss-Newton step
            blowup = ~(new_cost <= 100.0 * cost[idx])
            shrink = gain < 0.25
            grow = ~shrink & ((gain >= 0.75) | (lam_i == 0.0))
            bound = radius[idx]
            bound = np.where(shrink, np.where(blowup, 0.1, 0.5) * np.minimum(bound, 10.0 * step), bound)
            radius[idx] = np.where(grow, 2.0 * step, bound)
            stalled = radius[idx] <= xtol * size  # MINPACK's xtol test, on the bound
            small_step = np.zeros(idx.size, dtype=bool)
        else:
            lam[acc] *= np.maximum(_LAM_DOWN, 1.0 - (2.0 * gain[accept] - 1.0) ** 3)
            lam[acc] = np.maximum(lam[acc], 1e-300)
            nu[acc] = 2.0
            lam[rej] *= nu[rej]
            nu[rej] *= 2.0
            stalled = lam[idx] > _LAM_MAX
            small_step = accept & (step <= xtol * (size + xtol))
        # per-row stopping tests, in order of precedence
        flat = accept & (actual <= ftol * cost[idx]) & (pred <= ftol * cost[idx])
        st = np.where(accept & (fit_of(cost[idx]) <= fit_stop), 1, np.where(small_step, 2, np.where(flat, 3, 0)))
        st[(st == 0) & stalled] = 4
        st[(st == 0) & (nfev[idx] >= max_nfev)] = 5
        status[idx] = st
        if stop_after is not None:
            row_solved = fit_of(cost) <= solved_fit
            solved = row_solved.reshape(B, k).sum(axis=1) >= stop_after
            status[(status == 0) & solved[prob] & ~row_solved] = 7
        live = status[idx]
        cross_fold(idx[(live == 0) | ((live >= 2) & (live <= 4))], z, branch, cost, J, r, D, status, nfev)
    x = design_vectors(z, branch).reshape(B, k, 12)
    fit = fit_of(cost).reshape(B, k)
    return LMBatch(
        x=x,
        fit=fit,
        nfev=nfev.reshape(B, k),
        nit=nit.reshape(B, k),
        status=status.reshape(B, k),
        best=np.argmin(np.where(np.isfinite(fit), fit, np.inf), axis=1),
    )


def delta_of(delta, rows):
    """The prescribed offsets of problem(s) ``rows``: ``delta`` itself when shared (None or (N,)), else its rows."""
    return delta if delta is None or np.ndim(delta) == 1 else np.asarray(delta)[rows]


def refine_rounds(
    ws, x, fit, *, timing, frame, delta, budget, n_solutions, rounds, exhaustive=False, max_nfev=2000, scored=0
) -> list[dict]:
    """Starts (B, k, 12) of B problems refined by ``lm_batch`` in rounds of successive halving: the learned
    priors' (``oconnet+lm``, ``atlas+lm``) one refinement.

    Round r continues the ``rounds[r][0]`` best candidates of every problem not yet done (by ``fit`` (B, k)
    so far; -1 marks unscored starts, refined first) for ``rounds[r][1]`` evaluations each: cheap short runs
    sort the starts, the long run goes to the one or two that are in a basin. A problem is done when it
    holds ``n_solutions`` solved designs (fit <= 1e-9), and inside a round its other rows stop as soon as
    it does. ``exhaustive``: one round, every start ``max_nfev`` evaluations, all distinct end designs
    returned. ``budget`` per problem counts ``scored`` (the evaluations spent ranking the starts) and every LM
    evaluation (the last round is cut to fit). ``x`` and ``fit`` are overwritten by the refined candidates.

    Returns, per problem: {"solutions": distinct, best first, "nfev", "starts": the most candidates refined}.
    """
    n_rows = x.shape[1]
    plan = ((n_rows, int(max_nfev)),) if exhaustive else tuple((min(int(k), n_rows), int(n)) for k, n in rounds)
    nfev = np.full(len(ws), int(scored))
    refined = np.zeros(len(ws), dtype=int)
    cap = np.inf if budget is None else int(budget)
    done = np.zeros(len(ws), dtype=bool)
    for keep, each in plan:
        rows = np.flatnonzero(~done & (nfev + keep <= cap))
        if not rows.size:
            break
        if budget is not None:
            each = int(max(1, min(each, np.min((cap - nfev[rows]) // keep))))
        order = np.argsort(fit[rows], axis=1, kind="stable")[:, :keep]
        x_in = np.take_along_axis(x[rows], order[..., None], 1)
        res = lm_batch(ws[rows], x_in, timing=timing, frame=frame, delta=delta_of(delta, rows), max_nfev=each,
                       stop_after=None if exhaustive else n_solutions)  # fmt: skip
        nfev[rows] += res.nfev.sum(axis=1)
        refined[rows] = np.maximum(refined[rows], keep)
        for j, b in enumerate(rows):  # the refined candidates replace their starts
            x[b, order[j]] = res.x[j]
            fit[b, order[j]] = res.fit[j]
        done |= np.sum(fit <= SUCCESS_FIT, axis=1) >= n_solutions  # solved candidates (distinct at the end)
    outs = []
    for b in range(len(ws)):
        top = np.argsort(fit[b], kind="stable")
        top = top if exhaustive or n_solutions > 1 else top[:2]
        sols = distinct_solutions(
            [make_solution(x[b, i], ws[b], timing, frame, delta_of(delta, b)) for i in top], ws[b]
        )
        outs.append({"solutions": sols, "nfev": int(nfev[b]), "starts": int(refined[b])})
    return outs


def refine(
    w,
    x0s,
    *,
    timing: str = "free",
    frame: str = "world",
    delta=None,
    max_nfev: int = 2000,
    batched: bool = True,
) -> tuple[list[PathSolution], int]:
    """Refine starting design vectors of one problem with LM; the distinct solutions, best first.

    Args:
        w: waypoints (N, 3) in the user's frame.
        x0s: starts, (k, 12) design vectors (or (12,), a Design, a list of Designs), in the same frame.
        timing, frame, delta: as :func:`ocon_env.path.fit`.
        max_nfev: evaluations per start.
        batched: all starts in one :func:`lm_batch` (default) or one scipy ``lm`` run each.

    Returns:
        (solutions, nfev): the end designs as :class:`PathSolution` (fit recomputed on the Design object
        the user receives), one per distinct curve (section 8's test), best first; and the evaluations.
    """
    w = np.asarray(w, dtype=np.float64)
    starts = P.as_vectors(x0s).reshape(-1, 12)
    if batched:
        res = lm_batch(w, starts, timing=timing, frame=frame, delta=delta, max_nfev=max_nfev)
        ends, nfev = res.x[0], int(res.nfev.sum())
    else:
        ends, nfev = [], 0
        for x0 in starts:
            x, used = lm_one(w, x0, timing, frame, delta, max_nfev)
            ends.append(x)
            nfev += used
    sols = [make_solution(x, w, timing, frame, delta) for x in ends]
    return distinct_solutions(sols, w), nfev


# -- the registry's entries ------------------------------------------------------------------------------


def _starts_of(x0, name: str) -> np.ndarray:
    if x0 is None:
        raise ValueError(f"path method {name!r} refines a start: give x0 (a Design or a (12,) design vector)")
    return P.as_vectors(x0)


def solve_lm(w, *, timing, frame, delta, rng, budget, x0, n_solutions=1, max_nfev: int = 2000) -> dict:
    """LM from ``x0`` (a Design or a (12,) vector) to convergence or ``max_nfev``; ``budget`` caps the evaluations."""
    x0 = _starts_of(x0, "lm").reshape(-1, 12)[0]
    cap = max_nfev if budget is None else min(max_nfev, int(budget))
    x, nfev = lm_one(w, x0, timing, frame, delta, cap)
    return {"solutions": [make_solution(x, w, timing, frame, delta)], "nfev": nfev, "starts": 1}


def solve_lm_batch(w, *, timing, frame, delta, rng, budget, x0, n_solutions=1, max_nfev: int = 2000):
    """The vectorized LM (:func:`lm_batch`) from every start in ``x0`` ((k, 12), a Design or a list of them;
    with waypoints (B, N, 3): (B, k, 12) or (B, 12), one set per problem, solved in one batch).

    ``max_nfev``: evaluations per start; ``budget``: evaluations per problem over all its starts (each start
    gets ``budget // k``, at least 1; with ``budget < k`` only the first ``budget`` starts run). The distinct
    end designs come back best first."""
    w = np.asarray(w, dtype=np.float64)
    batch = w.ndim == 3
    starts = _starts_of(x0, "lm_batch")
    if batch:
        starts = starts.reshape(len(w), -1, 12) if starts.ndim >= 2 else np.broadcast_to(starts, (len(w), 1, 12))
        if starts.shape[0] != len(w):
            raise ValueError(
                f"lm_batch: x0 must be (B, k, 12) or (B, 12) for B = {len(w)} problems, got {starts.shape}"
            )
    else:
        starts = starts.reshape(1, -1, 12)
    k = starts.shape[1]
    cap = int(max_nfev)
    if budget is not None:
        k = min(k, int(budget))
        cap = min(cap, int(budget) // k)
    res = lm_batch(w if batch else w[None], starts[:, :k], timing=timing, frame=frame, delta=delta, max_nfev=cap)
    outs = []
    for b in range(res.x.shape[0]):
        wb = w[b] if batch else w
        db = delta if delta is None or np.ndim(delta) == 1 else np.asarray(delta)[b]
        sols = distinct_solutions([make_solution(x, wb, timing, frame, db) for x in res.x[b]], wb)
        status = [res.STATUS[s] for s in res.status[b]]
        outs.append({"solutions": sols, "nfev": int(res.nfev[b].sum()), "starts": k, "status": status})
    return outs if batch else outs[0]


__all__ = [
    "FREE_BASE",
    "FREE_WORLD",
    "LMBatch",
    "coordinates",
    "design_vectors",
    "free_coordinates",
    "lm_batch",
    "lm_one",
    "refine",
    "shape_terms",
    "solve_lm",
    "solve_lm_batch",
]
