"""Bricard 6R (line- and plane-symmetric): conditions, mobility, continuation through turning points.

Tolerances: the D-H read-off and a 6-link product of O(1) entries are a few ulps (~1e-15) each, the
read-off's common normals growing round-off by at most 1 / sin^2 alpha <= 400 inside the sampler's box
(measured worst 2.4e-13 over 2,000 draws of each type), so conditions and closure are checked at 1e-12,
the issue's bound, on draws inside that box, while a wrong sign or index is O(0.1).
A mobile loop's closure Jacobian has sigma_6 at round-off (~1e-15 of sigma_1); a rigid one has it O(1e-2)
and up, so 1e-6 separates them by orders of magnitude either way.
"""

import numpy as np
import pytest

from ocon_env import mechanisms
from ocon_env.mechanisms.base import chain_frames
from ocon_env.mechanisms.bricard import (
    dh_from_axes,
    is_crank,
    line_symmetric_axes,
    plane_symmetric_axes,
    sampler_rejects,
)
from ocon_env.mechanisms.continuation import STEP_MAX, closure, correct, residual_max, tangent

KINDS = {"bricard-line": line_symmetric_axes, "bricard-plane": plane_symmetric_axes}


def _wrap(a):
    return np.angle(np.exp(1j * a))


def _symmetric_gap(name, q):
    """How far configurations are from the type's symmetric motion (line: theta_i = theta_{i+3};
    plane: theta_6 = theta_2, theta_5 = theta_3), max over rows."""
    if name == "bricard-line":
        return np.abs(_wrap(q[..., :3] - q[..., 3:])).max()
    return np.abs(_wrap(q[..., [5, 4]] - q[..., [1, 2]])).max()


@pytest.mark.parametrize("name", KINDS)
def test_geometry_meets_the_condition_and_closes(name):
    m = mechanisms.get(name)
    points, dirs = KINDS[name](np.random.default_rng(4), 300)
    dh, q, base = dh_from_axes(points, dirs)
    keep = ~np.logical_or(*sampler_rejects(dh))
    assert keep.sum() >= 100
    points, dirs, dh, q, base = points[keep], dirs[keep], dh[keep], q[keep], base[keep]
    x, err = m.shape_of_dh(dh)
    assert err.max() <= 1e-12
    assert residual_max(dh, q).max() <= 1e-12
    assert _symmetric_gap(name, q) <= 1e-12
    frames = base[:, None] @ chain_frames(dh, q)  # frame j - 1 has its z on axis j
    along = np.cross(frames[:, :6, :3, 2], dirs / np.linalg.norm(dirs, axis=-1, keepdims=True))
    assert np.abs(along).max() <= 1e-12
    off = np.cross(frames[:, :6, :3, 3] - points, frames[:, :6, :3, 2])  # the origin lies on the axis
    assert np.abs(off).max() <= 1e-12
    s = tangent(closure(dh, q)[1])[1]
    assert (s[:, -1] <= 1e-12 * s[:, 0]).all()  # mobile: nullity 1 ...
    assert np.median(s[:, -2] / s[:, 0]) > 1e-3  # ... and typically not 2


def test_random_6r_controls_do_not_move():
    rng = np.random.default_rng(5)
    points, dirs = rng.uniform(-1, 1, (300, 6, 3)), rng.normal(size=(300, 6, 3))
    dh, q, _ = dh_from_axes(points, dirs)
    keep = ~np.logical_or(*sampler_rejects(dh))
    assert keep.sum() >= 100
    dh, q = dh[keep], q[keep]
    assert residual_max(dh, q).max() <= 1e-12  # assembled by construction ...
    s = tangent(closure(dh, q)[1])[1]
    assert (s[:, -1] > 1e-6 * s[:, 0]).all()  # ... but rigid: closure Jacobian nullity 0


@pytest.mark.parametrize("name", KINDS)
def test_sampler_counts_and_cranks(name):
    m = mechanisms.get(name)
    x, counts = m.sample_with_counts(np.random.default_rng(8), 6)
    assert counts["kept"] == 6 and counts["drawn"] >= 6 + sum(
        v for k, v in counts.items() if k not in ("drawn", "kept")
    )
    assert counts["condition"] == 0  # geometry always meets the condition
    for row in x:
        c = m.cycle(row)
        assert is_crank(c, 0) and c.ok
        assert _symmetric_gap(name, c.q) <= 1e-12  # the traced branch is the symmetric motion


def _rocking(name):
    m = mechanisms.get(name)
    x, counts = m.sample_with_counts(np.random.default_rng(21), 12, crank=False)
    rocks = [r for r in x if m.cycle(r).winding[0] == 0]
    assert rocks, counts
    return m, rocks[0]


@pytest.mark.parametrize("name", KINDS)
def test_turning_point_instance_is_traced_without_a_branch_jump(name):
    """A rocking input: the trace passes both of its turning points (the input's tangent entry changes sign),
    every point closes, consecutive points are at most one accepted step apart (step <= STEP_MAX plus a
    corrector move <= STEP_MAX / 2), the symmetric relation holds all along (a jump to another assembly
    branch breaks it), and the cycle returns to its start."""
    m, x = _rocking(name)
    c = m.cycle(x)
    dh = m.dh(x)
    assert residual_max(np.broadcast_to(dh, (len(c.q), 6, 3)), c.q).max() <= 1e-12
    assert np.linalg.norm(np.diff(c.q, axis=0), axis=-1).max() <= 1.5 * STEP_MAX
    sign = np.sign(c.tangent[:, 0])
    assert np.count_nonzero(sign[1:] != sign[:-1]) >= 2
    assert _symmetric_gap(name, c.q) <= 1e-12
    np.testing.assert_allclose(_wrap(c.q[-1] - c.q[0]), 0.0, atol=1e-12)
    lo, hi, full = m.input_range(x)
    assert not full and hi > lo
    inside = np.linspace(lo, hi, 41)[1:-1]
    q = m.joint_angles(x, inside)
    assert np.isfinite(q).all()
    assert residual_max(np.broadcast_to(dh, (len(inside), 6, 3)), q).max() <= 1e-12
    # the ascending half: each angle's configuration is on the cycle between the minimum and the maximum
    assert np.isnan(m.joint_angles(x, hi + 0.05)).all() and np.isnan(m.joint_angles(x, lo - 0.05)).all()
    # rates against central differences, away from the turning points (h = 1e-6: error ~1e-10 x rates)
    th = inside[5:-5]
    h = 1e-6
    fd = _wrap(m.joint_angles(x, th + h) - m.joint_angles(x, th - h)) / (2 * h)
    np.testing.assert_allclose(m.joint_rates(x, th), fd, atol=1e-6 * (1 + np.abs(fd).max()), rtol=0)


@pytest.mark.parametrize("name", KINDS)
def test_scipy_closure_solve_from_a_nearby_start_agrees(name):
    """scipy's least_squares on the five other joints (input held), started 0.05 rad off our configuration,
    lands on it, and so does our own corrector from the same start: residuals at round-off with
    sigma_5 >= 1e-3 sigma_1 make angles agree to ~1e-12; 1e-9."""
    from scipy.optimize import least_squares

    m = mechanisms.get(name)
    x = m.sample(np.random.default_rng(7), 2)
    theta = np.linspace(-3.0, 3.0, 7)
    for row in x:
        dh = m.dh(row)
        ours = m.joint_angles(row, theta)
        for th, q in zip(theta, ours, strict=True):

            def res(v, th=th, dh=dh):
                return closure(dh, np.insert(v, 0, th))[0]

            start = q + np.r_[0.0, np.full(5, 0.05)]
            sol = least_squares(res, start[1:], method="lm", xtol=1e-15, ftol=1e-15, gtol=1e-15)
            assert np.abs(sol.fun).max() <= 1e-12
            assert np.abs(_wrap(sol.x - q[1:])).max() <= 1e-9
            # our corrector (Gauss-Newton, input held) from the very same start lands on the same point
            mine, res_max, _ = correct(dh[None], start[None], None, iters=12, fixed=0)
            assert res_max[0] <= 1e-12
            assert np.abs(_wrap(mine[0, 1:] - sol.x)).max() <= 1e-9


@pytest.mark.parametrize("name", KINDS)
def test_mujoco_agrees_on_a_rocking_instance(name):
    """The welded MuJoCo chain with our joint angles inside the rocking range closes (<= 1e-9, as in
    tests/test_mechanisms.py) and puts the coupler site on our trace."""
    mujoco = pytest.importorskip("mujoco")
    from ocon_viz.mjcf import Loop, to_mjcf

    m, x = _rocking(name)
    lo, hi, _ = m.input_range(x)
    theta = np.linspace(lo, hi, 15)[1:-1]
    joints = m.joint_angles(x, theta)
    p = np.array([0.2, -0.3, 0.1])
    model = mujoco.MjModel.from_xml_string(to_mjcf(Loop(m.dh(x), np.eye(4), 3, p, joints[0]), closure="weld"))
    data = mujoco.MjData(model)
    site, end = model.site("coupler").id, model.body("end").id
    for k, th in enumerate(theta):
        data.qpos[:] = joints[k]
        mujoco.mj_forward(model, data)
        assert np.abs(data.site_xpos[site] - m.trace(x, th, p)).max() <= 1e-9
        assert np.abs(data.xpos[end]).max() <= 1e-9
        assert np.abs(data.xmat[end].reshape(3, 3) - np.eye(3)).max() <= 1e-9


def test_bad_shapes_raise():
    m = mechanisms.get("bricard-line")
    with pytest.raises(ValueError, match="infeasible bricard-line"):
        m.dh(np.array([0.7, 0.6, 1.0, 1.0, 1.0, 0.0, 0.0, 0.0]))  # a1 = 1 - a2 - a3 < 0
    with pytest.raises(ValueError, match=r"shape must have shape \(\.\.\., 7\)"):
        mechanisms.get("bricard-plane").dh(np.zeros(8))
    assert not m.feasible(np.array([0.3, 0.3, 0.0, 1.0, 1.0, 0.0, 0.0, 0.0]))  # axes 1, 2 parallel
