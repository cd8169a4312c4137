"""The one scorer that every path method and ``BennettPath-v0`` share (DESIGN.md section 8): :func:`fit`.

For each waypoint the nearest point of the design's closed curve (64 uniform samples of theta1,
trig-free, as one matmul per design block; the minimum of the quartic through the best sample and its
four neighbours; then Newton steps on theta1, each phase kept within one sample spacing of that start
and wrapped into [0, 2 pi)), the relative RMS fit (RMS distance divided by the RMS radius rho of the
waypoints about their centroid: scale-free), the phases, the residual vectors and, on request, their
analytic Jacobian. :func:`fit_one` is the same algorithm for one design in scalar arithmetic (the
environment's step). On the small batches of a least-squares solver the cost is the count of numpy
calls, not their size, so :func:`fit` scores a batch with B (N + 10) <= 48 (free or ordered timing)
design by design in that scalar arithmetic (:mod:`ocon_env.path.scalar`), and larger ones with every
per-phase quantity one flat array over the B N phases (the per-design constants expanded to it once);
the two agree to round-off (tests/test_path.py).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .._checks import as_finite, last_dim
from .constants import FRAMES, INFEASIBLE_FIT, N_SAMPLES, NEWTON_STEPS, TIMINGS
from .curve import _N_CURVE, _PHASE_ROWS, _Rows
from .design import _all_feasible, as_vectors, feasibility
from .jacobian import _jacobian
from .kernel import KERNEL
from .nearest import _free_phases, _timed_phases
from .rotations import _rotations
from .scalar import _fit_one

_DUMMY_SHAPE = KERNEL.FEASIBLE_SHAPE  # evaluated in place of an infeasible design (finite, then overwritten)


@dataclass
class PathFit:
    """What :func:`fit` returns; leading shape (...) is the broadcast batch of designs and waypoint sets.

    Attributes:
        fit: relative RMS fit (...): RMS waypoint-to-curve distance / rho; ``INFEASIBLE_FIT + excess``
            where a design is infeasible.
        feasible: (...) bool.
        theta: (..., N) theta1 of each waypoint's curve point, in [0, 2 pi) (0 where infeasible).
        residuals: (..., N, 3) curve point - waypoint, in the waypoints' units (0 where infeasible).
        rho: (...) RMS radius of each waypoint set about its centroid.
        phase: (...) the unknown phase for ``timing="timed"`` (theta = phase + delta), else None.
        jacobian: with ``jacobian=True``, d residuals / d x, (..., N, 3, 12) (0 where infeasible).
        jacobian_theta: with ``jacobian=True``, d residual_j / d theta_j, (..., N, 3).
    """

    fit: np.ndarray
    feasible: np.ndarray
    theta: np.ndarray
    residuals: np.ndarray
    rho: np.ndarray
    phase: np.ndarray | None = None
    jacobian: np.ndarray | None = None
    jacobian_theta: np.ndarray | None = None


def waypoint_radius(waypoints) -> np.ndarray:
    """rho (...): RMS distance of the waypoints (..., N, 3) to their centroid (its bits enter the
    generated problem sets, :mod:`ocon_env.path_data`, whose content hashes are recorded)."""
    w = np.asarray(waypoints, dtype=np.float64)
    d = w - w.mean(axis=-2, keepdims=True)
    return np.sqrt(np.einsum("...ni,...ni->...", d, d) / w.shape[-2])


def fit(
    designs,
    waypoints,
    timing: str = "free",
    frame: str = "world",
    *,
    delta=None,
    jacobian: bool = False,
    n_samples: int = N_SAMPLES,
    newton_steps: int = NEWTON_STEPS,
) -> PathFit:
    """Score design(s) against waypoint set(s): nearest curve points, relative fit, phases, residuals.

    Args:
        designs: a :class:`Design`, a list of them, or flat vectors (..., 12) (:mod:`ocon_env.path.design`).
        waypoints: (..., N, 3), broadcast against the designs' batch shape.
        timing: "free" (each waypoint's theta1 unknown), "ordered" (theta1 visits the waypoints in
            their given cyclic order, within one turn, in either driving direction: found by dynamic
            programming on the samples, then each phase refined by Newton within its sample cell, which
            may reorder two waypoints that share a cell) or "timed" (theta1_j = phase + delta_j, one
            unknown phase).
        frame: "world" (the design's pose applies) or "base" (waypoints in the base frame, units
            a12 + a23 = 1: the pose entries of the designs are ignored, their Jacobian columns are 0).
        delta: (N,) or (..., N) prescribed theta1 offsets, for ``timing="timed"`` only.
        jacobian: also return d residuals / d x and d residuals / d theta (analytic).
        n_samples: dense samples of theta1 (default 64).
        newton_steps: Newton steps on theta1 per waypoint (timed: on the phase; default 2). A Newton
            result that is farther than its sample is replaced by the sample, so the fit never exceeds
            the dense-sampling fit.

    Returns:
        :class:`PathFit`. A design failing Gate 1 or with a12 outside (0, 1) has fit
        ``INFEASIBLE_FIT + excess`` (:func:`feasibility`): finite, decreasing toward feasibility, and
        above the fit of every feasible design whose curve passes within 10 rho of the waypoints (a
        feasible design placed far away can score more: fits are distances, not bounded).

    Raises:
        ValueError: bad shapes, non-finite input, an unknown mode, coincident waypoints (rho = 0),
            ``delta`` missing for timed (or given otherwise), ordered timing with N < 2.
    """
    if timing not in TIMINGS:
        raise ValueError(f"timing must be one of {TIMINGS}, got {timing!r}")
    if frame not in FRAMES:
        raise ValueError(f"frame must be one of {FRAMES}, got {frame!r}")
    n_samples = int(n_samples)
    if n_samples < 4 or newton_steps < 0:
        raise ValueError(f"n_samples must be >= 4 and newton_steps >= 0, got {n_samples}, {newton_steps}")
    xb, wb, rho, delta, batch = _flat_inputs(designs, waypoints, timing, delta)
    n = wb.shape[1]
    out = _fit_flat(xb, wb, rho, timing, frame, delta, jacobian, n_samples, int(newton_steps))
    return PathFit(
        fit=out["fit"].reshape(batch),
        feasible=out["feasible"].reshape(batch),
        theta=out["theta"].reshape(batch + (n,)),
        residuals=out["residuals"].reshape(batch + (n, 3)),
        rho=rho.reshape(batch),
        phase=None if out["phase"] is None else out["phase"].reshape(batch),
        jacobian=None if not jacobian else out["jacobian"].reshape(batch + (n, 3, 12)),
        jacobian_theta=None if not jacobian else out["jacobian_theta"].reshape(batch + (n, 3)),
    )


def _flat_inputs(designs, waypoints, timing: str, delta) -> tuple:
    """:func:`fit`'s inputs validated, broadcast and flattened: (x (B, 12), w (B, N, 3), rho (B,),
    delta (B, N) or None, the batch shape)."""
    x = designs if _ready(designs, 12) else as_vectors(designs)
    w = waypoints if _ready(waypoints, 3) else as_finite("waypoints", waypoints)
    last_dim("waypoints", w, 3)
    if w.ndim < 2:
        raise ValueError(f"waypoints must have shape (..., N, 3), got {w.shape}")
    n = w.shape[-2]
    if timing == "ordered" and n < 2:
        raise ValueError("ordered timing needs at least 2 waypoints")
    if (delta is not None) != (timing == "timed"):
        raise ValueError("delta (the prescribed theta1 offsets) is required for timing='timed' and only then")
    x_batch, w_batch = x.shape[:-1], w.shape[:-2]
    if x_batch == w_batch:
        batch = x_batch
    else:
        try:
            batch = np.broadcast_shapes(x_batch, w_batch)
        except ValueError:
            raise ValueError(f"designs {x.shape} and waypoints {w.shape} do not broadcast") from None
    rho = waypoint_radius(w)
    if not (rho > 0.0).all():
        raise ValueError("waypoints must not all coincide (rho = 0): the relative fit is undefined")
    xb = (x if x_batch == batch else np.broadcast_to(x, batch + (12,))).reshape(-1, 12)
    wb = (w if w_batch == batch else np.broadcast_to(w, batch + (n, 3))).reshape(-1, n, 3)
    rho = (rho if w_batch == batch else np.broadcast_to(rho, batch)).reshape(-1)
    if timing == "timed":
        delta = as_finite("delta", delta)
        if delta.shape[-1:] != (n,):
            raise ValueError(f"delta must have shape (..., {n}) (one offset per waypoint), got {delta.shape}")
        delta = np.broadcast_to(delta, batch + (n,)).reshape(-1, n)
    return xb, wb, rho, delta, batch


def _ready(value, size: int) -> bool:
    """Whether ``value`` is already a finite float64 array (..., size) (the solvers' case: no conversion)."""
    return (
        type(value) is np.ndarray
        and value.dtype == np.float64
        and value.ndim > 0
        and value.shape[-1] == size
        and bool(np.isfinite(value).all())
    )


def _fit_flat(x, w, rho, timing, frame, delta, want_jac, n_samples, newton_steps) -> dict:
    """The scorer on flat inputs: x (B, 12), w (B, N, 3), rho (B,).

    Every per-phase array is flat (M = B N,) and the per-design constants are expanded to it once
    (:class:`_Rows`): elementwise calls on equal shapes cost a third of broadcast ones on small arrays.
    """
    b, n = w.shape[:2]
    if timing != "timed" and n_samples == N_SAMPLES and newton_steps == NEWTON_STEPS and b * (n + 10) <= _SCALAR_SIZE:
        return _fit_small(x, w, rho, timing == "ordered", frame, want_jac)
    feasible = excess = None
    if not _all_feasible(x):  # evaluate a harmless shape in place of infeasible ones, overwritten below
        feasible, excess = feasibility(x)
        x = x.copy()
        x[~feasible, 0:2] = _DUMMY_SHAPE
    shape = KERNEL.shape(x[:, 0], x[:, 1], x[:, 3:6])
    world = frame == "world"
    # waypoints in the base frame, normalized units, y = R^T (w - t) / s, with a 1 appended (the dense search's input)
    y4 = np.empty((b, n, 4))
    y4[..., 3] = 1.0
    if world:
        s = np.exp(x[:, 2])
        rot, jl = _rotations(x[:, 6:9], want_jac)
        np.matmul(w - x[:, None, 9:12], rot / s[:, None, None], out=y4[..., :3])
        sr = rot * s[:, None, None]
    else:
        y4[..., :3] = w
        sr = jl = None
    ph = np.empty((len(_PHASE_ROWS), b * n))
    ph[:_N_CURVE].reshape(_N_CURVE, b, n)[...] = shape.rows[:_N_CURVE, :, None]  # each design's, per phase
    ph[_N_CURVE : _N_CURVE + 3] = y4[..., :3].reshape(-1, 3).T
    ph = _Rows(_PHASE_ROWS, ph)
    phase = None
    if timing == "timed":
        theta, phase, pts = _timed_phases(shape, ph, y4, delta, n_samples, newton_steps)
    else:
        theta, pts = _free_phases(shape, ph, y4, n_samples, newton_steps, ordered=timing == "ordered")
    # residuals in the world: s R (p - y); distances scale by s
    r = (pts[:3] - ph.rows[_N_CURVE : _N_CURVE + 3]).T.reshape(b, n, 3)
    residuals = np.matmul(r, sr.transpose(0, 2, 1)) if world else np.ascontiguousarray(r)
    sq = residuals * residuals
    fit_value = np.sqrt(sq.reshape(b, -1).sum(axis=1) / n) / rho
    theta = theta.reshape(b, n)
    if feasible is None:
        feasible = np.ones(b, dtype=bool)
    else:
        bad = ~feasible
        fit_value = np.where(feasible, fit_value, INFEASIBLE_FIT + excess)
        theta = np.where(bad[:, None], 0.0, theta)
        residuals = np.where(bad[:, None, None], 0.0, residuals)
        if phase is not None:
            phase = np.where(bad, 0.0, phase)
    out = {"fit": fit_value, "feasible": feasible, "phase": phase, "theta": theta, "residuals": residuals}
    if want_jac:
        jac, jac_theta = _jacobian(shape, n, pts, sr, jl)
        jac, jac_theta = jac.reshape(b, n, 3, 12), jac_theta.reshape(b, n, 3)
        if not feasible.all():
            jac[~feasible] = 0.0
            jac_theta[~feasible] = 0.0
        out["jacobian"], out["jacobian_theta"] = jac, jac_theta
    return out


_SCALAR_SIZE = 48
"""Batches with B (N + 10) at most this (free or ordered timing, the default samples and steps) are scored
one design at a time in scalar arithmetic (:func:`_fit_one`), where that beats numpy's per-call cost
(measured: up to 3 designs at N = 3 or 6, 2 at N = 12, 1 at N = 20, with or without the Jacobian)."""


def _fit_small(x, w, rho, ordered, frame, want_jac) -> dict:
    """:func:`_fit_flat` by :func:`_fit_one` per design."""
    outs = [_fit_one(x[i], w[i], float(rho[i]), ordered, frame, want_jac) for i in range(len(x))]
    if len(outs) == 1:
        value, feasible, theta, residuals, jac, jac_theta = outs[0]
        out = {"fit": np.array([value]), "feasible": np.array([feasible]), "theta": theta[None]}
        out.update(residuals=residuals[None], jacobian=None if jac is None else jac[None])
        out["jacobian_theta"] = None if jac is None else jac_theta[None]
    else:
        cols = list(zip(*outs, strict=True))
        out = {"fit": np.array(cols[0]), "feasible": np.array(cols[1]), "theta": np.stack(cols[2])}
        out["residuals"] = np.stack(cols[3])
        out["jacobian"] = np.stack(cols[4]) if want_jac else None
        out["jacobian_theta"] = np.stack(cols[5]) if want_jac else None
    out["phase"] = None
    return out


def fit_one(x, waypoints, timing: str = "free", frame: str = "world", *, delta=None, rho=None) -> PathFit:
    """:func:`fit` of one flat design (12,) against one waypoint set (N, 3): the same numbers, faster.

    ``timing="free"`` and ``"ordered"`` run a lean single-design path (the dense samples as one small
    matmul, the Newton steps and the stopping rule of :func:`fit` per waypoint in scalar arithmetic, no
    re-validation of the design; :func:`fit` itself takes it for the smallest batches); ``"timed"`` calls
    :func:`fit`.
    Fits agree with :func:`fit`'s vectorized path to round-off (tests/test_path.py checks 1e-12
    relative over random designs). ``rho`` (the waypoints' RMS radius, :func:`waypoint_radius`) may be
    passed to skip recomputing it. Inputs are trusted to be finite and of the right shapes (this is
    the hot path; :func:`fit` validates).
    """
    w = np.asarray(waypoints, dtype=np.float64)
    if timing not in ("free", "ordered") or frame not in FRAMES or len(w) < 2:
        kw = {} if delta is None else {"delta": delta}
        return fit(x, waypoints, timing, frame, **kw)
    x = np.asarray(x, dtype=np.float64)
    rho = float(waypoint_radius(w)) if rho is None else float(rho)
    if not rho > 0.0:
        raise ValueError("waypoints must not all coincide (rho = 0): the relative fit is undefined")
    value, feasible, theta, residuals, _, _ = _fit_one(x, w, rho, timing == "ordered", frame, False)
    return PathFit(
        fit=np.float64(value), feasible=np.bool_(feasible), theta=theta, residuals=residuals, rho=np.float64(rho)
    )
