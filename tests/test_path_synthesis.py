"""agents.synthesize_path: the Gate-1-safe LM, lm_batch, the search methods, the result, the CLI from a user's CSV
to a design file."""

from __future__ import annotations

import numpy as np
import pytest

import agents
from agents import path_coordinates as C
from agents import path_local as L
from agents import path_synthesis as S
from ocon_cli.main import main as ocon
from ocon_env import design_file, path_data
from ocon_env import path as P


@pytest.fixture(scope="module")
def problems():
    return path_data.generate(n_problems=6, n_waypoints=6, seed=3)


def test_gate1_safe_coordinates_never_leave_gate1():
    """Every coordinate vector maps to a feasible design (the LM cannot stall at an infeasibility wall)."""
    gen = np.random.default_rng(0)
    for _ in range(2000):
        z = gen.normal(0.0, 3.0, 12)
        z[0] = gen.uniform(-16.0, 16.0)  # a12 from 1e-7 to 1 - 1e-7, clipped to [1e-6, 1 - 1e-6]
        x, _ = C.design_vector_and_jacobian(z, int(gen.integers(2)))
        P.Design.from_vector(x)  # raises ValueError on a Gate-1 failure


def test_prior_decodes_inside_the_lm_coordinates():
    """The path prior's decode (torch, ocon_net) and the LM's coordinates (numpy, agents.path_coordinates) share
    one map, sin alpha12 = c(a12) sin v: the same alpha12 where both margins agree to round-off, the prior's c
    never above the LM's (its trained margin, 1e-6, is wider), so every hypothesis maps into LM coordinates and
    back unchanged."""
    torch = pytest.importorskip("torch")
    from ocon_net import path_prior as NP

    gen = np.random.default_rng(3)
    raw = gen.normal(0.0, 1.0, (50, 8, 16))
    raw[..., 0] = gen.uniform(-8.0, 8.0, (50, 8))  # a12 inside the decode's clamp [1e-4, 1 - 1e-4]
    parts = NP.decode(torch.from_numpy(raw))
    a12 = parts["a12"].numpy()
    assert np.all(NP.gate1_factor(parts["a12"]).numpy() <= C.gate1_factor(a12))
    z = np.zeros((50, 8, 12))
    z[..., 0], z[..., 1] = raw[..., 0], np.arctan2(raw[..., 1], raw[..., 2])
    x = C.design_vectors(z, np.arange(8) % 2)
    np.testing.assert_allclose(a12, x[..., 0], rtol=1e-14)
    # the two margins differ by 1e-6 relative in sin alpha12: at most sqrt(2e-6) rad at the fold
    assert np.max(np.abs(parts["alpha12"].numpy() - x[..., 1])) < 2e-3
    xp = np.concatenate([np.stack([a12, parts["alpha12"].numpy()], -1), np.zeros((50, 8, 10))], -1)
    zc, branch = C.coordinates(xp)
    back = C.design_vectors(zc, branch)
    np.testing.assert_allclose(np.sin(back[..., 1]), np.sin(xp[..., 1]), atol=1e-12)
    np.testing.assert_allclose(np.cos(back[..., 1]), np.cos(xp[..., 1]), atol=1e-9)


def test_coordinates_round_trip_and_jacobian():
    gen = np.random.default_rng(1)
    for _ in range(200):
        a12 = gen.uniform(0.02, 0.98)
        c = min(1.0, a12 / (1 - a12))
        alpha = np.arcsin(gen.uniform(-c, c) * 0.999)
        alpha = alpha if gen.random() < 0.5 else np.pi - alpha
        x = np.r_[a12, alpha, gen.normal(size=10)]
        z, branch = C.coordinates(x)
        back, dxdz = C.design_vector_and_jacobian(z, branch)
        # a12 through log/exp, alpha12 through asin/sin: a few ulps each, amplified by 1/cos near the fold
        np.testing.assert_allclose(back[0], x[0], rtol=1e-12)
        np.testing.assert_allclose(np.sin(back[1]), np.sin(x[1]), atol=1e-9)
        np.testing.assert_allclose(np.cos(back[1]), np.cos(x[1]), atol=1e-9)
        h = 1e-7
        for k in (0, 1):
            e = np.zeros(12)
            e[k] = h
            fd = (
                C.design_vector_and_jacobian(z + e, branch)[0][:2] - C.design_vector_and_jacobian(z - e, branch)[0][:2]
            ) / (2 * h)
            # central differences: O(h^2) truncation plus 1e-16 / h rounding, relative to the derivative's size
            np.testing.assert_allclose(dxdz[:2, k], fd, rtol=1e-5, atol=1e-8)


def test_variable_projection_gradient_is_exact(problems):
    """J^T r of the projected Jacobian is the exact gradient of 0.5 |r|^2 (the phases at their nearest points)."""
    w, x = problems.waypoints[0], problems.x[0] + 0.02
    z0, branch = C.coordinates(x)
    obj = L._Objective(w, "free", "world", None, z0, branch, np.arange(12))
    g = obj.jacobian(z0).T @ obj.residuals(z0)
    h, fd = 1e-6, np.zeros(12)
    for k in range(12):
        e = np.zeros(12)
        e[k] = h
        fd[k] = (0.5 * np.sum(obj.residuals(z0 + e) ** 2) - 0.5 * np.sum(obj.residuals(z0 - e) ** 2)) / (2 * h)
    # central differences of a smooth function: truncation ~h^2 |f'''|, rounding ~1e-16 |f| / h
    np.testing.assert_allclose(g, fd, rtol=1e-5, atol=1e-9 * np.abs(g).max())


def test_lm_from_near_the_truth_solves(problems):
    """LM from the truth moved by 1 % of each variable's scale reaches round-off on most problems
    (DESIGN.md section 8 measured 87 % at 2 %); counted, not assumed: at least 5 of the 6 here."""
    solved = 0
    for i in range(len(problems)):
        r = agents.synthesize_path(problems.waypoints[i], "lm", x0=problems.x[i] + 0.01)
        assert r.nfev <= 2000
        solved += r.success
    assert solved >= 5


def test_multistart_solves_the_example_points_and_counts_evaluations():
    pts = design_file.read("examples/example_design.json").waypoints
    r = agents.synthesize_path(pts, rng=0, starts=40)
    assert r.success
    assert r.fit <= S.SUCCESS_FIT
    assert r.design is r.solutions[0].design
    np.testing.assert_allclose(P.fit(r.design, pts).fit, r.fit, rtol=1e-6, atol=1e-15)
    capped = agents.synthesize_path(pts, rng=0, starts=40, budget=50)
    assert capped.nfev <= 50


def test_bad_inputs_are_clear_errors():
    pts = np.random.default_rng(0).normal(size=(6, 3))
    with pytest.raises(ValueError, match="unknown path method"):
        agents.synthesize_path(pts, "nope")
    with pytest.raises(ValueError, match=r"\(N, 3\)"):
        agents.synthesize_path(pts[:, :2])
    with pytest.raises(ValueError, match="at least 3 waypoints"):
        agents.synthesize_path(pts[:2])
    with pytest.raises(ValueError, match="give x0"):
        agents.synthesize_path(pts, "lm")
    with pytest.raises(ValueError, match="n_solutions"):
        agents.synthesize_path(pts, n_solutions=0)
    with pytest.raises(ValueError, match="unknown option"):
        agents.synthesize_path(pts, bogus=1)
    local_and_search = ["lm", "multistart_lm", "de", "cma", "dual_annealing", "lm_batch"]
    assert [m for m in agents.path_methods() if m in local_and_search] == local_and_search


def test_designer_session_csv_to_design_file_to_views(tmp_path, capsys):
    """The README's session: points in a CSV in the user's units -> synthesize-path -> show -> export."""
    out = tmp_path / "d.json"
    args = ["synthesize-path", "--waypoints", "examples/points.csv", "--units", "mm", "--starts", "40"]
    assert ocon([*args, "--out", str(out)]) == 0
    assert "solved" in capsys.readouterr().out
    contents = design_file.read(out)
    assert contents.task == "path"
    assert contents.units == "mm"
    assert contents.fit <= S.SUCCESS_FIT
    assert ocon(["show", str(out), "--out", str(tmp_path / "d.png")]) == 0
    assert ocon(["export", str(out), "--mjcf", str(tmp_path / "d.xml")]) == 0


def test_auto_runs_each_stage_only_while_unsolved(monkeypatch, capsys):
    """`--method auto`: oconnet+lm, then atlas+lm, then multistart_lm seeded with the best design so far,
    each only while fewer than --solutions designs are solved, and multistart_lm only when the best design's
    fit still fell under LM; the best result wins. The stages are stand-ins (no atlas is built here): what is
    checked is the order, the stopping and the seeding."""
    from types import SimpleNamespace

    from agents import cli, path_auto

    def fake(fits, stalled=()):
        def synthesize_path(pts, method, **kw):
            calls.append((method, kw.get("x0")))
            fit = fits[method]
            sol = SimpleNamespace(fit=fit, design=f"design of {method}")
            extras = {"stalled": method in stalled}
            return SimpleNamespace(solutions=[sol], fit=fit, design=sol.design, message="m", nfev=1, wall_time=0.0,
                                   method=method, extras=extras)  # fmt: skip

        return synthesize_path

    kw = dict(timing="free", frame="world", n_solutions=1, rng=0, budget=None)
    monkeypatch.setattr(path_auto, "_announce_atlas", lambda size, report: None)
    for fits, stalled, stages in (
        ({"oconnet+lm": 1e-15, "atlas+lm": 1e-15, "multistart_lm": 1e-15}, (), ["oconnet+lm"]),
        ({"oconnet+lm": 1e-3, "atlas+lm": 1e-15, "multistart_lm": 1e-15}, (), ["oconnet+lm", "atlas+lm"]),
        (
            {"oconnet+lm": 1e-3, "atlas+lm": 1e-4, "multistart_lm": 1e-2},
            (),
            ["oconnet+lm", "atlas+lm", "multistart_lm"],
        ),
        (
            {"oconnet+lm": 1e-3, "atlas+lm": 1e-4, "multistart_lm": 1e-2},
            ("oconnet+lm",),
            ["oconnet+lm", "atlas+lm", "multistart_lm"],
        ),
        ({"oconnet+lm": 1e-3, "atlas+lm": 1e-4, "multistart_lm": 1e-15}, ("atlas+lm",), ["oconnet+lm", "atlas+lm"]),
    ):  # the last: the best design's fit no longer fell, so no multistart_lm from it
        calls = []
        monkeypatch.setattr(path_auto, "synthesize_path", fake(fits, stalled))
        res = cli._auto_path(np.random.default_rng(0).normal(size=(6, 3)), kw, {"starts": 5, "progress": False})
        assert [m for m, _ in calls] == stages
        assert res.fit == min(fits[m] for m in stages)  # multistart's worse 1e-2 does not replace atlas+lm's
        if len(stages) == 3:
            assert calls[-1] == ("multistart_lm", "design of atlas+lm")  # seeded with the best design so far
    out = capsys.readouterr().out
    assert "atlas+lm" in out
    assert out.count("no longer falls under LM") == 1
    assert out.count("trying the path atlas") == 4
    assert "note:" not in out  # generic points: their canonical frame is fixed


def test_auto_says_why_on_collinear_points(monkeypatch):
    """Collinear points: a one-line note on the canonical frame first, each LM stage ends once its fit no
    longer falls (the stall rule of agents.path_auto), not after thousands of evaluations, and the pipeline
    stops there, saying so, instead of running multistart_lm from that design."""
    from agents import path_auto
    from agents.path_prior import path_prior_available

    if not path_prior_available():
        pytest.fail("the shipped path prior must load")
    lines = []
    monkeypatch.setattr(path_auto, "_announce_atlas", lambda size, report: None)
    stages = []

    def only_the_prior(w, method, **kw):  # the atlas is not built here
        stages.append((method, kw.get("stall")))
        return agents.synthesize_path(w, "oconnet+lm", **{k: v for k, v in kw.items() if k != "size"})

    monkeypatch.setattr(path_auto, "synthesize_path", only_the_prior)
    pts = np.c_[np.linspace(0.0, 5.0, 6), np.zeros(6), np.zeros(6)]
    res = path_auto.synthesize_path_auto(pts, report=lines.append)
    assert lines[0].startswith("note: the waypoints are collinear")
    assert stages[0] == ("oconnet+lm", path_auto.STALL)
    # the stall rule at least halves the evaluations of the same call without it (measured here: 4,367 against
    # 10,164 to reach 6.7e-7 since the ranked passes; 8,088 against < 4,000 before them)
    unstalled = agents.synthesize_path(pts, "oconnet+lm")
    assert res.nfev < 0.5 * unstalled.nfev
    assert res.extras["stalled"]
    assert [m for m, _ in stages] == ["oconnet+lm", "atlas+lm"]  # no multistart_lm
    assert any("no longer falls under LM" in line for line in lines)


def test_points_files(tmp_path, capsys):
    from agents.cli import read_points

    pts = np.arange(12.0).reshape(4, 3)
    (tmp_path / "a.txt").write_text("# comment\n" + "\n".join(" ".join(map(str, p)) for p in pts))
    np.save(tmp_path / "a.npy", pts)
    np.testing.assert_array_equal(read_points(tmp_path / "a.txt"), pts)
    np.testing.assert_array_equal(read_points(tmp_path / "a.npy"), pts)
    (tmp_path / "bad.csv").write_text("x,y\n1,2\n")
    with pytest.raises(ValueError, match=r"\(N, 3\)"):
        read_points(tmp_path / "bad.csv")
    assert ocon(["synthesize-path", "--waypoints", str(tmp_path / "bad.csv")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1


def test_path_methods_live_in_the_shared_registry():
    from agents.registry import PATH_PREFIX, REGISTRY

    names = agents.methods(task="path")
    assert [n.removeprefix(PATH_PREFIX) for n in names] == agents.path_methods()
    assert all(REGISTRY[n].tasks == ("path",) for n in names)
    assert not set(names) & set(agents.methods())  # synthesize() (the paper's task) does not list them
    with pytest.raises(ValueError, match="unknown method 'path:lm'"):
        agents.synthesize(np.zeros((3, 7)), "path:lm", c99=41.0)


def test_de_counts_its_budget_and_polishes(problems):
    """DE is a baseline here (measured: fits ~1e-2 on generated N = 6 problems even at 290k evaluations):
    check the mechanics, the evaluation count inside the budget, and a valid, scored design."""
    w = problems.waypoints[0]
    r = agents.synthesize_path(w, "de", rng=0, budget=6000, popsize=5)
    assert r.nfev <= 6000
    assert r.extras["starts"] == 1
    assert np.isfinite(r.fit)
    np.testing.assert_allclose(P.fit(r.design, w).fit, r.fit, rtol=0, atol=0)  # scored as returned


# -- lm_batch, refine and the search methods (issue 11, step 2) ------------------------------------------


def _scaled_condition(w, x) -> tuple[float, float]:
    """(smallest, largest) singular value of the column-scaled projected Jacobian at design x."""
    z, branch = C.coordinates(x)
    jac = L._Objective(w, "free", "world", None, z, branch, np.arange(12)).jacobian(z)
    sv = np.linalg.svd(jac / np.linalg.norm(jac, axis=0), compute_uv=False)
    return float(sv[-1]), float(sv[0])


def test_lm_batch_agrees_with_lm_from_the_same_start(problems):
    """Four problems in one lm_batch call against four scipy lm runs from the same starts (truth + 0.01):
    both reach round-off, and their curves coincide.

    Tolerance: two designs that both fit the waypoints to f_a, f_b (relative) near one isolated root
    differ, to first order, by at most |r_a - r_b| / s_min in the column-scaled coordinates, and their
    curves by about s_max times that; |r_a - r_b| <= (f_a + f_b) sqrt(N) rho. So the curve distance is
    bounded by (f_a + f_b) sqrt(N) rho s_max / s_min (x 10 for the first-order estimate); measured
    here 1e-14 to 1e-13 rho against bounds of 1e-11 to 1e-8 rho, all far inside the section-8
    same-solution test (1e-6 rho)."""
    idx = [0, 1, 3, 4]
    w, x0 = problems.waypoints[idx], problems.x[idx] + 0.01
    res = L.lm_batch(w, x0[:, None])
    assert res.x.shape == (4, 1, 12)
    assert res.fit.shape == (4, 1)
    for j, i in enumerate(idx):
        x, nfev = L.lm_one(w[j], x0[j], "free", "world", None, 2000)
        a, b = S.make_solution(x, w[j]), S.make_solution(res.x[j, 0], w[j])
        assert a.fit <= S.SUCCESS_FIT, i
        assert b.fit <= S.SUCCESS_FIT, i
        rho = float(P.waypoint_radius(w[j]))
        s_min, s_max = _scaled_condition(w[j], x)
        bound = 10.0 * (a.fit + b.fit) * np.sqrt(len(w[j])) * rho * s_max / s_min
        assert S.curve_distance(a.design, b.design) <= min(bound, S.SAME_CURVE * rho), i
        np.testing.assert_allclose(res.fit[j, 0], b.fit, rtol=1e-6, atol=1e-14)  # its own fit, as scored


def test_lm_batch_front_door_batched_and_per_problem_starts(problems):
    idx = [0, 1, 3]  # problem 2 needs ~1,300 evaluations from this start (badly conditioned), lm too
    w, x = problems.waypoints[idx], problems.x[idx]
    rs = agents.synthesize_path(w, "lm_batch", x0=x + 0.01)
    assert len(rs) == 3
    assert all(r.success for r in rs)
    assert all(r.extras["batch"] == 3 for r in rs)
    gen = np.random.default_rng(0)
    from agents.path_search import random_start

    starts = np.stack([[x[i] + 0.01, random_start(w[i], gen)] for i in range(3)])  # (3, 2, 12)
    res = L.lm_batch(w, starts, max_nfev=300)
    assert res.x.shape == (3, 2, 12)
    np.testing.assert_array_equal(res.best_fit, res.fit.min(axis=1))
    assert np.all(res.best_fit <= S.SUCCESS_FIT)
    assert np.all(res.nfev <= 300)
    capped = agents.synthesize_path(w[0], "lm_batch", x0=starts[0], budget=7)
    assert capped.nfev <= 7
    with pytest.raises(ValueError, match="give x0"):
        agents.synthesize_path(w[0], "lm_batch")


def test_lm_batch_crosses_the_artificial_fold_at_right_angle_twists():
    """For a12 > a23 every alpha12 is feasible but each branch of the coordinates folds at +-pi/2: a start
    on the principal arc whose solution lies past the fold (alpha12 = 1.75) must cross to the twin arc and
    solve; rows with a12 < a23 (a real Gate-1 gap at the fold) never switch branch."""
    x_true = np.array([0.7, 1.75, 0.2, 0.3, -0.4, 0.5, 0.1, -0.2, 0.3, 0.0, 0.1, -0.1])
    theta = np.linspace(0.3, 5.9, 6)
    w = P.Design.from_vector(x_true).trace(theta)
    start = x_true.copy()
    start[1] = 1.40  # principal arc, 0.35 rad short of the truth, on the other side of the fold
    z, branch = L.coordinates(start)
    assert int(branch) == 0
    res = L.lm_batch(w, start[None], max_nfev=400)
    assert res.fit[0, 0] <= S.SUCCESS_FIT  # crossed: the principal arc alone stops at alpha12 <= pi/2
    assert np.cos(res.x[0, 0, 1]) < 0.0  # ended on the twin arc
    low = start.copy()
    low[0] = 0.45  # a12 < a23: |sin alpha12| <= a12 / a23 < 1 splits the arcs, no crossing exists
    res_low = L.lm_batch(w, low[None], max_nfev=400)
    assert np.cos(res_low.x[0, 0, 1]) > 0.0


def test_lm_batch_stop_after_stops_a_solved_problems_other_rows(problems):
    """stop_after=1: once a row of a problem is solved its other rows stop (status 7) with fewer
    evaluations than they would have used; the solved row ends at the same solution as without the option."""
    w, x = problems.waypoints[0], problems.x[0]
    gen = np.random.default_rng(1)
    from agents.path_search import random_start

    starts = np.stack([x + 0.01, *[random_start(w, gen) for _ in range(3)]])
    free = L.lm_batch(w, starts, max_nfev=600)
    stop = L.lm_batch(w, starts, max_nfev=600, stop_after=1)
    assert stop.fit[0, 0] <= S.SUCCESS_FIT
    # the solved row ends at the same solution (section 8's curve test; not bit for bit: alone in a call it
    # goes through the scorer's one-design path, whose rounding differs)
    same = S.curve_distance(P.Design.from_vector(stop.x[0, 0]), P.Design.from_vector(free.x[0, 0]))
    assert same <= S.SAME_CURVE * float(P.waypoint_radius(w))
    others = stop.status[0, 1:]
    assert np.all((others == 7) | (stop.fit[0, 1:] <= S.SUCCESS_FIT))
    assert stop.nfev.sum() < free.nfev.sum()
    assert L.LMBatch.STATUS[7].startswith("stopped")


def test_refine_returns_distinct_solutions_best_first(problems):
    w, x = problems.waypoints[0], problems.x[0]
    starts = np.stack([x + 0.01, x + 0.01, x - 0.01])  # one basin: one distinct solution
    for batched in (True, False):
        sols, nfev = L.refine(w, starts, batched=batched)
        assert len(sols) == 1
        assert sols[0].fit <= S.SUCCESS_FIT
        assert 3 <= nfev <= 3 * 2000
    sols, _ = L.refine(w, np.stack([x + 0.01, x + 0.4]), max_nfev=50)
    assert [s.fit for s in sols] == sorted(s.fit for s in sols)


class _CountingFit:
    """ocon_env.path.fit wrapped: counts every design scored from an array (the solvers' evaluations;
    the result's own fits and the curve test score Design objects and are not counted)."""

    def __init__(self, fit):
        self.fit, self.designs = fit, 0

    def __call__(self, designs, *args, **kwargs):
        if isinstance(designs, np.ndarray):
            self.designs += int(np.prod(designs.shape[:-1]))
        return self.fit(designs, *args, **kwargs)


SEARCH = {
    "de": dict(popsize=5),
    "cma": {},
    "dual_annealing": {},
    "multistart_lm": dict(starts=1000),
}


@pytest.mark.parametrize("name", [*SEARCH, "lm", "lm_batch"])
def test_budget_is_counted_exactly(problems, monkeypatch, name):
    from agents.registry import PATH_PREFIX, get_method

    counter = _CountingFit(P.fit)
    monkeypatch.setattr(P, "fit", counter)
    w = problems.waypoints[1]
    budget = 300 if name in ("lm", "lm_batch") else 1500
    x0 = None if name in SEARCH else np.stack([problems.x[1] + 0.3, problems.x[1] - 0.3])
    out = get_method(PATH_PREFIX + name, task="path").solve(
        w, timing="free", frame="world", delta=None, rng=0, budget=budget, x0=x0, **SEARCH.get(name, {})
    )
    assert out.nfev == counter.designs
    assert out.nfev <= budget


@pytest.mark.parametrize("name", list(SEARCH))
def test_search_is_reproducible_from_its_rng(problems, name):
    """Same rng, same search: the same draws and evaluation count, the same design to 1e-9. Not to the
    bit: numpy's SIMD reductions may round differently with a buffer's alignment, and 600 evaluations of
    a search that has not converged amplify a last-bit difference (measured once on an AMD EPYC: 1.3e-13
    relative); another seed moves the design by O(1), which the last line checks."""
    w = problems.waypoints[2]
    a, b = (agents.synthesize_path(w, name, rng=7, budget=600, **SEARCH[name]) for _ in range(2))
    np.testing.assert_allclose(a.design.to_vector(), b.design.to_vector(), rtol=1e-9, atol=1e-9)
    assert a.nfev == b.nfev
    other = agents.synthesize_path(w, name, rng=8, budget=600, **SEARCH[name])
    assert np.abs(other.design.to_vector() - a.design.to_vector()).max() > 1e-6


def test_search_methods_from_a_near_start(problems):
    """cma and dual annealing started at the truth + 0.01 (a start plain lm solves): both end solved,
    through their LM polish; they say so."""
    w, x0 = problems.waypoints[0], problems.x[0] + 0.01
    r = agents.synthesize_path(w, "cma", rng=0, x0=x0, sigma0=0.005, budget=3000)
    assert r.success, r.message
    assert r.extras["polished"]
    assert "polished by lm" in r.message
    r = agents.synthesize_path(w, "dual_annealing", rng=0, x0=x0, budget=1500)
    assert r.success, r.message
    assert r.extras["polished"]


def test_cma_writes_no_files_and_keeps_numpy_global_state(problems, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    state = np.random.get_state()
    agents.synthesize_path(problems.waypoints[0], "cma", rng=0, budget=600)
    assert list(tmp_path.iterdir()) == []  # pycma's outcmaes/ stays off (verb_log=0)
    after = np.random.get_state()
    assert after[0] == state[0]
    assert after[2:] == state[2:]
    np.testing.assert_array_equal(after[1], state[1])
