"""ocon_env.jit: the compiled path scorer, its Jacobian and the compiled LM against the numpy reference.

Tolerances (why each is what it is):
- theta: the reference and the kernel run the same Newton iteration from starts that differ by the rounding
  of the dense search (the kernel forms |p - y|^2 directly, the reference as a shifted matmul), and both stop
  once a step is below 1e-12 rad (``ocon_env.path.nearest._CONVERGED``) or the next is predicted below
  1e-15 rad; so phases agree to 1e-11 rad (ten times the stop), except where two curve points tie for nearest.
- residuals: theta's tolerance times the curve's speed |dr/dtheta| (the Jacobian's theta column), plus the
  round-off of forming s R (p - y): 1e-13 of the largest coordinate (|w| <= 30 rho here, 64 eps ~ 1.4e-14).
- fit: the RMS of those residual bounds over rho (the fit is their RMS over rho).
- Jacobian: its entries are smooth in theta with derivatives of the size of the entries themselves, so
  theta's 1e-11 rad moves them by 1e-11 of the largest entry; 1e-10 of it leaves room for the round-off.
"""

from __future__ import annotations

import functools
import os
import subprocess
import sys

import numpy as np
import pytest

pytest.importorskip("numba")

from agents import lm_engine as E  # noqa: E402
from agents import path_coordinates as PC  # noqa: E402
from agents import path_local as L  # noqa: E402
from ocon_env import family_path as FP  # noqa: E402
from ocon_env import path as P  # noqa: E402
from ocon_env import path_data as PD  # noqa: E402
from ocon_env.family_path_env import random_problem  # noqa: E402
from ocon_env.jit import api as J  # noqa: E402
from ocon_env.jit import lm as JL  # noqa: E402
from ocon_env.mechanisms import get  # noqa: E402

THETA_TOL = 1e-11  # rad: ten times the Newton stop (module docstring)
ROUND = 1e-13  # of the largest coordinate: forming s R (p - y)
JAC_TOL = 1e-10  # of the largest entry


def _near_misses(probs, rng, spread):
    x = probs.x + rng.normal(0.0, spread, probs.x.shape)
    x[:, 0] = np.clip(x[:, 0], 0.02, 0.98)
    return x


def _compare(a: P.PathFit, b: P.PathFit, w):
    """Assert the kernel's fit ``a`` agrees with the reference ``b`` to the module's tolerances."""
    assert np.array_equal(a.feasible, b.feasible)
    ok = b.feasible
    dth = np.abs(np.angle(np.exp(1j * (a.theta - b.theta))))
    big = np.abs(w).max(axis=(-1, -2), keepdims=True)[..., 0]  # (B, 1)
    speed = np.linalg.norm(b.jacobian_theta, axis=-1)  # (B, N)
    d_a = np.linalg.norm(a.residuals, axis=-1)
    d_b = np.linalg.norm(b.residuals, axis=-1)
    res_tol = THETA_TOL * speed + ROUND * big
    # a phase may differ only where two curve points tie for nearest (distances equal within the bound)
    moved = dth > THETA_TOL
    assert np.all(np.abs(d_a - d_b)[moved] <= res_tol[moved]), "a phase moved to a farther point"
    same = ~moved & ok[:, None]
    assert np.all(np.abs(a.residuals - b.residuals).max(axis=-1)[same] <= res_tol[same])
    fit_tol = np.sqrt(np.mean(res_tol**2, axis=-1)) / b.rho
    assert np.all(np.abs(a.fit - b.fit) <= fit_tol + 1e-15 * np.abs(b.fit))  # infeasible: INFEASIBLE_FIT + excess
    jmax = np.abs(b.jacobian).max(axis=(-1, -2), keepdims=True)
    assert np.all((np.abs(a.jacobian - b.jacobian) <= JAC_TOL * jmax)[same])
    tmax = np.abs(b.jacobian_theta).max(axis=-1, keepdims=True)
    assert np.all((np.abs(a.jacobian_theta - b.jacobian_theta) <= JAC_TOL * tmax)[same])
    return int(moved.sum())


@pytest.mark.parametrize("n", [3, 6, 12])
@pytest.mark.parametrize("frame", ["world", "base"])
def test_scorer_matches_the_reference_on_random_designs(n, frame):
    """Generated problems, proposals at 2 % and 20 % of each range from the truth (some fail Gate 1): fit,
    feasibility, phases, residuals and the Jacobian agree with ocon_env.path.fit."""
    rng = np.random.default_rng(n)
    probs = PD.generate(n_problems=150, n_waypoints=n, seed=40 + n)
    w = probs.waypoints
    if frame == "base":  # the base frame's waypoints: the truth's curve in its own frame
        w = P.base_positions(probs.x, probs.theta) + rng.normal(0.0, 0.05, w.shape)
    for spread in (0.02, 0.2):
        x = _near_misses(probs, rng, spread)
        a = J.fit(x, w, frame, jacobian=True)
        b = P.fit(x, w, "free", frame, jacobian=True)
        assert not b.feasible.all() or spread == 0.02  # the wide proposals include infeasible ones
        moved = _compare(a, b, w)
        assert moved <= 2  # near-ties are rare


@pytest.mark.parametrize("stem", ["prior-heldout-n6", "prior-heldout-n8"])
def test_scorer_matches_the_reference_on_the_shipped_sets(stem):
    probs = PD.shipped(PD.SHIPPED[stem])
    sub = slice(0, 128)
    w = probs.waypoints[sub]
    for x in (probs.x[sub], _near_misses(type("S", (), {"x": probs.x[sub]}), np.random.default_rng(1), 0.05)):
        _compare(J.fit(x, w, jacobian=True), P.fit(x, w, jacobian=True), w)
    truth = J.fit(probs.x[sub], w)
    assert truth.fit.max() <= 1e-12  # the truth's own waypoints, noise-free: round-off


def test_one_design_and_broadcast_shapes():
    probs = PD.generate(n_problems=4, n_waypoints=6, seed=3)
    one = J.fit(probs.x[0], probs.waypoints[0], jacobian=True)
    assert one.fit.shape == () and one.theta.shape == (6,) and one.jacobian.shape == (6, 3, 12)
    many = J.fit(probs.x[0], probs.waypoints)  # one design against four waypoint sets
    assert many.fit.shape == (4,)
    assert many.fit[0] == pytest.approx(float(one.fit), abs=1e-15)
    with pytest.raises(ValueError, match="designs must be"):
        J.fit(probs.x[:, :11], probs.waypoints)
    with pytest.raises(ValueError, match="rho = 0"):
        J.fit(probs.x[0], np.ones((6, 3)))
    with pytest.raises(ValueError, match="no compiled path kernel"):
        J.fit(probs.x[0], probs.waypoints[0], family_name="bricard-line")


@pytest.fixture(scope="module")
def goldberg():
    m = get("goldberg5r")
    rng = np.random.default_rng(5)
    problems = [random_problem(m, rng, 8, noise_std=0.05) for _ in range(40)]
    x = np.array([p["x"] for p in problems]) + rng.normal(0.0, 0.02, (40, 13))
    return m, x, np.array([p["wp"] for p in problems])


def test_goldberg_runs_on_the_same_kernel_and_matches_family_path(goldberg):
    """A second family on the one kernel: Goldberg 5R's compiled point (coupler link 3, any q) scored
    against ocon_env.family_path.fit (Gauss-Newton / secant steps, no quartic: the same nearest points)."""
    m, x, w = goldberg
    a = J.fit(x, w, family_name="goldberg5r")
    b = FP.fit(m, x, w)
    assert np.array_equal(a.feasible, b.feasible) and a.feasible.all()
    # family_path stops its steps at 1e-10 rad (its _STEP_TOL): the phases agree to ten times that
    assert np.abs(np.angle(np.exp(1j * (a.theta - b.theta)))).max() <= 1e-9
    # at a nearest point the distance is stationary in theta: 1e-9 rad moves the fit by ~1e-18 relative
    assert np.all(np.abs(a.fit - b.fit) <= 1e-12 * b.fit + 1e-15)
    bad = x.copy()
    bad[0, 1] = bad[0, 0]  # beta = alpha: Bennett A folded, infeasible
    assert not J.fit(bad, w, family_name="goldberg5r").feasible[0]
    assert J.fit(bad, w, family_name="goldberg5r").fit[0] == FP.fit(m, bad[:1], w[:1]).fit[0]


def test_goldberg_jacobian_matches_central_differences(goldberg):
    """The analytic columns against central differences of the residual at the kernel's phases (held fixed):
    h = 1e-6 leaves a truncation error of h^2 |r'''| ~ 1e-11 and a round-off of eps |r| / h ~ 1e-9 of the
    largest residual coordinate, so 1e-7 of the largest entry bounds both."""
    m, x, w = goldberg
    x, w = x[:8], w[:8]
    fit = J.fit(x, w, family_name="goldberg5r", jacobian=True)
    h = 1e-6
    for i in range(len(x)):
        jac = np.empty((8, 3, 13))
        for c in range(13):
            e = np.zeros(13)
            e[c] = h
            rp = FP.trace(m, x[i] + e, fit.theta[i]) - w[i]
            rm = FP.trace(m, x[i] - e, fit.theta[i]) - w[i]
            jac[..., c] = (rp - rm) / (2 * h)
        assert np.abs(fit.jacobian[i] - jac).max() <= 1e-7 * np.abs(jac).max()
        vt = (FP.trace(m, x[i], fit.theta[i] + h) - FP.trace(m, x[i], fit.theta[i] - h)) / (2 * h)
        assert np.abs(fit.jacobian_theta[i] - vt).max() <= 1e-7 * np.abs(vt).max()


def test_the_compiled_solve_uses_the_engines_status_values():
    names = ("RUNNING", "FIT_STOP", "XTOL", "FTOL", "STALLED", "MAX_NFEV", "NOT_FINITE", "ENOUGH_SOLVED", "FIT_STALLS")
    assert [getattr(JL, name) for name in names] == [int(getattr(E.Status, name)) for name in names]
    assert (JL.FOLD, JL.FOLD_LOSS, JL.LAM_MAX) == (PC.FOLD, PC.FOLD_LOSS, E._LAM_MAX)


@pytest.fixture(scope="module")
def starts():
    """24 problems (N = 6), 3 starts each at 5 % of each range from the truth."""
    probs = PD.generate(n_problems=24, n_waypoints=6, seed=8)
    rng = np.random.default_rng(2)
    x0 = probs.x[:, None] + rng.normal(0.0, 0.05, (24, 3, 12))
    x0[..., 0] = np.clip(x0[..., 0], 0.05, 0.95)
    return probs.waypoints, x0


@pytest.mark.parametrize("options", [{}, {"stop_after": 1}, {"frame": "base"}])
def test_compiled_lm_solves_what_the_engine_solves(starts, options):
    """Same problems solved at 1e-9 (the iterates differ by round-off, so row by row the paths may part),
    and each solved design is a solution on the numpy scorer too."""
    w, x0 = starts
    if options.get("frame") == "base":
        probs = PD.generate(n_problems=24, n_waypoints=6, seed=8)
        w = P.base_positions(probs.x, probs.theta)
    a = L.lm_batch(w, x0, max_nfev=300, compiled=True, **options)
    b = L.lm_batch(w, x0, max_nfev=300, compiled=False, **options)
    solved_a, solved_b = a.best_fit <= 1e-9, b.best_fit <= 1e-9
    assert solved_b.sum() >= len(w) // 2  # the comparison is not about an empty set
    assert abs(int(solved_a.sum()) - int(solved_b.sum())) <= 1
    frame = options.get("frame", "world")
    rescored = P.fit(a.best_x, w, "free", frame).fit
    assert np.all(rescored[solved_a] <= 1e-9)
    assert np.all(a.nfev <= 300) and np.all((a.status > 0) & (a.status < len(E.Status)))
    if "stop_after" in options:
        assert np.all(a.status[solved_a] != E.Status.RUNNING)


def test_fit_stalls_is_compiled_and_other_rules_keep_the_engine(starts, monkeypatch):
    w, x0 = starts
    stall = functools.partial(E.FitStalls, window=5, factor=1e6)  # marks at 5 iterations, stops at 10
    res = L.lm_batch(w[:4], x0[:4], max_nfev=300, compiled=True, stop_rules=(stall,))
    ref = L.lm_batch(w[:4], x0[:4], max_nfev=300, compiled=False, stop_rules=(stall,))
    assert np.all(res.nit <= 10) and np.all(ref.nit <= 10)
    assert np.sum(res.status == E.Status.FIT_STALLS) > 0

    def refuse(*args, **kwargs):
        raise AssertionError("the compiled solve ran")

    monkeypatch.setattr(J, "lm_solve", refuse)
    L.lm_batch(w[:2], x0[:2], max_nfev=20, stop_rules=(lambda fit: lambda state, idx: None,))  # unknown rule
    L.lm_batch(w[:2], x0[:2], max_nfev=20, damping="trust")
    monkeypatch.setenv("OCON_JIT", "0")
    L.lm_batch(w[:2], x0[:2], max_nfev=20)


def test_everything_imports_and_runs_without_numba(tmp_path):
    """numba hidden: ocon_env.jit imports, enabled() is False with a one-line note, lm_batch runs on numpy."""
    code = (
        "import sys; sys.modules['numba'] = None\n"
        "import numpy as np\n"
        "from ocon_env import jit, path_data as PD\n"
        "from agents import path_local as L\n"
        "assert not jit.AVAILABLE and not jit.enabled()\n"
        "p = PD.generate(n_problems=1, n_waypoints=6, seed=1)\n"
        "r = L.lm_batch(p.waypoints, p.x + 0.01, max_nfev=50)\n"
        "assert r.best_fit[0] < 1e-6\n"
    )
    env = dict(os.environ, OCON_JIT="1")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=300)
    assert out.returncode == 0, out.stderr
    assert out.stderr.count("numba is not installed") == 1


def test_the_kernel_cache_is_dropped_when_a_source_changes(tmp_path, monkeypatch):
    """numba keys a cached kernel by its own file only; ocon_env.jit.cache drops the package's cached
    kernels when any file they read changes (a callee in another file, an imported constant)."""
    from ocon_env.jit import cache

    src = tmp_path / "kernel.py"
    src.write_text("A = 1\n")
    monkeypatch.setattr(cache, "_SOURCES", (src,))
    monkeypatch.setattr(cache, "_HERE", tmp_path)
    (tmp_path / "__pycache__").mkdir()
    cached = tmp_path / "__pycache__" / "kernel.f-1.py311.nbi"
    cached.write_text("")
    assert cache.check() and not cached.exists()  # no stamp yet: dropped, stamped
    cached.write_text("")
    assert not cache.check() and cached.exists()  # unchanged sources: kept
    src.write_text("A = 2\n")
    assert cache.check() and not cached.exists()  # a changed source: dropped
