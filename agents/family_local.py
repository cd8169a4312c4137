"""Local least squares for any family's paper task: the one LM engine on the protocol's residuals.

The residuals are the tracked point's position differences at the waypoints' input angles (the shared
:class:`ocon_env.protocol.Protocol`), over the raw shape x (k entries, the family's shape space); the
Jacobian is by **central differences** of the same protocol, step h = 6e-6 rad (eps^(1/3): truncation
h^2 |p'''| / 6 and round-off eps |p| / h balance near 4e-11 relative, far below what LM needs to converge
to a fit of 1e-15). Why not analytic: the protocol reaches every family through its link frames, which
have no closed-form shape derivatives in the interface; a family's torch twin gives exact ones by
autograd, but a numpy central difference is one batched trace of 2k + 1 shapes and no torch call (on
these small arrays the cost is per call, not per shape; timings in ``ocon bench --mechanisms goldberg5r``).
One evaluation (the engine's count) is one residual and its Jacobian: 2k + 1 shapes traced at the waypoints.

Trial points that are not feasible shapes of the family (or whose difference stencil leaves the feasible
set) are not scored (cost inf: the engine rejects the step), so iterates stay feasible; the starts must be
feasible. The stencil is traced whole first and masked by ``Mechanism.feasible`` only when the protocol
refuses it (a feasibility test costs about as much as the trace on these small arrays). Angles move freely
and are wrapped into the shape box's period at the end (:func:`wrap_shapes`; lengths and offsets are not
angles and stay as they are).

A family whose motion is traced by continuation (Bricard 6R: ``Mechanism.cycles``) would pay a whole cycle
trace for every stencil shape (about 16 ms a shape in a batch of 20, 125 ms for one alone: the continuation's
~80 predictor-corrector steps, measured on this shared 2-core CPU), so :class:`WarmResiduals` solves the
closure only at the waypoints' input angles instead: each row keeps the configuration of its best point so
far, a trial shape is reached from there by a homotopy in the shape (substeps of at most
:data:`HOMOTOPY_STEP`, Gauss-Newton with the input joint held, ``continuation.correct``), and the stencil
shapes by one more Newton solve each from the trial's configuration. A homotopy that does not close every
substep to :data:`CLOSE_TOL` or moves a joint by more than :data:`JUMP` in one substep (a jump to another
assembly branch) scores inf, so the engine damps the step. Only the starts are traced (their configuration
at the waypoints); the answer is re-scored by the protocol itself (the registry's verdict), so a branch the
local solve followed that the protocol's cycle does not pick shows up as a miss, not as a false success.
"""

from __future__ import annotations

import numpy as np

from ocon_env.mechanisms.base import chain_frames
from ocon_env.mechanisms.continuation import correct

from . import lm_engine as E
from .family_problem import ShapeProblem, as_shapes, continuation_family
from .output import SolverOutput

TWO_PI = 2.0 * np.pi
STEP = 6e-6  # central-difference step (rad), eps^(1/3) (module docstring)
FIT_STOP = 1e-13
"""A row stops at this fit: four orders below the success threshold 1e-9, so re-scoring's round-off cannot
cross it, and LM's quadratic convergence puts the last step at round-off anyway (oconnet+lm on 1,461 val
problems: median fit 2e-16 with it, 2e-17 at 1e-16, the same problems solved, 30 % less time per call)."""


HOMOTOPY_STEP = 0.05
"""Largest change of any shape entry per homotopy substep: a joint then moves by ~0.05-0.2 rad, well inside
Gauss-Newton's basin on the closure (it converges in 3-4 steps from there) and far below the distance to
another assembly branch."""
JUMP = 0.5
"""A substep that moves some joint by more than this (rad) is taken for a jump to another branch."""
REACH = 0.4
"""A trial shape farther than this (any entry) from the row's best point is not followed (cost inf: the
engine damps the step): the homotopy's cost grows with the distance (one Newton solve per 0.05), and a
Gauss-Newton step that long on these ill-conditioned problems is rarely accepted (measured from
nearest-neighbour starts, 8 problems: without the bound 70 % of the time went to homotopies)."""
CLOSE_TOL = 1e-12
"""The loop closure every configuration must reach (``Mechanism.joint_angles``' contract)."""
_MAX_SUBSTEPS = int(np.ceil(REACH / HOMOTOPY_STEP))


def wrap_shapes(m, x: np.ndarray) -> np.ndarray:
    """Shapes with their angle entries wrapped into the shape box's period [low, low + 2 pi) (Goldberg:
    [0, 2 pi), Bricard's twists: [-pi, pi)); lengths and offsets unchanged."""
    space = m.shape_space
    angle, low = np.asarray(space.is_angle), np.asarray(space.low, dtype=np.float64)
    return np.where(angle, low + np.mod(x - low, TWO_PI), x)


class ShapeResiduals:
    """The engine's residuals (``agents.lm_engine.Residuals``) of a family's problems, one row per (problem,
    start): ``rows`` index the problems' waypoints through ``owner`` (R,), the problem of each row."""

    def __init__(self, problem: ShapeProblem, owner: np.ndarray):
        self.problem, self.owner = problem, np.asarray(owner)
        self.m = problem.mechanism
        self.k = problem.k

    def evaluate(self, rows, z):
        M, k = len(rows), self.k
        n = self.problem.n_waypoints
        stencil = z[:, None, :] + np.concatenate([np.zeros((1, k)), STEP * np.eye(k), -STEP * np.eye(k)])[None]
        cost, J, r = np.full(M, np.inf), np.zeros((M, 3 * n, k)), np.zeros((M, 3 * n))
        ok = np.ones(M, dtype=bool)
        # nearly every stencil is feasible: trace it whole, and mask only when the family refuses a shape
        # (Goldberg's trace raises on any infeasible one); a non-finite cost is rejected like a refusal
        try:
            p = self.problem.protocol.positions(stencil, self.problem.theta[self.owner[rows]][:, None, :])
        except ValueError:
            ok = np.all(self.m.feasible(stencil), axis=1)
            p = None
        if ok.any():
            own = self.owner[rows[ok]]
            if p is None:
                p = self.problem.protocol.positions(
                    stencil[ok], self.problem.theta[own][:, None, :]
                )  # (M', 2k + 1, N, 3)
            rk = (p[:, 0] - self.problem.positions[own]).reshape(len(own), -1)
            Jk = ((p[:, 1 : k + 1] - p[:, k + 1 :]) / (2.0 * STEP)).reshape(len(own), k, -1).transpose(0, 2, 1)
            cost[ok], J[ok], r[ok] = np.sum(rk * rk, axis=1), Jk, rk
        bad = ~np.isfinite(cost) | ~np.all(np.isfinite(J), axis=(1, 2))
        cost[bad], J[bad], r[bad] = np.inf, 0.0, 0.0
        return cost, J, r

    def fit(self, cost):
        """RMS waypoint distance of rows of cost |r|^2."""
        return np.sqrt(cost / self.problem.n_waypoints)


class WarmResiduals(ShapeResiduals):
    """:class:`ShapeResiduals` for a continuation family: the closure solved at the waypoints only, warm
    from each row's best point so far (module docstring).

    Args:
        problem, owner: as :class:`ShapeResiduals`.
        anchor: (R, k) shapes whose configurations at the waypoints seed each row (traced once, by the
            protocol's own ``joint_angles``); each row's first point is reached from its anchor.
    """

    def __init__(self, problem: ShapeProblem, owner: np.ndarray, anchor: np.ndarray):
        super().__init__(problem, owner)
        theta = problem.theta[self.owner]  # (R, N)
        self.j0 = self.m.input_joint
        q = np.full(theta.shape + (self.m.n_joints,), np.nan)
        uniq, inv = np.unique(np.asarray(anchor, dtype=np.float64), axis=0, return_inverse=True)
        inv = inv.reshape(-1)
        for u in range(len(uniq)):  # one traced cycle per distinct anchor; its waypoints' configurations
            rows = np.flatnonzero(inv == u)
            try:
                q[rows] = self.m.joint_angles(uniq[u], theta[rows])
            except ValueError:  # no traced branch: those rows score inf
                pass
        self.best_z, self.best_q = np.array(anchor, dtype=np.float64), q
        self.best_cost = np.full(len(self.owner), np.inf)
        self.theta = theta

    def _dh(self, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """D-H tables (M, n, 3) of shapes z (M, k) and which are valid tables (the rest hold a valid one)."""
        try:
            return self.m.dh(z), np.ones(len(z), dtype=bool)
        except ValueError:  # some shape outside the family's table (a length <= 0, parallel axes)
            ok = np.zeros(len(z), dtype=bool)
            for i, zi in enumerate(z):
                try:
                    self.m.dh(zi)
                    ok[i] = True
                except ValueError:
                    pass
            safe = np.where(ok[:, None], z, self.best_z[:1]) if ok.any() else z
            return (self.m.dh(safe) if ok.any() else np.zeros((len(z), self.m.n_joints, 3))), ok

    def _solve(self, z: np.ndarray, q: np.ndarray, theta: np.ndarray, iters: int = 10):
        """Newton with the input held: configurations (M, N, n) of shapes z (M, k) from q; (q, ok (M,))."""
        dh, ok = self._dh(z)
        q = q.copy()
        q[..., self.j0] = theta
        dhb = np.broadcast_to(dh[:, None], q.shape[:-1] + dh.shape[1:])
        qn, res, _ = correct(dhb, q, None, iters=iters, fixed=self.j0, want_jacobian=False)
        ok &= np.all(res <= CLOSE_TOL, axis=-1) & np.all(np.isfinite(qn), axis=(-1, -2))
        return qn, ok

    def _reach(self, rows: np.ndarray, z: np.ndarray):
        """Configurations (M, N, n) at shapes z (M, k) by the homotopy from each row's best point; ok (M,)."""
        za, q = self.best_z[rows], self.best_q[rows]
        theta = self.theta[rows]
        ok = np.all(np.isfinite(q), axis=(-1, -2)) & (np.max(np.abs(z - za), axis=-1, initial=0.0) <= REACH)
        ok[ok] = self._dh(z[ok])[1]  # a trial outside the table is not followed (the segment to it rarely leaves it)
        if not ok.any():
            return q, ok
        span = np.max(np.abs(z - za)[ok], initial=0.0)
        n = int(min(max(np.ceil(span / HOMOTOPY_STEP), 1), _MAX_SUBSTEPS))
        for s in range(1, n + 1):
            zs = za + (s / n) * (z - za)
            qn, good = self._solve(zs, np.where(ok[:, None, None], q, 0.0), theta)
            moved = np.abs(np.angle(np.exp(1j * (qn - q)))).max(axis=(-1, -2))
            ok &= good & (moved <= JUMP)
            q = np.where(ok[:, None, None], qn, q)
        return q, ok

    def _points(self, z: np.ndarray, q: np.ndarray) -> np.ndarray:
        """Normalized protocol points (M, N, 3) of shapes z (M, k) in configurations q (M, N, n)."""
        dh, _ = self._dh(z)
        f = chain_frames(np.broadcast_to(dh[:, None], q.shape[:-1] + dh.shape[1:]), q)[..., self.m.coupler_link, :, :]
        p = f[..., :3, :3] @ np.asarray(self.m.protocol_point, dtype=np.float64) + f[..., :3, 3]
        return p / (self.m.unit_length(z)[:, None, None] * self.problem.c99)

    def evaluate(self, rows, z):
        M, k = len(rows), self.k
        n = self.problem.n_waypoints
        cost, J, r = np.full(M, np.inf), np.zeros((M, 3 * n, k)), np.zeros((M, 3 * n))
        q, ok = self._reach(rows, z)
        if ok.any():
            live = np.flatnonzero(ok)
            steps = np.concatenate([STEP * np.eye(k), -STEP * np.eye(k)])  # (2k, k)
            zs = (z[live][:, None, :] + steps[None]).reshape(-1, k)
            th = np.repeat(self.theta[rows[live]], 2 * k, axis=0)
            qs, good = self._solve(zs, np.repeat(q[live], 2 * k, axis=0), th, iters=4)
            good = good.reshape(len(live), 2 * k).all(axis=1)
            p0 = self._points(z[live], q[live])  # (L, N, 3)
            ps = self._points(zs, qs).reshape(len(live), 2 * k, n, 3)
            own = self.owner[rows[live]]
            rk = (p0 - self.problem.positions[own]).reshape(len(live), -1)
            Jk = ((ps[:, :k] - ps[:, k:]) / (2.0 * STEP)).reshape(len(live), k, -1).transpose(0, 2, 1)
            keep = good & np.isfinite(rk).all(axis=1) & np.isfinite(Jk).all(axis=(1, 2))
            li = live[keep]
            cost[li], J[li], r[li] = np.sum(rk[keep] ** 2, axis=1), Jk[keep], rk[keep]
        better = cost < self.best_cost[rows]  # the engine accepts a point only if its cost drops: keep those
        bi = rows[better]
        self.best_cost[bi], self.best_z[bi], self.best_q[bi] = cost[better], z[better], q[better]
        return cost, J, r


def refine(
    problem: ShapeProblem,
    x0: np.ndarray,
    owner: np.ndarray,
    *,
    max_nfev: int = 101,
    strategy: str = "marquardt",
    lam0: float | None = None,
    fit_stop: float = FIT_STOP,
    xtol: float = 1e-15,
    stop_rules=(),
    anchor: np.ndarray | None = None,
) -> E.LMState:
    """The LM engine on rows x0 (R, k) (feasible starts), row r solving problem ``owner[r]``; ``lam0``: the
    damping strategy's first damping (None: its default). ``anchor`` (R, k): a continuation family's rows
    are reached from these traced shapes (:class:`WarmResiduals`; default x0 itself), so a start near a
    traced shape (a prior's jittered hypotheses) needs no trace of its own."""
    strategies = {"marquardt": E.Marquardt, "nielsen": E.Nielsen, "trust": E.TrustRegion}
    if strategy not in strategies:
        raise ValueError(f"lm: strategy must be one of {sorted(strategies)}, got {strategy!r}")
    damping = strategies[strategy]() if lam0 is None or strategy == "trust" else strategies[strategy](float(lam0))
    if continuation_family(problem.mechanism):
        res = WarmResiduals(problem, owner, x0 if anchor is None else anchor)
    else:
        res = ShapeResiduals(problem, owner)
    return E.solve(
        res, x0, max_nfev=max_nfev, strategy=damping, xtol=xtol, ftol=0.0, fit_stop=fit_stop,
        min_gain=None if strategy == "marquardt" else 1e-4, stop_rules=stop_rules,
    )  # fmt: skip


def best_rows(problem: ShapeProblem, state: E.LMState, owner: np.ndarray, what: str) -> SolverOutput:
    """Each problem's best row of an LM run (its lowest fit), with the run's counts summed per problem."""
    B = problem.size
    fit = np.where(np.isfinite(state.cost), state.cost, np.inf)
    order = np.lexsort((fit, owner))  # by problem, then by cost
    first = order[np.searchsorted(owner[order], np.arange(B))]
    x = wrap_shapes(problem.mechanism, state.z[first])
    nfev = np.bincount(owner, weights=state.nfev, minlength=B).astype(int)
    nit = np.bincount(owner, weights=state.nit, minlength=B).astype(int)
    starts = np.bincount(owner, minlength=B)
    solved = np.bincount(owner, weights=np.sqrt(fit / problem.n_waypoints) <= 1e-9, minlength=B).astype(int)
    conv = np.isin(state.status[first], np.array(E.CONVERGED + (E.Status.STALLED,), dtype=np.int64))
    msgs = [f"{what}: best of {starts[i]} start(s): {E.Status(state.status[j]).message}" for i, j in enumerate(first)]
    return SolverOutput(
        a12n=None, alpha12=None, x=x, nfev=nfev, nit=nit, messages=msgs, converged=conv,
        extras=dict(starts_solved=solved),
    )  # fmt: skip


def solve_lm_batch(
    problem: ShapeProblem, *, rng=None, budget=None, x0=None, max_iter: int = 100, strategy: str = "marquardt"
) -> SolverOutput:
    """LM from ``x0`` (a feasible raw shape (k,) or (B, k); required) for every problem at once.

    ``budget``: evaluations per problem (one residual + central-difference Jacobian each); ``max_iter``
    without one; ``strategy``: the engine's damping ("marquardt", "nielsen", "trust")."""
    xs = as_shapes(x0, problem)
    if xs is None:
        raise ValueError("lm_batch on a family other than Bennett needs a start x0 (a feasible shape)")
    cap = int(max_iter) + 1 if budget is None else max(int(budget), 1)
    owner = np.arange(problem.size)
    return best_rows(problem, refine(problem, xs, owner, max_nfev=cap, strategy=strategy), owner, "lm_batch")


__all__ = [
    "STEP",
    "ShapeResiduals",
    "WarmResiduals",
    "best_rows",
    "continuation_family",
    "refine",
    "solve_lm_batch",
    "wrap_shapes",
]
