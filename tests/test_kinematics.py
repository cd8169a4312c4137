"""Closed-form kinematics: closure, Bennett ratio, the twins agree, derivatives, bad input."""

import numpy as np
import pytest
import torch

from ocon_env import kinematics as K
from ocon_env import kinematics_torch as KT
from ocon_env import lm_solver

# One table drives both twins: random feasible pairs plus the near-singular corners.
_rng = np.random.default_rng(7)
_a, _al = _rng.uniform(0.02, 0.98, 4000), _rng.uniform(0.0, 2 * np.pi, 4000)
_ok = K.alpha23(_a, _al)[1]
RANDOM = list(zip(_a[_ok][:60], _al[_ok][:60], strict=True))
NEAR_SINGULAR = [
    (0.5 - 1e-6, 0.3),
    (0.5 + 1e-6, 2.0),
    (0.49999, 1e-4),
    (0.98, 1e-6),
    (0.98, np.pi - 1e-6),
    (0.98, 2 * np.pi - 1e-6),
    (0.98, 1.5),
    (0.02, 1e-3),
    (0.02, np.pi - 1e-3),
    (0.6, np.pi),
    (0.7, 2 * np.pi - 1e-9),
]
TABLE = RANDOM + NEAR_SINGULAR


def _feasible_table():
    a = np.array([t[0] for t in TABLE])
    al = np.array([t[1] for t in TABLE])
    ok = K.alpha23(a, al)[1]
    return a[ok], al[ok]


def test_table_is_feasible_and_rich():
    a, al = _feasible_table()
    assert len(a) >= len(TABLE) - 2  # near-singular corners stay feasible


def test_closure_residual_below_1e10():
    a, al = _feasible_table()
    theta = K.driving_angles(360)
    res = K.closure_residual(theta, a[:, None], al[:, None])
    assert res.max() <= 1e-10


def test_bennett_ratio_holds():
    a, al = _feasible_table()
    b, ok = K.alpha23(a, al)
    assert ok.all()
    np.testing.assert_allclose(np.sin(al) / a, np.sin(b) / (1 - a), rtol=1e-12, atol=1e-12)


def test_fast_trajectory_equals_transform_chain():
    a, al = _feasible_table()
    theta = K.driving_angles(360)
    t = K.loop_transforms(theta, a[:, None], al[:, None])
    chain = (t[..., 0, :, :] @ t[..., 1, :, :])[..., :3, 3]
    np.testing.assert_allclose(K.trajectory(a, al), chain, atol=1e-12)


def test_joint3_moves_on_circle_about_joint4_axis():
    a, al = _feasible_table()
    p = K.trajectory(a, al)
    centre = np.stack([-(1 - a), 0 * a, 0 * a], -1)[:, None]
    np.testing.assert_allclose(np.linalg.norm(p - centre, axis=-1), a[:, None] * np.ones((1, 360)), atol=1e-12)


@pytest.mark.parametrize("dtype", [torch.float64, torch.float32])
def test_torch_twin_matches_numpy(dtype):
    a, al = _feasible_table()
    ta, tal = torch.tensor(a, dtype=dtype), torch.tensor(al, dtype=dtype)
    ref = K.trajectory(ta.double().numpy(), tal.double().numpy())  # same (rounded) inputs
    got = KT.trajectory(ta, tal).double().numpy()
    err = np.abs(got - ref).max(axis=(-1, -2))
    if dtype == torch.float64:
        assert err.max() <= 1e-11
    else:
        # float32 cannot resolve D = a23 cos(alpha12) - a12 cos(alpha23) within 1e-3 of a12 = 1/2,
        # where D itself is ~1e-6: there it is ill-conditioned, everywhere else accurate.
        regular = np.abs(a - 0.5) > 1e-3
        assert err[regular].max() <= 1e-4


@pytest.mark.parametrize("dtype", [torch.float64, torch.float32])
def test_torch_twin_coupler_point_matches_numpy(dtype):
    a, al = _feasible_table()
    regular = np.abs(a - 0.5) > 1e-3
    a, al = a[regular], al[regular]
    q = [0.1, -0.2, 0.3]
    ta, tal = torch.tensor(a, dtype=dtype), torch.tensor(al, dtype=dtype)
    ref = K.trajectory(ta.double().numpy(), tal.double().numpy(), n_frames=90, point=q)
    got = KT.trajectory(ta, tal, n_frames=90, point=q).double().numpy()
    assert np.abs(got - ref).max() <= (1e-11 if dtype == torch.float64 else 1e-4)
    with pytest.raises(ValueError, match="point"):
        KT.trajectory(ta, tal, point=[1.0, 2.0])


def test_torch_gradients_match_finite_differences():
    a = torch.tensor([0.3, 0.7, 0.85], dtype=torch.float64, requires_grad=True)
    al = torch.tensor([0.4, 2.0, 4.0], dtype=torch.float64, requires_grad=True)

    def f(a_, al_):
        return (KT.trajectory(a_, al_, n_frames=24) ** 2).sum()

    def g(a_, al_):
        return (KT.trajectory(a_, al_, n_frames=24, point=[0.1, -0.2, 0.3]) ** 2).sum()

    assert torch.autograd.gradcheck(f, (a, al), eps=1e-7, atol=1e-6)
    assert torch.autograd.gradcheck(g, (a, al), eps=1e-7, atol=1e-6)


def test_analytic_velocity_matches_central_difference():
    a, al = _feasible_table()
    regular = np.abs(a - 0.5) > 1e-2
    a, al = a[regular], al[regular]
    theta = K.driving_angles(90)
    h = 1e-6
    for point in (None, np.array([0.1, -0.2, 0.3])):
        v = K.velocity(theta, a[:, None], al[:, None], point)
        fd = (
            K.coupler_positions(theta + h, a[:, None], al[:, None], point)
            - K.coupler_positions(theta - h, a[:, None], al[:, None], point)
        ) / (2 * h)
        scale = np.abs(v).max(axis=(-1, -2), keepdims=True) + 1
        assert (np.abs(v - fd) / scale).max() < 1e-5


def test_batched_coupler_point_matches_one_by_one():
    a, al = _feasible_table()
    q = [0.1, -0.2, 0.3]
    batch = K.trajectory(a, al, n_frames=30, point=q)
    assert batch.shape == (len(a), 30, 3)
    for i in (0, 5, len(a) - 1):
        np.testing.assert_allclose(batch[i], K.trajectory(a[i], al[i], n_frames=30, point=q), atol=1e-14)


def test_coupler_point_gives_spatial_curve():
    p = K.trajectory(0.7, 1.0, point=[0.1, 0.2, 0.3])
    centred = p - p.mean(0)
    # a genuine coupler curve is not planar: the smallest singular value is far from zero
    assert np.linalg.svd(centred, compute_uv=False)[-1] > 1e-3
    np.testing.assert_allclose(K.trajectory(0.7, 1.0, point=[0, 0, 0]), K.trajectory(0.7, 1.0), atol=0)


def test_phase_offset_shifts_frames():
    base = K.trajectory(0.7, 1.0, n_frames=360)
    shifted = K.trajectory(0.7, 1.0, n_frames=360, phase=2 * np.pi * 5 / 360)
    np.testing.assert_allclose(shifted[:-5], base[5:], atol=1e-12)


def test_closed_form_matches_lm_solver():
    rng = np.random.default_rng(11)
    done = 0
    while done < 20:
        a, al = rng.uniform(0.02, 0.98), rng.uniform(0, 2 * np.pi)
        if not K.alpha23(a, al)[1]:
            continue
        pos, _, ok = lm_solver.solve_trajectory(a, al, n_frames=36)
        assert ok.all()
        assert np.abs(pos - K.trajectory(a, al, n_frames=36)).max() <= 1e-8
        done += 1


@pytest.mark.parametrize(
    "a12, alpha12, match",
    [
        (0.0, 1.0, "a12"),
        (1.0, 1.0, "a12"),
        (-0.2, 1.0, "a12"),
        (np.nan, 1.0, "a12"),
        (0.5, np.inf, "alpha12"),
        ("x", 1.0, "a12"),
        (np.ones(3) * 0.6, np.ones(2), "broadcast"),
        (0.3, 1.0, "infeasible"),
    ],
)
def test_bad_input_raises_named_error(a12, alpha12, match):
    with pytest.raises(ValueError, match=match):
        K.trajectory(a12, alpha12)


def test_bad_frames_and_point():
    with pytest.raises(ValueError, match="n_frames"):
        K.trajectory(0.7, 1.0, n_frames=0)
    with pytest.raises(ValueError, match="point"):
        K.trajectory(0.7, 1.0, point=[1.0, 2.0])
    with pytest.raises(ValueError, match="phase"):
        K.trajectory(0.7, 1.0, phase=np.nan)
    with pytest.raises(ValueError, match="infeasible"):
        K.Bennett(0.3, 1.0)
    with pytest.raises(ValueError, match=r"infeasible \(a12, alpha12\) pair\(s\) \(Gate 1\)"):
        KT.trajectory(torch.tensor([0.3]), torch.tensor([1.0]))


def test_mask_reports_infeasible_without_nan():
    b, ok = K.alpha23(np.array([0.3, 0.7]), np.array([1.0, 1.0]))
    assert ok.tolist() == [False, True]
    assert np.isfinite(b).all()
