"""The one vectorized Levenberg-Marquardt: many rows of n parameters at once, with named statuses and
strategies as small objects (like ``scipy.optimize.least_squares``: one driver, its methods named).

Both tasks run on it: path synthesis (``agents.path_local.lm_batch``: 12 or 5 Gate-1-safe coordinates
per row, the phases projected out) and the paper's task (``agents.local.solve_lm_batch``: (a12n, alpha12)
per row). What is particular to a task comes in as objects:

* the **residuals** (:class:`Residuals`): ``evaluate(rows, z) -> (cost, J, r)`` for some rows at trial
  parameters, cost inf where a trial does not score (the step is then rejected), and ``fit(cost)``, the
  rows' fit that the stopping tests read;
* the **strategy** (:class:`Nielsen`, :class:`TrustRegion`, :class:`Marquardt`): how a damped step is
  computed from a row's Jacobian and how its damping follows the gain ratio;
* **stop rules** (:class:`EnoughSolved`, :class:`FitStalls`): tests across rows or iterations that end
  running rows with a named status;
* **hooks**: callables ``hook(state, rows)`` run after every iteration on the rows that iterated, which
  may move a row in ways the residuals know and the engine does not (a mechanism's fold crossing,
  ``agents.path_coordinates.FoldCrossing``), through :meth:`LMState.replace`.

One iteration (:func:`solve`) is four named steps: every running row proposes a step
(``strategy.step``), the finite trial points are scored in one batched call (:func:`_score_trials`),
a step is accepted when the cost drops and the gain ratio (actual / predicted drop) exceeds
``min_gain`` (:func:`_accept`), and the stopping tests set each row's :class:`Status`
(:func:`_stop_tests`), then the stop rules and hooks run.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from enum import IntEnum
from typing import Protocol

import numpy as np


class Status(IntEnum):
    """Why a row stopped (RUNNING while it has not)."""

    RUNNING = 0
    FIT_STOP = 1
    XTOL = 2
    FTOL = 3
    STALLED = 4
    MAX_NFEV = 5
    NOT_FINITE = 6
    ENOUGH_SOLVED = 7
    FIT_STALLS = 8

    @property
    def message(self) -> str:
        return _MESSAGES[self]


_MESSAGES = {
    Status.RUNNING: "running",
    Status.FIT_STOP: "converged: fit below fit_stop",
    Status.XTOL: "converged: step below xtol",
    Status.FTOL: "converged: cost reduction below ftol",
    Status.STALLED: "stalled: no step left (bound below xtol, or damping above 1e16)",
    Status.MAX_NFEV: "max_nfev reached",
    Status.NOT_FINITE: "start not finite",
    Status.ENOUGH_SOLVED: "stopped: its problem holds enough solved rows",
    Status.FIT_STALLS: "stopped: the fit no longer falls",
}
STATUS = tuple(s.message for s in Status)
"""Each status's message, indexed by its value."""
CONVERGED = (Status.FIT_STOP, Status.XTOL, Status.FTOL)
"""The statuses of a row that converged (as opposed to one that was stopped or ran out)."""


class Residuals(Protocol):
    """The task's side of the engine, for R rows of n parameters."""

    def evaluate(self, rows: np.ndarray, z: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(cost (M,), J (M, m, n), r (M, m)) of rows ``rows`` (M,) at parameters z (M, n): cost inf (and
        J, r zero) where a point does not score; each call counts one evaluation per row."""

    def fit(self, cost: np.ndarray) -> np.ndarray:
        """The rows' fit from their cost (what ``fit_stop`` and the stop rules compare)."""


@dataclass
class LMState:
    """Every row's state, updated in place by the engine, its strategy, stop rules and hooks.

    Attributes:
        z: (R, n) parameters; cost (R,), J (R, m, n), r (R, m): at z, from the last accepted evaluation.
        scale: (R, n) column scale D, the largest column norms of J seen so far (MINPACK's
            ``x_scale="jac"``; the SVD strategies step in D z).
        nfev, nit: (R,) evaluations and iterations per row; status: (R,) :class:`Status` values.
        max_nfev: evaluations per row at most; lam, nu, radius: the strategy's damping state.
    """

    z: np.ndarray
    cost: np.ndarray
    J: np.ndarray
    r: np.ndarray
    scale: np.ndarray
    nfev: np.ndarray
    nit: np.ndarray
    status: np.ndarray
    max_nfev: int
    lam: np.ndarray | None = None
    nu: np.ndarray | None = None
    radius: np.ndarray | None = None

    def replace(self, rows: np.ndarray, cost, J, r) -> None:
        """Rows ``rows`` move to a new evaluation (cost, J, r); their column scale grows to it."""
        self.cost[rows], self.J[rows], self.r[rows] = cost, J, r
        self.scale[rows] = np.maximum(self.scale[rows], np.linalg.norm(self.J[rows], axis=1))

    def running(self) -> np.ndarray:
        return np.flatnonzero(self.status == Status.RUNNING)


# -- strategies: the damped step and its damping --------------------------------------------------------

_LAM_MAX = 1e16  # scaled normal matrix has unit diagonal: a damping this large means no step is left


@dataclass
class Step:
    """One iteration's proposal for rows ``idx``: the step dz (M, n) in z, the damping used (M,), the cost
    drop the model predicts (M,), and the strategy's own scaled step (for its xtol test)."""

    dz: np.ndarray
    lam: np.ndarray
    pred: np.ndarray
    scaled: np.ndarray
    trial: np.ndarray | None = None  # z + dz, set when the trial points are scored
    new_cost: np.ndarray | None = None  # their cost (inf: not scored)


def _svd(Js: np.ndarray):
    """np.linalg.svd of a stack; a row LAPACK cannot decompose gets zero singular values (no step)."""
    try:
        return np.linalg.svd(Js, full_matrices=False)
    except np.linalg.LinAlgError:  # LAPACK did not converge on some row: its step is zero (rejected)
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


class _ScaledSVD:
    """Damped steps from the SVD of each row's column-scaled Jacobian J D^-1: y(lam) = V s c / (s^2 + lam),
    c = U^T (-r) (that is (A + lam I) y = -g with A = D^-1 J^T J D^-1), which costs no squared condition
    number; z moves by D^-1 y. Subclasses choose lam."""

    def step(self, state: LMState, idx: np.ndarray) -> Step:
        d = state.scale[idx]
        Js = state.J[idx] / d[:, None, :]  # column-scaled Jacobian (rows, m, n)
        ri = state.r[idx]
        gs = np.einsum("bki,bk->bi", Js, ri)
        U, sv, Vt = _svd(Js)
        c = -np.einsum("bki,bk->bi", U, ri)  # U^T (-r): Gauss-Newton step V (c / s)
        lam = self.damping(state, idx, sv, c)
        with np.errstate(divide="ignore", invalid="ignore"):
            coef = np.where(sv > 0, sv * c / (sv * sv + lam[:, None]), 0.0)
        y = np.einsum("bij,bi->bj", Vt, coef)
        pred = 0.5 * np.einsum("bi,bi->b", y, lam[:, None] * y - gs)  # cost's drop predicted by the model
        return Step(dz=y / d, lam=lam, pred=pred, scaled=y)

    def damping(self, state, idx, sv, c) -> np.ndarray:
        raise NotImplementedError

    @staticmethod
    def _size(state: LMState, idx: np.ndarray) -> np.ndarray:
        return np.linalg.norm(state.scale[idx] * state.z[idx], axis=1)


@dataclass
class Nielsen(_ScaledSVD):
    """A damping factor relative to the scaled normal matrix (unit diagonal), Nielsen's update:
    lam *= max(1/3, 1 - (2 ratio - 1)^3) on acceptance, else lam *= nu, nu *= 2. A row stalls once lam
    exceeds 1e16; it converges on an accepted scaled step below xtol (|D z| + xtol)."""

    lam0: float = 1e-3
    down: float = 1.0 / 3.0  # the largest cut of the damping after one accepted step

    def start(self, state: LMState) -> None:
        state.lam = np.full(len(state.z), float(self.lam0))
        state.nu = np.full(len(state.z), 2.0)

    def damping(self, state, idx, sv, c) -> np.ndarray:
        return state.lam[idx]

    def update(self, state: LMState, idx, accept, gain, step: Step, xtol: float):
        acc, rej = idx[accept], idx[~accept]
        lam, nu = state.lam, state.nu
        lam[acc] *= np.maximum(self.down, 1.0 - (2.0 * gain[accept] - 1.0) ** 3)
        lam[acc] = np.maximum(lam[acc], 1e-300)
        nu[acc] = 2.0
        lam[rej] *= nu[rej]
        nu[rej] *= 2.0
        stalled = lam[idx] > _LAM_MAX
        small_step = accept & (np.linalg.norm(step.scaled, axis=1) <= xtol * (self._size(state, idx) + xtol))
        return stalled, small_step


@dataclass
class TrustRegion(_ScaledSVD):
    """MINPACK's lmder rule: a bound on the scaled step (initially ``factor`` x |D z0|); lam = 0
    (Gauss-Newton) when that step fits inside it, else the lam that puts it on the bound; the bound
    shrinks (x 0.5, x 0.1 on a blow-up) when the gain ratio is < 0.25 and becomes twice the step when it
    is >= 0.75 or the step was Gauss-Newton. A row stalls once its bound is below xtol |D z|."""

    factor: float = 100.0

    def start(self, state: LMState) -> None:
        size = np.linalg.norm(state.scale * state.z, axis=1)
        state.radius = np.where(size > 0, self.factor * size, self.factor)

    def damping(self, state, idx, sv, c) -> np.ndarray:
        return trust_damping(sv, c, state.radius[idx])

    def update(self, state: LMState, idx, accept, gain, step: Step, xtol: float):
        norm = np.linalg.norm(step.scaled, axis=1)
        blowup = ~(step.new_cost <= 100.0 * state.cost[idx])
        shrink = gain < 0.25
        grow = ~shrink & ((gain >= 0.75) | (step.lam == 0.0))
        bound = state.radius[idx]
        bound = np.where(shrink, np.where(blowup, 0.1, 0.5) * np.minimum(bound, 10.0 * norm), bound)
        state.radius[idx] = np.where(grow, 2.0 * norm, bound)
        stalled = state.radius[idx] <= xtol * self._size(state, idx)  # MINPACK's xtol test, on the bound
        return stalled, np.zeros(idx.size, dtype=bool)


def trust_damping(sv: np.ndarray, c: np.ndarray, radius: np.ndarray) -> np.ndarray:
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


@dataclass
class Marquardt:
    """Marquardt's normal equations (J^T J + lam diag(J^T J)) dz = -J^T r in the parameters themselves,
    solved in closed form for two parameters (the paper's task: its exact arithmetic) and by
    ``numpy.linalg.solve`` otherwise; lam = max(lam / 3, 1e-12) on acceptance, lam x 4 on rejection. A
    row stalls once lam exceeds 1e16; it converges on an accepted step below xtol (|z| + xtol). Cheap
    where n is tiny and the problem well conditioned; the SVD strategies are for the hard ones."""

    lam0: float = 1e-3
    down: float = 3.0  # lam / down on acceptance
    up: float = 4.0  # lam x up on rejection
    floor: float = 1e-12

    def start(self, state: LMState) -> None:
        state.lam = np.full(len(state.z), float(self.lam0))

    def step(self, state: LMState, idx: np.ndarray) -> Step:
        Ji, ri = state.J[idx], state.r[idx]
        g = np.einsum("bki,bk->bi", Ji, ri)
        H = np.einsum("bki,bkj->bij", Ji, Ji)
        lam = state.lam[idx]
        if H.shape[-1] == 2:
            h00 = H[:, 0, 0] * (1.0 + lam) + 1e-300
            h11 = H[:, 1, 1] * (1.0 + lam) + 1e-300
            h01 = H[:, 0, 1]
            det = h00 * h11 - h01 * h01
            det = np.where(np.abs(det) > 1e-300, det, 1e-300)
            dz = np.stack([-(h11 * g[:, 0] - h01 * g[:, 1]) / det, -(h00 * g[:, 1] - h01 * g[:, 0]) / det], -1)
        else:
            diag = np.einsum("bii->bi", H) * lam[:, None] + 1e-300
            A = H + diag[:, :, None] * np.eye(H.shape[-1])
            try:
                dz = -np.linalg.solve(A, g[..., None])[..., 0]
            except np.linalg.LinAlgError:
                dz = np.zeros_like(g)
        pred = -np.einsum("bi,bi->b", dz, g) - 0.5 * np.einsum("bi,bij,bj->b", dz, H, dz)
        return Step(dz=dz, lam=lam, pred=pred, scaled=dz)

    def update(self, state: LMState, idx, accept, gain, step: Step, xtol: float):
        acc, rej = idx[accept], idx[~accept]
        state.lam[acc] = np.maximum(state.lam[acc] / self.down, self.floor)
        state.lam[rej] = state.lam[rej] * self.up
        norm = np.hypot(*step.dz.T) if step.dz.shape[1] == 2 else np.linalg.norm(step.dz, axis=1)
        size = np.hypot(*state.z[idx].T) if step.dz.shape[1] == 2 else np.linalg.norm(state.z[idx], axis=1)
        return state.lam[idx] > _LAM_MAX, accept & (norm <= xtol * (size + xtol))


# -- stop rules ---------------------------------------------------------------------------------------


@dataclass
class EnoughSolved:
    """Rows are grouped (``groups`` (R,): a problem's index per row); once ``count`` rows of a group reach
    a fit of ``solved_fit``, the group's other running rows stop (:attr:`Status.ENOUGH_SOLVED`): a solver
    that needs one solution per problem wastes no evaluations on the rest of its starts. The solved rows
    themselves run on to their own stop."""

    groups: np.ndarray
    count: int
    solved_fit: float
    fit: Callable

    def __call__(self, state: LMState, idx: np.ndarray) -> None:
        row_solved = self.fit(state.cost) <= self.solved_fit
        solved = np.bincount(self.groups, weights=row_solved, minlength=self.groups.max() + 1) >= self.count
        state.status[(state.status == Status.RUNNING) & solved[self.groups] & ~row_solved] = Status.ENOUGH_SOLVED


@dataclass
class FitStalls:
    """A running row stops (:attr:`Status.FIT_STALLS`) once its fit no longer falls: after each ``window``
    of its iterations, when the fit fell by less than a factor ``factor`` over that window (a row
    converging geometrically halves its fit in a few iterations; one crawling along a valley, or towards a
    limit it cannot reach, does not). The rule's reason is the status's message and this docstring."""

    fit: Callable
    window: int = 100
    factor: float = 2.0
    _mark: np.ndarray | None = None

    def __call__(self, state: LMState, idx: np.ndarray) -> None:
        fit = self.fit(state.cost)
        if self._mark is None:
            self._mark = np.full(len(state.cost), np.inf)
        due = idx[(state.nit[idx] % self.window == 0) & (state.status[idx] == Status.RUNNING)]
        stalls = fit[due] * self.factor > self._mark[due]
        state.status[due[stalls]] = Status.FIT_STALLS
        self._mark[due] = fit[due]


# -- the driver --------------------------------------------------------------------------------------


def solve(
    residuals: Residuals,
    z0: np.ndarray,
    *,
    max_nfev: int,
    strategy=None,
    xtol: float = 1e-15,
    ftol: float = 1e-15,
    fit_stop: float = 1e-15,
    min_gain: float | None = 1e-4,
    stop_rules: Sequence[Callable] = (),
    hooks: Sequence[Callable] = (),
) -> LMState:
    """Levenberg-Marquardt on every row of z0 (R, n) until each row stops; the final :class:`LMState`.

    Args:
        residuals: the task's :class:`Residuals`.
        z0: starting parameters, one row per (problem, start).
        max_nfev: evaluations per row (the first, at the start, included).
        strategy: :class:`Nielsen` (default), :class:`TrustRegion` or :class:`Marquardt`.
        xtol, ftol, fit_stop: a row converges on a step below xtol (the strategy's test), on an accepted
            step whose actual and predicted cost reductions are both below ftol x cost, or at a fit at or
            below fit_stop.
        min_gain: a step is accepted when the cost drops and the gain ratio exceeds this (None: whenever
            the cost drops).
        stop_rules, hooks: callables ``f(state, rows)`` run after each iteration, in that order, on the
            rows that iterated.
    """
    strategy = Nielsen() if strategy is None else strategy
    state = _start(residuals, np.array(z0, dtype=np.float64), int(max_nfev), fit_stop)
    strategy.start(state)
    while (idx := state.running()).size:
        step = strategy.step(state, idx)
        new_cost, new_J, new_r = _score_trials(residuals, state, idx, step)
        state.nit[idx] += 1
        accept, actual, gain = _accept(state, idx, step, new_cost, min_gain)
        state.replace(idx[accept], new_cost[accept], new_J[accept], new_r[accept])
        stalled, small_step = strategy.update(state, idx, accept, gain, step, xtol)
        _stop_tests(residuals, state, idx, accept, actual, step.pred, stalled, small_step, ftol, fit_stop)
        for rule in stop_rules:
            rule(state, idx)
        for hook in hooks:
            hook(state, idx)
    return state


def _start(residuals: Residuals, z: np.ndarray, max_nfev: int, fit_stop: float) -> LMState:
    """The first evaluation of every row, its column scale, and the statuses a start can already have."""
    rows = np.arange(len(z))
    cost, J, r = residuals.evaluate(rows, z)
    norms = np.linalg.norm(J, axis=1)
    state = LMState(
        z=z, cost=cost, J=J, r=r, scale=np.where(norms > 0, norms, 1.0), nfev=np.ones(len(z), dtype=np.int64),
        nit=np.zeros(len(z), dtype=np.int64), status=np.zeros(len(z), dtype=np.int64), max_nfev=max(max_nfev, 1),
    )  # fmt: skip
    status = state.status
    status[~np.isfinite(cost)] = Status.NOT_FINITE
    status[(status == Status.RUNNING) & (residuals.fit(cost) <= fit_stop)] = Status.FIT_STOP
    status[(status == Status.RUNNING) & (state.nfev >= state.max_nfev)] = Status.MAX_NFEV
    return state


def _score_trials(residuals: Residuals, state: LMState, idx: np.ndarray, step: Step):
    """The trial points z + dz of rows ``idx`` scored in one batched call (a non-finite trial point is not
    scored and costs no evaluation): (cost (M,), J, r), cost inf where a trial did not score."""
    zt = state.z[idx] + step.dz
    finite = np.all(np.isfinite(zt), axis=1)
    new_cost = np.full(idx.size, np.inf)
    new_J, new_r = np.zeros((idx.size,) + state.J.shape[1:]), np.zeros((idx.size, state.r.shape[1]))
    if finite.any():
        c_f, J_f, r_f = residuals.evaluate(idx[finite], zt[finite])
        new_cost[finite], new_J[finite], new_r[finite] = c_f, J_f, r_f
        state.nfev[idx[finite]] += 1
    step.trial, step.new_cost = zt, new_cost
    return new_cost, new_J, new_r


def _accept(state: LMState, idx, step: Step, new_cost, min_gain):
    """Which trial steps are kept (the cost drops, and the gain ratio exceeds ``min_gain``); moves those
    rows' parameters. Returns (accept (M,), actual drop (M,), gain ratio (M,))."""
    actual = state.cost[idx] - new_cost
    with np.errstate(invalid="ignore", divide="ignore"):
        gain = np.where(step.pred > 0, actual / step.pred, -1.0)
    accept = np.isfinite(new_cost) & (actual > 0)
    if min_gain is not None:
        accept &= gain > min_gain
    state.z[idx[accept]] = step.trial[accept]
    return accept, actual, gain


def _stop_tests(residuals, state: LMState, idx, accept, actual, pred, stalled, small_step, ftol, fit_stop) -> None:
    """Each iterated row's status, tests in order of precedence: fit, step, flat cost, stalled, budget."""
    cost = state.cost[idx]
    flat = accept & (actual <= ftol * cost) & (pred <= ftol * cost)
    st = np.where(
        accept & (residuals.fit(cost) <= fit_stop),
        Status.FIT_STOP,
        np.where(small_step, Status.XTOL, np.where(flat, Status.FTOL, Status.RUNNING)),
    )
    st[(st == Status.RUNNING) & stalled] = Status.STALLED
    st[(st == Status.RUNNING) & (state.nfev[idx] >= state.max_nfev)] = Status.MAX_NFEV
    state.status[idx] = st


__all__ = [
    "CONVERGED",
    "STATUS",
    "EnoughSolved",
    "FitStalls",
    "LMState",
    "Marquardt",
    "Nielsen",
    "Residuals",
    "Status",
    "Step",
    "TrustRegion",
    "solve",
    "trust_damping",
]
