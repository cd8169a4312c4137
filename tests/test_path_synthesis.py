"""agents.synthesize_path: the Gate-1-safe LM, multistart, the result, the CLI from a user's CSV to a design file."""

from __future__ import annotations

import numpy as np
import pytest

import agents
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
        x, _ = S._design_vector(z, int(gen.integers(2)))
        P.Design.from_vector(x)  # raises ValueError on a Gate-1 failure


def test_coordinates_round_trip_and_jacobian():
    gen = np.random.default_rng(1)
    for _ in range(200):
        a12 = gen.uniform(0.02, 0.98)
        c = min(1.0, a12 / (1 - a12))
        alpha = np.arcsin(gen.uniform(-c, c) * 0.999)
        alpha = alpha if gen.random() < 0.5 else np.pi - alpha
        x = np.r_[a12, alpha, gen.normal(size=10)]
        z, branch = S._coordinates(x)
        back, dxdz = S._design_vector(z, branch)
        # a12 through log/exp, alpha12 through asin/sin: a few ulps each, amplified by 1/cos near the fold
        np.testing.assert_allclose(back[0], x[0], rtol=1e-12)
        np.testing.assert_allclose(np.sin(back[1]), np.sin(x[1]), atol=1e-9)
        np.testing.assert_allclose(np.cos(back[1]), np.cos(x[1]), atol=1e-9)
        h = 1e-7
        for k in (0, 1):
            e = np.zeros(12)
            e[k] = h
            fd = (S._design_vector(z + e, branch)[0][:2] - S._design_vector(z - e, branch)[0][:2]) / (2 * h)
            # central differences: O(h^2) truncation plus 1e-16 / h rounding, relative to the derivative's size
            np.testing.assert_allclose(dxdz[:2, k], fd, rtol=1e-5, atol=1e-8)


def test_variable_projection_gradient_is_exact(problems):
    """J^T r of the projected Jacobian is the exact gradient of 0.5 |r|^2 (the phases at their nearest points)."""
    w, x = problems.waypoints[0], problems.x[0] + 0.02
    z0, branch = S._coordinates(x)
    obj = S._Objective(w, "free", "world", None, z0, branch, np.arange(12))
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
    assert agents.path_methods() == ["lm", "multistart_lm", "de"]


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
