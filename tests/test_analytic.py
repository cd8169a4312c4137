"""The closed-form inverse (agents.analytic): exact over the whole domain, both twins, batched."""

import numpy as np
import pytest

import agents
from agents.problem import default_dataset
from ocon_env import scoring as S
from ocon_env.metrics import alpha12_twin_error, wrap_angle

C99 = 41.0


@pytest.fixture(scope="module")
def test_split():
    ds = default_dataset()
    te = ds.split("test")
    a12n = S.a12_to_norm(te.a12, ds.c99)
    return a12n, te.alpha12, S.features(a12n, te.alpha12, ds.c99), ds.c99


def _feasible_domain(n, seed, lo=0.02, hi=0.98):
    rng = np.random.default_rng(seed)
    a12 = rng.uniform(lo, hi, 4 * n)
    alpha12 = rng.uniform(0.0, 2 * np.pi, 4 * n)
    a12n = S.a12_to_norm(a12, C99)
    ok = S.alpha23(a12n, alpha12, C99)[1]
    return a12n[ok][:n], alpha12[ok][:n]


def test_exact_on_the_test_split(test_split):
    a12n, alpha12, X, c99 = test_split
    r = agents.synthesize(X, "analytic")
    assert r.success.all()
    assert np.max(np.abs(r.a12n - a12n)) <= 1e-12
    assert np.max(np.abs(wrap_angle(r.alpha12 - alpha12))) <= 1e-12
    assert np.max(r.fit) <= 1e-13
    assert not r.twin_ambiguous.any()


def test_both_twins_recovered():
    a12n, alpha12 = _feasible_domain(2000, 1)
    twin = np.mod(np.pi - alpha12, 2 * np.pi)  # same circle, other phase: feasible too
    for al in (alpha12, twin):
        r = agents.synthesize(S.features(a12n, al, C99), "analytic", c99=C99)
        assert r.success.all()
        assert np.max(np.abs(r.a12n - a12n)) <= 1e-12
        good = np.abs(np.cos(al)) > 1e-3  # well conditioned (the twins have not collapsed)
        assert np.max(np.abs(wrap_angle(r.alpha12 - al))[good]) <= 1e-12
        assert np.max(np.abs(wrap_angle(r.alpha12 - al))) <= 1e-9


@pytest.mark.parametrize(
    "a12, alpha12",
    [
        (0.5, np.pi / 2),
        (0.3, np.arcsin(0.3 / 0.7)),
        (0.7, 1e-3),
        (0.98, np.pi - 1e-6),
        (0.02, 2 * np.pi - 1e-4),
        (0.6, np.pi),
    ],
)
def test_near_singular_corners(a12, alpha12):
    a12n = float(S.a12_to_norm(a12, C99))
    r = agents.synthesize(S.features(a12n, alpha12, C99), "analytic", c99=C99)
    assert np.isfinite([r.a12n, r.alpha12]).all()
    assert r.fit <= 1e-9
    assert abs(r.a12n - a12n) <= 1e-9


def test_positions_only_and_more_waypoints():
    a12n, alpha12 = _feasible_domain(300, 2)
    for n_wp in (2, 3, 5, 12):
        X = S.features(a12n, alpha12, C99, n_waypoints=n_wp)
        r = agents.synthesize(X[..., :3], "analytic", c99=C99)
        assert np.max(np.abs(r.a12n - a12n)) <= 1e-12
        if n_wp == 2:  # theta1 = 0 and pi put the point at theta2 = pi and 0: on the x axis, any alpha12 fits
            assert all("undetermined" in m for m in r.message)
            assert r.fit.max() <= 1e-12
        else:
            good = np.abs(np.cos(alpha12)) > 1e-3
            assert np.max(np.abs(wrap_angle(r.alpha12 - alpha12))[good]) <= 1e-12


def test_explicit_theta_and_phase():
    a12n, alpha12 = _feasible_domain(200, 3)
    theta = np.array([0.3, 1.1, 2.9, 4.4])
    P = S.joint3(a12n[:, None], alpha12[:, None], theta, C99)
    r = agents.synthesize(P, "analytic", c99=C99, theta=theta)
    good = np.abs(np.cos(alpha12)) > 1e-3
    assert np.max(np.abs(wrap_angle(r.alpha12 - alpha12))[good]) <= 1e-12
    assert r.success.all()


def test_free_phase_up_to_the_twin():
    a12n, alpha12 = _feasible_domain(300, 4)
    X = S.features(a12n, alpha12, C99)
    rng = np.random.default_rng(0)
    theta = np.sort(rng.uniform(0, 2 * np.pi, (300, 3)), axis=1)  # unknown to the solver
    P = S.joint3(a12n[:, None], alpha12[:, None], theta, C99)
    r = agents.synthesize(P, "analytic", c99=C99, phase="free")
    assert np.max(np.abs(r.a12n - a12n)) <= 1e-12
    assert np.max(alpha12_twin_error(r.alpha12, alpha12)) <= 1e-9
    assert r.twin_ambiguous.all() or np.all(r.twin_ambiguous | (alpha12_twin_error(r.alpha12, alpha12) < 1e-9))
    # with velocities the twin is picked where the velocities tell the twins apart
    rv = agents.synthesize(X, "analytic", c99=C99, phase="free")
    right = np.abs(wrap_angle(rv.alpha12 - alpha12)) <= 1e-9
    assert np.all(right | rv.twin_ambiguous)
    assert right.mean() > 0.99  # the dataset stencil reproduces the right twin's velocities to round-off


def test_noisy_waypoints_least_squares():
    a12n, alpha12 = _feasible_domain(200, 5, lo=0.3, hi=0.9)
    X = S.features(a12n, alpha12, C99, n_waypoints=8)[..., :3]
    noise = 1e-6 * np.random.default_rng(1).standard_normal(X.shape)
    r = agents.synthesize(X + noise, "analytic", c99=C99, fit_tol=1e-4)
    assert np.isfinite(r.a12n).all()
    assert np.isfinite(r.alpha12).all()
    assert np.median(np.abs(r.a12n - a12n)) < 1e-5
    assert np.median(np.abs(wrap_angle(r.alpha12 - alpha12))) < 1e-3
    assert np.median(r.fit) < 1e-5


def test_degenerate_waypoints_fail_cleanly():
    on_axis = np.array([[0.1, 0, 0], [-0.1, 0, 0], [0.05, 0, 0]])
    r = agents.synthesize(on_axis, "analytic", c99=C99)
    assert not r.success
    assert "undetermined" in r.message
    assert np.isfinite([r.a12, r.alpha12, r.fit]).all()
    at_centre = np.tile([-1.0 / C99, 0.0, 0.0], (3, 1))
    r = agents.synthesize(at_centre, "analytic", c99=C99)
    assert not r.success
    assert np.isfinite([r.a12, r.alpha12, r.fit]).all()
    collinear = np.array([[0.0, 0.1, 0.1], [0.0, 0.2, 0.2], [0.0, 0.3, 0.3]])
    r = agents.synthesize(collinear, "analytic", c99=C99)
    assert not r.success
    assert np.isfinite([r.a12, r.alpha12, r.fit]).all()
