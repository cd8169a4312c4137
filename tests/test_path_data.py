"""Path synthesis: canonical frame, degrees of freedom, the problem generator and its files."""

from __future__ import annotations

import zipfile

import numpy as np
import pytest

from ocon_cli.main import main
from ocon_env import kinematics as K
from ocon_env import path as P
from ocon_env import path_data as PD

# -- canonical frame ---------------------------------------------------------------------------------


def _random_rotation(rng):
    return P.rotation_matrix(rng.normal(size=3) * 2)


def test_canonical_frame_properties():
    rng = np.random.default_rng(0)
    w = rng.normal(size=(7, 3)) * [3.0, 1.0, 0.2] + [5, -2, 1]
    c = P.canonicalize(w)
    # centroid 0 and rho 1 to round-off of coordinates ~ 1
    np.testing.assert_allclose(c.points.mean(0), 0, atol=1e-14)
    assert abs(np.sqrt(np.mean(np.sum(c.points**2, 1))) - 1) <= 1e-14
    cov = c.points.T @ c.points / 7
    np.testing.assert_allclose(cov - np.diag(np.diag(cov)), 0, atol=1e-14)  # principal axes
    assert np.all(np.diff(np.diag(cov)) < 0)
    assert np.all(np.mean(c.points[:, :2] ** 3, 0) > 0)  # signs fixed by the third moments
    assert abs(np.linalg.det(c.axes) - 1) <= 1e-14
    assert not c.degenerate


def test_canonical_round_trip_is_exact():
    rng = np.random.default_rng(1)
    probs = PD.generate(n_problems=20, seed=1)
    for i in range(20):
        w, d = probs.waypoints[i], probs.design(i)
        c = P.canonicalize(w)
        np.testing.assert_allclose(c.points_to_world(c.points), w, atol=1e-13 * np.abs(w).max())
        dc = c.design_to_canonical(d)
        back = c.design_to_world(dc)
        # two similarity products: round-off of the pose entries
        np.testing.assert_allclose(back.to_vector(), d.to_vector(), atol=1e-12 * max(1, np.abs(d.translation).max()))
        # the canonical design traces the canonical points
        assert float(P.fit(dc, c.points).fit) <= 1e-12
        np.testing.assert_allclose(
            c.vector_to_world(dc.to_vector()), d.to_vector(), atol=1e-12 * max(1, np.abs(d.translation).max())
        )
    del rng


def test_canonical_points_are_invariant_to_similarity_and_order():
    rng = np.random.default_rng(2)
    w = rng.normal(size=(6, 3)) * [2.0, 1.0, 0.5]
    c = P.canonicalize(w)
    for _ in range(10):
        rot, t, s = _random_rotation(rng), rng.normal(size=3) * 10, np.exp(rng.normal())
        perm = rng.permutation(6)
        moved = P.canonicalize(s * w[perm] @ rot.T + t)
        # eigenvectors of a well-separated spectrum: round-off over the gap (gaps here are ~ 0.5)
        np.testing.assert_allclose(moved.points, c.points[perm], atol=1e-12)


def test_degenerate_axes_are_flagged_and_still_exact():
    # a regular hexagon: two equal variances, and symmetric (third moments 0)
    ang = np.arange(6) * np.pi / 3
    hexagon = np.column_stack([np.cos(ang), np.sin(ang), np.zeros(6)]) * 2.0 + 1.0
    c = P.canonicalize(hexagon)
    assert c.degenerate
    np.testing.assert_allclose(c.points_to_world(c.points), hexagon, atol=1e-14)
    assert abs(np.linalg.det(c.axes) - 1) <= 1e-14
    two = P.canonicalize(np.array([[0.0, 0, 0], [1.0, 0, 0]]))  # N = 2: a line, two zero variances
    assert two.degenerate
    # zero third moment: the documented fallback makes the first point's coordinate positive
    np.testing.assert_allclose(two.points[:, 0], [1, -1], atol=1e-15)
    with pytest.raises(ValueError, match="coincide"):
        P.canonicalize(np.ones((4, 3)))


# -- degrees of freedom -----------------------------------------------------------------------------


def _full_jacobian(probs, timing, frame):
    w = probs.waypoints
    if frame == "base":
        w = np.stack([K.coupler_positions(t, x[0], x[1], x[3:6]) for x, t in zip(probs.x, probs.theta, strict=True)])
    kw = {"delta": probs.theta - probs.theta[:, :1]} if timing == "timed" else {}
    r = P.fit(probs.x, w, timing, frame, jacobian=True, **kw)
    b, n = probs.theta.shape
    jx = r.jacobian.reshape(b, 3 * n, 12)[:, :, [0, 1, 3, 4, 5] if frame == "base" else slice(None)]
    if timing == "timed":
        jt = r.jacobian_theta.reshape(b, 3 * n, 1)
    else:
        jt = np.zeros((b, 3 * n, n))
        for j in range(n):
            jt[:, 3 * j : 3 * j + 3, j] = r.jacobian_theta[:, j]
    jac = np.concatenate([jx, jt], -1)
    return jac / np.linalg.norm(jac, axis=1, keepdims=True), r.fit


# (frame, timing): unknowns as a function of N. ordered timing has the free count (order is an inequality)
UNKNOWNS = {("world", "free"): lambda n: 12 + n, ("world", "timed"): lambda n: 13, ("base", "free"): lambda n: 5 + n}
UNKNOWNS[("base", "timed")] = lambda n: 6


@pytest.mark.parametrize("frame, timing", list(UNKNOWNS))
@pytest.mark.parametrize("n", [3, 5, 6, 9])
def test_generic_rank_is_min_of_equations_and_unknowns(frame, timing, n):
    probs = PD.generate(n_problems=12, n_waypoints=n, seed=100 + n)
    jac, fit = _full_jacobian(probs, timing, frame)
    assert fit.max() <= 1e-12  # on the curve: the Jacobian of a zero-residual problem
    unknowns = UNKNOWNS[(frame, timing)](n)
    assert jac.shape[1:] == (3 * n, unknowns)
    sv = np.linalg.svd(jac, compute_uv=False)
    rel = sv / sv[:, :1]
    # unit columns in float64: the Jacobian is exact to ~1e-15, so a true zero singular value reads
    # below 1e-13; measured smallest non-zero ones are 1e-5 .. 1e-3 (median), 1e-10 leaves margin both ways
    ranks = np.sum(rel > 1e-10, axis=1)
    assert np.all(ranks == min(3 * n, unknowns))


# -- the generator -----------------------------------------------------------------------------------


def test_generator_is_seeded_and_counts_its_gates():
    a, b = PD.generate(n_problems=40, seed=3), PD.generate(n_problems=40, seed=3)
    assert a.content_hash == b.content_hash
    assert np.array_equal(a.waypoints, b.waypoints)
    assert PD.generate(n_problems=40, seed=4).content_hash != a.content_hash
    g = a.meta["gates"]
    assert g["kept"] == 40
    assert g["gate1_rejected_no_real_alpha23"] > 0
    assert g["near_circular"] > 0
    assert g["drawn"] >= 40 + g["gate1_rejected_no_real_alpha23"] + g["near_circular"] + g["waypoints_too_close"]
    assert np.all(K.alpha23(a.x[:, 0], a.x[:, 1])[1])
    assert float(P.fit(a.x, a.waypoints).fit.max()) <= 1e-12


def test_generator_distribution_edges():
    p = PD.generate(n_problems=300, seed=5)
    a12, deg = p.x[:, 0], np.degrees(p.x[:, 1])
    assert np.all(((a12 >= 0.02) & (a12 <= 0.48)) | ((a12 >= 0.52) & (a12 <= 0.98)))
    assert np.all(((deg >= 5) & (deg <= 178)) | ((deg >= 185) & (deg <= 355)))
    s = np.exp(p.x[:, 2])
    assert s.min() >= 0.1
    assert s.max() <= 10
    assert np.all(np.diff(p.theta, axis=1) >= 0)  # ascending: the driving order
    assert np.all(PD.circularity(p.x) > 1e-2)


def test_near_circular_gate_sees_the_joint_axis_circles():
    p = PD.generate(n_problems=3, seed=6)
    x = p.x.copy()
    x[:, 3:6] = [0.0, 0.0, 0.7]  # on the joint-3 axis: a circle
    assert np.all(PD.circularity(x) <= 1e-12)


def test_arc_mode_and_relative_noise():
    p = PD.generate(n_problems=200, seed=7, arc_deg=(90.0, 120.0), noise_std=0.01)
    span = np.degrees(np.mod(p.theta[:, -1] - p.theta[:, 0], 2 * np.pi))
    unwrapped = np.degrees(np.max(np.diff(np.sort(p.theta, 1), axis=1, append=p.theta[:, :1] + 2 * np.pi), 1))
    assert np.all((span <= 120 + 1e-9) | (unwrapped >= 240 - 1e-9))  # inside one arc of <= 120 deg
    rel = (p.waypoints - p.clean) / P.waypoint_radius(p.clean)[:, None, None]
    assert abs(rel.std() - 0.01) <= 0.001  # 3600 draws: std of the std ~ 0.01 / sqrt(7200) ~ 1.2e-4
    assert float(P.fit(p.x, p.clean).fit.max()) <= 1e-12


def test_bad_config_is_a_clear_error():
    with pytest.raises(ValueError, match="arc_deg"):
        PD.ProblemConfig(arc_deg=(10.0, 400.0))
    with pytest.raises(ValueError, match="n_waypoints"):
        PD.ProblemConfig(n_waypoints=1)
    with pytest.raises(ValueError, match="unknown"):
        PD.ProblemConfig.from_dict({"colour": 1})


def _spans(theta):
    """The smallest arc (degrees) holding each set's phases: 360 minus its largest cyclic gap."""
    t = np.sort(np.mod(theta, 2 * np.pi), axis=1)
    gaps = np.diff(t, axis=1, append=t[:, :1] + 2 * np.pi)
    return 360.0 - np.degrees(gaps.max(axis=1))


@pytest.mark.parametrize("n", [6, 12])
def test_wide_generator_has_every_hard_mode_and_only_exact_problems(n):
    p = PD.generate(PD.wide(n_problems=400, n_waypoints=n, seed=30 + n))
    g = p.meta["gates"]
    assert g["kept"] == 400
    # the last block's surplus is drawn but neither kept nor rejected
    assert g["drawn"] >= 400 + sum(v for k, v in g.items() if k not in ("drawn", "kept"))
    assert "truth_not_exact" in g
    # the truth through the shared scorer: the gate's own measure, every problem kept
    assert float(P.fit(p.x, p.waypoints).fit.max()) <= 1e-12
    # and independently of the scorer's nearest-point search: the waypoints are the design's trace at theta
    for i in range(0, 400, 7):
        w = p.design(i).trace(p.theta[i])
        # two evaluations of one closed form: round-off of the largest coordinate (translation ~ s tau)
        np.testing.assert_allclose(w, p.waypoints[i], rtol=0, atol=1e-13 * np.abs(p.waypoints[i]).max())
    a12, alpha12, s = p.x[:, 0], p.x[:, 1], np.exp(p.x[:, 2])
    a23 = 1.0 - a12
    dist = np.linalg.norm(p.x[:, 3:6] - np.column_stack([-0.5 * a23, 0 * a23, 0 * a23]), axis=1)
    fold = (np.abs(np.abs(np.mod(alpha12 + np.pi, 2 * np.pi) - np.pi) - np.pi / 2) <= np.radians(5)) & (a12 >= 0.5)
    spans = _spans(p.theta)
    # each mode's share of the kept problems is well above what the default distribution puts there
    # (defaults: distance >= 1 from a N(0, 0.25 I) point ~ 11 %, |alpha12 -+ 90| <= 5 deg ~ 6 % x half,
    # min(a12, a23) < 0.02 never, scale outside [0.1, 10] never, spans < 90 deg never for N >= 6)
    assert np.mean(dist >= 1.0) >= 0.2
    assert dist.max() <= 5.0 + 1e-12
    assert np.mean(fold) >= 0.1
    assert np.mean(np.minimum(a12, a23) < 0.02) >= 0.03
    assert np.all(np.minimum(a12, a23) >= 0.005)
    assert np.mean((s < 0.1) | (s > 10)) >= 0.4
    assert 1e-3 <= s.min() and s.max() <= 1e3
    assert np.mean(spans <= 90 + 1e-9) >= 0.1
    assert np.mean(spans <= 20) >= 0.003  # a short arc's points spread over part of its 20-90 degrees
    assert np.all(K.alpha23(a12, alpha12)[1])
    assert np.all(PD.circularity(p.x) > 1e-2)


def test_wide_bunched_sets_have_most_points_in_a_window():
    p = PD.generate(PD.wide(n_problems=300, n_waypoints=10, seed=3, short_arc_share=0.0, bunched_share=1.0))
    t = np.mod(p.theta, 2 * np.pi)
    # the most points inside any 30-degree window (checked from each point: a window may start there)
    rel = np.mod(t[:, None, :] - t[:, :, None], 2 * np.pi)
    most = np.max(np.sum(rel <= np.radians(30) + 1e-12, axis=2), axis=1)
    assert np.all(most >= 5)  # ceil(10 / 2) of the 10 drawn inside the window
    assert np.all(np.diff(p.theta, axis=1) >= 0)


def test_wide_options_are_off_by_default_and_round_trip():
    base = PD.ProblemConfig()
    assert not base.widened
    assert "far_point_share" not in base.to_dict() and "exact_tol" not in base.to_dict()
    w = PD.wide(n_waypoints=9)
    assert w.widened and w.exact_tol == 1e-12
    assert PD.ProblemConfig.from_dict(PD.config_json(w)) == w
    assert w.key() != base.key()
    # off: the gates' keys and the draws are the original ones
    p = PD.generate(n_problems=30, seed=12)
    assert "truth_not_exact" not in p.meta["gates"]
    on = PD.generate(n_problems=30, seed=12, exact_tol=1e-12)  # the gate alone moves no draw
    assert np.array_equal(on.x[:5], p.x[:5]) or on.meta["gates"]["truth_not_exact"] > 0
    for bad, match in (
        (dict(fold_share=1.5), "share"),
        (dict(small_link_range=(0.1, 0.7)), "small_link_range"),
        (dict(short_arc_deg=(0.0, 90.0)), "short_arc_deg"),
        (dict(fold_deg=95.0), "fold_deg"),
        (dict(exact_tol=-1.0), "exact_tol"),
    ):
        with pytest.raises(ValueError, match=match):
            PD.ProblemConfig(**bad)


# -- files -----------------------------------------------------------------------------------------


def test_files_are_byte_identical_and_validated(tmp_path):
    a, b = tmp_path / "a.npz", tmp_path / "b.npz"
    PD.generate(n_problems=30, seed=8).save(a)
    PD.generate(n_problems=30, seed=8).save(b)
    assert a.read_bytes() == b.read_bytes()
    loaded = PD.load(a)
    assert np.array_equal(loaded.x, PD.generate(n_problems=30, seed=8).x)
    assert not list(tmp_path.glob(".*tmp"))  # atomic write leaves no temporary behind
    # truncated
    bad = tmp_path / "truncated.npz"
    bad.write_bytes(a.read_bytes()[:200])
    with pytest.raises(ValueError, match="truncated or corrupted"):
        PD.load(bad)
    # edited array: the hash catches it
    edited = tmp_path / "edited.npz"
    with zipfile.ZipFile(a) as zin, zipfile.ZipFile(edited, "w") as zout:
        for item in zin.infolist():
            data = zin.read(item)
            if item.filename == "waypoints.npy":
                data = data[:-8] + np.float64(1.0).tobytes()
            zout.writestr(item, data)
    with pytest.raises(ValueError, match="content-hash"):
        PD.load(edited)
    with pytest.raises(ValueError, match="no archive"):
        PD.load(tmp_path / "missing.npz")


def test_fixed_sets_are_cached(tmp_path, monkeypatch):
    monkeypatch.setenv("OCON_CACHE_DIR", str(tmp_path))
    v = PD.problem_set("val", n_problems=20)
    assert len(v) == 20
    assert v.config.seed == PD.SETS["val"].seed
    assert len(list(tmp_path.glob("path-val-*.npz"))) == 1
    assert PD.problem_set("val", n_problems=20).content_hash == v.content_hash
    assert PD.problem_set("test", n_problems=20).content_hash != v.content_hash
    with pytest.raises(ValueError, match="split"):
        PD.problem_set("train")


def test_cli_generate_task_path(tmp_path, capsys):
    out = tmp_path / "p.npz"
    assert (
        main(["data", "generate", "--task", "path", "--path-set", "test", "--n-problems", "25", "--out", str(out)]) == 0
    )
    assert PD.load(out).config == PD.ProblemConfig(**{**PD.SETS["test"].to_dict(), "n_problems": 25})
    assert main(["data", "info", str(out)]) == 0
    text = capsys.readouterr().out
    assert "near_circular" in text
    assert "path problems" in text


# The fixed sets' first designs and the sum of |waypoints| over each set, recorded from the generator when
# the sets were fixed (2026-12-15, on an Intel Xeon). problem_set now reads the shipped files (written from
# the generator on an AMD EPYC), so this also checks that the files hold the recorded sets: another CPU's
# libm differs in the last ulp, which moves these by ~1e-15 relative (measured: the heads equal, the sums
# 2e-16 relative apart), so they are compared at 1e-12; any change to the distribution, the seeds, the
# gates or the order of draws moves them by O(1).
FIXED = {
    "val": ([0.7176219093085477, 0.4481434946722143, -1.6083198801202538], 18331.752479989456),
    "test": ([0.7814286085337667, 5.39619405897857, 1.967633696598217], 18750.51685784218),
}


@pytest.mark.parametrize("split", sorted(FIXED))
def test_fixed_sets_are_the_recorded_ones(split):
    s = PD.problem_set(split)
    head, total = FIXED[split]
    assert len(s) == 500
    np.testing.assert_allclose(s.x[0, :3], head, rtol=1e-12)
    np.testing.assert_allclose(np.abs(s.waypoints).sum(), total, rtol=1e-12)


# -- shipped sets: stored bytes, and the generator against them to round-off ---------------------------------

EPS = np.finfo(np.float64).eps
# How far the generator may be from a shipped set written on another CPU. numpy's float64 sin, cos, exp
# and arctan2 are within 1 ulp of the exact value on every SIMD target (numpy's accuracy tables,
# umath-validation-set-*.csv), so two CPUs can differ by 2 ulp in each; the rest is the same IEEE
# arithmetic on those. Emulated here (every such result moved by a random -2..2 ulp, 8 draws over all
# shipped sets: test_tolerances_cover_another_cpus_last_bits), the rotation vector and translation moved by
# at most 3.3 eps max(1, |x|), the waypoints by at most 23 eps times their problem's largest coordinate:
X_TOL = 16  # eps max(1, |x|): about 5x the emulated worst
W_TOL = 128  # eps max|w| of the problem (noisy: of its clean points): about 5x the emulated worst
# A real change (another formula, frame, gate, seed or order of draws) moves them by far more than 1e-12
# relative (4,500 eps): test_tolerances_catch_a_real_change.


def _within(diff, tol, what):
    worst = float(np.max(diff / tol))
    assert worst <= 1.0, f"{what}: {worst:.3g} x its tolerance"


def assert_same_problems(stored, fresh):
    """``fresh`` is ``stored`` up to another CPU's last bits (the tolerances above)."""
    assert fresh.meta["gates"] == stored.meta["gates"]  # the same draws kept: integer decisions
    assert fresh.config == stored.config
    for name in ("x", "theta", "waypoints", "clean"):
        assert getattr(fresh, name).shape == getattr(stored, name).shape, name
    # a12, alpha12 and theta are uniform draws times constants (and a sort): IEEE arithmetic on the
    # generator's integers, no libm, so exact on every CPU
    assert np.array_equal(fresh.x[:, :2], stored.x[:, :2])
    assert np.array_equal(fresh.theta, stored.theta)
    _within(np.abs(fresh.x[:, 2:] - stored.x[:, 2:]), X_TOL * EPS * np.maximum(1.0, np.abs(stored.x[:, 2:])), "x")
    scale = W_TOL * EPS * np.abs(stored.clean).max(axis=(1, 2))[:, None, None]
    for name in ("waypoints", "clean"):
        _within(np.abs(getattr(fresh, name) - getattr(stored, name)), scale, name)


def _other_libm(monkeypatch, seed):
    """numpy's transcendental functions moved by a random -2..2 ulp: what another CPU may give."""
    rng = np.random.default_rng(seed)

    def nudged(f):
        def g(*args, out=None, **kw):
            r = np.asarray(f(*args, **kw))
            r = r + rng.integers(-2, 3, r.shape) * np.spacing(np.abs(r))
            if out is not None:
                out[...] = r
                return out
            return r if r.shape else r[()]

        return g

    for name in ("sin", "cos", "tan", "exp", "log", "arctan2", "arcsin", "arccos", "arctan"):
        monkeypatch.setattr(np, name, nudged(getattr(np, name)))


def _shipped_configs():
    return [(name, PD.ProblemConfig.from_dict(e["config"])) for name, e in PD.read_manifest(PD.DATA_DIR).items()]


def test_every_fixed_set_ships_and_is_read_from_its_file():
    names = {name for name, _ in _shipped_configs()}
    assert names == {f"{stem}.npz" for stem in PD.SHIPPED}
    for stem, config in PD.SHIPPED.items():
        probs = PD.shipped(config)
        assert probs.meta["file"] == f"{stem}.npz"
        assert len(probs) == config.n_problems
    assert PD.problem_set("test").meta["file"] == "test.npz"
    assert PD.shipped(PD.ProblemConfig(n_problems=7, seed=1)) is None


def test_generator_reproduces_every_shipped_set():
    for name, config in _shipped_configs():
        assert_same_problems(PD.shipped(config), PD.generate(config)), name


def test_bench_evaluates_its_shipped_sets_and_the_generator_reproduces_them():
    from benchmarks.suite.config import PATH_PROTOCOLS, BenchConfig
    from benchmarks.suite.path import cases
    from benchmarks.suite.path import problems as BP

    cfg = BenchConfig(protocols=PATH_PROTOCOLS)
    by_key = {c.key: c for c in cases(cfg)}
    entries = PD.read_manifest(BP.DATA_DIR)
    generated = [k for k, c in by_key.items() if c.protocol not in ("path-shapes", "path-wide")]  # stored apart
    assert sorted(e["case"] for e in entries.values() if "case" in e) == sorted(generated)
    for name, e in entries.items():
        if "case" not in e:
            continue
        case, s = by_key[e["case"]], BP.set_seed(0, by_key[e["case"]], 0)
        stored = BP.case_set(cfg, case, s)
        assert stored.meta["file"] == name
        run = BP.make_path_problems(cfg, case, 0, BP.CHUNK)  # what the bench evaluates: the file's bytes
        assert np.array_equal(run.waypoints, stored.waypoints) and np.array_equal(run.x, stored.x)
        assert_same_problems(stored, BP.generated_set(cfg, case, s))
        assert "file" not in BP.case_set(cfg, case, BP.set_seed(0, case, 1)).meta  # later sets: generated
        assert "file" not in BP.case_set(cfg, case, BP.set_seed(1, case, 0)).meta  # other seeds: generated
    from ocon_env.path_shapes import shape_targets

    stored = BP.shape_set(cfg.path_shapes, 20)
    fresh = shape_targets(names=cfg.path_shapes, n_points=20)
    for k in cfg.path_shapes:
        # letters and a helix on a cylinder: r sin(phi), r cos(phi), emulated worst 1.5 eps max|w|
        _within(np.abs(fresh[k] - stored[k]), W_TOL * EPS * np.abs(stored[k]).max(), k)


@pytest.mark.parametrize("seed", range(8))
def test_tolerances_cover_another_cpus_last_bits(monkeypatch, seed):
    from benchmarks.suite.config import PATH_PROTOCOLS, BenchConfig
    from benchmarks.suite.path import cases
    from benchmarks.suite.path import problems as BP

    stored = [PD.shipped(config) for _, config in _shipped_configs()]
    cfg = BenchConfig(protocols=PATH_PROTOCOLS)
    bench = [(c, BP.set_seed(0, c, 0)) for c in cases(cfg) if c.protocol not in ("path-shapes", "path-wide")]
    bench_stored = [BP.case_set(cfg, c, s) for c, s in bench]
    _other_libm(monkeypatch, seed)
    for probs in stored:
        assert_same_problems(probs, PD.generate(probs.config))
    for probs, (c, s) in zip(bench_stored, bench, strict=True):
        assert_same_problems(probs, BP.generated_set(cfg, c, s))


def test_tolerances_catch_a_real_change():
    import dataclasses

    config = PD.SHIPPED["prior-study-n8"]
    stored = PD.shipped(config)
    fresh = PD.generate(config)
    moved = fresh.waypoints.copy()
    moved[17] *= 1.0 + 1e-12  # one problem's points, 1e-12 relative
    with pytest.raises(AssertionError):
        assert_same_problems(stored, dataclasses.replace(fresh, waypoints=moved))
    x = fresh.x.copy()
    x[3, 9] += 1e-12 * max(1.0, abs(x[3, 9]))  # one translation entry
    with pytest.raises(AssertionError):
        assert_same_problems(stored, dataclasses.replace(fresh, x=x))
    with pytest.raises(AssertionError):  # another seed, same shapes
        assert_same_problems(stored, PD.generate(config, seed=config.seed + 1))


def test_shipped_files_are_checked_over_their_stored_bytes(tmp_path):
    import hashlib
    import shutil

    for name, entry in PD.read_manifest(PD.DATA_DIR).items():  # the one pin on bytes: the stored ones
        assert hashlib.sha256((PD.DATA_DIR / name).read_bytes()).hexdigest() == entry["sha256"], name
    copy = tmp_path / "data"
    shutil.copytree(PD.DATA_DIR, copy)
    config = PD.SHIPPED["prior-study-n6"]
    assert PD.shipped(config, directory=copy).meta["sha256"] == PD.read_manifest(copy)["prior-study-n6.npz"]["sha256"]
    f = copy / "prior-study-n6.npz"
    data = bytearray(f.read_bytes())
    data[len(data) // 2] ^= 1  # one bit of the stored (compressed) waypoints
    f.write_bytes(bytes(data))
    with pytest.raises(ValueError, match="sha256"):
        PD.shipped(config, directory=copy)
    f.unlink()
    with pytest.raises(ValueError, match="missing"):
        PD.shipped(config, directory=copy)
