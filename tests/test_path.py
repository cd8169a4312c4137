"""Path synthesis, part 1: Design, its torch twin, the scorer fit() and its Jacobian (DESIGN.md sections 8, 10)."""

from __future__ import annotations

import itertools
import json
import math

import numpy as np
import pytest
import torch

from ocon_env import kinematics as K
from ocon_env import path as P
from ocon_env import path_data as PD
from ocon_env import path_torch as PT

torch.set_num_threads(1)

EPS = np.finfo(float).eps


def random_vectors(rng, n: int) -> np.ndarray:
    """n feasible flat designs: (a12, alpha12) over the paper's Gate-1 domain, q ~ N(0, 0.5^2), any pose."""
    out = []
    while len(out) < n:
        a12 = rng.choice([rng.uniform(0.02, 0.48), rng.uniform(0.52, 0.98)])
        alpha12 = rng.uniform(0, 2 * np.pi)
        if K.alpha23(a12, alpha12)[1]:
            out.append(
                np.concatenate(
                    [[a12, alpha12, rng.normal()], rng.normal(0, 0.5, 3), rng.normal(0, 1.5, 3), rng.normal(0, 2, 3)]
                )
            )
    return np.array(out)


def random_design(rng) -> P.Design:
    return P.Design.from_vector(random_vectors(rng, 1)[0])


# -- Design ----------------------------------------------------------------------------------------


def test_trace_is_the_posed_closed_form():
    rng = np.random.default_rng(0)
    d = random_design(rng)
    theta = rng.uniform(0, 2 * np.pi, (4, 5))
    p = K.coupler_positions(theta, d.a12, d.alpha12, d.point)
    w = d.trace(theta)
    assert w.shape == (4, 5, 3)
    # one matrix product and a sum on positions of size ~10: a few ulps of 10
    np.testing.assert_allclose(w, d.scale * np.einsum("ij,...j->...i", d.rotation, p) + d.translation, atol=1e-13)
    assert d.trace(0.3).shape == (3,)


def test_velocity_is_the_exact_derivative():
    rng = np.random.default_rng(1)
    d = random_design(rng)
    theta = rng.uniform(0, 2 * np.pi, 20)
    h = 1e-6
    fd = (d.trace(theta + h) - d.trace(theta - h)) / (2 * h)
    # central difference: truncation h^2 |w'''| / 6 ~ 1e-12 |w'''| plus rounding eps |w| / h ~ 1e-9
    np.testing.assert_allclose(d.velocity(theta), fd, atol=1e-7 * max(1.0, np.abs(fd).max()))


def test_json_round_trip_is_exact(tmp_path):
    rng = np.random.default_rng(2)
    d = random_design(rng)
    text = d.to_json(task="path", fit=1e-13)
    e = P.Design.from_json(text)
    assert np.array_equal(e.to_vector(), d.to_vector())  # repr floats round-trip exactly
    assert np.array_equal(e.rotation, d.rotation)
    doc = json.loads(text)
    assert doc["schema"] == "ocon.design"
    assert doc["task"] == "path"
    assert len(doc["dh"]) == 4
    path = tmp_path / "d.json"
    path.write_text(text)
    assert np.array_equal(P.Design.from_json(path).translation, d.translation)


def test_vector_round_trip():
    rng = np.random.default_rng(3)
    for x in random_vectors(rng, 20):
        d = P.Design.from_vector(x)
        y = d.to_vector()
        # the rotation vector goes matrix -> scipy's as_rotvec: round-off of the Rodrigues product
        np.testing.assert_allclose(y, x if np.linalg.norm(x[6:9]) <= np.pi else y, atol=1e-12)
        np.testing.assert_allclose(P.Design.from_vector(y).rotation, d.rotation, atol=1e-14)


@pytest.mark.parametrize(
    "kwargs, field",
    [
        (dict(a12=0.3, alpha12=1.2), "Gate 1"),
        (dict(a12=1.2, alpha12=0.1), "a12"),
        (dict(a12=0.7, alpha12=np.nan), "alpha12"),
        (dict(a12=0.7, alpha12=0.1, scale=0.0), "scale"),
        (dict(a12=0.7, alpha12=0.1, scale=-1.0), "scale"),
        (dict(a12=0.7, alpha12=0.1, point=(0, 1)), "point"),
        (dict(a12=0.7, alpha12=0.1, translation=(0, np.inf, 0)), "translation"),
        (dict(a12=0.7, alpha12=0.1, rotation=np.diag([1.0, 1.0, -1.0])), "proper rotation"),
        (dict(a12=0.7, alpha12=0.1, rotation=np.eye(3) * 1.01), "orthonormal"),
        (dict(a12=0.7, alpha12=0.1, rotation=np.eye(2)), "rotation"),
    ],
)
def test_design_validation_names_the_field(kwargs, field):
    with pytest.raises(ValueError, match=field):
        P.Design(**kwargs)


def test_design_is_frozen():
    d = P.Design(0.7, 0.1)
    with pytest.raises(AttributeError, match="cannot assign to field 'a12'"):
        d.a12 = 0.5
    with pytest.raises(ValueError, match="read-only"):
        d.point[0] = 1.0  # read-only array


# -- torch twin ----------------------------------------------------------------------------------


def test_rotation_vector_round_trip_up_to_the_half_turn():
    """Regression: the arccos / vee form lost up to 6e-10 within 0.1 rad of a half turn."""
    rng = np.random.default_rng(33)
    axis = rng.normal(size=(400, 3))
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    gap = np.concatenate([np.geomspace(3.0, 1e-12, 399), [0.0]])
    r = axis * (np.pi - gap)[:, None]
    rot = P.rotation_matrix(r)
    back = P.rotation_vector(rot)
    # Rodrigues twice at |r| <= pi: a few ulps of the unit entries
    np.testing.assert_allclose(P.rotation_matrix(back), rot, rtol=0, atol=1e-14)
    np.testing.assert_allclose(np.linalg.norm(back, axis=1), np.pi - gap, rtol=0, atol=1e-14)
    for m, b in zip(rot, back, strict=True):  # the scalar twin (the environment's decoder)
        one = np.array(P._rotvec_one(m))
        np.testing.assert_allclose(P.rotation_matrix(one), m, rtol=0, atol=1e-14)
        if np.linalg.norm(b) < np.pi - 1e-9:  # at the half turn itself r and -r are the same rotation
            np.testing.assert_allclose(one, b, rtol=0, atol=1e-14)


def test_torch_twin_matches_numpy():
    rng = np.random.default_rng(4)
    x = random_vectors(rng, 16)
    theta = rng.uniform(0, 2 * np.pi, (16, 7))
    w = np.stack([P.Design.from_vector(xi).trace(ti) for xi, ti in zip(x, theta, strict=True)])
    wt = PT.trace(torch.tensor(theta), torch.tensor(x)[:, None, :]).numpy()
    # two float64 evaluations of the same formulas (different factorings): ~100 ulps of |w| ~ 10
    np.testing.assert_allclose(wt, w, atol=1e-12)


def test_torch_twin_gradcheck_every_variable():
    rng = np.random.default_rng(5)
    x = random_vectors(rng, 3)
    x[0, 6:9] = [1e-3, -2e-3, 5e-4]  # near the identity: the rotation series branch
    x = torch.tensor(x, requires_grad=True)
    theta = torch.tensor(rng.uniform(0, 2 * np.pi, (3, 4)), requires_grad=True)
    assert torch.autograd.gradcheck(lambda t, v: PT.trace(t, v[:, None, :]), (theta, x), eps=1e-6, atol=1e-6)
    grad = torch.autograd.grad(PT.trace(theta, x[:, None, :]).sum(), x)[0]
    assert bool((grad != 0).all())  # every one of the 12 numbers moves the point


def test_torch_rotation_matches_numpy():
    rng = np.random.default_rng(6)
    r = np.concatenate([rng.normal(0, 2, (50, 3)), rng.normal(0, 1e-3, (5, 3)), np.zeros((1, 3))])
    np.testing.assert_allclose(PT.rotation_matrix(torch.tensor(r)).numpy(), P.rotation_matrix(r), atol=1e-15)


# -- the scorer --------------------------------------------------------------------------------------


@pytest.mark.parametrize("timing", P.TIMINGS)
@pytest.mark.parametrize("frame", P.FRAMES)
def test_own_waypoints_fit_to_round_off(timing, frame):
    rng = np.random.default_rng(7)
    x = random_vectors(rng, 64)
    theta = rng.uniform(0, 2 * np.pi, (64, 8))
    if timing == "ordered":
        theta = np.sort(theta, axis=1)
        theta[1::2] = theta[1::2, ::-1]  # the other driving direction
    designs = [P.Design.from_vector(v) for v in x]
    if frame == "world":
        w = np.stack([d.trace(t) for d, t in zip(designs, theta, strict=True)])
    else:
        w = np.stack([K.coupler_positions(t, d.a12, d.alpha12, d.point) for d, t in zip(designs, theta, strict=True)])
    kw = {"delta": theta - theta[:, :1]} if timing == "timed" else {}
    r = P.fit(x, w, timing, frame, **kw)
    assert r.fit.shape == (64,)
    assert r.feasible.all()
    # a converged Newton phase leaves ~ eps |w| / rho; rho is >= 1e-2 |w| on these sets
    assert r.fit.max() <= 1e-12
    np.testing.assert_allclose(np.abs(r.residuals).max(), 0, atol=1e-12 * np.abs(w).max())


def test_theta_is_recovered_and_inside_the_cycle():
    rng = np.random.default_rng(8)
    x = random_vectors(rng, 32)
    theta = rng.uniform(0, 2 * np.pi, (32, 6))
    w = np.stack([P.Design.from_vector(v).trace(t) for v, t in zip(x, theta, strict=True)])
    r = P.fit(x, w)
    assert np.all((r.theta >= 0) & (r.theta < 2 * np.pi))
    # a curve could self-intersect at a waypoint; random ones do not: the phase itself comes back
    err = np.abs(np.angle(np.exp(1j * (r.theta - theta))))
    assert err.max() <= 1e-6


def test_fit_is_relative_and_scale_free():
    rng = np.random.default_rng(9)
    x = random_vectors(rng, 8)
    w = rng.normal(size=(8, 6, 3))
    base = P.fit(x, w).fit
    y = x.copy()
    y[:, 2] += math.log(7.5)
    y[:, 9:12] *= 7.5
    # the same similarity on designs and waypoints: the same relative fit, to round-off
    np.testing.assert_allclose(P.fit(y, 7.5 * w).fit, base, rtol=1e-9)
    d = P.Design.from_vector(x[0])
    r = P.fit(d, w[0])
    manual = np.sqrt(np.mean(np.sum(r.residuals**2, -1))) / P.waypoint_radius(w[0])
    assert r.fit.shape == ()
    assert abs(float(r.fit) - manual) <= 1e-15 * manual


def test_fit_is_the_nearest_curve_point():
    """Against a brute-force 200,000-sample search: never worse, and within its resolution."""
    rng = np.random.default_rng(10)
    x = random_vectors(rng, 6)
    w = rng.normal(size=(6, 5, 3))
    r = P.fit(x, w)
    theta = np.linspace(0, 2 * np.pi, 200_000, endpoint=False)
    for i, v in enumerate(x):
        curve = P.Design.from_vector(v).trace(theta)
        brute = np.sqrt(((curve[None] - w[i][:, None]) ** 2).sum(-1).min(1))
        mine = np.linalg.norm(r.residuals[i], axis=-1)
        # brute force is off by at most (speed * spacing)^2 / (2 dist); a local minimum would be far worse
        assert np.all(mine <= brute + 1e-9)
        assert np.all(mine >= brute - 1e-3 * brute.max())


def test_ordered_is_at_least_free():
    rng = np.random.default_rng(11)
    x = random_vectors(rng, 16)
    w = rng.normal(size=(16, 6, 3))
    free, ordered = P.fit(x, w).fit, P.fit(x, w, "ordered").fit
    assert np.all(ordered >= free * (1 - 1e-12))
    # reversing the waypoint order is the other driving direction: the same ordered fit
    np.testing.assert_allclose(P.fit(x, w[:, ::-1], "ordered").fit, ordered, rtol=1e-9)


def test_batching_broadcasts_designs_against_waypoint_sets():
    rng = np.random.default_rng(12)
    x = random_vectors(rng, 5)
    w = rng.normal(size=(3, 1, 7, 3))
    r = P.fit(x, w)
    assert r.fit.shape == (3, 5)
    assert r.theta.shape == (3, 5, 7)
    assert r.residuals.shape == (3, 5, 7, 3)
    one = P.fit(x[2], w[1, 0])
    # the same formulas on differently shaped blocks (einsum may sum in another order): round-off
    np.testing.assert_allclose(r.fit[1, 2], one.fit, rtol=1e-13)
    designs = [P.Design.from_vector(v) for v in x]
    np.testing.assert_allclose(P.fit(designs, w[0, 0]).fit, r.fit[0], rtol=1e-13)


@pytest.mark.parametrize("timing", ["free", "ordered"])
@pytest.mark.parametrize("frame", P.FRAMES)
def test_fit_one_gives_the_batched_numbers(frame, timing, monkeypatch):
    """The lean single-design scorer (the environment's hot path, and fit's for the smallest batches)
    against the vectorized one."""
    monkeypatch.setattr(P.scorer, "_SCALAR_SIZE", 0)  # fit: always the vectorized path
    rng = np.random.default_rng(21)
    x = random_vectors(rng, 300)
    x[:20, 0] = rng.choice([-0.2, 0.0, 1.0, 1.3], 20)  # out of (0, 1): the penalty branch
    x[20:40, 1] = np.pi / 2  # with small a12 below: Gate 1 fails
    x[20:40, 0] = rng.uniform(0.02, 0.4, 20)
    n = rng.integers(3, 13, 300)
    for i, v in enumerate(x):
        w = rng.normal(size=(n[i], 3)) * rng.choice([0.01, 1.0, 30.0]) + rng.normal(0, 5, 3)
        if i % 3 == 0 and P.feasibility(v)[0]:  # own waypoints (fit at round-off) on a third of them
            d = P.Design.from_vector(v)
            w = (
                d.trace(rng.uniform(0, 2 * np.pi, n[i]))
                if frame == "world"
                else K.coupler_positions(rng.uniform(0, 2 * np.pi, n[i]), d.a12, d.alpha12, d.point)
            )
        a, b = P.fit(v, w, timing, frame), P.fit_one(v, w, timing, frame)
        assert bool(a.feasible) == bool(b.feasible)
        # the same algorithm in scalar arithmetic: phases equal to round-off of theta (a few 1e-15;
        # the dense argmin could differ only on an exact tie), fits to round-off of the residuals
        assert abs(float(b.fit) - float(a.fit)) <= 1e-12 * float(a.fit) + 1e-14
        np.testing.assert_allclose(b.residuals, a.residuals, rtol=0, atol=1e-12 * max(1.0, np.abs(w).max()))
        dth = np.abs(np.angle(np.exp(1j * (b.theta - a.theta))))
        assert dth.max() <= 1e-12
    # timed goes through fit itself
    r = P.fit_one(x[50], w[:3], "timed", delta=np.array([0.0, 1.0, 2.0]))
    assert r.fit == P.fit(x[50], w[:3], "timed", delta=np.array([0.0, 1.0, 2.0])).fit


def _generated(rng, n_problems: int, n_waypoints: int, seed: int, frame: str):
    """Proposals for generated problems (path_data): the truth on a quarter, else 0.2 %, 2 % or 20 % off
    it (some then fail Gate 1); world waypoints, or the truth's base-frame points plus 1 % noise; the
    timed offsets (with 0.01 rad of noise on the proposals that are off)."""
    probs = PD.generate(n_problems=n_problems, n_waypoints=n_waypoints, seed=seed)
    off = rng.choice([0.0, 0.002, 0.02, 0.2], (n_problems, 1))
    x = probs.x + rng.normal(size=probs.x.shape) * off
    x[:, 0] = np.clip(x[:, 0], 0.02, 0.98)
    w = probs.waypoints
    if frame == "base":
        w = P.base_positions(probs.x, probs.theta) + 0.01 * rng.normal(size=w.shape) * (off > 0)[..., None]
    delta = probs.theta - probs.theta[:, :1] + 0.01 * rng.normal(size=probs.theta.shape) * (off > 0)
    return x, w, delta


@pytest.mark.parametrize("timing", ["free", "ordered"])
@pytest.mark.parametrize("frame", P.FRAMES)
def test_scalar_and_vectorized_scorers_agree_on_generated_problems(frame, timing, monkeypatch):
    """1500 generated problems, N = 3 to 20: the vectorized scorer (one batch) against fit_one's scalar
    arithmetic, design by design: fits to 1e-12 relative (or the round-off of the residuals, eps |w|),
    residuals to round-off of |w|, phases to 1e-12 rad."""
    monkeypatch.setattr(P.scorer, "_SCALAR_SIZE", 0)
    rng = np.random.default_rng(31)
    for n in (3, 6, 8, 12, 20):
        x, w, _ = _generated(rng, 300, n, 200 + n, frame)
        batched = P.fit(x, w, timing, frame)
        one = [P.fit_one(x[i], w[i], timing, frame) for i in range(len(x))]
        assert np.array_equal([bool(r.feasible) for r in one], batched.feasible)
        fits = np.array([float(r.fit) for r in one])
        size = np.abs(w).max(axis=(1, 2))
        assert np.all(np.abs(fits - batched.fit) <= 1e-12 * batched.fit + 1e-14 * size / batched.rho)
        residuals = np.stack([r.residuals for r in one])
        assert np.all(np.abs(residuals - batched.residuals) <= 1e-13 * size[:, None, None])
        dth = np.abs(np.angle(np.exp(1j * (np.stack([r.theta for r in one]) - batched.theta))))
        assert dth.max() <= 1e-12


def _autograd_jacobians(x: np.ndarray, theta: np.ndarray):
    """d trace / d x (B, N, 3, 12) and d trace / d theta1 (B, N, 3) by torch autograd on the twin."""
    xt = torch.tensor(x, requires_grad=True)
    tt = torch.tensor(theta, requires_grad=True)
    out = PT.trace(tt, xt[:, None, :])
    b, n = theta.shape
    jx, jt = np.empty((b, n, 3, 12)), np.empty((b, n, 3))
    for j in range(n):
        for i in range(3):
            gx, gt = torch.autograd.grad(out[:, j, i].sum(), (xt, tt), retain_graph=True)
            jx[:, j, i], jt[:, j, i] = gx.numpy(), gt.numpy()[:, j]
    return jx, jt


@pytest.mark.parametrize("timing", P.TIMINGS)
@pytest.mark.parametrize("frame", P.FRAMES)
def test_jacobian_matches_autograd_on_generated_problems(frame, timing):
    """The analytic Jacobians at the scorer's phases against torch autograd of the twin (another
    factoring of the kinematics), generated problems at N = 3, 8 and 20, in one batch (the vectorized
    path) and design by design (fit's scalar path for free and ordered): 1e-12 of each column's size,
    plus the round-off of theta2, which grows like 1 / g (g = D^2 sin^2(theta1/2) + cos^2(theta1/2),
    theta2' = -D / g: near D = 0 theta2 turns fast at theta1 = pi; measured 1.3e-11 at 1 / g = 6e5)."""
    rng = np.random.default_rng(32)
    for n in (3, 8, 20):
        x, w, delta = _generated(rng, 120, n, 300 + n, frame)
        keep = P.feasibility(x)[0]  # the twin takes feasible designs only
        x, w, delta = x[keep], w[keep], delta[keep]
        kw = {"delta": delta} if timing == "timed" else {}
        batched = P.fit(x, w, timing, frame, jacobian=True, **kw)
        singles = [
            P.fit(x[i], w[i], timing, frame, jacobian=True, **({"delta": delta[i]} if kw else {})) for i in range(10)
        ]
        for res, sl in [(batched, slice(None))] + [(r, slice(i, i + 1)) for i, r in enumerate(singles)]:
            jac, jac_theta, theta = (res.jacobian, res.jacobian_theta, res.theta)
            if jac.ndim == 3:
                jac, jac_theta, theta = jac[None], jac_theta[None], theta[None]
            xr = x[sl].copy()
            if frame == "base":  # the base frame: no pose
                xr[:, 2], xr[:, 6:12] = 0.0, 0.0
            ref, ref_theta = _autograd_jacobians(xr, theta)
            if frame == "base":
                ref[..., 2], ref[..., 6:] = 0.0, 0.0
            a12, alpha12 = xr[:, 0:1], xr[:, 1:2]
            d = (1 - a12) * np.cos(alpha12) - a12 * np.cos(K.alpha23(a12, alpha12)[0])
            g = d**2 * np.sin(theta / 2) ** 2 + np.cos(theta / 2) ** 2
            rel = (1e-12 + 1e-14 / g)[..., None]  # (B, N, 1)
            scale = np.abs(ref).max(axis=(1, 2), keepdims=True)  # per design and column
            assert np.all(np.abs(jac - ref) <= rel[..., None] * scale)
            scale_theta = np.abs(ref_theta).max(axis=(1, 2), keepdims=True)
            assert np.all(np.abs(jac_theta - ref_theta) <= rel * scale_theta)


def test_ordered_samples_are_the_brute_force_optimum():
    """The ordered dynamic program against every sample assignment: the cheapest cyclically monotone
    one, in either direction (offsets from the first visited waypoint's sample non-decreasing)."""
    rng = np.random.default_rng(33)
    for trial in range(60):
        n, g = int(rng.integers(2, 5)), int(rng.integers(3, 8))
        d2 = rng.normal(size=(4, n, g))
        if trial % 3 == 0:
            d2 = np.round(d2, 1)  # ties
        got = P._ordered_indices(d2)
        for b in range(4):
            best = min(
                d2[b, np.arange(n), ks].sum()
                for ks in map(np.array, itertools.product(range(g), repeat=n))
                if any(np.all(np.diff((o - o[0]) % g) >= 0) for o in (ks, ks[::-1]))
            )
            ks = got[b]
            assert any(np.all(np.diff((o - o[0]) % g) >= 0) for o in (ks, ks[::-1]))
            assert abs(d2[b, np.arange(n), ks].sum() - best) <= 1e-12


def test_timed_phase_is_the_best_over_the_cycle():
    """Generated problems with offsets 0.01 rad off: the timed fit against the best of 8192 phases
    traced by Design.trace. Never worse, and better by at most the samples' resolution (the RMS fit
    changes by at most its RMS speed / rho per radian of phase, the samples lie 2 pi / 8192 apart)."""
    rng = np.random.default_rng(34)
    x, w, delta = _generated(rng, 40, 6, 400, "world")
    keep = P.feasibility(x)[0]
    x, w, delta = x[keep], w[keep], delta[keep]
    r = P.fit(x, w, "timed", delta=delta)
    phases = np.linspace(0, 2 * np.pi, 8192, endpoint=False)
    for i in range(len(x)):
        design = P.Design.from_vector(x[i])
        curve = design.trace(phases[:, None] + delta[i])  # (8192, N, 3)
        brute = np.sqrt(np.mean(np.sum((curve - w[i]) ** 2, -1), -1)).min() / r.rho[i]
        speed = np.sqrt(np.mean(np.sum(design.velocity(phases[:, None] + delta[i]) ** 2, -1), -1)).max()
        assert r.fit[i] <= brute + 1e-12
        assert r.fit[i] >= brute - 1.01 * speed / r.rho[i] * np.pi / len(phases)


def test_infeasible_designs_get_a_finite_graded_penalty():
    rng = np.random.default_rng(13)
    w = rng.normal(size=(6, 3))
    x = np.tile(random_vectors(rng, 1), (6, 1))
    x[:, 0] = [0.3, 0.3, 0.3, 1e-300, -5.0, 3.0]
    x[:, 1] = [1.2, 1.0, 0.9, 1.0, 1.0, 1.0]  # excess shrinks toward the Gate-1 boundary in rows 0-2
    r = P.fit(x, w, jacobian=True)
    assert not r.feasible.any()
    assert np.all(np.isfinite(r.fit))
    assert np.all(r.fit > P.INFEASIBLE_FIT)
    assert r.fit[0] > r.fit[1] > r.fit[2]
    assert r.fit[4] > r.fit[5] > P.INFEASIBLE_FIT + 1e6  # outside (0, 1): farther is worse
    assert np.all(r.residuals == 0)
    assert np.all(r.jacobian == 0)
    assert np.all(r.theta == 0)


@pytest.mark.parametrize(
    "kwargs, message",
    [
        (dict(timing="sometimes"), "timing"),
        (dict(frame="moon"), "frame"),
        (dict(timing="timed"), "delta"),
        (dict(delta=np.zeros(5)), "delta"),
        (dict(waypoints=np.zeros((5, 3))), "coincide"),
        (dict(waypoints=np.full((5, 3), np.nan)), "finite"),
        (dict(waypoints=np.zeros((5, 2))), "shape"),
        (dict(designs=np.zeros(11)), "shape"),
        (dict(designs=np.zeros((4, 12)), waypoints=np.ones((3, 5, 3))), "broadcast"),
    ],
)
def test_bad_input_is_a_clear_error(kwargs, message):
    rng = np.random.default_rng(14)
    args = dict(designs=random_vectors(rng, 1)[0], waypoints=rng.normal(size=(5, 3)))
    args.update(kwargs)
    with pytest.raises(ValueError, match=message):
        P.fit(args.pop("designs"), args.pop("waypoints"), **args)


# -- the Jacobian ----------------------------------------------------------------------------------


def _residuals(x, theta, w):
    return P.Design.from_vector(x).trace(theta) - w


@pytest.mark.parametrize("frame", P.FRAMES)
def test_jacobian_matches_finite_differences(frame):
    rng = np.random.default_rng(15)
    x = random_vectors(rng, 6)
    w = rng.normal(size=(6, 5, 3))
    r = P.fit(x, w, frame=frame, jacobian=True)
    h = 1e-6
    for i in range(6):
        xi, th = x[i], r.theta[i]
        if frame == "base":
            xi = xi.copy()
            xi[2:3], xi[6:12] = 0.0, 0.0
        fd = np.zeros((5, 3, 12))
        for k in range(12):
            e = np.zeros(12)
            e[k] = h
            fd[..., k] = (_residuals(xi + e, th, w[i]) - _residuals(xi - e, th, w[i])) / (2 * h)
        if frame == "base":
            fd[..., 2], fd[..., 6:12] = 0.0, 0.0
        fd_t = (_residuals(xi, th + h, w[i]) - _residuals(xi, th - h, w[i])) / (2 * h)
        # central differences: h^2 truncation (~1e-12 x third derivatives up to ~1e3) + eps |w| / h ~ 1e-9
        scale = max(1.0, np.abs(fd).max())
        np.testing.assert_allclose(r.jacobian[i], fd, atol=2e-7 * scale)
        np.testing.assert_allclose(r.jacobian_theta[i], fd_t, atol=2e-7 * scale)


def test_jacobian_of_timed_and_ordered_is_the_same_formula():
    rng = np.random.default_rng(16)
    x = random_vectors(rng, 4)
    w = rng.normal(size=(4, 5, 3))
    rt = P.fit(x, w, "timed", delta=np.linspace(0, 3, 5), jacobian=True)
    rf = P.fit(x, w, jacobian=True)
    for r in (rt, rf):
        for i in range(4):
            res = _residuals(x[i], r.theta[i], w[i])
            # the reported residuals are the posed curve minus the waypoints, to round-off of |w|
            np.testing.assert_allclose(r.residuals[i], res, atol=1e-12 * max(1, np.abs(w).max()))


# -- against the outside: a textbook D-H product ------------------------------------------------------


def _rz(t):
    c, s = math.cos(t), math.sin(t)
    return np.array([[c, -s, 0, 0], [s, c, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1.0]])


def _tx(a):
    m = np.eye(4)
    m[0, 3] = a
    return m


def _rx(t):
    c, s = math.cos(t), math.sin(t)
    return np.array([[1, 0, 0, 0], [0, c, -s, 0], [0, s, c, 0], [0, 0, 0, 1.0]])


def test_textbook_dh_product_scores_round_off():
    """Waypoints from Rz Tx Rx products with the paper's K (not Design.trace, not the D form)."""
    a12, alpha12 = 0.63, math.radians(40.0)
    a23 = 1 - a12
    alpha23 = math.asin(a23 / a12 * math.sin(alpha12))
    kk = math.sin((alpha23 + alpha12) / 2) / math.sin((alpha23 - alpha12) / 2)
    q = np.array([0.2, -0.4, 0.3, 1.0])
    ang = 0.8
    rot = _rz(ang) @ _rx(-0.5) @ _rz(1.9)  # the world pose as another D-H-style product
    pose = rot.copy()
    pose[:3, 3] = [1.5, -0.7, 2.0]
    s = 3.0
    pts = []
    for t1 in np.radians([10, 60, 115, 170, 200, 250, 300, 340]):
        t2 = 2 * math.atan(kk / math.tan(t1 / 2))
        link = lambda t, a, al: _rz(t) @ _tx(a) @ _rx(al)  # noqa: E731
        chain = link(t1, a12, alpha12) @ link(t2, a23, alpha23) @ link(-t1, a12, alpha12) @ link(-t2, a23, alpha23)
        assert np.abs(chain - np.eye(4)).max() <= 1e-14  # the loop closes: the D-H reading is the same
        local = link(t1, a12, alpha12) @ link(t2, a23, alpha23) @ q
        pts.append(pose[:3, :3] @ (s * local[:3]) + pose[:3, 3])
    design = P.Design(a12, alpha12, s, q[:3], pose[:3, :3], pose[:3, 3])
    assert float(P.fit(design, np.array(pts)).fit) <= 1e-12


# -- the symmetry group ------------------------------------------------------------------------------


def _same_curve(d: P.Design, e: P.Design, tol: float) -> None:
    """Symmetric nearest-point fit of each curve's samples on the other (a discrete Hausdorff check)."""
    theta = np.linspace(0, 2 * np.pi, 360, endpoint=False)
    dense = np.linspace(0, 2 * np.pi, 4096, endpoint=False)
    for a, b in ((d, e), (e, d)):
        w = b.trace(theta)
        # 4096 dense samples resolve the fast stretch of a curve (theta2 turns by ~pi over ~|D| rad
        # near theta1 = pi); Newton stops at steps below 1e-12 rad, which leaves up to
        # 1e-12 |dw/dtheta1| of distance: the tolerance scales with the curve's top speed / rho
        speed = np.linalg.norm(a.velocity(dense), axis=-1).max() / P.waypoint_radius(w)
        assert float(P.fit(a, w, n_samples=4096).fit) <= tol * max(1.0, speed)


def test_reversing_the_loop_labels_gives_the_same_curve():
    rng = np.random.default_rng(30)
    for v in random_vectors(rng, 40):
        d = P.Design.from_vector(v)
        e = d.reversed()
        assert (e.a12, e.alpha12, e.scale, e.alpha23) == (d.a12, d.alpha12, d.scale, d.alpha23)
        assert not np.allclose(e.to_vector(), d.to_vector())  # other parameters
        theta = rng.uniform(0, 2 * np.pi, 50)
        theta2 = K.joint_angles(theta, d.a12, d.alpha12)[..., 1]
        w = d.trace(theta)
        # point for point at the mapped phase theta1' = theta2(theta1): closed forms of size |w|
        # through one more 3 x 3 product, so a few ulps of |w|
        np.testing.assert_allclose(e.trace(theta2), w, rtol=0, atol=1e-12 * max(1.0, np.abs(w).max()))
        _same_curve(d, e, 1e-12)
        back = e.reversed()  # an involution
        np.testing.assert_allclose(back.to_vector(), d.to_vector(), rtol=0, atol=1e-12 * max(1.0, np.abs(v).max()))


def test_equivalent_designs_are_the_symmetry_group():
    rng = np.random.default_rng(31)
    for v in random_vectors(rng, 20):
        d = P.Design.from_vector(v)
        orbit = P.equivalent_designs(d)
        assert len(orbit) == 4
        assert orbit[0] is d
        theta = rng.uniform(0, 2 * np.pi, 30)
        theta2 = K.joint_angles(theta, d.a12, d.alpha12)[..., 1]
        w = d.trace(theta)
        atol = 1e-12 * max(1.0, np.abs(w).max())
        for e, phase in zip(orbit[1:], (theta2, -theta, -theta2), strict=True):
            np.testing.assert_allclose(e.trace(phase), w, rtol=0, atol=atol)
            _same_curve(d, e, 1e-12)
        # four distinct parameter sets; each element its own inverse; reversal and flip commute
        vecs = np.array([e.to_vector() for e in orbit])
        assert min(np.abs(vecs[i] - vecs[j]).max() for i in range(4) for j in range(i)) > 1e-6
        for e in orbit[1:]:
            again = P.equivalent_designs(e)
            assert any(np.abs(g.to_vector() - d.to_vector()).max() <= 1e-12 * max(1.0, np.abs(v).max()) for g in again)
        np.testing.assert_allclose(
            d.axes_flipped().reversed().to_vector(),
            orbit[3].to_vector(),
            rtol=0,
            atol=1e-12 * max(1.0, np.abs(v).max()),
        )


def test_a_twist_shift_by_pi_alone_is_another_mechanism():
    """alpha12 + pi (alpha23 then on the principal branch of the new ratio) is not in the orbit: its
    curve differs from every posed copy of the original's (checked against the orbit's curves)."""
    rng = np.random.default_rng(32)
    for v in random_vectors(rng, 5):
        d = P.Design.from_vector(v)
        e = d.replace(alpha12=d.alpha12 + np.pi)
        theta = np.linspace(0, 2 * np.pi, 90, endpoint=False)
        assert all(float(P.fit(g, e.trace(theta), n_samples=1024).fit) > 1e-3 for g in P.equivalent_designs(d))
