"""path-wide: the separate generator family (ocon_env.path_wide), its stored sets and the bench protocol."""

from __future__ import annotations

import hashlib
import shutil

import numpy as np
import pytest
from test_path_data import _other_libm

from benchmarks.suite.config import BenchConfig
from benchmarks.suite.path import PROTOCOL, cases
from benchmarks.suite.path import problems as BP
from ocon_env import kinematics as K
from ocon_env import path as P
from ocon_env import path_data as PD
from ocon_env import path_wide as W

EPS = np.finfo(np.float64).eps
# How far the generator may be from a stored set written on another CPU. Emulated (numpy's sin, cos, exp,
# log, arctan2, arcsin moved by a random -2..2 ulp, 4 draws over the three sets), the designs moved by at
# most 382 eps max(1, |x|) (the translation: a centroid difference), theta by 248 eps (the arc-length
# inverse: chord sums over 4,096 samples, then an interpolation), the waypoints by 80 eps times their
# problem's largest coordinate. About 5x each:
X_TOL = 2048
THETA_TOL = 1024
W_TOL = 512


def _within(diff, tol, what):
    worst = float(np.max(diff / tol))
    assert worst <= 1.0, f"{what}: {worst:.3g} x its tolerance"


def assert_same_set(stored, fresh):
    assert fresh.meta["gates"] == stored.meta["gates"]  # the same candidates kept: integer decisions
    assert W.WideConfig.from_dict(fresh.meta["config"]) == W.WideConfig.from_dict(stored.meta["config"])
    for name in ("x", "theta", "waypoints"):
        assert getattr(fresh, name).shape == getattr(stored, name).shape, name
    _within(np.abs(fresh.x - stored.x), X_TOL * EPS * np.maximum(1.0, np.abs(stored.x)), "x")
    _within(np.abs(fresh.theta - stored.theta), THETA_TOL * EPS, "theta")
    scale = W_TOL * EPS * np.abs(stored.waypoints).max(axis=(1, 2))[:, None, None]
    _within(np.abs(fresh.waypoints - stored.waypoints), scale, "waypoints")


@pytest.mark.parametrize("n", BP.WIDE_N)
def test_stored_sets_are_exact_problems(n):
    s = BP.wide_set(n)
    assert len(s) == BP.WIDE_SIZE and s.waypoints.shape == (BP.WIDE_SIZE, n, 3)
    assert s.meta["generator"] == W.GENERATOR and W.WideConfig.from_dict(s.meta["config"]) == W.SETS[n]
    assert s.meta["gates"]["kept"] == BP.WIDE_SIZE
    # exactly solvable by the shared scorer's measure (the gate), every problem
    assert float(P.fit(s.x, s.waypoints).fit.max()) <= 1e-12
    # and independently of the scorer: the waypoints are the design's trace at the stored theta
    for i in range(len(s)):
        # two evaluations of one closed form: round-off of the largest coordinate
        np.testing.assert_allclose(s.design(i).trace(s.theta[i]), s.waypoints[i], rtol=0,
                                   atol=1e-13 * np.abs(s.waypoints[i]).max())  # fmt: skip
    assert np.all(K.alpha23(s.x[:, 0], s.x[:, 1])[1])
    assert np.all(PD.circularity(s.x) > 1e-2)


def test_stored_sets_are_another_distribution_than_the_training_generator():
    x = np.concatenate([BP.wide_set(n).x for n in BP.WIDE_N])
    a12 = x[:, 0]
    ratio = a12 / (1.0 - a12)
    # a12 / a23 log-uniform over 4 decades (Gate 1 trims the top): a12 below path_data's 0.02 occurs
    assert np.any(a12 < 0.02) and np.all((a12 > 0) & (a12 < 1))
    assert np.log10(ratio).max() - np.log10(ratio).min() >= 2.0
    # the point on the coupler body, from beyond joint 2 to beyond joint 3 (u = 1 + q_x / a23)
    u = 1.0 + x[:, 3] / (1.0 - a12)
    assert u.min() < 0.0 and u.max() > 1.0
    s = np.exp(x[:, 2])
    assert s.min() < 0.1 and s.max() > 10.0  # the designer's units


def test_arc_length_phases_follow_the_curve():
    # spread sets over the whole closed curve: equal arc-length steps jittered by at most 0.3 of a step
    cfg = W.WideConfig(n_problems=40, n_waypoints=8, seed=5, portion_share=0.0, spread_share=1.0)
    p = W.generate(cfg)
    th = np.linspace(0.0, 2 * np.pi, 4097)
    for i in range(len(p)):
        pts = p.design(i).trace(th)
        cum = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))])
        pos = np.sort(np.interp(np.mod(p.theta[i], 2 * np.pi), th, cum) / cum[-1])
        steps = np.diff(np.concatenate([pos, pos[:1] + 1.0]))
        # step between 1/8 - 2 x 0.3/8 and 1/8 + 2 x 0.3/8; the table's interpolation is exact for this check
        assert np.all(steps >= 0.4 / 8 - 1e-9) and np.all(steps <= 1.6 / 8 + 1e-9)


def test_generator_reproduces_the_stored_sets():
    for n, cfg in W.SETS.items():
        assert_same_set(BP.wide_set(n), W.generate(cfg))


@pytest.mark.parametrize("seed", range(2))
def test_tolerances_cover_another_cpus_last_bits(monkeypatch, seed):
    stored = {n: BP.wide_set(n) for n in W.SETS}
    _other_libm(monkeypatch, seed)
    for n, cfg in W.SETS.items():
        assert_same_set(stored[n], W.generate(cfg))


def test_tolerances_catch_a_real_change():
    import dataclasses

    stored = BP.wide_set(8)
    fresh = W.generate(W.SETS[8])
    moved = fresh.waypoints.copy()
    moved[11] *= 1.0 + 1e-11  # one problem's points, 1e-11 relative
    with pytest.raises(AssertionError):
        assert_same_set(stored, dataclasses.replace(fresh, waypoints=moved))
    with pytest.raises(AssertionError):
        assert_same_set(stored, W.generate(W.SETS[8], seed=W.SETS[8].seed + 1))


def test_card_holds_the_stored_bytes_and_a_changed_file_is_refused(tmp_path):
    card = BP.read_wide_card()
    assert card["generator"] == W.GENERATOR
    assert sorted(card["files"]) == sorted(BP.WIDE_FILE.format(n=n) for n in BP.WIDE_N)
    for name, entry in card["files"].items():  # the one pin on bytes: the stored ones
        assert hashlib.sha256((BP.DATA_DIR / name).read_bytes()).hexdigest() == entry["sha256"], name
    copy = tmp_path / "data"
    shutil.copytree(BP.DATA_DIR, copy)
    f = copy / BP.WIDE_FILE.format(n=6)
    data = bytearray(f.read_bytes())
    data[len(data) // 2] ^= 1
    f.write_bytes(bytes(data))
    with pytest.raises(ValueError, match="sha256"):
        BP.wide_set(6, directory=copy)
    with pytest.raises(ValueError, match="no path-wide set"):
        BP.wide_set(7)
    (copy / BP.WIDE_CARD).unlink()
    with pytest.raises(ValueError, match="card"):
        BP.wide_set(8, directory=copy)


def test_bench_protocol_reads_the_stored_sets():
    cfg = BenchConfig(protocols=("path", "path-wide"), path_problems=500)
    wide = [c for c in cases(cfg) if c.protocol == "path-wide"]
    assert [c.key for c in wide] == ["path-wide-n6", "path-wide-n8", "path-wide-n12"]
    assert not any(c.main for c in wide)
    for c in wide:
        for seed in (0, 3):  # every run seed: the same stored problems
            probs = BP.make_path_problems(cfg, c, seed, 20)
            stored = BP.wide_set(c.n_waypoints)
            assert np.array_equal(probs.waypoints, stored.waypoints[:20]) and np.array_equal(probs.x, stored.x[:20])
            assert probs.frame == "world" and probs.timing == "free"
            assert float(probs.truth_fit.max()) <= 1e-12
        assert PROTOCOL.problem_count(cfg, c, "oconnet+lm", {}) == BP.WIDE_SIZE  # 500 asked: capped
    with pytest.raises(ValueError, match="stores 100"):
        BP.make_path_problems(cfg, wide[0], 0, BP.WIDE_SIZE + 1)


def test_bad_config_is_a_clear_error():
    for bad, match in (
        (dict(n_waypoints=2), "n_waypoints"),
        (dict(twist_deg=(10.0, 95.0)), "twist_deg"),
        (dict(portion=(0.5, 1.5)), "portion"),
        (dict(spread_share=2.0), "share"),
        (dict(offset=-1.0), "offset"),
    ):
        with pytest.raises(ValueError, match=match):
            W.WideConfig(**bad)
    with pytest.raises(ValueError, match="unknown"):
        W.WideConfig.from_dict({"colour": 1})


# -- the path prior's training on the wider generator ------------------------------------------------------


def test_wide_batches_are_the_configured_share_of_steps():
    from ocon_net import path_prior as PP

    for f, want in ((0.0, 0), (0.6, 60), (0.25, 25), (1.0, 100)):
        cfg = PP.PathPriorConfig(wide_fraction=f)
        assert sum(PP.is_wide(cfg, s) for s in range(100)) == want
    cfg = PP.PathPriorConfig(wide_fraction=0.5, batch_size=8, wide_n_waypoints=(11,))
    rng = np.random.default_rng(0)
    infos = [PP.draw_batch(cfg, s, rng)[1] for s in range(4)]
    assert [i.get("wide", False) for i in infos] == [PP.is_wide(cfg, s) for s in range(4)]
    assert all(i["n"] == 11 for i in infos if i.get("wide"))
    batch, _ = PP.draw_batch(cfg, next(s for s in range(4) if PP.is_wide(cfg, s)), rng)
    assert batch.y.shape == (8, 11, 3)
    with pytest.raises(ValueError, match="wide_fraction"):
        PP.PathPriorConfig(wide_fraction=1.5)


def test_fine_tuning_starts_from_the_given_weights(tmp_path):
    import torch

    from ocon_net import path_prior as PP

    small = dict(width=16, blocks=1, heads=2, hypotheses=2)
    first = PP.PathPrior(PP.PathPriorConfig(**small))
    path = tmp_path / "start.pt"
    torch.save({"format": PP.FORMAT, "config": first.cfg.to_dict(), "model": first.state_dict()}, path)
    tuned = PP.initial_model(PP.PathPriorConfig(**small, seed=1, init=str(path), wide_fraction=0.5))
    for k, v in first.state_dict().items():
        assert torch.equal(tuned.state_dict()[k], v), k
    fresh = PP.initial_model(PP.PathPriorConfig(**small, seed=1))
    assert not all(torch.equal(fresh.state_dict()[k], v) for k, v in first.state_dict().items())
    with pytest.raises(ValueError, match="another network"):
        PP.initial_model(PP.PathPriorConfig(width=32, blocks=1, heads=2, hypotheses=2, init=str(path)))
