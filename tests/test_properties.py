"""Property-based tests (hypothesis) over the whole feasible domain, near-singular corners included."""

import numpy as np
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from ocon_env import features as F
from ocon_env import kinematics as K
from ocon_env import metrics as M
from ocon_env import scoring as S

SETTINGS = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])

# a12 anywhere in (0, 1), with extra weight on the corners 0.02, 0.5, 0.98 and the domain edges
a12_values = st.one_of(
    st.floats(1e-3, 1 - 1e-3),
    st.sampled_from([0.02, 0.48, 0.52, 0.98]).flatmap(lambda c: st.floats(c - 1e-6, c + 1e-6)),
    st.floats(0.5 - 1e-4, 0.5 + 1e-4).filter(lambda x: abs(x - 0.5) > 1e-9),
)
# alpha12 anywhere, with extra weight near 0, pi, 2 pi
alpha12_values = st.one_of(
    st.floats(0.0, 2 * np.pi),
    st.sampled_from([0.0, np.pi, 2 * np.pi]).flatmap(lambda c: st.floats(c - 1e-7, c + 1e-7)),
)


def _feasible(a12, alpha12):
    return bool(K.alpha23(a12, alpha12)[1])


@SETTINGS
@given(a12_values, alpha12_values, st.floats(0, 2 * np.pi))
def test_closure_and_bennett_ratio(a12, alpha12, theta1):
    assume(_feasible(a12, alpha12))
    assert K.closure_residual(theta1, a12, alpha12) <= 1e-10
    b = K.alpha23(a12, alpha12)[0]
    assert abs(np.sin(alpha12) / a12 - np.sin(b) / (1 - a12)) <= 1e-9 * max(1.0, 1 / a12)


@SETTINGS
@given(a12_values, alpha12_values)
def test_trajectory_finite_closed_and_on_circle(a12, alpha12):
    assume(_feasible(a12, alpha12))
    p = K.trajectory(a12, alpha12, n_frames=72)
    assert np.isfinite(p).all()
    radius = np.linalg.norm(p - np.array([-(1 - a12), 0, 0]), axis=-1)
    np.testing.assert_allclose(radius, a12, atol=1e-12)


@SETTINGS
@given(a12_values, alpha12_values)
def test_feasibility_mask_is_exactly_gate_one(a12, alpha12):
    ratio = (1 - a12) / a12 * np.sin(alpha12)
    b, ok = K.alpha23(a12, alpha12)
    assert bool(ok) == (abs(ratio) <= 1)
    assert np.isfinite(b)


@SETTINGS
@given(st.floats(0.021, 0.979), alpha12_values, st.floats(20.0, 60.0))
def test_normalization_and_features(a12, alpha12, c99):
    assume(_feasible(a12, alpha12))
    an = S.a12_to_norm(a12, c99)
    assert abs(S.a12_to_raw(an, c99) - a12) <= 1e-13
    f = S.features(np.array([an]), np.array([alpha12]), c99)
    assert f.shape == (1, 3, 7)
    assert np.isfinite(f).all()
    r = f[0, :, 6]
    assert np.all((r >= 0) & (r <= 1))
    assert r.max() == 1.0
    # stage 1 + stage 2: the normalized point is the raw one divided by a23 c99
    raw = K.trajectory(a12, alpha12)[F.traj_frame_indices()[F.waypoint_indices()]]
    np.testing.assert_allclose(f[0, :, :3], raw / (1 - a12) / c99, atol=1e-12 / c99 / (1 - a12))


@SETTINGS
@given(st.floats(-50, 50), st.integers(-5, 5))
def test_wrap_angle(delta, turns):
    w = M.wrap_angle(delta)
    assert -np.pi < w <= np.pi
    assert abs(np.sin(w) - np.sin(delta)) < 1e-9
    assert abs(np.cos(w) - np.cos(delta)) < 1e-9
    assert abs(M.wrap_angle(delta + 2 * np.pi * turns) - w) < 1e-9 or abs(abs(w) - np.pi) < 1e-9


@SETTINGS
@given(st.floats(0, 2 * np.pi), st.floats(-1e-9, 1e-9))
def test_alpha12_mae_is_zero_across_the_seam(alpha, eps):
    assert M.alpha12_mae([alpha + eps], [alpha + 2 * np.pi]) <= 2e-9


@SETTINGS
@given(st.floats(1e-4, 2.0), st.floats(-10, 10), st.integers(2, 6), st.floats(30, 45))
def test_scorer_never_nan(a12n, alpha12, n_wp, c99):
    targets = np.zeros((n_wp, 3))
    fit, ok = S.waypoint_fit(np.array(a12n), np.array(alpha12), targets, c99)
    assert np.isfinite(fit)
    fit_free, _ = S.waypoint_fit(np.array(a12n), np.array(alpha12), targets, c99, phase="free")
    assert np.isfinite(fit_free)
    assert not ok or fit_free <= fit + 1e-12
