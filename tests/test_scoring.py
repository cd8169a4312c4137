"""The shared batched FK scorer against the kinematics and the dataset."""

import numpy as np
import pytest

from ocon_env import dataset as D
from ocon_env import features as F
from ocon_env import kinematics as K
from ocon_env import metrics as M
from ocon_env import scoring as S

C99 = 41.0


@pytest.fixture(scope="module")
def params():
    rng = np.random.default_rng(3)
    a, al = rng.uniform(0.02, 0.98, 3000), rng.uniform(0, 2 * np.pi, 3000)
    ok = K.alpha23(a, al)[1]
    return a[ok][:300], al[ok][:300]


def test_joint3_is_the_normalized_trajectory(params):
    a, al = params
    theta = K.driving_angles(360)
    ref = K.trajectory(a, al) / (1 - a)[:, None, None] / C99
    got = S.joint3(S.a12_to_norm(a, C99)[:, None], al[:, None], theta, C99)
    np.testing.assert_allclose(got, ref, atol=1e-13)


def test_derivative_is_exact(params):
    a, al = params
    an = S.a12_to_norm(a, C99)[:, None]
    theta = K.driving_angles(64)
    _, dp = S.joint3(an, al[:, None], theta, C99, derivative=True)
    ref = K.velocity(theta, a[:, None], al[:, None]) / (1 - a)[:, None, None] / C99
    np.testing.assert_allclose(dp, ref, atol=1e-10 * np.abs(ref).max())


def test_a12_maps_are_inverse(params):
    a, _ = params
    np.testing.assert_allclose(S.a12_to_raw(S.a12_to_norm(a, C99), C99), a, rtol=1e-14)


def test_true_parameters_fit_exactly_fixed_and_free(params):
    a, al = params
    an = S.a12_to_norm(a, C99)
    f = S.features(an, al, C99)
    fit, ok = S.waypoint_fit(an, al, f[..., :3], C99)
    assert ok.all()
    assert fit.max() < 1e-15
    fit, _ = S.waypoint_fit(an, al, f[..., :3], C99, phase="free")
    assert fit.max() < 1e-12
    fit, _ = S.waypoint_fit(an, al, f[..., :3], C99, target_velocity=f[..., 3:6], velocity_weight=1.0)
    assert fit.max() < 1e-12


def test_free_phase_is_below_fixed_and_refined_below_grid(params):
    a, al = params
    an = S.a12_to_norm(a, C99)
    f = S.features(an, al, C99)
    an2, al2 = an * 1.01, al + 0.01
    fixed, _ = S.waypoint_fit(an2, al2, f[..., :3], C99)
    free, _ = S.waypoint_fit(an2, al2, f[..., :3], C99, phase="free")
    assert np.all(free <= fixed + 1e-15)
    coarse, _ = S.waypoint_fit(an2, al2, f[..., :3], C99, phase="free", free_grid=24)
    fine, _ = S.waypoint_fit(an2, al2, f[..., :3], C99, phase="free", free_grid=2000)
    np.testing.assert_allclose(coarse, fine, rtol=1e-3, atol=1e-12)


def test_infeasible_proposals_get_a_finite_graded_penalty():
    fit, ok = S.waypoint_fit(np.array([1e-3, 2e-3, 0.5]), np.array([1.0, 1.0, 1.0]), np.zeros((3, 3)), C99)
    assert ok.tolist() == [False, False, True]
    assert np.isfinite(fit).all()
    assert fit[0] > fit[1] > S.INFEASIBLE_FIT > fit[2]


def test_features_match_dataset_on_clean_samples():
    ds = D.generate(grid_size=31)
    exact = S.features(ds.a12n, ds.alpha12, ds.c99)
    err = np.abs(exact - ds.features)[..., :6].max(axis=(1, 2))  # positions, velocities
    ratio_err = np.abs(exact - ds.features)[..., 6].max(axis=1)  # r = |v| / max |v| amplifies round-off
    raw = K.trajectory(ds.a12, ds.alpha12)
    moved = np.abs(D.lowpass(raw, 72) - raw).max(axis=(1, 2)) / (1 - ds.a12) / ds.c99
    untouched = moved < 1e-12  # samples the low-pass filter left alone (up to FFT round-off)
    assert untouched.mean() > 0.85
    assert err[untouched].max() < 1e-12
    assert ratio_err[untouched].max() < 1e-8


def test_phase_shifts_waypoints():
    an, al = S.a12_to_norm(np.array([0.7]), C99), np.array([1.0])
    shifted = S.features(an, al, C99, phase=np.array([2 * np.pi * F.traj_frame_indices()[1] / 360]))
    # waypoint 0 moved to the angle of the second 64-frame sample
    p = S.joint3(an, al, 2 * np.pi * F.traj_frame_indices()[1] / 360, C99)
    np.testing.assert_allclose(shifted[0, 0, :3], p[0], atol=1e-15)


def test_metrics_wrap_and_twin():
    assert M.wrap_angle(np.pi) == pytest.approx(np.pi)
    assert M.wrap_angle(-np.pi) == pytest.approx(np.pi)
    assert M.alpha12_mae([0.01], [2 * np.pi - 0.01]) == pytest.approx(0.02)
    assert M.alpha12_twin_error(np.array([np.pi - 0.3]), np.array([0.3]))[0] == pytest.approx(0.0)
    assert M.param_mae([1.0], [0.0], [1.5], [0.5]) == pytest.approx(0.5)


def test_bad_targets():
    with pytest.raises(ValueError, match="targets"):
        S.waypoint_fit(0.5, 1.0, np.zeros((3, 2)), C99)
    with pytest.raises(ValueError, match="phase"):
        S.waypoint_fit(0.5, 1.0, np.zeros((3, 3)), C99, phase="sometimes")
    with pytest.raises(ValueError, match="feasible"):
        S.features(np.array([1e-3]), np.array([1.0]), C99)


def test_scalar_fit_agrees_with_batched():
    rng = np.random.default_rng(0)
    a, al = rng.uniform(1e-4, 2.0, 500), rng.uniform(-1.0, 7.0, 500)
    targets = rng.normal(scale=0.05, size=(500, 3, 3))
    theta = np.array([0.3, 1.0, 4.0])
    for th in (None, theta):
        fit, ok = S.waypoint_fit(a, al, targets, C99, theta=th)
        one = [S.fit_one(a[i], al[i], targets[i], C99, theta=th) for i in range(500)]
        np.testing.assert_allclose([f for f, _ in one], fit, rtol=1e-12, atol=1e-15)  # libm vs numpy sin: last bits
        assert [o for _, o in one] == ok.tolist()


def test_twist23_is_a_deprecated_alias_of_alpha23():
    with pytest.warns(DeprecationWarning, match="twist23 is deprecated: use ocon_env.scoring.alpha23"):
        old = S.twist23(0.02, 1.0, 41.0)
    new = S.alpha23(0.02, 1.0, 41.0)
    for a, b in zip(old, new, strict=True):
        assert np.array_equal(a, b)
