"""O-ConNet, its ablations and baselines: shapes, invariances, initialization, losses (tiny configs)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

import ocon_net
from ocon_net.config import ABLATIONS, get_config
from ocon_net.losses import OConNetLoss, angle_loss, wrapped_delta
from ocon_net.model import decode

torch.set_num_threads(1)  # the CPU is shared; oversubscribed threads make tiny models crawl

TINY = dict(
    enc_widths=(8, 16),
    attn_hidden=8,
    latent=16,
    d_model=16,
    n_layers=1,
    n_heads=2,
    d_ff=16,
    head_hidden=8,
    shortcut_widths=(16, 8),
    res_widths=(8, 16),
    res_mlp=(8, 4),
    mlp_widths=(16, 16, 8),
    lstm_hidden=16,
)


def tiny(name="oconnet-compact", **kw):
    torch.manual_seed(0)
    return ocon_net.build(name, **{**TINY, **kw})


def batch(b=5, n=3, seed=0):
    g = torch.Generator().manual_seed(seed)
    x = torch.randn(b, n, 7, generator=g) * 0.1
    target = {
        "a12n": torch.rand(b, generator=g) * 1.1 + 0.01,
        "alpha12": torch.rand(b, generator=g) * 2 * math.pi,
        "traj": torch.randn(b, 64, 3, generator=g) * 0.1,
        "vel": torch.randn(b, 64, 3, generator=g) * 0.01,
    }
    return x, target


@pytest.mark.parametrize("name", ocon_net.model_names())
def test_every_name_builds_runs_forward_loss_backward(name):
    model = tiny(name)
    x, target = batch()
    out = model(x)
    assert out["logits"].shape == (5, 3)
    has_traj = model.cfg.arch in ("oconnet", "lstm-seq2seq")
    assert (out["traj"] is not None) == has_traj
    if has_traj:
        assert out["traj"].shape == (5, 64, 3)
        assert out["vel"].shape == (5, 64, 3)
    assert (out["sc"] is not None) == (model.cfg.arch == "oconnet")
    crit = OConNetLoss(model.cfg)
    loss, parts = crit(out, target)
    assert torch.isfinite(loss)
    loss.backward()
    grads = [p.grad for p in model.parameters() if p.requires_grad]
    assert any(g is not None and torch.any(g != 0) for g in grads)
    assert "L_p" in parts
    assert ("L_aux" in parts) == (model.cfg.arch == "oconnet" and model.cfg.use_aux_loss)
    assert ("L_v" in parts) == (has_traj and model.cfg.use_vel_loss)


def test_predict_shapes_ranges_and_inputs():
    model = tiny()
    x, _ = batch(b=7)
    res = model.predict(x.numpy())
    assert res["a12n"].shape == (7,)
    assert res["alpha12"].shape == (7,)
    assert res["trajectory"].shape == (7, 64, 3)
    assert res["velocity"].shape == (7, 64, 3)
    assert np.all((res["a12n"] > 0) & (res["a12n"] < model.cfg.a_max))
    assert np.all((res["alpha12"] >= 0) & (res["alpha12"] < 2 * np.pi))
    same = model.predict(x, batch_size=3)  # tensor input, several chunks
    # chunks of 3 against one of 7: other GEMM shapes, other float32 summation orders; a tiny model's
    # outputs carry ~10 ulps (6e-8 each) of that, so 1e-6 relative
    np.testing.assert_allclose(same["a12n"], res["a12n"], rtol=1e-6)
    one = model.predict(x[0].numpy())
    assert one["a12n"].shape == ()
    assert one["trajectory"].shape == (64, 3)
    with pytest.warns(DeprecationWarning, match=r'predict\(\)\["a12"\] is deprecated: use "a12n"'):
        old = res["a12"]
    assert old is res["a12n"]
    assert model.training  # predict restores the mode
    with pytest.raises(ValueError, match="shape"):
        model.predict(np.zeros((2, 3, 6)))
    base = tiny("mlp-direct").predict(x)
    assert base["trajectory"] is None
    assert base["velocity"] is None


@pytest.mark.parametrize("pooling", ["attn", "max+attn", "max", "max+avg"])
def test_encoder_and_outputs_are_permutation_invariant(pooling):
    model = tiny(pooling=pooling).eval()
    x, _ = batch(b=4, n=5)
    perm = torch.tensor([3, 0, 4, 1, 2])
    # pooling over permuted points sums in another order: float32 round-off only, ~100 ulps through the
    # tiny model's layers (rtol 1e-5); atol 1e-6 for outputs near 0. A wrong pooling moves them by O(1).
    with torch.no_grad():
        torch.testing.assert_close(model.encoder(x), model.encoder(x[:, perm]), rtol=1e-5, atol=1e-6)
        a, b = model(x), model(x[:, perm])
    torch.testing.assert_close(a["logits"], b["logits"], rtol=1e-5, atol=1e-6)
    torch.testing.assert_close(a["traj"], b["traj"], rtol=1e-5, atol=1e-6)


def test_zero_initialized_residual_gives_the_shortcut_output():
    model = tiny().eval()
    assert torch.all(model.residual.out.weight == 0)
    assert torch.all(model.residual.out.bias == 0)
    x, _ = batch()
    with torch.no_grad():
        out = model(x)
    torch.testing.assert_close(out["logits"], out["sc"], rtol=0, atol=0)
    a, alpha = decode(out["logits"], model.cfg.a_max)
    a_sc, alpha_sc = decode(out["sc"], model.cfg.a_max)
    assert torch.equal(a, a_sc)
    assert torch.equal(alpha, alpha_sc)


def test_local_attention_bias_acts_in_training_only():
    x, _ = batch()
    plain, local = tiny(), tiny(local_attn_bias=True, local_attn_sigma=1.0)
    local.load_state_dict(plain.state_dict())  # same weights; the bias is a non-persistent buffer
    plain.eval(), local.eval()
    with torch.no_grad():
        torch.testing.assert_close(plain(x)["traj"], local(x)["traj"])
        plain.train(), local.train()  # compact has no dropout: train mode is deterministic
        assert not torch.allclose(plain(x)["traj"], local(x)["traj"])
        torch.testing.assert_close(plain(x)["traj"], plain.eval()(x)["traj"])


def test_standardization_switch_and_buffers():
    x, _ = batch()
    stats = {
        "feat_mean": [0.1] * 7,
        "feat_std": [0.5] * 7,
        "out_mean": [[0.0, 0.1, 0.2], [0.0, 0.0, 0.0]],
        "out_std": [[2.0, 2.0, 2.0], [0.1, 0.1, 0.1]],
    }
    on = tiny(standardize=True).eval()
    ref = on(x)
    on.set_standardization(stats)
    assert not torch.allclose(on(x)["logits"], ref["logits"])
    torch.testing.assert_close(on.standardization()["feat_std"], [0.5] * 7)
    off = tiny(standardize=False).eval()
    ref = off(x)
    off.set_standardization(stats)
    torch.testing.assert_close(off(x)["logits"], ref["logits"])  # buffers present but unused


def test_init_a_bias_starts_at_the_median():
    model = tiny(init_a_bias=True)
    model.init_a_bias(0.03)
    res = model.predict(torch.zeros(4, 3, 7))
    # the bias sets m_a; the weights add a small input-dependent term on top
    assert np.all(np.abs(np.log(res["a12n"] / 0.03)) < 1.5)


def test_paper_config_size_and_names():
    n = ocon_net.build("oconnet-paper").num_params()
    assert 4.8e6 < n < 5.0e6  # the paper reports 5.00 M; see the README for the 0.13 M difference
    assert ocon_net.build("mlp-direct").num_params() < 0.12e6
    assert len(ABLATIONS) >= 9
    with pytest.raises(ValueError, match="valid"):
        ocon_net.build("oconnet-huge")
    with pytest.raises(ValueError, match="ablation"):
        ocon_net.build("oconnet-compact/no-such-thing")
    with pytest.raises(ValueError, match="field"):
        get_config("oconnet-compact", no_such_field=1)
    assert get_config("oconnet-compact/no-residual").residual is False


def test_wrapped_angle_loss_is_periodic():
    pred, true = torch.tensor([0.01]), torch.tensor([2 * math.pi - 0.01])
    assert abs(float(wrapped_delta(pred, true)) - 0.02) < 1e-6
    assert float(angle_loss(pred, true, periodic=True)) < 1e-4
    assert float(angle_loss(pred, true, periodic=False)) > 0.4


def test_loss_ablation_switches_drop_their_terms():
    x, target = batch()
    model = tiny()
    out = model(x)
    full, _ = OConNetLoss(model.cfg)(out, target)
    for field in ("use_aux_loss", "use_vel_loss", "use_sincos_loss", "use_periodic_loss"):
        cfg = get_config("oconnet-compact", **TINY, **{field: False})
        value, _ = OConNetLoss(cfg)(out, target)
        assert not torch.isclose(value, full), field


def test_parameter_only_numpy_path_matches_the_shortcut_head():
    """ocon_net.fast (the prior's path) computes model(x)["sc"]: within float32 round-off of the float64 value.

    Both are float32 evaluations of one formula in different summation orders; each sits within its own
    round-off of the exact (float64) value, so the numpy path must be as close to it as torch's float32
    (4x, for another summation order and another CPU), far below what any wrong layer would give.
    """
    import copy

    from ocon_net.fast import param_predictor
    from ocon_net.pretrained import load_pretrained

    model = load_pretrained()
    x = np.random.default_rng(0).normal(0.0, 0.05, (64, 3, 7))
    x[..., 6] = np.abs(x[..., 6]) / np.abs(x[..., 6]).max(axis=1, keepdims=True)
    fast = param_predictor(model)
    with torch.no_grad():
        out32 = model(torch.as_tensor(x, dtype=torch.float32))
        exact = copy.deepcopy(model).double()(torch.as_tensor(x, dtype=torch.float64))["sc"].numpy()
    band = 4 * np.abs(out32["sc"].numpy() - exact).max()
    got = fast.logits(x.astype(np.float32))
    assert np.abs(got - exact).max() <= band
    assert np.abs(out32["logits"].numpy() - exact).max() > band  # the full head's logits are another output
    a12n, alpha12 = fast.predict(x)
    assert np.all((a12n > 0) & (a12n < model.cfg.a_max))
    assert np.all((alpha12 >= 0) & (alpha12 < 2 * np.pi))
    assert param_predictor(tiny("mlp-direct")) is None  # baselines fall back to model.predict


# --- the head of another family (issue 20 item 5): sized by its ShapeSpace, nothing else changes ----------


@pytest.mark.parametrize("arch", ["oconnet-compact", "mlp-direct", "pointnet-only", "lstm-seq2seq"])
def test_head_size_comes_from_the_family_shape_space(arch):
    from ocon_net.model import head_layout, n_logits

    bennett, goldberg = tiny(arch), tiny(arch, mechanism="goldberg5r")
    # Bennett (a12, alpha12): one sigmoid logit + one (sin, cos) pair = the paper's 3; Goldberg's three angles: 6
    assert head_layout(bennett.cfg) == (("length", bennett.cfg.a_max), ("angle", 0.0))
    assert head_layout(goldberg.cfg) == (("angle", 0.0),) * 3
    assert (n_logits(bennett.cfg), n_logits(goldberg.cfg)) == (3, 6)
    x, _ = batch(b=4)
    assert bennett(x)["logits"].shape == (4, 3)
    out = goldberg(x)
    assert out["logits"].shape == (4, 6)
    # everything but the head's last layer is the same network: the same parameter names and shapes
    # apart from the layers that emit logits (their out-size is 6 instead of 3)
    b_shapes = {k: tuple(v.shape) for k, v in bennett.state_dict().items()}
    g_shapes = {k: tuple(v.shape) for k, v in goldberg.state_dict().items()}
    assert b_shapes.keys() == g_shapes.keys()
    differ = {k for k in b_shapes if b_shapes[k] != g_shapes[k]}
    assert differ and all(b_shapes[k][0] == 3 and g_shapes[k][0] == 6 for k in differ), differ
    res = goldberg.predict(x)
    assert res["shape"].shape == (4, 3)
    assert np.all((res["shape"] >= 0) & (res["shape"] < 2 * np.pi))
    assert "a12n" not in res and (res["trajectory"] is None) == (arch in ("mlp-direct", "pointnet-only"))


def test_unknown_mechanism_is_a_clear_error():
    with pytest.raises(ValueError, match="mechanism must be one of"):
        get_config("oconnet-compact", mechanism="sarrus")


def test_decode_shape_is_bennett_decode_and_atan2_per_angle():
    from ocon_net.model import decode_shape, head_layout

    g = torch.Generator().manual_seed(3)
    logits = torch.randn(50, 3, generator=g, dtype=torch.float64)
    cfg = get_config("oconnet-compact")
    a12, alpha12 = decode(logits, cfg.a_max)
    torch.testing.assert_close(decode_shape(logits, head_layout(cfg)), torch.stack([a12, alpha12], -1), rtol=0, atol=0)
    six = torch.randn(50, 6, generator=g, dtype=torch.float64)
    shape = decode_shape(six, head_layout(get_config("oconnet-compact", mechanism="goldberg5r")))
    for i in range(3):  # each angle from its own (sin, cos) pair, in entry order
        want = torch.remainder(torch.atan2(six[:, 2 * i], six[:, 2 * i + 1]), 2 * math.pi)
        torch.testing.assert_close(shape[:, i], want, rtol=0, atol=0)


def _paper_lp(logits, a12, alpha12, lambda_sc=1.0):
    """The paper's L_p written out (Sec. IV-B), the oracle of the per-entry sum."""
    a_hat = torch.sigmoid(logits[:, 0]) * 2.0
    alpha_hat = torch.atan2(logits[:, 1], logits[:, 2])
    s = (logits[:, 1] - torch.sin(alpha12)) ** 2 + (logits[:, 2] - torch.cos(alpha12)) ** 2
    return (
        torch.mean((a_hat - a12) ** 2)
        + 0.5 * torch.mean(torch.abs(torch.log(a_hat + 1e-8) - torch.log(a12)))
        + angle_loss(alpha_hat, alpha12, periodic=True)
        + lambda_sc * s.mean()
    )


def test_family_parameter_loss_is_the_paper_loss_per_entry():
    from ocon_net.losses import shape_parameter_loss

    g = torch.Generator().manual_seed(4)
    logits = torch.randn(32, 3, generator=g, dtype=torch.float64)
    a12 = torch.rand(32, generator=g, dtype=torch.float64) + 0.01
    alpha12 = torch.rand(32, generator=g, dtype=torch.float64) * 2 * math.pi
    cfg = get_config("oconnet-compact")
    got = shape_parameter_loss(logits, torch.stack([a12, alpha12], -1), cfg)
    # float64 throughout; the two differ only in the order of the same few operations: round-off, 1e-12
    torch.testing.assert_close(got, _paper_lp(logits, a12, alpha12), rtol=1e-12, atol=1e-12)
    # Goldberg: the sum over its three angles of alpha12's terms (the length terms are absent)
    six = torch.randn(32, 6, generator=g, dtype=torch.float64)
    shape = torch.rand(32, 3, generator=g, dtype=torch.float64) * 2 * math.pi
    want = 0.0
    for i in range(3):
        m_sin, m_cos, t = six[:, 2 * i], six[:, 2 * i + 1], shape[:, i]
        want = want + angle_loss(torch.atan2(m_sin, m_cos), t, periodic=True)
        want = want + ((m_sin - torch.sin(t)) ** 2 + (m_cos - torch.cos(t)) ** 2).mean()
    got = shape_parameter_loss(six, shape, get_config("oconnet-compact", mechanism="goldberg5r"))
    torch.testing.assert_close(got, want, rtol=1e-12, atol=1e-12)


def test_goldberg_batch_overfits():
    from ocon_net import family
    from ocon_net.model import standardization_stats
    from ocon_net.train import to_tensors

    ds = family.protocol_dataset("goldberg5r", 120, seed=5)
    model = tiny(mechanism="goldberg5r")
    model.set_standardization(standardization_stats(ds.split("train"), "goldberg5r"))
    crit = OConNetLoss(model.cfg)
    b = {k: v[:16] for k, v in to_tensors(ds.split("train"), "cpu", "goldberg5r").items()}
    opt = torch.optim.Adam(list(model.parameters()) + list(crit.parameters()), lr=3e-3)

    def err():
        return family.entry_errors(model.predict(b["x"])["shape"], b["shape"].numpy(), "goldberg5r").mean()

    before = err()
    model.train()
    for _ in range(300):
        loss, _ = crit(model(b["x"]), b)
        opt.zero_grad()
        loss.backward()
        opt.step()
    after = err()
    assert after < 0.05 * before, (before, after)
