"""Every member of ocon_env.mechanisms against an independent oracle: a textbook D-H product.

Tolerances: a loop of n link transforms with O(1) entries accumulates a few ulps per product, so
closure and frame agreement are ~1e-15 on a generic shape; 1e-12 (the issue's bound) leaves room for
shapes near a family's singular set while a wrong angle or sign (errors of order 1e-2 and up) fails.
Central differences with step h: truncation h^2 |f'''| / 6 ~ 1e-13 plus round-off eps / h ~ 2e-10 at
h = 1e-6, so 1e-7 relative to the value's size.
"""

import numpy as np
import pytest
from dh_oracle import textbook_frames

from ocon_env import kinematics as K
from ocon_env import mechanisms

FAMILIES = mechanisms.names()
THETA = np.linspace(-np.pi, np.pi, 13)


@pytest.fixture(params=FAMILIES)
def family(request):
    m = mechanisms.get(request.param)
    return m, m.sample(np.random.default_rng(7), 24)


def test_registry_names_and_errors():
    assert "bennett" in FAMILIES
    assert mechanisms.get(mechanisms.get("bennett")) is mechanisms.get("bennett")
    with pytest.raises(ValueError, match="unknown mechanism 'nope'; choose one of"):
        mechanisms.get("nope")


def test_joint_angles_close_the_loop_under_a_plain_dh_product(family):
    m, xs = family
    worst = 0.0
    for x in xs:
        rows = m.dh(x)
        assert rows.shape == (m.n_joints, 3)
        for th in THETA:
            q = m.joint_angles(x, th)
            assert q.shape == (m.n_joints,) and q[m.input_joint] == pytest.approx(th)
            end = textbook_frames(q, rows)[-1]
            worst = max(worst, np.abs(end - np.eye(4)).max())
    assert worst <= 1e-12, worst
    assert m.loop_residual(xs[:, None, :], THETA).max() <= 1e-12


def test_link_frames_reproduce_the_traced_points(family):
    m, xs = family
    q = np.array([0.3, -0.2, 0.5])
    for x in xs[:8]:
        frames = m.link_frames(x, THETA)  # (F, n + 1, 4, 4)
        for i, th in enumerate(THETA):
            ref = textbook_frames(m.joint_angles(x, th), m.dh(x))
            np.testing.assert_allclose(frames[i], np.array(ref), atol=1e-12, rtol=0)
            for link in range(1, m.n_joints):
                want = (ref[link] @ np.r_[q, 1.0])[:3]
                np.testing.assert_allclose(m.trace(x, th, q, link=link), want, atol=1e-12, rtol=0)


def test_joint_rates_and_velocity_match_central_differences(family):
    m, xs = family
    h = 1e-6
    q = np.array([0.1, 0.4, -0.3])
    for x in xs[:8]:
        th = THETA[1:-1]
        fd = (m.joint_angles(x, th + h) - m.joint_angles(x, th - h)) / (2 * h)
        fd = (fd + np.pi / h) % (2 * np.pi / h) - np.pi / h  # a joint wrapping by 2 pi inside the step
        np.testing.assert_allclose(m.joint_rates(x, th), fd, atol=1e-7 * (1 + np.abs(fd).max()), rtol=0)
        fdv = (m.trace(x, th + h, q) - m.trace(x, th - h, q)) / (2 * h)
        np.testing.assert_allclose(m.trace_velocity(x, th, q), fdv, atol=1e-7 * (1 + np.abs(fdv).max()), rtol=0)


def test_symmetries_trace_the_identical_curve(family):
    m, xs = family
    q = np.array([0.25, 0.1, -0.4])
    for x in xs[:8]:
        group = m.symmetries(x)
        assert group[0].name == "identity"
        for s in group:
            q_new = (np.linalg.inv(s.coupler) @ np.r_[q, 1.0])[:3]
            th_new = s.input_sign * m.joint_angles(x, THETA)[:, s.input_joint]
            got = (s.base[:3, :3] @ m.trace(s.shape, th_new, q_new).T).T + s.base[:3, 3]
            np.testing.assert_allclose(got, m.trace(x, THETA, q), atol=1e-12, rtol=0, err_msg=s.name)


def test_sampler_and_feasibility_mask(family):
    m, xs = family
    assert xs.shape == (24, m.shape_space.size) and m.feasible(xs).all()
    again = m.sample(np.random.default_rng(7), 24)
    np.testing.assert_array_equal(again, xs)  # same seed, same draws: the sampler owns no global state


def test_bennett_member_is_the_paper_kinematics():
    m = mechanisms.get("bennett")
    xs = m.sample(3, 16)
    theta = K.driving_angles(64)
    traj = K.trajectory(xs[:, 0], xs[:, 1], n_frames=64)
    np.testing.assert_allclose(m.trace(xs[:, None, :], theta), traj, atol=1e-13, rtol=0)
    q = np.array([0.2, -0.1, 0.3])
    np.testing.assert_allclose(
        m.trace(xs[:, None, :], theta, q), K.coupler_positions(theta, xs[:, :1], xs[:, 1:], q), atol=1e-13, rtol=0
    )
    np.testing.assert_allclose(
        m.trace_velocity(xs[:, None, :], theta, q),
        K.velocity(theta, xs[:, :1], xs[:, 1:], q),
        atol=1e-12,
        rtol=0,
    )
    assert not m.feasible(np.array([[0.1, 1.2], [0.0, 0.3], [1.0, 0.3]])).any()
    with pytest.raises(ValueError, match="Gate 1"):
        m.dh(np.array([0.1, 1.5]))


def test_the_papers_lm_closure_generalized_to_n_links_agrees_with_the_closed_form(family):
    """The LM solver, started one radian off the closed form's first frame, converges onto it and tracks it
    over a whole turn: the same configurations to its own tolerance (1e-10 on the residual: 1e-9 in angle
    on these well-conditioned shapes), so the closed form is the loop's solution, not one of its own."""
    from ocon_env.lm_solver import solve_loop

    m, xs = family
    theta = np.linspace(0.0, 2.0 * np.pi, 73)
    for x in xs[:3]:
        exact = m.joint_angles(x, theta)
        others = np.delete(exact[0], m.input_joint) + 0.3
        joints, ok = solve_loop(m, x, theta, tol=1e-10, start=others)
        assert ok.all()
        gap = np.angle(np.exp(1j * (joints - exact)))
        assert np.abs(gap).max() <= 1e-7


def test_mujoco_forward_kinematics_matches_every_family(tmp_path):
    """Each family exported as an n-body chain (ocon_viz.mjcf.Loop), welded shut: with our joint angles
    mj_forward puts the coupler site on our trace and the welded end frame on the base (the same D-H
    product in MuJoCo's quaternions: ~1e-15 of the size; the issue asks <= 1e-9)."""
    mujoco = pytest.importorskip("mujoco")
    from ocon_viz.mjcf import Loop, to_mjcf

    q = np.array([0.2, -0.3, 0.1])
    for name in FAMILIES:
        m = mechanisms.get(name)
        x = m.sample(5, 1)[0]
        theta = np.linspace(0.0, 2.0 * np.pi, 19)
        joints = m.joint_angles(x, theta)
        loop = Loop(m.dh(x), np.eye(4), m.coupler_link, q, joints[0])
        model = mujoco.MjModel.from_xml_string(to_mjcf(loop, closure="weld", name=name))
        data = mujoco.MjData(model)
        site, end = model.site("coupler").id, model.body("end").id
        for k, th in enumerate(theta):
            data.qpos[:] = joints[k]
            mujoco.mj_forward(model, data)
            assert np.abs(data.site_xpos[site] - m.trace(x, th, q)).max() <= 1e-9, name
            assert np.abs(data.xpos[end]).max() <= 1e-9, name
            assert np.abs(data.xmat[end].reshape(3, 3) - np.eye(3)).max() <= 1e-9, name


def test_torch_twin_matches_numpy_and_has_finite_gradients(family):
    """float64 torch against numpy: the same formulas in another library's sin/cos, ~1e-15; 1e-12 fails a
    wrong term. Gradients flow to every shape parameter and agree with central differences (1e-6)."""
    torch = pytest.importorskip("torch")
    m, xs = family
    theta = np.linspace(0.0, 2.0 * np.pi, 16, endpoint=False)
    q = np.array([0.2, -0.1, 0.3])
    xt = torch.tensor(xs[:6], dtype=torch.float64, requires_grad=True)
    got = m.torch_trace(xt, torch.tensor(theta), q)
    np.testing.assert_allclose(got.detach().numpy(), m.trace(xs[:6, None, :], theta, q), atol=1e-12, rtol=0)
    got.sum().backward()
    grad = xt.grad.numpy()
    h, fd = 1e-6, np.zeros_like(grad)
    for k in range(xs.shape[1]):
        e = np.zeros(xs.shape[1])
        e[k] = h
        plus, minus = m.trace((xs[:6] + e)[:, None, :], theta, q), m.trace((xs[:6] - e)[:, None, :], theta, q)
        fd[:, k] = (plus - minus).sum(axis=(-1, -2)) / (2 * h)
    np.testing.assert_allclose(grad, fd, atol=1e-6 * (1 + np.abs(fd).max()), rtol=0)


def test_goldberg_tracked_point_closed_form_matches_the_dh_product():
    """Goldberg's trace of the protocol's point (the joint on axis 4) is its circle in closed form; the
    textbook D-H product's frame-3 origin is the oracle. Both are ~1e-15 of the O(1) size (a few ulps per
    product, and 1 / R >= 1 / min(nB, dB)^2 ~ 4e6 at worst on a feasible shape multiplies no error
    beyond that); 1e-12 fails a wrong sign or term. The shapes of every call broadcast like the D-H path,
    and a batch larger than one block (16,384 points) is filled block by block."""
    from ocon_env.mechanisms.base import Mechanism

    m = mechanisms.get("goldberg5r")
    xs = m.sample(np.random.default_rng(11), 60)
    worst = 0.0
    for x in xs[:12]:
        for th in THETA:
            want = textbook_frames(m.joint_angles(x, th), m.dh(x))[m.coupler_link][:3, 3]
            worst = max(worst, np.abs(m.trace(x, th) - want).max())
    assert worst <= 1e-12, worst
    theta = K.driving_angles(360)
    batch = m.trace(xs[:, None, :], theta)  # 21,600 points: two blocks
    assert batch.shape == (60, 360, 3)
    np.testing.assert_allclose(batch, Mechanism.trace(m, xs[:, None, :], theta), atol=1e-12, rtol=0)
    for x, th in ((xs[0], THETA), (xs[:5], 0.7), (xs[:5, None, None, :], THETA.reshape(1, 13, 1) + THETA)):
        got = m.trace(x, th)
        np.testing.assert_allclose(got, Mechanism.trace(m, x, th), atol=1e-12, rtol=0)
    # the circle of radius b = 1 about the ground axis 5 (through (-(a + c), 0, 0) along (0, sin S, cos S))
    beta, alpha, gamma = xs[0]
    a, c = m.lengths(xs[0])
    rel = batch[0] - np.array([-(a + c), 0.0, 0.0])
    normal = np.array([0.0, np.sin(alpha + gamma), np.cos(alpha + gamma)])
    np.testing.assert_allclose(rel @ normal, 0.0, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(rel, axis=-1), 1.0, atol=1e-12)
    # another point of frame 3, or another link, goes through the link frames
    q = np.array([0.1, 0.2, 0.3])
    np.testing.assert_allclose(m.trace(xs[0], THETA, q), Mechanism.trace(m, xs[0], THETA, q), atol=0, rtol=0)
    with pytest.raises(ValueError, match="infeasible Goldberg"):
        m.trace(np.array([0.5, 0.5, 1.0]), 0.0)  # beta = alpha: Bennett A folded


def test_goldberg_symmetry_group_and_the_reversal_that_is_not_in_it():
    """The four axis flips are the group (the generic test checks identical curves for each); the flip of
    axes 2 and 4 names the same linkage by shape + pi. The loop reversal (= the swap of the two Bennett
    halves) relabels the family into itself, but what moves with the old coupler link 3 is the new link 2:
    checked here through the D-H product (the same ~1e-15 bound as the traces, 1e-12)."""
    m = mechanisms.get("goldberg5r")
    q = np.array([0.3, -0.2, 0.5])

    def frame(twist, offset):  # x reversed, z along the old axis: Bennett's reversal frame, any twist
        f = np.eye(4)
        f[:3, :3] = [[-1.0, 0.0, 0.0], [0.0, -np.cos(twist), np.sin(twist)], [0.0, np.sin(twist), np.cos(twist)]]
        f[0, 3] = offset
        return f

    for x in m.sample(np.random.default_rng(3), 8):
        group = m.symmetries(x)
        assert [s.name for s in group] == ["identity", "axes_flipped", "axes_2_4_flipped", "axes_1_3_5_flipped"]
        assert m.feasible(np.array([s.shape for s in group])).all()
        assert np.allclose(m.lengths(group[2].shape), m.lengths(x), atol=1e-12)  # same a and c
        beta, alpha, gamma = x
        a, c = m.lengths(x)
        swapped = np.array([beta, gamma, alpha])
        np.testing.assert_allclose(m.dh(swapped), m.dh(x)[[3, 2, 1, 0, 4]], atol=1e-12)  # the loop reversed
        base, coupler = frame(alpha + gamma, -(a + c)), frame(gamma, -c)
        th_new = -m.joint_angles(x, THETA)[:, 3]  # the new input, joint 2, is the old joint 4 on axis 4
        q_new = (np.linalg.inv(coupler) @ np.r_[q, 1.0])[:3]
        moved = (base[:3, :3] @ m.trace(swapped, th_new, q_new, link=2).T).T + base[:3, 3]
        np.testing.assert_allclose(moved, m.trace(x, THETA, q), atol=1e-12, rtol=0)
    with pytest.raises(ValueError, match=r"one shape \(3,\)"):
        m.symmetries(m.sample(0, 2))
