"""The exact inverse of the paper's task on the Goldberg 5R: a circle fit, then a quartic, batched.

**The path.** With x = (beta, alpha, gamma), b = 1, a = sin(alpha) / sin(beta), c = sin(gamma) / sin(beta),
the tracked point (the joint on axis 4, origin of frame 3) is ``F_4 (-b, 0, 0)`` with
``F_4 = T_5^-1 = Rx(-S) Tx(-(a + c)) Rz(-theta_5)``, S = alpha + gamma, so in stage-1 units

    p(t) = (-(a + c) - cos theta_5,  sin theta_5 cos S,  -sin theta_5 sin S),

a circle of radius b = 1 about ground axis 5: centre (-(a + c), 0, 0), plane normal (0, sin S, cos S). Its
angle follows the shared Bennett B: ``tan(theta_5 / 2) = -K_B tan(t / 2)``, K_B = sin((beta + gamma) / 2) /
sin((beta - gamma) / 2), t the input angle (joint 2) (measured: 4e-15 on 2,000 sampled shapes; note the sign:
with phi = -theta_5, tan(phi / 2) = +K_B tan(t / 2)). So the path, and every feature of the protocol, depends
on the shape only through three numbers, L = a + c, S and K_B.

**Closed form, per problem** (positions times c99 give stage-1 units):

1. plane: the (y, z) parts of the waypoints lie on one line through the origin, direction (cos S, -sin S):
   the principal axis of their 2 x 2 scatter; the signed distance along it is v_i = sin theta_5,i.
   (S, v) and (S + pi, -v) describe the same points: both are candidates.
2. circle: x_i^2 + v_i^2 = 2 u0 x_i + k, linear least squares in (u0, k); L = -u0, and
   theta_5,i = atan2(v_i, -(x_i + L)).
3. K_B: least squares of sin(phi_i / 2) cos(t_i / 2) = K_B cos(phi_i / 2) sin(t_i / 2), phi = -theta_5
   (waypoints at t = 0 or pi carry no K_B; the paper's 3 waypoints have two that do).
4. gamma from beta: K_B (u - w) = u + w with u = tan(beta / 2), w = tan(gamma / 2), so
   tan(gamma / 2) = rho tan(beta / 2), rho = (K_B - 1) / (K_B + 1); alpha = S - gamma.
5. beta: L sin(beta) = sin(alpha) + sin(gamma) with step 4 substituted and multiplied by (1 + u^2)(1 + w^2)
   is a quartic in u (s = sin S, q = 1 - cos S):

       -s rho^2 u^4 + 2 rho (q - L rho) u^3 + s (1 - rho^2) u^2 + 2 (rho q - L) u + s = 0.

   Its real roots (the companion matrix's eigenvalues, two Newton steps on the quartic where they lower
   its value: a double root, e.g. beta = 3 pi / 2 with alpha = gamma, comes as a pair +-5e-8 i) give beta =
   2 atan(u); (beta = pi, u infinite, is a parallel-axis shape, never feasible).

So the inverse is closed form throughout (least squares, a 2 x 2 eigenproblem, a quartic solved by its
companion matrix; no scan, no 1-D root search). Every feasible root traces the same path as the truth,
so **the inverse is not unique**: measured on 2,000 sampled shapes at the paper's 3 waypoints (seed 1),
every problem solved at fit <= 1e-9 with 2 to 6 exact solutions (2: 17 %, 3: 0.6 %, 4: 68 %, 5: 0.6 %,
6: 14 %), each a different linkage with the same (a + c, alpha + gamma, K_B); velocities cannot tell them
apart (the path as a function of t is identical). ``extras["solutions"]`` holds them all, best first:
those whose fit is within :data:`~agents.result.SUCCESS_FIT` of the best (they trace the best's path; the
fits of true solutions agree to round-off), in the family dataset's convention: first those inside its
domain (a, c in ``FamilyDataConfig.length_range``), smallest beta first (the dataset keeps the smallest-beta
twin); the returned ``x`` is the first.

Both plane orientations matter: of the 2,000 problems, 79 % hold an exact solution inside the dataset's
domain on the flipped plane (S + pi, -K_B), which a twin search over one orientation misses.

Measured on the default dataset's 1,461 test problems (exact features of the test shapes,
``ocon bench --mechanisms goldberg5r`` with ``fast_problems`` = all): 100 % solved, median fit 1.5e-16, the
first solution equal to the dataset's target on every problem (within 1e-12 rad but for 4 grid shapes with
beta = pi / 2 or 3 pi / 2 and alpha = gamma, double roots, within 5e-8 rad),
0.23 ms per problem batched and about 2 ms per single ``synthesize`` call (loaded 2-core AMD EPYC).
"""

from __future__ import annotations

import numpy as np

from ocon_env.family_data import FamilyDataConfig
from ocon_env.mechanisms import get

from .family_problem import ShapeProblem
from .output import SolverOutput
from .result import SUCCESS_FIT

TWO_PI = 2.0 * np.pi
MECHANISM = "goldberg5r"
_REAL = 1e-6  # |Im u| / (1 + |u|) below this counts as real: a double root splits into a pair ~sqrt(eps) apart
_SAME = 1e-7  # two candidates closer than this in every angle (rad) are one root found twice
_DEGENERATE = 1e-12  # relative size below which a fit's normal matrix carries no information


def path_invariants(positions, theta, c99: float) -> dict:
    """Steps 1-3 of the module docstring, batched: per problem (B, N, 3) positions (normalized units) at
    input angles theta (B, N), the two plane orientations (B, 2) of S, the centre L (B,), K_B (B, 2) and
    whether the plane, circle and K_B are determined (B,) each."""
    p = np.asarray(positions, dtype=np.float64) * c99
    th = np.asarray(theta, dtype=np.float64)
    yz = p[..., 1:]
    scatter = np.einsum("bni,bnj->bij", yz, yz)
    w, V = np.linalg.eigh(scatter)
    d = V[..., -1]  # principal direction (cos S, -sin S)
    plane_ok = w[:, -1] > _DEGENERATE * (1.0 + np.max(np.abs(p), axis=(1, 2)) ** 2)
    S = np.arctan2(-d[:, 1], d[:, 0])
    v = np.einsum("bni,bi->bn", yz, d)
    x = p[..., 0]
    n = x.shape[1]
    sx, sxx, r = x.sum(1), (x * x).sum(1), x * x + v * v
    det = 4.0 * (n * sxx - sx * sx)  # normal matrix [[4 sxx, 2 sx], [2 sx, n]] of (u0, k)
    circle_ok = det > _DEGENERATE * (1.0 + sxx) ** 2
    safe = np.where(circle_ok, det, 1.0)
    u0 = (n * 2.0 * (x * r).sum(1) - 2.0 * sx * r.sum(1)) / safe
    L = -u0
    Ks = []
    for sign in (1.0, -1.0):
        theta5 = np.arctan2(sign * v, -(x + L[:, None]))
        A, Bc = np.sin(-0.5 * theta5) * np.cos(0.5 * th), np.cos(-0.5 * theta5) * np.sin(0.5 * th)
        den = np.sum(Bc * Bc, 1)
        Ks.append(np.sum(A * Bc, 1) / np.where(den > _DEGENERATE, den, 1.0))
    k_ok = np.sum(np.sin(0.5 * th) ** 2 * np.cos(0.5 * th) ** 2, 1) > _DEGENERATE
    return dict(
        S=np.stack([S, S + np.pi], 1), L=L, K=np.stack(Ks, 1), plane_ok=plane_ok, circle_ok=circle_ok, k_ok=k_ok
    )


def quartic(S, L, K) -> np.ndarray:
    """Coefficients (..., 5), highest power first, of step 5's quartic in u = tan(beta / 2)."""
    rho = (K - 1.0) / (K + 1.0)
    s, q = np.sin(S), 1.0 - np.cos(S)
    return np.stack([-s * rho**2, 2 * rho * (q - L * rho), s * (1 - rho**2), 2 * (rho * q - L), s], -1)


def real_roots(coef: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Roots u (M, 4) of quartics (M, 5) and which are real (M, 4): companion eigenvalues (np.roots per row
    where the leading coefficient vanishes), then two Newton steps on the real ones."""
    coef = coef / np.max(np.abs(coef), axis=1, keepdims=True)
    roots = np.full((len(coef), 4), np.nan + 0j)
    full = np.abs(coef[:, 0]) > 1e-14
    if full.any():
        C = np.zeros((int(full.sum()), 4, 4))
        C[:, 0, :] = -coef[full, 1:] / coef[full, :1]
        C[:, 1, 0] = C[:, 2, 1] = C[:, 3, 2] = 1.0
        roots[full] = np.linalg.eigvals(C)
    for i in np.flatnonzero(~full & np.all(np.isfinite(coef), 1)):
        r = np.roots(np.where(np.abs(coef[i]) > 1e-14, coef[i], 0.0))  # lower degree: fewer roots
        roots[i, : len(r)] = r
    real = np.isfinite(roots) & (np.abs(roots.imag) <= _REAL * (1.0 + np.abs(roots)))
    u = np.where(real, roots.real, 0.0)
    for _ in range(2):  # a Newton step is kept only where it lowers |f|: at a double root f' ~ 0 throws it far
        f, df = _horner(coef, u)
        trial = u - f / np.where(np.abs(df) > 0, df, np.inf)
        better = real & (np.abs(_horner(coef, trial)[0]) < np.abs(f))
        u = np.where(better, trial, u)
    return u, real


def _horner(coef: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Values and derivatives (M, R) of polynomials (M, 5) at points u (M, R)."""
    f, df = np.zeros_like(u), np.zeros_like(u)
    for j in range(coef.shape[1]):
        df = df * u + f
        f = f * u + coef[:, j : j + 1]
    return f, df


def candidates(problem: ShapeProblem) -> tuple[np.ndarray, np.ndarray, dict]:
    """Every candidate shape (B, 8, 3) of each problem (two plane orientations x four roots), which are
    real roots (B, 8), and the invariants of :func:`path_invariants`."""
    inv = path_invariants(problem.positions, problem.theta, problem.c99)
    S, K = inv["S"], inv["K"]
    L = np.broadcast_to(inv["L"][:, None], S.shape)
    u, real = real_roots(quartic(S, L, K).reshape(-1, 5))
    B = problem.size
    u, real = u.reshape(B, 2, 4), real.reshape(B, 2, 4)
    rho = ((K - 1.0) / (K + 1.0))[..., None]
    beta = 2.0 * np.arctan(u)
    gamma = 2.0 * np.arctan2(rho * np.sin(0.5 * beta), np.cos(0.5 * beta))
    alpha = S[..., None] - gamma
    x = np.mod(np.stack([beta, alpha, gamma], -1), TWO_PI).reshape(B, 8, 3)
    ok = (real & np.isfinite(rho)).reshape(B, 8) & np.all(np.isfinite(x), -1)
    return np.where(ok[..., None], x, 1.0), ok, inv


def solve(problem: ShapeProblem, *, rng=None, budget=None, x0=None) -> SolverOutput:
    """Closed-form inverse of every Goldberg problem of the batch (``rng``, ``budget``, ``x0`` ignored);
    ``extras["solutions"]``: per problem, every exact solution (n_i, 3), best first, and
    ``extras["n_solutions"]`` their counts (B,)."""
    m = get(MECHANISM)
    if problem.mechanism is not m:
        raise ValueError(f"goldberg_analytic serves {MECHANISM!r}, not {problem.mechanism.name!r}")
    X, ok, inv = candidates(problem)
    feasible = ok & m.feasible(X)
    fit, _ = problem.fit(X)
    fit = np.where(feasible, fit, np.inf)
    B = problem.size
    best_x, sols, fits, messages = np.zeros((B, 3)), [], [], []
    a, c = m.lengths(np.where(feasible[..., None], X, 1.0))
    lo, hi = FamilyDataConfig().length_range
    outside = ~((a >= lo) & (a <= hi) & (c >= lo) & (c <= hi))
    for i in range(B):
        keep = np.flatnonzero(feasible[i] & (fit[i] <= np.min(fit[i]) + SUCCESS_FIT))
        keep = keep[np.lexsort((X[i, keep, 0], outside[i, keep]))]
        uniq: list[int] = []
        for j in keep:
            diff = np.abs(np.angle(np.exp(1j * (X[i, j] - X[i, uniq])))) if uniq else None
            if diff is None or not np.any(np.all(diff < _SAME, axis=-1)):
                uniq.append(int(j))
        sols.append(X[i, uniq])
        fits.append(fit[i, uniq])
        best_x[i] = X[i, uniq[0]] if uniq else np.array([0.5 * np.pi, 0.25 * np.pi, 0.25 * np.pi])
        why = []
        if not inv["plane_ok"][i]:
            why.append("the waypoints lie on the base x axis: the circle's plane is undetermined")
        if not inv["circle_ok"][i]:
            why.append("the waypoints share one x: the circle's centre is undetermined")
        if not inv["k_ok"][i]:
            why.append("no waypoint away from t = 0, pi: K_B is undetermined")
        if not uniq:
            why.append("no feasible root")
        messages.append("; ".join(why) or f"closed-form circle fit and quartic: {len(uniq)} solution(s)")
    n_sol = np.array([len(s) for s in sols])
    return SolverOutput(
        a12n=None,
        alpha12=None,
        x=best_x,
        nfev=np.full(B, 8),
        nit=np.ones(B, int),
        messages=messages,
        converged=n_sol > 0,
        extras=dict(solutions=sols, solution_fits=fits, n_solutions=n_sol, sum_length=inv["L"]),
    )


__all__ = ["MECHANISM", "candidates", "path_invariants", "quartic", "real_roots", "solve"]
