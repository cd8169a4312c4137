"""The path layer reads Bennett through its mechanism: the kernel's closed forms against the interface's
generic ones (link frames by a D-H product, the Symmetry elements applied as plain frame changes).

Tolerances: the closed forms and the D-H product round differently, by a few ulps of O(1) entries per
product; 1e-12 leaves room while a wrong sign or angle (errors of order 1e-2 and up) fails.
"""

import numpy as np

from ocon_env import mechanisms
from ocon_env import path as P
from ocon_env.path.kernel import KERNEL, MECHANISM

THETA = np.linspace(-np.pi, np.pi, 11)


def random_designs(rng, n: int) -> list[P.Design]:
    shapes = MECHANISM.sample(rng, n)
    return [
        P.Design(
            a,
            al,
            np.exp(rng.normal()),
            rng.normal(0, 0.5, 3),
            P.rotation_matrix(rng.normal(0, 1.5, 3)),
            rng.normal(0, 2, 3),
        )
        for a, al in shapes
    ]


def test_the_path_layer_reads_the_bennett_member_and_its_kernel():
    assert MECHANISM is mechanisms.get("bennett")
    assert KERNEL is MECHANISM.path_kernel
    assert mechanisms.get("goldberg5r").path_kernel is None  # no fast kernel: the generic trace
    for name in ("SHAPE_ROWS", "N_CURVE", "shape", "curve", "newton_sums", "jacobian_local", "excess"):
        assert hasattr(KERNEL, name)


def test_closed_forms_agree_with_the_link_frames():
    rng = np.random.default_rng(40)
    for d in random_designs(rng, 12):
        x = np.array([d.a12, d.alpha12])
        frames = MECHANISM.link_frames(x, THETA)  # (F, 5, 4, 4)
        coupler = frames[:, MECHANISM.coupler_link]
        np.testing.assert_allclose(
            MECHANISM.coupler_trace(x, THETA, d.point), coupler[:, :3, :3] @ d.point + coupler[:, :3, 3], atol=1e-12
        )
        np.testing.assert_allclose(d.base_trace(THETA), MECHANISM.trace(x, THETA, d.point), atol=1e-12)
        np.testing.assert_allclose(
            MECHANISM.coupler_velocity(x, THETA, d.point), MECHANISM.trace_velocity(x, THETA, d.point), atol=1e-12
        )
        # joint j + 1 is the origin of frame j (d = 0)
        np.testing.assert_allclose(MECHANISM.joint_positions(x, THETA), frames[:, :4, :3, 3], atol=1e-12)
        dh = np.array(d.dh_table())
        np.testing.assert_allclose(dh, MECHANISM.dh(x) * [d.scale, 1.0, 1.0], rtol=0, atol=0)


def test_equivalent_designs_are_the_mechanism_symmetries_applied_to_the_pose():
    """Element k of equivalent_designs is the Symmetry k of the member applied as a frame change: the new
    base pose is the old one times ``base``, the new point ``inv(coupler) q``, the shape ``shape``."""
    rng = np.random.default_rng(41)
    for d in random_designs(rng, 12):
        syms = MECHANISM.symmetries(np.array([d.a12, d.alpha12]))
        orbit = P.equivalent_designs(d)
        assert len(orbit) == len(syms)
        pose = np.eye(4)
        pose[:3, :3], pose[:3, 3] = d.scale * d.rotation, d.translation
        for sym, e in zip(syms, orbit, strict=True):
            new = pose @ sym.base
            q = np.linalg.inv(sym.coupler) @ np.append(d.point, 1.0)
            assert (e.a12, e.alpha12) == tuple(sym.shape)
            np.testing.assert_allclose(e.scale * e.rotation, new[:3, :3], atol=1e-12 * d.scale)
            np.testing.assert_allclose(e.translation, new[:3, 3], atol=1e-12 * max(1.0, d.scale))
            np.testing.assert_allclose(e.point, q[:3], atol=1e-12)
            # and the same curve at the mapped input angle (Symmetry.input_joint, input_sign)
            theta = sym.input_sign * MECHANISM.joint_angles(sym.shape, THETA)[:, sym.input_joint]
            np.testing.assert_allclose(e.trace(theta), d.trace(THETA), atol=1e-12 * max(1.0, d.scale))


def test_the_graded_excess_is_zero_exactly_on_the_mechanisms_feasible_shapes():
    rng = np.random.default_rng(42)
    x = np.stack([rng.uniform(-0.2, 1.2, 4000), rng.uniform(0, 2 * np.pi, 4000)], -1)
    excess = KERNEL.excess(x[:, 0], x[:, 1])
    assert (excess >= 0).all() and np.isfinite(excess).all()
    np.testing.assert_array_equal(excess == 0.0, MECHANISM.feasible(x))
    assert [KERNEL.excess_one(float(a), float(b)) for a, b in x[:200]] == excess[:200].tolist()
    feasible = x[MECHANISM.feasible(x)]
    assert KERNEL.all_feasible(feasible[:, 0], feasible[:, 1])
    assert not KERNEL.all_feasible(x[:, 0], x[:, 1])
    a, b = KERNEL.FEASIBLE_SHAPE
    assert bool(MECHANISM.feasible(np.array([a, b])))
