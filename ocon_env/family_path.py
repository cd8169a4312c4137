"""Path fit for any family: a placed linkage's traced point against N world waypoints (DESIGN.md sections 8, 13).

A placed design of a family with k shape parameters is the flat vector
``x = [shape (k), log s, q (3), r (3), t (3)]`` (Bennett's 12-number layout for k = 2): q a point fixed
in frame ``link`` of the linkage (default: the family's ``coupler_link``), s > 0 a scale, r the rotation
vector of the base rotation R, t the translation. Its traced point is
``w(theta) = s R trace(shape, theta, q, link) + t`` with theta the family's input angle.

:func:`fit` is the relative RMS distance of the waypoints to the nearest points of that curve, divided
by the waypoints' RMS radius rho about their centroid (BennettPath-v0's fit, scale-free). The nearest
point is found in the base frame (y = R^T (w - t) / s, where distances are those of the world over s):
a grid of ``n_samples`` input angles, then Gauss-Newton steps on each waypoint's angle with
:meth:`Mechanism.trace_velocity` (after the first, with the secant slope of the same evaluations: see
:func:`_gauss_newton`), the angle kept within one grid cell of its sample (the nearest point
lies in a cell next to the nearest sample, and where the speed varies within a cell, in its farther
half: a half-cell clip missed it by 1e-6 on Goldberg targets) and the result kept only where it is
nearer than its grid sample (so the fit never exceeds the grid's). A traced family (Bricard) traces each
shape once (the family caches its cycle) and is scored only where its input turns fully (:func:`drivable`). Timings as in
:func:`ocon_env.path.fit`: "free" (every angle unknown), "ordered" (the grid search restricted to the
given cyclic order, either direction, then Gauss-Newton per waypoint) and "timed" (theta_j = phase +
delta_j, one unknown phase: a grid over the phase, then the same steps on it).

Designs are scored one at a time (``Mechanism.trace`` takes one point q per call); the result type is
:class:`ocon_env.path.PathFit`. An infeasible shape or a non-positive scale scores
:data:`INFEASIBLE_FIT` (constant: no family but Bennett has a graded distance to its feasible set).
"""

from __future__ import annotations

import math

import numpy as np

from . import path as P
from ._checks import as_finite, last_dim
from .mechanisms import Mechanism, get
from .placed import unground
from .protocol import INFEASIBLE_FIT

N_SAMPLES = 128
"""Grid of input angles per cycle. Measured on 150 GoldbergPath-v0 problems at 0, 10 and 50 % noise: 64 (Bennett's
P.N_SAMPLES) found every nearest point a 4096-grid finds too; 128 costs the same one trace call and halves the
cell where the speed varies (its max / min over a cycle reaches 75)."""
NEWTON_STEPS = 12
"""Most Gauss-Newton / secant steps per waypoint; they stop once every step is below ``_STEP_TOL`` (measured on
those problems: 4.5 steps on average on the curve, 5.1 at 10 % and 5.4 at 50 % noise; Gauss-Newton alone took
up to all 12 off the curve)."""
_TWO_PI = 2.0 * math.pi
_TINY = 1e-300  # keeps a division finite
# rad: stop once every step is below this. What is left after it is of the order of the next step: the secant
# converges with order 1.6, so (1e-10)^1.6 ~ 1e-16 rad (at 1e-8, curve points were left 1e-13 off); off the
# curve that moves the distance only to second order
_STEP_TOL = 1e-10
__all__ = [
    "INFEASIBLE_FIT",
    "N_SAMPLES",
    "NEWTON_STEPS",
    "drivable",
    "fit",
    "nearest_theta",
    "split_design",
    "to_canonical",
    "to_world",
    "trace",
]


def split_design(mechanism, x) -> tuple[np.ndarray, float, np.ndarray, np.ndarray, np.ndarray]:
    """One flat design (k + 10,) -> (shape (k,), scale s, q (3,), R (3, 3), t (3,))."""
    m = get(mechanism)
    k = m.shape_space.size
    x = as_finite("design", x)
    if x.shape != (k + 10,):
        raise ValueError(f"a {m.name} design is a flat vector of shape ({k + 10},), got {x.shape}")
    return x[:k], math.exp(x[k]), x[k + 1 : k + 4], P.rotation_matrix(x[k + 4 : k + 7]), x[k + 7 :]


def trace(mechanism, x, theta, link: int | None = None) -> np.ndarray:
    """World positions (..., 3) of design ``x``'s traced point at input angles ``theta`` (...)."""
    m = get(mechanism)
    shape, s, q, rot, t = split_design(m, x)
    return s * m.trace(shape, theta, point=q, link=link) @ rot.T + t


def to_world(mechanism, canon: P.Canonical, x) -> np.ndarray:
    """A flat design (k + 10,) in the canonical frame of ``canon`` -> the same design in the waypoints' frame."""
    m = get(mechanism)
    k = m.shape_space.size
    x = np.array(as_finite("design", x), dtype=np.float64)
    x[k] += math.log(canon.rho)
    x[k + 4 : k + 7] = P.rotation_vector(canon.axes @ P.rotation_matrix(x[k + 4 : k + 7]))
    x[k + 7 :] = canon.centroid + canon.rho * canon.axes @ x[k + 7 :]
    return x


def to_canonical(mechanism, canon: P.Canonical, x) -> np.ndarray:
    """The inverse of :func:`to_world`: a flat design in the waypoints' frame -> the canonical frame."""
    m = get(mechanism)
    k = m.shape_space.size
    x = np.array(as_finite("design", x), dtype=np.float64)
    x[k] -= math.log(canon.rho)
    x[k + 4 : k + 7] = P.rotation_vector(canon.axes.T @ P.rotation_matrix(x[k + 4 : k + 7]))
    x[k + 7 :] = (x[k + 7 :] - canon.centroid) @ canon.axes / canon.rho
    return x


def nearest_theta(
    mechanism, shape, points, *, point=None, link: int | None = None, n_samples: int = N_SAMPLES,
    newton_steps: int = NEWTON_STEPS,
) -> np.ndarray:  # fmt: skip
    """Input angles (N,) of the curve points nearest ``points`` (N, 3) (frame 0, the family's units) of the
    point ``point`` of frame ``link`` (defaults: the family's protocol point on its coupler link) of one
    feasible shape: the grid, then Gauss-Newton (module docstring)."""
    m = get(mechanism)
    y = as_finite("points", points)
    if y.ndim != 2 or y.shape[1] != 3:
        raise ValueError(f"points must have shape (N, 3), got {y.shape}")
    q = m.protocol_point if point is None else point
    grid = _TWO_PI * np.arange(int(n_samples)) / int(n_samples)
    curve = m.trace(shape, grid, point=q, link=link)
    d2 = np.sum((y[:, None, :] - curve[None, :, :]) ** 2, axis=-1)
    idx = np.argmin(d2, axis=1)
    theta, _ = _gauss_newton(
        m, shape, q, link, y, grid[idx], curve[idx], d2[np.arange(len(y)), idx], grid[1], newton_steps
    )
    return theta


def fit(
    mechanism,
    designs,
    waypoints,
    timing: str = "free",
    frame: str = "world",
    *,
    delta=None,
    link: int | None = None,
    n_samples: int = N_SAMPLES,
    newton_steps: int = NEWTON_STEPS,
) -> P.PathFit:
    """Score placed design(s) of one family against waypoint set(s) (module docstring).

    Args:
        mechanism: the family (a :class:`Mechanism` or its name).
        designs: flat designs (..., k + 10).
        waypoints: (..., N, 3), broadcast against the designs' batch shape.
        timing: "free", "ordered" or "timed".
        frame: "world" (the pose applies) or "base" (waypoints in the base frame, the family's units:
            the pose entries are ignored).
        delta: (N,) or (..., N) prescribed input-angle offsets, for ``timing="timed"`` only.
        link: the frame that carries q (default: the family's ``coupler_link``).
        n_samples: grid of input angles (>= 8); newton_steps: Gauss-Newton steps (>= 0).

    Returns:
        :class:`ocon_env.path.PathFit` (fit, feasible, theta, residuals in the waypoints' units, rho, phase).

    Raises:
        ValueError: bad shapes, non-finite input, an unknown mode, coincident waypoints (rho = 0), ``delta``
            missing for timed or given otherwise.
    """
    m = get(mechanism)
    if timing not in P.TIMINGS:
        raise ValueError(f"timing must be one of {P.TIMINGS}, got {timing!r}")
    if frame not in P.FRAMES:
        raise ValueError(f"frame must be one of {P.FRAMES}, got {frame!r}")
    if int(n_samples) < 8 or int(newton_steps) < 0:
        raise ValueError(f"n_samples must be >= 8 and newton_steps >= 0, got {n_samples}, {newton_steps}")
    k = m.shape_space.size
    x = as_finite("designs", designs)
    last_dim("designs", x, k + 10)
    w = as_finite("waypoints", waypoints)
    if w.ndim < 2 or w.shape[-1] != 3:
        raise ValueError(f"waypoints must have shape (..., N, 3), got {w.shape}")
    n = w.shape[-2]
    batch = np.broadcast_shapes(x.shape[:-1], w.shape[:-2])
    if timing == "timed":
        if delta is None:
            raise ValueError("timing='timed' needs delta (N prescribed input-angle offsets)")
        delta = np.broadcast_to(as_finite("delta", delta), batch + (n,))
    elif delta is not None:
        raise ValueError("delta goes with timing='timed' only")
    xb = np.broadcast_to(x, batch + (k + 10,)).reshape(-1, k + 10)
    wb = np.broadcast_to(w, batch + (n, 3)).reshape(-1, n, 3)
    rho = P.waypoint_radius(wb)
    if not np.all(rho > 0.0):
        raise ValueError("waypoints must not all coincide (rho = 0)")
    db = None if delta is None else delta.reshape(-1, n)
    grid = _TWO_PI * np.arange(int(n_samples)) / int(n_samples)
    out = [_fit_one(m, xb[i], wb[i], rho[i], timing, frame, None if db is None else db[i], link, grid,
                    int(newton_steps)) for i in range(len(xb))]  # fmt: skip
    fits, ok, theta, res, phase = (np.array(v) for v in zip(*out, strict=True)) if out else (np.zeros(0),) * 5
    return P.PathFit(
        fit=fits.reshape(batch),
        feasible=ok.astype(bool).reshape(batch),
        theta=theta.reshape(batch + (n,)),
        residuals=res.reshape(batch + (n, 3)),
        rho=rho.reshape(batch),
        phase=phase.reshape(batch) if timing == "timed" else None,
    )


def drivable(mechanism, shape) -> bool:
    """Whether one shape (k,) is scored: feasible, and its input turns through a full revolution (a traced
    family's input may rock, ``Bricard.input_range``: then it has no configuration at some input angles; the
    rule of every family env and scorer, for any ground)."""
    m = get(mechanism)
    if not bool(m.feasible(shape)):
        return False
    turns = getattr(unground(m)[0], "input_range", None)
    return turns is None or bool(turns(np.asarray(shape, dtype=np.float64))[2])


def _fit_one(m: Mechanism, x, w, rho, timing, frame, delta, link, grid, steps) -> tuple:
    """(fit, feasible, theta (N,), residuals (N, 3), phase) of one design against one waypoint set."""
    n = len(w)
    k = m.shape_space.size
    shape, q = x[:k], x[k + 1 : k + 4]
    if frame == "world":
        s, rot, t = math.exp(x[k]), P.rotation_matrix(x[k + 4 : k + 7]), x[k + 7 :]
    else:
        s, rot, t = 1.0, np.eye(3), np.zeros(3)
    if not (math.isfinite(s) and s > 0.0 and drivable(m, shape)):
        return INFEASIBLE_FIT, False, np.zeros(n), np.zeros((n, 3)), 0.0
    try:
        return _fit_drivable(m, shape, s, q, rot, t, w, rho, timing, delta, link, grid, steps)
    except ValueError:
        # a traced family's configuration that its lookup could not close at some angle (NaN joints, which the
        # D-H product refuses): that design has no curve point there, so it is scored as not drivable
        if getattr(unground(m)[0], "input_range", None) is None:
            raise
        return INFEASIBLE_FIT, False, np.zeros(n), np.zeros((n, 3)), 0.0


def _fit_drivable(m: Mechanism, shape, s, q, rot, t, w, rho, timing, delta, link, grid, steps) -> tuple:
    """:func:`_fit_one` past its feasibility test."""
    n = len(w)
    y = (w - t) @ rot / s  # the waypoints in the base frame, in units of the scale
    curve = m.trace(shape, grid, point=q, link=link)  # (G, 3)
    d2 = np.sum((y[:, None, :] - curve[None, :, :]) ** 2, axis=-1)  # (N, G)
    cell = grid[1]
    phase = 0.0
    if timing == "timed":
        theta, phase, p = _timed(m, shape, q, link, y, delta, grid, steps)
    else:
        if timing == "ordered" and n >= 2:
            idx = P._ordered_indices(d2[None])[0]
        else:
            idx = np.argmin(d2, axis=1)
        theta, p = _gauss_newton(m, shape, q, link, y, grid[idx], curve[idx], d2[np.arange(n), idx], cell, steps)
    res = s * (p - y) @ rot.T  # curve point - waypoint, world units
    fit = math.sqrt(float(np.mean(np.sum(res * res, axis=-1)))) / rho
    return fit, True, np.mod(theta, _TWO_PI), res, float(np.mod(phase, _TWO_PI))


def _gauss_newton(m, shape, q, link, y, theta, p, d2, cell, steps) -> tuple[np.ndarray, np.ndarray]:
    """Each waypoint's angle (and curve point) refined from its grid sample (theta, p, squared distance d2);
    a waypoint that does not get nearer keeps its sample. One velocity and one position per step.

    The first step is Gauss-Newton on |p - y|^2; later ones are secant steps on its half-derivative
    g = (p - y) . v, whose slope |v|^2 + (p - y) . p'' Gauss-Newton drops: off the curve that term makes
    Gauss-Newton converge only linearly (12 steps at 5 % noise), the secant superlinearly from the same
    two evaluations. A secant slope that is not positive (no minimum between the two angles) falls back
    to Gauss-Newton's |v|^2.
    """
    start, p_start = theta, p
    prev_theta = prev_g = None
    for _ in range(steps):
        v = m.trace_velocity(shape, theta, point=q, link=link)
        g = np.sum((p - y) * v, -1)
        slope = np.sum(v * v, -1)
        if prev_g is not None:
            dt = theta - prev_theta
            secant = (g - prev_g) / np.where(dt == 0.0, 1.0, dt)
            slope = np.where((dt != 0.0) & (secant > 0.0), secant, slope)
        step = g / np.maximum(slope, _TINY)
        prev_theta, prev_g = theta, g
        theta = np.clip(theta - step, start - cell, start + cell)
        p = m.trace(shape, theta, point=q, link=link)
        if float(np.max(np.abs(step))) < _STEP_TOL:
            break
    keep = np.sum((p - y) ** 2, -1) <= d2
    return np.where(keep, theta, start), np.where(keep[:, None], p, p_start)


def _timed(m, shape, q, link, y, delta, grid, steps) -> tuple[np.ndarray, float, np.ndarray]:
    """theta = phase + delta minimizing the summed squared distance: the phase grid, then Gauss-Newton /
    secant steps on the phase; returns (theta, phase, curve points)."""
    pts = m.trace(shape, grid[:, None] + delta[None, :], point=q, link=link)  # (G, N, 3)
    d2 = np.sum((pts - y) ** 2, axis=(-1, -2))  # (G,)
    g = int(np.argmin(d2))
    start = phase = grid[g]
    p = pts[g]
    prev = None  # (phase, g) of the last step, for the secant slope as in _gauss_newton
    for _ in range(steps):
        v = m.trace_velocity(shape, phase + delta, point=q, link=link)
        grad, slope = float(np.sum((p - y) * v)), float(np.sum(v * v))
        if prev is not None and phase != prev[0] and (grad - prev[1]) / (phase - prev[0]) > 0.0:
            slope = (grad - prev[1]) / (phase - prev[0])
        prev = (phase, grad)
        step = grad / max(slope, _TINY)
        phase = min(max(phase - step, start - grid[1]), start + grid[1])
        p = m.trace(shape, phase + delta, point=q, link=link)
        if abs(step) < _STEP_TOL:
            break
    if not float(np.sum((p - y) ** 2)) <= d2[g]:
        phase, p = start, pts[g]
    return phase + delta, phase, p
