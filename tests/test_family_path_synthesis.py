"""Family path synthesis (issue 20 item 7, issue 21 item 6): agents.synthesize_path(..., mechanism=NAME), any
link as the ground (ocon_env.placed.reground), Bricard's closure LM."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import agents
from agents import family_path_lm as L
from agents import family_path_synthesis as F
from ocon_cli.main import main as ocon
from ocon_env import design_file, mechanisms
from ocon_env import family_path as FP
from ocon_env.family_path_env import random_problem
from ocon_env.placed import PlacedLinkage, reground
from tests.dh_oracle import textbook_frames

G = "goldberg5r"
SMALL = dict(atlas_size=2048, starts=32)  # a small atlas (1 s to build) that solves the problems drawn here
# a fit is relative to the waypoints' RMS radius: a design LM converged on lies within a few 1e-16 of them
# (every residual a sum of a few O(1) float64 products), so 1e-9 (SUCCESS_FIT) leaves six orders of margin
TOL = 1e-9


def _problem(seed: int, n: int = 8, link: int | None = None) -> dict:
    return random_problem(G, np.random.default_rng(seed), n, link=link)


def _textbook_errors(doc: dict) -> tuple[float, float]:
    """(loop residual relative to the largest length, largest waypoint distance relative to rho) of a design
    file by a plain D-H product of its rows, base and joints (nothing of ocon)."""
    rows = np.asarray(doc["design"]["dh"], float)
    base = np.eye(4)
    base[:3, :3] = doc["design"]["base"]["rotation"]
    base[:3, 3] = doc["design"]["base"]["translation"]
    link = doc["design"]["coupler"]["link"]
    point = np.r_[doc["design"]["coupler"]["point"], 1.0]
    w = np.asarray(doc["waypoints"], float)
    rho = math.sqrt(float(np.mean(np.sum((w - w.mean(0)) ** 2, -1))))
    size = np.abs(rows[:, [0, 2]]).max()
    loop, dist = 0.0, 0.0
    for joints, wi in zip(np.asarray(doc["joints"], float), w, strict=True):
        f = textbook_frames(joints, rows, base)
        loop = max(loop, float(np.abs(np.linalg.inv(base) @ f[-1] - np.eye(4)).max()) / size)
        dist = max(dist, float(np.linalg.norm((f[link] @ point)[:3] - wi)) / rho)
    return loop, dist


def test_generated_n8_problem_solved_and_its_design_file_checks_by_a_plain_dh_product(tmp_path):
    pr = _problem(1)
    res = agents.synthesize_path(pr["wp"], "atlas+lm", mechanism=G, rng=0, **SMALL)
    assert res.success and res.fit <= TOL
    assert isinstance(res.design, PlacedLinkage) and res.design.mechanism == G and res.design.link == 3
    assert isinstance(res, agents.PathResult) and "beta=" in repr(res)
    # the family's scorer on the flat design agrees, and so do the stored angles
    d = res.design
    x = np.r_[d.shape, math.log(d.scale), d.point, FP.P.rotation_vector(d.rotation), d.translation]
    assert float(FP.fit(G, x, pr["wp"]).fit) <= TOL
    rho = float(FP.P.waypoint_radius(pr["wp"]))
    assert np.abs(d.trace(res.theta) - pr["wp"]).max() / rho <= 1e-8  # max <= sqrt(N) x RMS (fit <= 1e-9)
    out = design_file.write(tmp_path / "g.json", design_file.DesignFile(
        design=d, waypoints=pr["wp"], theta=res.theta, fit=res.fit, method=res.method))  # fmt: skip
    doc = json.loads(out.read_text())
    assert doc["version"] == 2 and doc["mechanism"] == G
    loop, dist = _textbook_errors(doc)
    assert loop <= 1e-12  # the closed form closes the loop to ~1e-15 (DESIGN.md section 11: 3e-14 worst)
    assert dist <= 1e-8  # the fit above, as the largest single distance (sqrt(8) x 1e-9 < 1e-8)


def test_point_on_another_link_and_multistart_lm():
    """Link 2 (between axes 2 and 3: a spatial curve; links 1 and 4 turn about a ground axis, circle arcs)."""
    pr = _problem(0, link=2)
    res = agents.synthesize_path(pr["wp"], "multistart_lm", mechanism=G, rng=0, starts=64, link=2)
    assert res.success and res.design.link == 2
    assert float(FP.fit(G, F._flat(res.design), pr["wp"], link=2).fit) <= TOL


def test_dof_one_gauge_null_direction_alpha_with_the_pose():
    """N = 7 and 8: rank 12 + N of 13 + N unknowns; the null vector moves alpha and the base pose only (the
    curve of a point on link 3 is blind to alpha up to a rigid motion), and holding alpha leaves full rank."""
    for n in (7, 8):
        pr = _problem(10 + n, n)
        out = F.jacobian_rank(G, pr["x"], pr["theta"], pr["wp"])
        assert (out["unknowns"], out["equations"]) == (13 + n, 3 * n)
        assert out["rank"] == 12 + n and out["nullity"] == 1
        null = np.abs(out["null"])
        # a unit vector: its alpha entry is O(0.1 .. 1), its beta, gamma, log s, q and angle entries are the
        # finite-difference noise of the Jacobian (~1e-10), far below 1e-6
        assert null[1] > 0.05
        assert np.all(null[[0, 2, 3, 4, 5, 6]] < 1e-6) and np.all(null[13:] < 1e-6)
        assert L.gauge(F.mechanisms.get(G), 3) == 1
    # a point on link 2 (frames 1, 2 hold Bennett A only): gamma alone is the null direction
    pr = _problem(17, 7, link=2)
    out = F.jacobian_rank(G, pr["x"], pr["theta"], pr["wp"], link=2)
    assert out["nullity"] == 1 and abs(out["null"][2]) > 1.0 - 1e-9  # gamma's column is exactly zero
    assert L.gauge(F.mechanisms.get(G), 2) == 2


def test_cli_end_to_end_writes_a_checked_version_2_file(tmp_path, capsys):
    pr = _problem(1)
    pts = tmp_path / "points.csv"
    pts.write_text("x,y,z\n" + "\n".join(",".join(repr(float(v)) for v in p) for p in pr["wp"]))
    out = tmp_path / "g.json"
    args = ["synthesize-path", "--mechanism", G, "--waypoints", str(pts), "--starts", "32", "--atlas-size", "2048"]
    assert ocon([*args, "--out", str(out), "--units", "mm"]) == 0
    text = capsys.readouterr().out
    assert "solved" in text and "beta" in text and "a12" not in text
    contents = design_file.read(out)  # the project's reader validates joints against the family's closed form
    assert contents.mechanism == G and contents.fit <= TOL and contents.units == "mm"
    loop, dist = _textbook_errors(json.loads(out.read_text()))
    assert loop <= 1e-12 and dist <= 1e-8  # as in the first test


def test_bad_input_is_refused(capsys):
    w = _problem(1)["wp"]
    cases = [
        (dict(method="de"), "unknown path method"),
        (dict(timing="ordered"), "timing='free'"),
        (dict(frame="base"), "timing='free'"),
        (dict(link=5), "link must be"),
        (dict(link=True), "link must be"),
        (dict(bogus=1), "unknown option"),
        (dict(n_solutions=0), "n_solutions"),
        (dict(budget=0), "budget"),
        (dict(x0=np.zeros(5)), "x0 must be"),
    ]
    for kw, msg in cases:
        kw = {"method": "multistart_lm", **kw}
        with pytest.raises(ValueError, match=msg):
            agents.synthesize_path(w, kw.pop("method"), mechanism=G, **kw)
    for bad, msg in ((w[:2], "at least 3"), (np.full((5, 3), np.nan), "finite"), (np.ones((5, 3)), "coincide")):
        with pytest.raises(ValueError, match=msg):
            agents.synthesize_path(bad, "multistart_lm", mechanism=G)
    with pytest.raises(ValueError, match="unknown|valid"):
        agents.synthesize_path(w, "multistart_lm", mechanism="nonesuch")
    assert ocon(["synthesize-path", "--mechanism", G, "--waypoints", "x.csv", "--out", "d.txt"]) == 2
    assert len(capsys.readouterr().err.strip().splitlines()) == 1


# -- any link as the ground (DESIGN.md section 13) ---------------------------------------------------------------

CHECKER = Path(__file__).resolve().parents[2] / "shared" / "tools" / "check_design_file.py"


@pytest.mark.parametrize("name", ["bennett", G, "bricard-line"])
def test_reground_is_the_loop_seen_from_another_link(name):
    """Relabeled frame j is F_g^-1 F_(g+j) of the family's own loop, by a textbook D-H product of each table; the
    input angle stays the family's input joint's."""
    family = mechanisms.get(name)
    x = family.sample(np.random.default_rng(3), 1)[0]
    t = 0.7
    n = family.n_joints
    own = textbook_frames(family.joint_angles(x, t), family.dh(x))
    for g in range(1, n + 1):
        m = reground(name, g)
        assert (m is family) == (g == n)
        q = m.joint_angles(x, t)
        assert q[m.input_joint] == pytest.approx(t, abs=1e-12)
        mine = textbook_frames(q, m.dh(x))
        for j in range(n + 1):
            # products of n O(1) transforms: ~1e-15 apart; 1e-12 is far below any relabeling error (O(1))
            want = np.linalg.inv(own[g % n]) @ own[(g + j) % n]
            assert np.abs(mine[j] - want).max() <= 1e-12
    if name == "bennett":  # opposite links equal: ground 2 is the family's own table, ground 1 the swapped one
        assert np.array_equal(reground(name, 2).dh(x), family.dh(x))
        rows = reground(name, 1).dh(x)
        assert np.array_equal(rows[0], family.dh(x)[1]) and np.array_equal(rows[1], family.dh(x)[0])
    with pytest.raises(ValueError, match="ground must be"):
        reground(name, n + 1)


def test_non_default_ground_solved_and_its_design_file_checks(tmp_path):
    """Goldberg 5R with its link 1 fixed: a generated problem solved, the file names the ground, and its traced
    point is base @ F_k(joints) @ [point, 1] under a plain D-H product of the relabeled table."""
    m = reground(G, 1)
    pr = random_problem(m, np.random.default_rng(2), 7)
    res = agents.synthesize_path(pr["wp"], "multistart_lm", mechanism=G, ground=1, rng=0, starts=64)
    assert res.success and res.fit <= TOL
    d = res.design
    assert d.ground == 1 and d.link == 3 and d.family_link() == 4 and not d.default_ground
    out = design_file.write(tmp_path / "g1.json", design_file.DesignFile(
        design=d, waypoints=pr["wp"], theta=res.theta, fit=res.fit, method=res.method))  # fmt: skip
    doc = json.loads(out.read_text())
    assert doc["design"]["ground"] == 1
    assert np.array_equal(
        np.asarray(doc["design"]["dh"]), np.roll(mechanisms.get(G).dh(d.shape), -1, 0) * [d.scale, 1, d.scale]
    )
    loop, dist = _textbook_errors(doc)
    assert loop <= 1e-12 and dist <= 1e-8  # as in the first test
    back = design_file.read(out)
    assert back.design == d
    if CHECKER.exists():
        run = subprocess.run([sys.executable, str(CHECKER), str(out)], capture_output=True, text=True)
        assert run.returncode == 0, run.stdout


def test_cli_ground_option(tmp_path, capsys):
    pr = random_problem(reground(G, 3), np.random.default_rng(1), 7)
    pts = tmp_path / "points.csv"
    pts.write_text("\n".join(",".join(repr(float(v)) for v in p) for p in pr["wp"]))
    out = tmp_path / "g3.json"
    args = ["synthesize-path", "--mechanism", G, "--ground", "3", "--waypoints", str(pts), "--method", "multistart_lm"]
    assert ocon([*args, "--starts", "64", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "solved" in text and "not solved" not in text and "ground link 3" in text and "family link 1" in text
    contents = design_file.read(out)
    assert contents.placed.ground == 3 and contents.fit <= TOL
    loop, dist = _textbook_errors(json.loads(out.read_text()))
    assert loop <= 1e-12 and dist <= 1e-8
    with pytest.raises(ValueError, match="ground must be"):
        agents.synthesize_path(pr["wp"], "multistart_lm", mechanism=G, ground=6)


def test_gauge_is_measured_for_other_grounds():
    """The default ground's rule (alpha for links 3, 4; gamma for 1, 2) is what the measurement finds there too."""
    own = mechanisms.get(G)
    assert L.measured_gauge(own, 3) == L.gauge(own, 3) == 1
    assert L.measured_gauge(own, 2) == L.gauge(own, 2) == 2
    for g in (1, 3):  # whatever is held, the world + free Jacobian is left without a null direction
        m = reground(G, g)
        pr = random_problem(m, np.random.default_rng(5), 8)
        out = F.jacobian_rank(m, pr["x"], pr["theta"], pr["wp"])
        held = L.gauge(m, 3)
        assert out["nullity"] == (0 if held is None else 1)


# -- Bricard: the closure LM (every waypoint's configuration unknown) -------------------------------------------


def _bricard_problem(kind: str, seed: int, n: int) -> dict:
    return random_problem(f"bricard-{kind}", np.random.default_rng(seed), n)


def test_closure_residuals_jacobian_against_differences():
    """The closure LM's analytic joint columns (positions and F_n - I) and its shape / pose differences against
    central differences of its own residual vector. Step 1e-6: truncation h^2 |r'''| / 6 ~ 1e-13 and round-off
    eps |r| / h ~ 1e-10 on O(1) entries, so 1e-7 of the largest entry separates a wrong column (O(1)) cleanly."""
    m = mechanisms.get("bricard-line")
    pr = _bricard_problem("line", 0, 5)
    canon = FP.P.canonicalize(pr["wp"])
    z = L.with_joints(m, np.r_[FP.to_canonical(m, canon, pr["x"]), pr["theta"]][None])[0]
    z = z + 0.01 * np.random.default_rng(1).normal(size=z.shape)  # off the solution: every residual non-zero
    res = L.ClosureResiduals(m, canon.points[None], np.zeros(1, dtype=int), m.coupler_link)
    _, J, r = res.evaluate(np.zeros(1, dtype=int), z[None])
    h = 1e-6
    fd = np.empty_like(J[0])
    for i in range(len(z)):
        e = np.zeros_like(z)
        e[i] = h
        fd[:, i] = (res.evaluate(np.zeros(1, dtype=int), (z + e)[None])[2][0]
                    - res.evaluate(np.zeros(1, dtype=int), (z - e)[None])[2][0]) / (2 * h)  # fmt: skip
    assert J.shape == (1, 15 * 5, 8 + 10 + 6 * 5) and np.abs(r).max() > 1e-3
    assert np.abs(J[0] - fd).max() <= 1e-7 * np.abs(J[0]).max()


def test_closure_lm_converges_from_near_the_truth():
    """From the true design moved by 1e-3 (shape, pose and every joint), LM lands on the waypoints and on the loop:
    the residual vector (positions and closure together) at round-off (1e-12 of O(1) entries)."""
    m = mechanisms.get("bricard-line")
    pr = _bricard_problem("line", 1, 9)
    canon = FP.P.canonicalize(pr["wp"])
    z = np.r_[FP.to_canonical(m, canon, pr["x"]), pr["theta"]]
    z0 = z + 1e-3 * np.random.default_rng(2).normal(size=(4, len(z)))
    state = L.refine(m, canon.points[None], z0, np.zeros(4, dtype=int), link=m.coupler_link, max_nfev=200)
    assert np.all(np.sqrt(state.cost) <= 1e-12)
    theta = L.input_angles(m, state.z)
    assert theta.shape == (4, 9)


@pytest.mark.parametrize(("kind", "n", "nullity"), [("line", 8, 2), ("line", 10, 0), ("plane", 8, 1), ("plane", 9, 0)])
def test_bricard_dof(kind, n, nullity):
    """The count k + 10 + N unknowns against 3N equations (line k = 8: finite from N = 9; plane k = 7: from N = 9,
    N = 8 leaves one free direction), measured at a generated problem's true design."""
    pr = _bricard_problem(kind, 100 * n, n)
    out = F.jacobian_rank(f"bricard-{kind}", pr["x"], pr["theta"], pr["wp"])
    assert out["nullity"] == nullity
    assert out["unknowns"] == (8 if kind == "line" else 7) + 10 + n and out["equations"] == 3 * n


def test_bricard_cli_end_to_end_writes_a_checked_version_2_file(tmp_path, capsys):
    """Six points on a line-symmetric Bricard's curve (an under-determined problem, 24 unknowns against 18
    equations: solved from the data's shapes in a few rounds), the version-2 file with six joints per waypoint,
    checked by a plain D-H product here and by the shared checker."""
    pr = _bricard_problem("line", 0, 6)
    pts = tmp_path / "points.csv"
    pts.write_text("\n".join(",".join(repr(float(v)) for v in p) for p in pr["wp"]))
    out = tmp_path / "b.json"
    args = ["synthesize-path", "--mechanism", "bricard-line", "--waypoints", str(pts), "--method", "multistart_lm"]
    assert ocon([*args, "--starts", "64", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "solved" in text and "not solved" not in text and "alpha1" in text
    doc = json.loads(out.read_text())
    assert doc["mechanism"] == "bricard-line" and np.asarray(doc["joints"]).shape == (6, 6)
    contents = design_file.read(out)  # the reader checks the joints against the family's traced angles
    assert contents.fit <= TOL
    loop, dist = _textbook_errors(doc)
    assert loop <= 1e-12 and dist <= 1e-8  # the continuation's contract (closes to 1e-12); the fit as above
    if CHECKER.exists():
        run = subprocess.run([sys.executable, str(CHECKER), str(out)], capture_output=True, text=True)
        assert run.returncode == 0, run.stdout


def test_bennett_with_another_ground_runs_the_family_methods(tmp_path, capsys):
    """Bennett's opposite links are equal: ground 1 is the Bennett table with (a12, alpha12) and (a23, alpha23)
    exchanged, so its curves are Bennett curves again; the family methods solve it and the file names the ground."""
    pr = random_problem(reground("bennett", 1), np.random.default_rng(0), 6)
    pts = tmp_path / "points.csv"
    pts.write_text("\n".join(",".join(repr(float(v)) for v in p) for p in pr["wp"]))
    out = tmp_path / "b1.json"
    args = ["synthesize-path", "--mechanism", "bennett", "--ground", "1", "--waypoints", str(pts)]
    assert ocon([*args, "--method", "multistart_lm", "--starts", "64", "--out", str(out)]) == 0
    assert "ground link 1" in capsys.readouterr().out
    contents = design_file.read(out)
    assert isinstance(contents.design, PlacedLinkage) and contents.design.ground == 1 and contents.fit <= TOL
    loop, dist = _textbook_errors(json.loads(out.read_text()))
    assert loop <= 1e-12 and dist <= 1e-8
    with pytest.raises(ValueError, match="only a Bennett linkage"):
        contents.design.to_bennett()


def test_the_front_door_routes_bennett_with_a_ground_to_the_family_methods():
    """synthesize_path(..., ground=) on Bennett is the relabeled loop of section 13, not an unknown option."""
    pr = random_problem(reground("bennett", 1), np.random.default_rng(0), 6)  # the CLI test's problem
    res = agents.synthesize_path(pr["wp"], "multistart_lm", ground=1, rng=0, starts=64)
    assert isinstance(res.design, PlacedLinkage) and res.design.ground == 1 and res.fit <= TOL
    with pytest.raises(ValueError, match="valid methods: multistart_lm"):
        agents.synthesize_path(pr["wp"], "oconnet+lm", ground=1)
