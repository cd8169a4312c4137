"""The O-ConNet path prior: decoding, invariances, the loss's curve, training's resume, checkpoints."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import torch

from ocon_env import path as P
from ocon_env import path_data as PD
from ocon_net import path_prior as PP

TINY = PP.PathPriorConfig(width=16, blocks=1, heads=2, hypotheses=4, batch_size=8, curve_samples=16)


@pytest.fixture(scope="module")
def tiny_model():
    torch.manual_seed(0)
    return PP.PathPrior(TINY).eval()


def test_every_decoded_hypothesis_is_a_valid_design_on_alternating_branches():
    torch.manual_seed(1)
    raw = torch.randn(64, 6, PP.OUT_PER_HYPOTHESIS, dtype=torch.float64) * 20.0  # far outside any trained range
    parts = PP.decode(raw)
    x = PP.design_vectors(parts).reshape(-1, 12)
    for xi in x:
        P.Design.from_vector(xi)  # raises on Gate 1 or a12 outside (0, 1)
    cos_alpha = torch.cos(parts["alpha12"])
    assert bool((cos_alpha[:, 0::2] >= 0).all())  # branch 0: alpha12 = asin(.) in [-pi/2, pi/2]
    assert bool((cos_alpha[:, 1::2] <= 0).all())  # branch 1: pi - asin(.)


def test_torch_curve_matches_the_numpy_design_trace():
    probs = PD.generate(n_problems=5, n_waypoints=6, seed=3)
    theta = torch.linspace(0.0, 2.0 * math.pi, 33, dtype=torch.float64)
    for x in probs.x:
        d = P.Design.from_vector(x)
        t64 = lambda v: torch.tensor([[v]], dtype=torch.float64)  # noqa: E731
        parts = {
            "a12": t64(d.a12),
            "alpha12": t64(d.alpha12),
            "twist23": t64(d.alpha23),
            "log_s": t64(math.log(d.scale)),
            "q": torch.tensor(d.point)[None, None],
            "rotation": torch.tensor(d.rotation)[None, None],
            "t": torch.tensor(d.translation)[None, None],
        }
        got = PP.curves(parts, theta)[0, 0].numpy()
        # float64 on both sides, the same closed form: round-off of a few ulps of the curve's size
        np.testing.assert_allclose(got, d.trace(theta.numpy()), atol=1e-12 * max(1.0, d.scale * 10))


def test_hypotheses_ignore_waypoint_order(tiny_model):
    w = PD.generate(n_problems=1, n_waypoints=7, seed=4).waypoints[0]
    perm = np.random.default_rng(0).permutation(7)
    a = PP.hypotheses(tiny_model, w[None])[0]
    b = PP.hypotheses(tiny_model, w[perm][None])[0]
    # the network is permutation-invariant in exact arithmetic; in float32 the pooled sums run in
    # another order (relative round-off ~1e-7 per feature, amplified by the untrained head's gain, well
    # under 1e-4 in the design numbers); a network that used the order would differ by O(0.1)
    np.testing.assert_allclose(a, b, atol=1e-4)


def test_hypotheses_follow_the_users_frame_and_units(tiny_model):
    w = PD.generate(n_problems=1, n_waypoints=6, seed=5).waypoints[0]
    rot = P.rotation_matrix(np.array([0.3, -1.1, 0.7]))
    s, t = 37.5, np.array([120.0, -4.0, 9.0])
    a = PP.hypotheses(tiny_model, w[None])[0]
    b = PP.hypotheses(tiny_model, (s * w @ rot.T + t)[None])[0]
    theta = np.linspace(0.0, 2.0 * math.pi, 40, endpoint=False)
    rho = float(P.waypoint_radius(w))
    for xa, xb in zip(a, b, strict=True):
        moved = s * P.Design.from_vector(xa).trace(theta) @ rot.T + t
        # the canonical points agree to float64 round-off (eigh of the same scatter up to rotation),
        # so the float32 network sees inputs equal to ~1e-7: designs agree to ~1e-5 of rho at most
        np.testing.assert_allclose(P.Design.from_vector(xb).trace(theta), moved, atol=1e-4 * s * rho)


def test_curve_loss_is_zero_for_the_true_curve_and_positive_elsewhere():
    probs = PD.generate(n_problems=4, n_waypoints=6, seed=6)
    batch = PP.canonical_batch(probs.waypoints, probs.x, 16)
    theta = torch.linspace(0.0, 2.0 * math.pi, 17)[:-1]
    pred = batch.true_curve[:, None]  # a "prediction" that traces exactly the true samples
    way = batch.y[:, None]
    chamfer = PP._to_nearest(pred, pred) + PP._to_nearest(pred, pred)
    assert float(chamfer.max()) < 1e-5  # sqrt(1e-12) per point: the gradient guard, nothing else
    assert float(PP._to_nearest(way, pred).min()) > 0  # 16 samples: waypoints between them
    assert theta.shape == (16,)


def test_training_resumes_and_refuses_another_config(tmp_path):
    out = tmp_path / "run"
    PP.train(TINY, out, cpu_minutes=0.02, eval_every=10**9, progress=False, val_problems=8)
    first = torch.load(out / "last.pt", weights_only=False)["state"]["step"]
    PP.train(TINY, out, cpu_minutes=0.04, eval_every=10**9, progress=False, val_problems=8)
    second = torch.load(out / "last.pt", weights_only=False)["state"]["step"]
    assert first >= 1
    assert second > first
    other = PP.PathPriorConfig(width=16, blocks=1, heads=2, hypotheses=2, batch_size=8, curve_samples=16)
    with pytest.raises(ValueError, match="another config"):
        PP.train(other, out, cpu_minutes=0.05, progress=False)


def test_load_rejects_missing_and_foreign_files(tmp_path):
    with pytest.raises(ValueError, match="no path prior"):
        PP.load(tmp_path / "absent.pt")
    foreign = tmp_path / "foreign.pt"
    torch.save({"format": "something-else"}, foreign)
    with pytest.raises(ValueError, match="not a path-prior checkpoint"):
        PP.load(foreign)


def test_config_is_validated():
    with pytest.raises(ValueError, match="loss must be"):
        PP.PathPriorConfig(loss="l2")
    with pytest.raises(ValueError, match="n_waypoints must be >= 3"):
        PP.PathPriorConfig(n_waypoints=(2,))


# -- the shipped prior through agents.synthesize_path ------------------------------------------------------


@pytest.fixture(scope="module")
def heldout():
    return PD.generate(n_problems=6, n_waypoints=6, seed=91)


def test_shipped_card_figures_reproduce():
    """The card's figures from its held-out sets, which ship as data files (ocon_env/data): the card names
    each file and the sha256 of its stored bytes (ocon_net/pretrained/path-prior.json; the checkpoint's own
    copy of the card keeps the figures and the older content_hash of the Intel run's generated arrays, so
    that the weights file keeps the sha256 that atlas caches and committed results record)."""
    model = PP.load()
    card = json.loads((PP.PRETRAINED / "path-prior.json").read_text())
    for key, n in (("n6", 6), ("n8", 8)):
        rec = card["heldout_prior_alone"][key]
        _, probs = PP.validation_set(rec["problems"], n_waypoints=n)
        assert probs.meta["file"] == rec["problems_file"]
        assert probs.meta["sha256"][:16] == rec["problems_sha256"]  # stored bytes, checked on reading
        got = PP.prior_metrics(model, probs)
        for name in ("best_fit_median", "best_fit_p90", "worst_fit_median"):
            assert model.card["heldout_prior_alone"][key][name] == rec[name]  # the two copies of the card
            # float32 forward passes differ between CPUs (kernel blocking, FMA): measured 1.2e-6 relative at
            # most between the Intel machine that wrote the card and an AMD EPYC (AVX2), on the same stored
            # waypoints; the waypoints' own last bits move these by 4e-15 (fits are smooth in them).
            # 1e-4 relative is ~100x the CPU spread, while another checkpoint or a changed decoder or
            # canonical frame moves these medians by percent
            assert got[name] == pytest.approx(rec[name], rel=1e-4), name


def test_oconnet_returns_the_ranked_hypotheses_with_their_scored_fits(heldout):
    from agents import synthesize_path

    w = heldout.waypoints[0]
    res = synthesize_path(w, method="oconnet")
    k = PP.load().cfg.hypotheses
    assert res.nfev == k
    assert 1 <= len(res.solutions) <= k
    fits = [s.fit for s in res.solutions]
    assert fits == sorted(fits)
    assert res.fit == pytest.approx(float(P.fit(res.design, w).fit), rel=1e-12)


def test_oconnet_lm_refines_never_worsens_and_counts_its_budget(heldout):
    from agents import synthesize_path

    for w in heldout.waypoints[:3]:
        alone = synthesize_path(w, method="oconnet")
        refined = synthesize_path(w, method="oconnet+lm")
        assert refined.fit <= alone.fit
        capped = synthesize_path(w, method="oconnet+lm", budget=60)
        assert capped.nfev <= 60


def test_oconnet_lm_batched_matches_single_calls(heldout):
    from agents import synthesize_path

    batch = synthesize_path(heldout.waypoints, method="oconnet+lm")
    for w, b in zip(heldout.waypoints, batch, strict=True):
        one = synthesize_path(w, method="oconnet+lm")
        assert one.success == b.success
        # lm_batch rows are independent (elementwise and per-row solves), so a row computes the same
        # in a batch of 6 as alone up to BLAS blocking round-off; both end at the same basin's bottom
        assert one.fit == pytest.approx(b.fit, rel=1e-6, abs=1e-12)


# -- the refinement's passes (agents.path_refine.refine_passes) -------------------------------------------------


def _starts(probs, far: int, gen):
    """Each problem's truth (in its basin: fit ~1e-16, LM keeps it) and ``far`` random designs (outside it)."""
    from agents.path_search import random_start

    x = np.stack([np.concatenate([t[None], [random_start(w, gen) for _ in range(far)]]) for w, t in zip(probs.waypoints, probs.x, strict=True)])  # fmt: skip
    fit = np.stack([P.fit(xi, w).fit for xi, w in zip(x, probs.waypoints, strict=True)])
    return x, fit


def _passes(probs, x, fit, passes, **kw):
    from agents.path_refine import refine_passes

    common = dict(timing="free", frame="world", delta=None, budget=None, n_solutions=1, scored=x.shape[1])
    return refine_passes(probs.waypoints, x.copy(), fit.copy(), passes=passes, **(common | kw))


SHORT = ((1, 5),)  # one start, five evaluations: a pass cheap enough for a test


def test_a_first_pass_that_solves_ends_the_problem():
    probs = PD.generate(n_problems=2, n_waypoints=6, seed=21)
    x, fit = _starts(probs, 3, np.random.default_rng(0))
    outs = _passes(probs, x, fit, ((1, SHORT), (None, ((3, 5),))))
    for o in outs:
        assert o.solutions[0].fit <= 1e-9  # the truth, best ranked, refined first
        assert o.extras["passes"] == 1 and o.starts == 1
        assert o.nfev <= x.shape[1] + 5  # the rankings and the first pass's five evaluations, nothing more


def test_a_later_pass_refines_more_starts_anew_only_where_the_first_failed():
    probs = PD.generate(n_problems=2, n_waypoints=6, seed=22)
    x, fit = _starts(probs, 3, np.random.default_rng(1))
    fake = fit.copy()
    fake[:, 0] = 1.0 + fake[:, 1:].max()  # rank the truth last: the first pass refines a far design
    outs = _passes(probs, x, fake, ((1, SHORT), (None, ((4, 5),))), floor=None)
    for o in outs:
        assert o.extras["passes"] == 2 and o.starts == 4  # one start, then all four anew (the truth among them)
        assert o.solutions[0].fit <= 1e-9
        assert len(o.extras["pass_fits"]) == 2 and o.extras["pass_fits"][1] <= 1e-9 < o.extras["pass_fits"][0]


def test_a_pass_that_does_not_lower_the_fit_ends_on_the_floor():
    """Noisy N = 8 waypoints: every start in the truth's basin ends at the same noise-limited fit (~1e-2 rho,
    far above 1e-9), so the second pass lowers it by less than FLOOR and the third never runs."""
    from agents.path_refine import FLOOR

    probs = PD.generate(PD.ProblemConfig(n_problems=1, n_waypoints=8, noise_std=1e-2, seed=23))
    truth = np.repeat(probs.x[:, None], 3, axis=1)
    fit = np.stack([P.fit(xi, w).fit for xi, w in zip(truth, probs.waypoints, strict=True)])
    passes = ((1, ((1, 200),)), (2, ((2, 200),)), (3, ((3, 200),)))  # one start, then two, then three
    floored = _passes(probs, truth, fit, passes)[0]
    assert floored.extras["floor"] and floored.extras["passes"] == 2
    first, second = floored.extras["pass_fits"]
    assert 1e-9 < second and second * FLOOR >= first
    everything = _passes(probs, truth, fit, passes, floor=None)[0]
    assert everything.extras["passes"] == 3 and not everything.extras["floor"]
    assert everything.nfev > floored.nfev


def test_passes_keep_the_budget_and_refuse_bad_options():
    probs = PD.generate(n_problems=1, n_waypoints=6, seed=24)
    x, fit = _starts(probs, 5, np.random.default_rng(2))
    fake = fit.copy()
    fake[:, 0] = 1.0 + fake[:, 1:].max()  # the truth last: every pass runs while the budget lasts
    out = _passes(probs, x, fake, ((2, ((2, 50),)), (None, ((4, 50),))), budget=x.shape[1] + 60, floor=None)[0]
    assert out.nfev <= x.shape[1] + 60
    with pytest.raises(ValueError, match="at least one"):
        _passes(probs, x, fit, ())
    with pytest.raises(ValueError, match="floor must be"):
        _passes(probs, x, fit, ((1, SHORT),), floor=1.0)


def test_prior_starts_score_every_start(heldout):
    from agents.path_prior import prior_starts

    x, fit, n_hyp = prior_starts(heldout.waypoints[:2], "free", "world", None, 0)
    assert x.shape[1] > n_hyp  # the jittered copies, scored too (they used to enter unscored)
    for xb, fb, w in zip(x, fit, heldout.waypoints[:2], strict=True):
        # the same batched scorer on the same designs: equal up to round-off
        np.testing.assert_allclose(fb, P.fit(xb, w).fit, rtol=1e-12, atol=0)
