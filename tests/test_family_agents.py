"""The paper's task on another family (Goldberg 5R) through agents.synthesize(..., mechanism=...)."""

import numpy as np
import pytest

import agents
from agents import goldberg_analytic as GA
from agents.family_problem import make_shape_problem
from agents.registry import REGISTRY
from ocon_env import features as F
from ocon_env import mechanisms
from ocon_env.protocol import Protocol
from tests.dh_oracle import textbook_frames

G = "goldberg5r"
C99 = 4.0  # any positive frame divisor: the family dataset's is not needed to test the solvers
# A fit is round-off where it is a few hundred ulps of the unit-size positions: 1e-12 leaves three orders
# of margin above the 1e-15 the closed form reaches and stays three below the success threshold 1e-9.
ROUND_OFF = 1e-12


@pytest.fixture(scope="module")
def mech():
    return mechanisms.get(G)


def _problems(mech, seed, n):
    x = mech.sample(seed, n)
    return x, Protocol(mech, C99).features(x)


def _oracle_points(mech, x, theta):
    """The tracked point (joint on axis 4 = origin of frame 3) by a textbook D-H product, in the frame;
    and the loop's closure error (F_5 against the identity)."""
    pts, closure = [], 0.0
    for t in theta:
        f = textbook_frames(mech.joint_angles(x, t), mech.dh(x))
        pts.append(f[mech.coupler_link][:3, 3] / C99)
        closure = max(closure, np.abs(f[-1] - np.eye(4)).max())
    return np.array(pts), closure


def test_path_invariants_are_the_circle_of_the_docstring(mech):
    # L = a + c, S = alpha + gamma, K_B read off exact waypoints agree with the shape's to round-off, on
    # one of the two plane orientations (S, K_B) or (S + pi, -K_B), which describe the same points
    x, f = _problems(mech, 5, 50)
    inv = GA.path_invariants(f[..., :3], np.broadcast_to(F.waypoint_angles(3), (50, 3)), C99)
    beta, alpha, gamma = x.T
    a, c = mech.lengths(x)
    k_b = np.sin(0.5 * (beta + gamma)) / np.sin(0.5 * (beta - gamma))
    assert np.allclose(inv["L"], a + c, atol=1e-9)  # |L| up to 6: 1e-9 is 1e5 ulps of slack for the fit
    wrapped = np.abs(np.angle(np.exp(1j * (inv["S"] - (alpha + gamma)[:, None]))))
    side = np.argmin(wrapped, axis=1)
    assert wrapped[np.arange(50), side].max() < 1e-9
    assert np.allclose(inv["K"][np.arange(50), side], k_b, rtol=1e-7)  # K_B's condition number reaches 1e2


def test_analytic_solves_and_returns_every_solution(mech):
    x, f = _problems(mech, 11, 40)
    res = agents.synthesize(f, "analytic", mechanism=G, c99=C99)
    assert res.mechanism == G and res.x.shape == (40, 3)
    assert res.success.all() and res.fit.max() < ROUND_OFF
    theta = F.waypoint_angles(3)
    for i in range(40):
        sols = res[i].solutions
        assert 1 <= len(sols) <= 8 and np.array_equal(sols[0], res[i].x)
        # every solution is a distinct linkage that closes and reproduces the targets (an independent
        # D-H product); the true shape is one of them
        diff = np.abs(np.angle(np.exp(1j * (sols[:, None] - sols[None])))).max(-1)
        assert np.all(diff[~np.eye(len(sols), dtype=bool)] > 1e-7)
        for s in sols:
            pts, closure = _oracle_points(mech, s, theta)
            assert closure < ROUND_OFF and np.abs(pts - f[i, :, :3]).max() < ROUND_OFF
        assert np.abs(np.angle(np.exp(1j * (sols - x[i])))).max(-1).min() < 1e-7  # quartic roots: 1e-8 rad


def test_analytic_inverse_is_not_unique(mech):
    # the protocol's path depends on (a + c, alpha + gamma, K_B) only: most problems hold several exact
    # linkages (the module docstring's measurement; here a smaller sample)
    _, f = _problems(mech, 1, 200)
    n = agents.synthesize(f, "analytic", mechanism=G, c99=C99).n_solutions
    assert n.min() >= 2 and np.mean(n >= 4) > 0.5


@pytest.mark.parametrize("method", ["multistart_lm", "de", "cma"])
def test_searches_solve_generated_problems(mech, method):
    _, f = _problems(mech, 3, 2)
    res = agents.synthesize(f, method, mechanism=G, c99=C99, rng=0)
    assert res.success.all(), res.message
    assert (res.nfev > 0).all() and res.mechanism == G


def test_lm_batch_from_a_nearby_start(mech):
    x, f = _problems(mech, 8, 6)
    start = x + 0.02  # 0.02 rad off in every angle: inside the basin of LM on these shapes
    res = agents.synthesize(f, "lm_batch", mechanism=G, c99=C99, x0=start)
    assert res.success.all() and res.fit.max() < ROUND_OFF


class StandInPrior:
    """A prior stand-in until oconnet-goldberg5r ships: the truth moved by 0.03 rad, and an infeasible guess."""

    c99 = 2.0 * C99  # trained in another frame: the method must rescale the features into it

    def __init__(self, truth):
        self.truth = truth

    def predict(self, feats):
        assert feats.shape[-1] == 7
        near = self.truth + 0.03
        bad = np.zeros_like(self.truth)  # beta = 0: parallel axes, replaced by a sampler draw
        return {"shape": np.stack([near, bad], 1)}


def test_oconnet_lm_with_a_stand_in_prior(mech):
    x, f = _problems(mech, 21, 8)
    res = agents.synthesize(f, "oconnet+lm", mechanism=G, c99=C99, model=StandInPrior(x), rng=0)
    assert res.success.all() and res.fit.max() < ROUND_OFF
    assert (res.prior_replaced == 1).all()
    one = agents.synthesize(f, "oconnet", mechanism=G, c99=C99, model=StandInPrior(x), rng=0)
    assert np.allclose(one.x, np.mod(x + 0.03, 2 * np.pi)) and not one.success.any()  # the first guess, as is


def test_bad_mechanism_method_pairs_refused(mech):
    _, f = _problems(mech, 0, 1)
    with pytest.raises(ValueError, match="does not apply to 'goldberg5r'.*multistart_lm"):
        agents.synthesize(f[0], "atlas", mechanism=G, c99=C99)
    with pytest.raises(ValueError, match="does not apply"):
        agents.synthesize(f[0], "no-such-method", mechanism=G, c99=C99)
    with pytest.raises(ValueError, match="unknown mechanism"):
        agents.synthesize(f[0], "analytic", mechanism="bricard-9r", c99=C99)
    with pytest.raises(ValueError, match="phase='fixed' only"):
        agents.synthesize(f[0], "analytic", mechanism=G, c99=C99, phase="free")
    with pytest.raises(ValueError, match="unknown option"):
        agents.synthesize(f[0], "analytic", mechanism=G, c99=C99, starts=3)
    with pytest.raises(ValueError, match="needs a start x0"):
        agents.synthesize(f[0], "lm_batch", mechanism=G, c99=C99)
    with pytest.raises(ValueError, match="infeasible"):
        agents.synthesize(f[0], "lm_batch", mechanism=G, c99=C99, x0=np.zeros(3))


def test_registry_says_which_methods_serve_a_family():
    names = agents.methods(mechanism=G)
    assert {"analytic", "multistart_lm", "de", "cma", "oconnet+lm"} <= set(names)
    assert all(G in REGISTRY[n].mechanisms for n in names)
    assert "atlas" not in names and "atlas" in agents.methods()
    assert set(agents.methods(available=True, mechanism=G)) <= set(names)


def test_bennett_default_unchanged():
    from ocon_env.scoring import features

    w = features(0.3, 1.0, c99=41.0)
    default = agents.synthesize(w, "analytic", c99=41.0)
    named = agents.synthesize(w, "analytic", c99=41.0, mechanism="bennett")
    assert default.mechanism == named.mechanism == "bennett"
    assert default.a12n == named.a12n and default.alpha12 == named.alpha12 and default.fit == named.fit
    assert np.array_equal(default.x, [default.a12, default.alpha12])
    assert abs(default.a12n - 0.3) < ROUND_OFF and abs(default.alpha12 - 1.0) < ROUND_OFF


def test_shape_problem_checks_its_frame():
    with pytest.raises(ValueError, match="c99"):
        make_shape_problem(np.zeros((3, 7)), G, c99=-1.0)


def test_analytic_at_a_double_root(mech):
    # a grid shape of the dataset's test split: beta = 3 pi / 2, alpha = gamma gives the quartic a double
    # root (a complex pair +-5e-8 i), where an unguarded Newton step on f' ~ 0 threw the root 0.12 away
    x = np.array([1.5 * np.pi, 3.85559098, 3.85559098])
    assert mech.feasible(x)
    res = agents.synthesize(Protocol(mech, C99).features(x), "analytic", mechanism=G, c99=C99)
    assert res.success and res.fit < ROUND_OFF
    assert np.abs(np.angle(np.exp(1j * (res.solutions - x)))).max(-1).min() < 1e-7


@pytest.mark.parametrize("method", ["de", "cma", "multistart_lm"])
def test_budget_caps_the_evaluations(mech, method):
    _, f = _problems(mech, 3, 2)
    res = agents.synthesize(f, method, mechanism=G, c99=C99, rng=0, budget=300)
    assert (res.nfev <= 300).all() and (res.nfev > 0).all()


def test_shipped_goldberg_prior_solves_test_problems(mech):
    from agents import family_prior

    if not family_prior.prior_available(G):
        pytest.skip("oconnet-goldberg5r is not shipped in this tree")
    from ocon_env import family_data

    ds = family_data.default(G).split("test")
    x = ds.shape[:30]
    res = agents.synthesize(Protocol(mech, ds.c99).features(x), "oconnet+lm", mechanism=G, c99=ds.c99, rng=0)
    # measured 99.3 % of the 1,461 test problems with an epoch-18 snapshot: 27 of 30 leaves room for the
    # shipped model's own rate and a 30-problem draw (P(<= 27 of 30 | 99 %) < 0.4 %)
    assert res.success.sum() >= 27


def test_numpy_decode_matches_the_model():
    torch = pytest.importorskip("torch")
    from agents.family_prior import decode_logits
    from ocon_net.model import decode_shape

    layout = (("angle", None), ("length", 2.0), ("angle", None))
    logits = np.random.default_rng(0).standard_normal((50, 5))
    ref = decode_shape(torch.from_numpy(logits), layout).numpy()
    assert np.allclose(decode_logits(logits, layout), ref, rtol=0, atol=1e-12)  # the same float64 formulas


# --- Bricard 6R: a continuation family (its motion traced, no closed form) -----------------------------

BL = "bricard-line"


@pytest.fixture(scope="module")
def bricard():
    m = mechanisms.get(BL)
    x = m.sample(4, 6)
    return m, x, Protocol(m, C99).features(x)


def test_warm_residuals_are_the_protocol(bricard):
    # the closure solved at the waypoints only, warm from a traced shape, gives the protocol's own points:
    # both close the loop to 1e-12 on the same branch, so positions of size ~1 agree to that order
    from agents.family_local import STEP, WarmResiduals

    m, x, f = bricard
    problem = make_shape_problem(f, BL, c99=C99)
    res = WarmResiduals(problem, np.arange(len(x)), x)
    moved = x + 0.01 * np.random.default_rng(0).standard_normal(x.shape)  # reached by the homotopy
    cost, J, r = res.evaluate(np.arange(len(x)), moved)
    assert np.isfinite(cost).all()
    proto = problem.protocol
    p = proto.positions(moved, F.waypoint_angles(3))
    assert np.abs(r.reshape(p.shape) - (p - f[..., :3])).max() < 1e-11
    # the Jacobian column of a2 against a central difference of the protocol itself (its truncation error
    # STEP^2 |p'''| ~ 4e-11 and round-off 1e-12 / STEP ~ 2e-7 of the column: 1e-6 absolute on O(1) entries)
    e = np.zeros(m.shape_space.size)
    e[0] = STEP
    col = proto.positions(moved[0] + e, F.waypoint_angles(3)) - proto.positions(moved[0] - e, F.waypoint_angles(3))
    assert np.abs(J[0, :, 0] - (col / (2 * STEP)).reshape(-1)).max() < 1e-6


def test_bricard_lm_batch_from_a_nearby_start(bricard):
    m, x, f = bricard
    start = x + 0.01  # every entry 0.01 off: inside LM's basin on these shapes (measured 20 of 20 test shapes)
    res = agents.synthesize(f, "lm_batch", mechanism=BL, c99=C99, x0=start)
    assert res.success.all() and res.fit.max() < ROUND_OFF
    # offsets and lengths are not angles: they come back as they are (signed), the twists mod 2 pi
    space = m.shape_space
    lengths = ~np.asarray(space.is_angle)
    assert np.abs(res.x[:, lengths] - x[:, lengths]).max() < 1e-6  # a fit of 1e-12 pins the shape to ~1e-9
    assert np.abs(np.angle(np.exp(1j * (res.x[:, ~lengths] - x[:, ~lengths])))).max() < 1e-6


def test_rocking_shape_scores_infeasible(bricard):
    # an assembled shape whose input rocks has no configuration at some input angles: the protocol cannot
    # drive it through the paper's revolution, so it scores INFEASIBLE_FIT like a shape that does not assemble
    from agents.family_problem import drivable
    from ocon_env.protocol import INFEASIBLE_FIT

    m, x, f = bricard
    shapes, _ = m.sample_with_counts(7, 12, crank=False)
    rock = np.array([not m.input_range(s)[2] for s in shapes])
    assert rock.any()
    problem = make_shape_problem(f[:1], BL, c99=C99)
    fit, ok = problem.fit(shapes[rock][None])
    assert not ok.any() and np.all(fit == INFEASIBLE_FIT)
    assert not drivable(m, shapes[rock]).any() and drivable(m, x).all()


class BricardStandIn:
    """A Bricard prior stand-in: the truth 0.02 off in every entry, in the model's target coordinates."""

    def __init__(self, truth):
        self.truth = truth

    def predict(self, feats):
        from ocon_net.family import to_targets

        return {"shape": to_targets(self.truth + 0.02, BL)}


def test_bricard_oconnet_lm_with_a_stand_in_prior(bricard):
    m, x, f = bricard
    res = agents.synthesize(f, "oconnet+lm", mechanism=BL, c99=C99, model=BricardStandIn(x), rng=0)
    assert res.success.all() and res.fit.max() < ROUND_OFF
    one = agents.synthesize(f, "oconnet", mechanism=BL, c99=C99, model=BricardStandIn(x), rng=0)
    lengths = ~np.asarray(m.shape_space.is_angle)
    assert np.allclose(one.x[:, lengths], x[:, lengths] + 0.02)  # the target map inverted: the raw offsets


def test_closed_form_methods_say_why_not_on_bricard(bricard):
    _, _, f = bricard
    for name in ("bricard-line", "bricard-plane"):
        with pytest.raises(ValueError, match="has none.*continuation"):
            agents.synthesize(f[0], "analytic", mechanism=name, c99=C99)
        assert {"de", "cma", "multistart_lm", "lm_batch", "oconnet", "oconnet+lm"} <= set(
            agents.methods(mechanism=name)
        )
        assert "analytic" not in agents.methods(mechanism=name)
