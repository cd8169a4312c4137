"""agents.synthesize(): every method on an easy target, consistent fields, batches, every bad input."""

import math

import numpy as np
import pytest

import agents
from agents import local, make_problem
from ocon_env import features as F
from ocon_env import scoring as S

C99 = 41.0
A12, ALPHA12 = 0.6, 1.0  # an easy mechanism (a12 = 0.5 would be degenerate: the point stands still)
A12N = float(S.a12_to_norm(A12, C99))
W = S.features(A12N, ALPHA12, C99)  # (3, 7)
NEAR = (0.62, 1.05)  # a start in the basin

# small budgets/options that still recover the easy mechanism (seeded)
EASY = {
    "analytic": {},
    "de": dict(rng=0, popsize=10, maxiter=200),
    "dual_annealing": dict(rng=0, maxiter=200),
    "basinhopping": dict(rng=0, x0=NEAR, niter=2),
    "shgo": dict(n=64, iters=2),
    "direct": dict(budget=3000),
    "multistart_lm": dict(rng=0, starts=16),
    "nelder_mead": dict(x0=NEAR),
    "lm": dict(x0=NEAR),
    "lm_batch": dict(x0=NEAR),
    "atlas+lm": {},
    "atlas+de": dict(rng=0, popsize=8, maxiter=200),
}
SEARCH_TOL = {"dual_annealing": 1e-6, "shgo": 1e-6, "direct": 1e-6, "basinhopping": 1e-6}


def _needing(artefact):
    return [n for n in agents.methods() if agents.get_method(n).needs == artefact]


def _registry_where(**facts):
    """The registered methods whose registry entries have every one of ``facts`` (e.g. needs=None)."""
    return [n for n in agents.methods() if all(getattr(agents.get_method(n), k) == v for k, v in facts.items())]


def test_registry_names():
    names = agents.methods()
    assert len(set(names)) == len(names)
    for n in names:
        assert agents.get_method(n).name == n
    for n in EASY:  # every method with an easy-target fixture here is registered
        assert n in names
    with pytest.raises(ValueError, match="valid methods: analytic, de"):
        agents.synthesize(W, "gradient_descent", c99=C99)
    assert "lm" in agents.describe("lm")
    for task in ("path", "motion"):  # every task's names describe themselves (the prefix picks the task)
        for name in agents.methods(task=task):
            assert agents.describe(name).startswith(name + " (")


def test_registry_facts():
    reg = agents.registry
    displays = sorted(reg.REGISTRY[n].display for n in agents.methods())
    assert displays == list(range(len(agents.methods())))
    for n in agents.methods():
        m = agents.get_method(n)
        assert m.family in reg.FAMILIES
        assert m.tier in ("fast", "medium", "slow")
        assert m.vectorized == (m.tier == "fast")
        assert "bennett" in m.tasks
    assert agents.methods(task="bennett") == agents.methods()
    with pytest.raises(ValueError, match="unknown task 'nope'; valid tasks: bennett"):
        agents.methods(task="nope")
    assert reg.base_name("oconnet@oconnet-paper") == "oconnet"
    assert reg.base_name("sb3_ppo[refine]") == "sb3_ppo"


def test_check_options_names_the_accepted_ones():
    reg = agents.registry
    with pytest.raises(ValueError, match=r"method 'lm': unknown option\(s\) \['foo'\]; accepted: \['ftol', 'gtol'"):
        reg.check_options(agents.get_method("lm"), {"foo": 1})
    with pytest.raises(ValueError, match=r"method 'atlas': unknown option\(s\) \['foo'\]; accepted: none"):
        reg.check_options(agents.get_method("atlas"), {"foo": 1})
    reg.check_options(agents.get_method("lm"), {"xtol": 1e-12})  # accepted: no error


def test_reference_rows_of_evaluate():
    """The synthesis rows ``ocon evaluate`` / ``ocon table`` get passed in: every label, in order, near-exact."""
    from agents.references import SYNTHESIS_REFERENCES, synthesis_rows
    from ocon_env.dataset import generate

    rows = synthesis_rows(generate(grid_size=30).split("val"))
    assert list(rows) == [label for label, _ in SYNTHESIS_REFERENCES]
    for label, row in rows.items():
        assert row["param_mae"] < 1e-4, label
        assert row["feasible_fraction"] == 1.0, label


@pytest.mark.parametrize("name", list(EASY))
def test_method_recovers_easy_mechanism(name):
    opts = dict(EASY[name])
    tol = SEARCH_TOL.get(name, 1e-9)
    r = agents.synthesize(W, name, c99=C99, fit_tol=tol, **opts)
    assert r.success, r.message
    assert r.method == name
    assert abs(r.a12 - A12) < 1e3 * tol
    assert abs(r.alpha12 - ALPHA12) < 1e3 * tol
    _check_fields(r, W, fit_tol=tol)


@pytest.mark.parametrize("name", _registry_where(kind="amortized", needs=None))  # atlas, atlas_cvx
def test_amortized_are_close(name):
    r = agents.synthesize(W, name, c99=C99)
    assert r.fit < 1e-2
    assert abs(r.a12 - A12) < 0.02
    assert abs(math.remainder(r.alpha12 - ALPHA12, 2 * math.pi)) < 0.05
    _check_fields(r, W)
    assert np.all(np.asarray(r.atlas_index) >= 0)


@pytest.mark.parametrize("name", _needing("oconnet"))
def test_oconnet_methods(name):
    # the checkpoint ships: a MethodUnavailable here is a failure, never a skip
    opts = dict(rng=0, popsize=8, maxiter=100) if name.endswith("de") else {}
    r = agents.synthesize(W, name, c99=C99, **opts)
    _check_fields(r, W)
    assert r.fit < (1e-1 if name == "oconnet" else 1e-9)


@pytest.mark.parametrize("name", _needing("sb3"))
def test_sb3_methods_wired(name):
    # the policies ship: a MethodUnavailable here is a failure, never a skip
    r = agents.synthesize(W, name)
    assert np.isfinite([r.a12, r.alpha12, r.fit]).all()


def _check_fields(r, w, c99=C99, fit_tol=1e-9):
    fit, feas = S.waypoint_fit(r.a12n, r.alpha12, np.asarray(w)[..., :3], c99)
    # the registry scores a (B,) batch, this a scalar: numpy's reductions may round the last bit
    # differently for the two shapes, and a fit near 1e-9 is a difference of ~1e-2 positions
    np.testing.assert_allclose(r.fit, fit, rtol=1e-8, atol=1e-300)
    np.testing.assert_allclose(r.a12n, S.a12_to_norm(r.a12, c99), rtol=1e-12)
    assert np.all((0 <= r.alpha12) & (r.alpha12 < 2 * np.pi))
    np.testing.assert_array_equal(r.success, feas & (fit <= fit_tol))
    assert np.all(np.asarray(r.nfev) >= 0)
    assert r.wall_time >= 0


def test_success_means_fit_within_tolerance():
    r = agents.synthesize(W, "atlas", c99=C99, fit_tol=1e-9)
    assert not r.success
    assert "fit_tol" in r.message
    r = agents.synthesize(W, "atlas", c99=C99, fit_tol=1.0)
    assert r.success


def test_batch_matches_single():
    rng = np.random.default_rng(3)
    a12 = rng.uniform(0.55, 0.9, 6)
    a12n = S.a12_to_norm(a12, C99)
    alpha12 = rng.uniform(0.2, 1.3, 6)
    X = S.features(a12n, alpha12, C99)
    for name in ["analytic", "atlas+lm", "lm_batch"]:
        x0 = np.stack([a12 + 0.01, alpha12 + 0.02], 1) if name == "lm_batch" else None
        rb = agents.synthesize(X, name, c99=C99, x0=x0)
        assert rb.a12.shape == (6,)
        assert rb.success.shape == (6,)
        assert len(rb.message) == 6
        assert len(rb) == 6
        assert rb.success.all(), rb.message
        one = agents.synthesize(X[2], name, c99=C99, x0=None if x0 is None else x0[2])
        assert isinstance(one.a12, float)
        assert isinstance(one.success, bool)
        assert abs(one.a12n - rb[2].a12n) < 1e-12
        assert rb[2].success
        _check_fields(rb, X)


def test_jacobian_matches_finite_differences():
    rng = np.random.default_rng(0)
    a12n, alpha12 = S.a12_to_norm(rng.uniform(0.05, 0.95, 40), C99), rng.uniform(0, 2 * np.pi, 40)
    a12n = np.maximum(a12n, np.abs(np.sin(alpha12)) / C99 * 1.05)
    th = np.broadcast_to(F.waypoint_angles(5), (40, 5))
    tg = np.zeros((40, 5, 3))
    r, J = local.residual_jacobian(a12n, alpha12, th, tg, C99)
    np.testing.assert_allclose(r, S.joint3(a12n[:, None], alpha12[:, None], th, C99))
    for k, (da, dal) in enumerate([(1e-7, 0), (0, 1e-7)]):
        fd = (local.residual_jacobian(a12n + da, alpha12 + dal, th, tg, C99, jacobian=False)
              - local.residual_jacobian(a12n - da, alpha12 - dal, th, tg, C99, jacobian=False)) / 2e-7  # fmt: skip
        np.testing.assert_allclose(J[..., k], fd, atol=1e-6 * np.abs(fd).max())
    # the single-problem fast path of `lm` uses the same formulas
    for i in range(5):
        args = (th[i], np.sin(0.5 * th[i]), np.cos(0.5 * th[i]), np.sin(th[i]), tg[i], C99, 1e3)
        r1, J1 = local.single_residual_jacobian(np.array([a12n[i], alpha12[i]]), *args)
        np.testing.assert_allclose(r1[:-1], r[i].ravel(), atol=1e-15)
        np.testing.assert_allclose(J1[:-1], J[i].reshape(-1, 2), rtol=1e-10, atol=1e-13)


# --- bad input --------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "bad, match",
    [
        (np.full((3, 7), np.nan), "finite"),
        (np.array([[0.0, np.inf, 0.0]] * 3), "finite"),
        (np.zeros((3, 4)), "shape"),
        (np.zeros(7), "shape"),
        (np.zeros((1, 3, 3, 7)), "shape"),
        (np.zeros((1, 7)), "at least 2 waypoints"),
        (np.zeros((0, 3, 7)), "empty"),
        ("waypoints", "numeric"),
        ([[1, 2], [3]], "numeric"),
        (np.full((3, 3), 1e200), "within"),
    ],
)
def test_bad_waypoints(bad, match):
    with pytest.raises(ValueError, match=match):
        agents.synthesize(bad, "analytic", c99=C99)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(c99=-1.0), "c99"),
        (dict(c99="x"), "c99"),
        (dict(phase="loose"), "phase"),
        (dict(theta=[0.0, 1.0]), "theta"),
        (dict(phase="free", theta=[0, 1, 2]), "theta"),
        (dict(budget=-3), "budget"),
        (dict(budget=2.5), "budget"),
        (dict(fit_tol=-1), "fit_tol"),
        (dict(wiggle=3), "unknown option"),
        (dict(rng="seed"), "rng"),
    ],
)
def test_bad_arguments(kwargs, match):
    kwargs.setdefault("c99", C99)
    with pytest.raises(ValueError, match=match):
        agents.synthesize(W, "analytic", **kwargs)


@pytest.mark.parametrize(
    "x0, match", [((0.5,), "shape"), ((1.5, 1.0), r"\(0, 1\)"), ((np.nan, 1.0), "finite"), ("ab", "numeric")]
)
def test_bad_x0(x0, match):
    with pytest.raises(ValueError, match=match):
        agents.synthesize(W, "lm", c99=C99, x0=x0)


def test_unknown_option_of_forwarding_method():
    with pytest.raises(ValueError, match="method 'de': .*unexpected keyword argument 'wiggle'"):
        agents.synthesize(W, "de", c99=C99, wiggle=3, budget=20)
    with pytest.raises(ValueError, match="k must be"):
        agents.synthesize(W, "atlas_cvx", c99=C99, k=1)


def test_lm_needs_phase():
    with pytest.raises(ValueError, match="phase"):
        agents.synthesize(W, "lm", c99=C99, phase="free", x0=NEAR)


@pytest.mark.parametrize("name", ["lm", "lm_batch"])
def test_infeasible_x0_is_projected(name):
    x0 = (0.001, 1.2)  # |sin alpha12| far above a12/a23: Gate 1 fails
    r = agents.synthesize(W, name, c99=C99, x0=x0)
    assert "infeasible" in r.message
    assert "projection" in r.message
    assert np.isfinite([r.a12, r.alpha12, r.fit]).all()
    assert r.feasible


@pytest.mark.parametrize("name, budget", [("de", 30), ("dual_annealing", 20), ("direct", 15), ("nelder_mead", 10),
                                           ("shgo", 10), ("basinhopping", 10), ("lm", 3), ("lm_batch", 2),
                                           ("multistart_lm", 8), ("atlas+lm", 1), ("atlas+de", 12)])  # fmt: skip
def test_budget_runs_out(name, budget):
    x0 = (0.3, 2.5) if name in ("lm", "lm_batch", "nelder_mead", "basinhopping") else None
    r = agents.synthesize(W, name, c99=C99, budget=budget, x0=x0, rng=1)
    assert not r.success
    assert r.nfev <= budget + 2  # lm: its Jacobian evaluations come on top of the residual budget
    assert "budget" in r.message or "fit_tol" in r.message
    assert np.isfinite([r.a12, r.alpha12, r.fit]).all()


def test_zero_budget():
    r = agents.synthesize(W, "de", c99=C99, budget=0, rng=0)
    assert not r.success
    assert np.isfinite([r.a12, r.alpha12]).all()
    assert r.nfev == 0


@pytest.mark.parametrize("name", _registry_where(slow=False, needs=None))  # every quick method without an artefact
@pytest.mark.parametrize(
    "points",
    [
        np.tile([0.1, 0.2, 0.3], (3, 1)),  # duplicates
        np.array([[0.0, 0.1, 0.1], [0.0, 0.2, 0.2], [0.0, 0.3, 0.3]]),  # collinear
        np.array([[0.5, 0.5, 0.5], [0.1, -0.2, 0.3], [-0.4, 0.1, 0.0]]),  # on no Bennett circle
        np.array([[5.0, -7.0, 3.0], [1e3, 0.0, 0.0], [0.0, 0.0, 0.0]]),  # far outside the workspace
    ],
)
def test_degenerate_points_never_nan(name, points):
    opts = dict(budget=200, rng=0) if name in ("nelder_mead", "multistart_lm") else {}
    r = agents.synthesize(points, name, c99=C99, **opts)
    assert not r.success
    assert r.message
    assert np.isfinite([r.a12, r.alpha12, r.a12n, r.fit]).all()
    assert 0 < r.a12 < 1


def test_result_indexing_and_repr():
    r = agents.synthesize(np.stack([W, W]), "analytic", c99=C99)
    assert "alpha12" in repr(r)
    assert r[1].success
    with pytest.raises(AttributeError, match="SynthesisResult has no field or extra 'nonexistent'"):
        r.nonexistent  # noqa: B018
    with pytest.raises(TypeError, match="a single-problem SynthesisResult cannot be indexed"):
        r[0][0]


def test_make_problem_theta_default():
    p = make_problem(W, c99=C99)
    np.testing.assert_array_equal(p.theta[0], F.waypoint_angles(3))


# --- policies and the CLI ---------------------------------------------------------------------------


def _env(**kw):
    import gymnasium as gym

    import ocon_env.env  # noqa: F401  (registers Bennett-v0)

    return gym.make("Bennett-v0", split="test", **kw)


@pytest.mark.parametrize("phase", ["fixed", "random"])
def test_method_policy_through_evaluate_policy(phase):
    from stable_baselines3.common.evaluation import evaluate_policy
    from stable_baselines3.common.monitor import Monitor

    from agents.policy import MethodPolicy

    env = Monitor(_env(phase=phase))
    policy = MethodPolicy.for_env(env, "analytic", dtype=np.float64)
    mean, _ = evaluate_policy(policy, env, n_eval_episodes=4)
    assert -1e-6 < mean <= 0  # -fit; the observation is float32, so the fit is ~1e-8, not round-off
    act, state = policy.predict(env.observation_space.sample())
    assert act.shape == (3,)
    assert state is None
    batch, _ = policy.predict(np.stack([env.observation_space.sample()] * 2))
    assert batch.shape == (2, 3)
    assert np.all(np.abs(batch) <= 1)


def test_oconnet_policy():
    from stable_baselines3.common.evaluation import evaluate_policy
    from stable_baselines3.common.monitor import Monitor

    env = Monitor(_env())
    policy = agents.OConNetPolicy.for_env(env)
    mean, _ = evaluate_policy(policy, env, n_eval_episodes=4)
    assert -0.1 < mean <= 0


def test_policy_bad_arguments():
    from agents.policy import MethodPolicy

    with pytest.raises(ValueError, match="valid methods"):
        MethodPolicy("nope")
    with pytest.raises(ValueError, match="observation"):
        MethodPolicy("analytic").predict(np.zeros(5))


def test_cli_synthesize(capsys, tmp_path):
    from ocon_cli.main import main

    assert main(["synthesize", "--method", "analytic", "--a12", "0.6", "--alpha12", "1.0", "--c99", "41"]) == 0
    assert "success True" in capsys.readouterr().out
    path = tmp_path / "w.npy"
    np.save(path, W)
    assert (
        main(
            ["synthesize", "--method", "lm", "--waypoints", str(path), "--c99", "41", "--x0", "0.62", "1.05", "--json"]
        )
        == 0
    )
    import json

    out = json.loads(capsys.readouterr().out)
    assert out["success"]
    assert abs(out["a12"] - A12) < 1e-9
    assert main(["synthesize", "--method", "nope", "--a12", "0.6", "--alpha12", "1.0"]) == 2
    assert main(["synthesize", "--method", "atlas_cvx", "--index", "0", "--option", "k=1"]) == 2
    assert main(["synthesize", "--list"]) == 0
    assert "atlas_cvx" in capsys.readouterr().out


class _FakeOConNet:
    """Stands in for a checkpoint: the truth plus a small error, in a frame of its own (c99 = 30)."""

    c99 = 30.0

    def __init__(self, truth):
        self.truth = truth

    def predict(self, features):
        assert features.shape[-1] == 7
        assert features.dtype == np.float32
        a12n, alpha12 = self.truth
        n = features.shape[0]
        return dict(a12n=np.full(n, a12n * C99 / self.c99 * 1.01), alpha12=np.full(n, alpha12 + 0.01), trajectory=None)


def test_oconnet_prior_wiring(monkeypatch):
    from agents import prior

    seen = []
    monkeypatch.setattr(prior, "_oconnet_model", lambda name: seen.append(name) or _FakeOConNet((A12N, ALPHA12)))
    r = agents.synthesize(W, "oconnet", c99=C99)
    assert abs(r.a12n - A12N * 1.01) < 1e-6
    assert abs(r.alpha12 - ALPHA12 - 0.01) < 1e-6  # frame rescaled back
    for name, opts in [("oconnet+lm", {}), ("oconnet+de", dict(rng=0, popsize=8, maxiter=200))]:
        r = agents.synthesize(W, name, c99=C99, **opts)
        assert r.success, r.message
        assert abs(r.prior_a12n - A12N * 1.01) < 1e-6
    rb = agents.synthesize(np.stack([W] * 4), "oconnet+lm", c99=C99, checkpoint="mlp-reference", max_iter=50)
    assert rb.success.all()
    assert rb.local == "lm_batch"
    assert seen[-1] == "mlp-reference"
    with pytest.raises(ValueError, match=r"\(N, 7\)"):
        agents.synthesize(W[:, :3], "oconnet", c99=C99)
