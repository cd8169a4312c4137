"""The motion prior (ocon_net.motion_prior) and oconnet+lm: the torch chain against numpy's, pose-order
invariance, the world-frame map of its hypotheses, one batch learned, the shipped checkpoint and a solve."""

from __future__ import annotations

import math

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from agents import motion_lm  # noqa: E402
from agents import motion_prior as agents_prior  # noqa: E402
from agents.motion_poses import pose_error  # noqa: E402
from agents.motion_problems import make_batch, make_problem, random_rotation  # noqa: E402
from agents.result import SUCCESS_FIT  # noqa: E402
from ocon_net import motion_prior as MP  # noqa: E402


@pytest.fixture(autouse=True)
def _one_thread():
    # a tiny model on a shared 2-core machine: torch's 2-thread pool ran 20x slower than 1 thread (measured)
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


def _parts(z: np.ndarray) -> dict:
    def hom(rot, t):
        out = np.zeros(rot.shape[:-2] + (4, 4))
        out[..., :3, :3], out[..., :3, 3], out[..., 3, 3] = rot, t, 1.0
        return torch.tensor(out)

    return {
        "alpha": torch.tensor(z[:, 0]), "beta": torch.tensor(z[:, 1]), "s": torch.tensor(z[:, 2]),
        "base": hom(motion_lm.rodrigues(z[:, 3:6]), z[:, 6:9]), "body": hom(motion_lm.rodrigues(z[:, 9:12]), z[:, 12:15]),
    }  # fmt: skip


def test_torch_chain_is_numpys_twin():
    # float64 both sides, O(1) normalized coordinates: agreement to 1e-12 is ~5000 ulps of slack for the
    # differently ordered products of four 4x4 matrices
    _, z = make_batch(11, 6, 5)
    theta = np.linspace(0.0, 2.0 * math.pi, 7)
    rows = np.concatenate([z[:, : motion_lm.N_FIXED], np.broadcast_to(theta, (6, 7))], 1)
    want = motion_lm.chain_poses(rows)
    got = MP.chain_poses(_parts(z), torch.tensor(theta)).numpy()
    assert np.abs(got - want).max() <= 1e-12


def _small():
    torch.manual_seed(0)
    return MP.MotionPrior(MP.MotionPriorConfig(width=32, blocks=1, heads=2, hypotheses=4)).eval()


def test_pose_order_does_not_matter():
    model = _small()
    poses, _ = make_batch(2, 3, 5)
    axes = MP.canonical_axes(poses)
    perm = np.array([3, 0, 4, 1, 2])
    assert np.allclose(axes, MP.canonical_axes(poses[:, perm]), atol=1e-12)
    with torch.no_grad():
        a, b = model(MP.tokens_of(poses, axes)), model(MP.tokens_of(poses[:, perm], axes))
    assert torch.allclose(a, b, atol=1e-5)  # float32 attention sums in another order: ~1e-6


def test_hypotheses_follow_a_rotation_of_the_world():
    # the network sees the canonical frame only: rotating the poses rotates every proposed design with them
    # (float32 network, O(1) coordinates: 1e-4)
    model = _small()
    poses, _ = make_batch(4, 2, 4)
    g = np.eye(4)
    g[:3, :3] = random_rotation(np.random.default_rng(0))
    turned = g @ poses
    grid = np.linspace(0.0, 2.0 * math.pi, 5)

    def reached(p):
        h = MP.hypotheses(model, p)  # (B, K, 15)
        rows = np.concatenate([h.reshape(-1, 15), np.broadcast_to(grid, (h.shape[0] * h.shape[1], 5))], 1)
        return motion_lm.chain_poses(rows)

    assert np.abs(g @ reached(poses) - reached(turned)).max() <= 1e-4


def test_one_batch_is_learned():
    torch.manual_seed(0)
    cfg = MP.MotionPriorConfig(width=32, blocks=1, heads=2, hypotheses=4, grid=16)
    model = MP.MotionPrior(cfg)
    poses, _ = make_batch(5, 16, 4)
    axes = MP.canonical_axes(poses)
    tok, tgt = MP.tokens_of(poses, axes), MP.canonical_targets(poses, axes)
    opt = torch.optim.Adam(model.parameters(), lr=3e-3)
    losses = []
    for _ in range(60):
        loss = MP.loss_of(MP.profiled_errors(MP.decode(model(tok)), tgt, cfg.grid), cfg.mean_weight)
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(loss.item())
    assert losses[-1] < 0.7 * losses[0]


shipped = pytest.mark.skipif(not agents_prior.available(), reason="no shipped motion prior")


@shipped
def test_shipped_prior_loads_strictly_and_matches_its_card():
    import json

    from ocon_net.checkpoint import file_sha256

    model = MP.load()
    card = json.loads((MP.PRETRAINED / "motion-prior.json").read_text())
    assert card["sha256"] == file_sha256(MP.PRETRAINED / "motion-prior.pt")
    assert card["format"] == MP.FORMAT and card["parameters"] == model.num_params()
    assert card["training"]["cpu_seconds"] <= 12 * 60


@shipped
@pytest.mark.parametrize("n", [3, 5])
def test_oconnet_lm_solves_a_generated_problem(n):
    from agents.motion import synthesize_motion

    prob = make_problem(3, n)
    r = synthesize_motion(prob.poses, "oconnet+lm", n_starts=8, rng=0)
    assert r.success, r.message
    got = r.design.link_frames(r.extras["theta"])[:, r.design.link] @ r.frame
    assert pose_error(prob.poses, got) <= SUCCESS_FIT
