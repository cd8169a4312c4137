"""O-ConNet for motion synthesis: a set encoder that maps N poses of a rigid body to K Bennett designs.

Input. The poses come normalized (centroid 0, RMS radius 1: ``agents.motion_lm.normalize``) and are turned
into the canonical frame of their positions (:func:`canonical_axes`: ``ocon_env.path.canonicalize``'s
principal axes, signs by third moments), so the network never sees the user's frame, units or pose order.
A pose is one token of 9 numbers: its position and the first two columns of its rotation (the 6-D form of
Zhou et al.).

Network. The path prior's blocks (:mod:`ocon_net.path_prior`): a per-pose MLP, ``blocks`` self-attention
blocks without positions (permutation-equivariant), the paper's attention + max pooling
(``ocon_net.model.SetPool``), a head with K hypotheses of 23 numbers: alpha and beta (2 each, as atan2),
log|s| (hypothesis k has s > 0 for even k, s < 0 for odd k: the two signs cannot be joined continuously),
the base rotation (6-D) and origin (3), the body frame's rotation (6-D) and origin (3): the least squares'
15 fixed unknowns (``agents.motion_lm``: links (A, alpha), (B, beta) with A = s sin alpha, B = s sin beta,
every value a mobile Bennett linkage). :func:`chain_poses` is the torch twin of
``agents.motion_lm.chain_poses`` (tests compare them).

Loss (curve-free, label-free). A hypothesis is scored as the search baselines score a design: each target
pose is matched by the body's pose at the best of ``grid`` input angles (the residual of
``agents.motion_lm.pose_residual``: position error and (R - R_t) / sqrt(2)), the per-pose residual norms are
averaged, and the loss is the min over hypotheses plus ``mean_weight`` x their mean (so none is left
untrained). No parameter target is used: a motion has several labelings (loop reversal, the choice of
ground), and several linkages fit N = 3 poses; the pose loss is the same for all of them.

Training draws fresh problems every step from a sampler (``agents.motion_problems.make_batch``, given by
the recipe in :mod:`agents.motion_prior`: the data generator lives in the agents layer above this one).
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from torch import nn

from ocon_env.config_io import DictConfig
from ocon_env.path import canonicalize

from .model import SetPool, mlp
from .path_prior import AttentionBlock, rotation_6d  # the path prior's attention block and 6-D decode

FORMAT = "ocon_net-motion-prior-v1"
OUT_PER_HYPOTHESIS = 23
TOKEN = 9  # position (3) and two rotation columns (6)


@dataclass(frozen=True)
class MotionPriorConfig(DictConfig):
    """The network and its training recipe (everything the checkpoint needs to rebuild and resume)."""

    KIND = "motion prior config"

    width: int = 128
    """Feature width of the per-pose MLP and the attention blocks."""
    blocks: int = 2
    """Self-attention blocks over the poses (0: per-pose MLP + pooling only)."""
    heads: int = 4
    """Attention heads per block."""
    hypotheses: int = 8
    """K candidate designs per input."""
    grid: int = 48
    """Input angles each hypothesis is profiled over in the loss (7.5 degree steps: LM finishes from there)."""
    mean_weight: float = 0.05
    """Weight of the mean over hypotheses next to their min."""
    n_poses: tuple[int, ...] = (3, 4, 5, 6)
    """Pose counts drawn in training (one per batch, cycled)."""
    noise_levels: tuple[float, ...] = (0.0, 0.0, 1e-3)
    """Pose noise per batch (cycled; ``agents.motion_problems.make_problem``'s rule)."""
    batch_size: int = 128
    lr: float = 1e-3
    weight_decay: float = 1e-4
    seed: int = 0

    def __post_init__(self):
        if self.hypotheses < 1 or self.width < 8 or self.blocks < 0 or self.width % self.heads:
            raise ValueError("need hypotheses >= 1, width >= 8 divisible by heads, blocks >= 0")
        if not self.n_poses or min(self.n_poses) < 3:
            raise ValueError(f"n_poses must be >= 3, got {self.n_poses}")
        if self.grid < 8:
            raise ValueError(f"grid must be >= 8 input angles, got {self.grid}")


class MotionPrior(nn.Module):
    """Pose tokens (B, N, 9) in the canonical frame -> raw hypotheses (B, K, 23); :func:`decode` reads them."""

    def __init__(self, cfg: MotionPriorConfig):
        super().__init__()
        self.cfg = cfg
        d = cfg.width
        self.pose = mlp((TOKEN, d, d), norm=True, dropout=0.0)
        self.blocks = nn.ModuleList(AttentionBlock(d, cfg.heads) for _ in range(cfg.blocks))
        self.pool = SetPool(d, "attn+max", d)
        self.head = nn.Sequential(
            nn.Linear(self.pool.out_dim, 2 * d), nn.LayerNorm(2 * d), nn.GELU(), nn.Linear(2 * d, 2 * d), nn.GELU(),
            nn.Linear(2 * d, cfg.hypotheses * OUT_PER_HYPOTHESIS),
        )  # fmt: skip

    def forward(self, tokens: torch.Tensor) -> torch.Tensor:
        # tokens (B, N, 9) -> per-pose features (B, N, D) -> pooled (B, P) -> (B, K, 23)
        f = self.pose(tokens)
        for block in self.blocks:
            f = block(f)
        out = self.head(self.pool(f))
        return out.view(tokens.shape[0], self.cfg.hypotheses, OUT_PER_HYPOTHESIS)

    def num_params(self) -> int:
        return sum(p.numel() for p in self.parameters())


# -- frames, decoding and the chain ----------------------------------------------------------------------


def canonical_axes(poses: np.ndarray) -> np.ndarray:
    """Rotations Q (B, 3, 3) of normalized poses (B, N, 4, 4): canonical positions are p @ Q."""
    return np.stack([canonicalize(p[:, :3, 3]).axes for p in poses])


def tokens_of(poses: np.ndarray, axes: np.ndarray) -> torch.Tensor:
    """(B, N, 9) float32 tokens of normalized poses in the canonical frames ``axes`` (B, 3, 3)."""
    qt = np.swapaxes(axes, 1, 2)[:, None]  # (B, 1, 3, 3): Q^T
    pos = (qt @ poses[..., :3, 3:4])[..., 0]
    rot = qt @ poses[..., :3, :3]
    return torch.as_tensor(np.concatenate([pos, rot[..., :, 0], rot[..., :, 1]], -1), dtype=torch.float32)


def _homogeneous(rot: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
    top = torch.cat([rot, t[..., None]], -1)
    bottom = torch.zeros_like(top[..., :1, :])
    bottom[..., 0, 3] = 1.0
    return torch.cat([top, bottom], -2)


def decode(raw: torch.Tensor) -> dict:
    """Raw hypotheses (..., K, 23) -> alpha, beta, s (each (..., K)), base and body (..., K, 4, 4)."""
    k = raw.shape[-2]
    sign = 1.0 - 2.0 * (torch.arange(k, device=raw.device) % 2).to(raw.dtype)  # + for even k, - for odd k
    return {
        "alpha": torch.atan2(raw[..., 0], raw[..., 1]),
        "beta": torch.atan2(raw[..., 2], raw[..., 3]),
        "s": sign * torch.exp(raw[..., 4].clamp(-5.0, 5.0)),
        "base": _homogeneous(rotation_6d(raw[..., 5:11]), raw[..., 11:14]),
        "body": _homogeneous(rotation_6d(raw[..., 14:20]), raw[..., 20:23]),
    }


def _dh(theta: torch.Tensor, a: torch.Tensor, alpha: torch.Tensor) -> torch.Tensor:
    """Rz(theta) Tx(a) Rx(alpha) (..., 4, 4): ``ocon_env.mechanisms.base.dh_transform`` with d = 0."""
    ct, st, ca, sa = torch.cos(theta), torch.sin(theta), torch.cos(alpha), torch.sin(alpha)
    z, o = torch.zeros_like(ct), torch.ones_like(ct)
    rows = [
        torch.stack([ct, -st * ca, st * sa, a * ct], -1),
        torch.stack([st, ct * ca, -ct * sa, a * st], -1),
        torch.stack([z, sa, ca, z], -1),
        torch.stack([z, z, z, o], -1),
    ]
    return torch.stack(rows, -2)


def chain_poses(parts: dict, theta: torch.Tensor) -> torch.Tensor:
    """Body poses (..., M, 4, 4) of decoded designs (leading shape ...) at input angles theta (M,)."""
    al, be, s = (parts[n][..., None] for n in ("alpha", "beta", "s"))
    t2 = 2.0 * torch.atan2(torch.sin(0.5 * (be + al)) * torch.cos(0.5 * theta),
                           torch.sin(0.5 * (be - al)) * torch.sin(0.5 * theta))  # fmt: skip
    f = _dh(theta.expand_as(t2), s * torch.sin(al), al.expand_as(t2)) @ _dh(t2, s * torch.sin(be), be.expand_as(t2))
    return parts["base"][..., None, :, :] @ f @ parts["body"][..., None, :, :]


def profiled_errors(parts: dict, target: torch.Tensor, grid: int) -> torch.Tensor:
    """Mean over poses of each target pose's residual norm at the best of ``grid`` inputs: (B, K) for
    decoded hypotheses (B, K) and canonical target poses (B, N, 4, 4)."""
    theta = torch.linspace(0.0, 2.0 * math.pi, grid + 1, dtype=target.dtype)[:-1]
    p = chain_poses(parts, theta)  # (B, K, G, 4, 4)
    dp = p[:, :, :, None, :3, 3] - target[:, None, None, :, :3, 3]
    dr = p[:, :, :, None, :3, :3] - target[:, None, None, :, :3, :3]
    sq = (dp * dp).sum(-1) + 0.5 * (dr * dr).sum((-1, -2))  # (B, K, G, N)
    return torch.sqrt(sq.amin(2) + 1e-12).mean(-1)  # 1e-12: sqrt's gradient finite at an exact fit


def loss_of(errors: torch.Tensor, mean_weight: float) -> torch.Tensor:
    return (errors.amin(-1) + mean_weight * errors.mean(-1)).mean()


def canonical_targets(poses: np.ndarray, axes: np.ndarray) -> torch.Tensor:
    """Normalized poses (B, N, 4, 4) rotated into their canonical frames: Q^T pose."""
    out = poses.copy()
    qt = np.swapaxes(axes, 1, 2)[:, None]
    out[..., :3, :] = qt @ poses[..., :3, :]
    return torch.as_tensor(out, dtype=torch.float32)


@torch.no_grad()
def hypotheses(model: MotionPrior, poses: np.ndarray) -> np.ndarray:
    """LM rows' 15 fixed unknowns (B, K, 15) (``agents.motion_lm`` layout) of normalized poses (B, N, 4, 4),
    mapped back from the canonical frame: base = Q base_c (the body frame is unchanged)."""
    axes = canonical_axes(poses)
    parts = decode(model(tokens_of(poses, axes)).double())
    base = parts["base"].numpy()
    q = axes[:, None]  # (B, 1, 3, 3)
    rot_b, t_b = q @ base[..., :3, :3], (q @ base[..., :3, 3:4])[..., 0]
    body = parts["body"].numpy()
    from scipy.spatial.transform import Rotation

    def rotvec(m):
        return Rotation.from_matrix(m.reshape(-1, 3, 3)).as_rotvec().reshape(m.shape[:-2] + (3,))

    out = np.concatenate(
        [parts["alpha"].numpy()[..., None], parts["beta"].numpy()[..., None], parts["s"].numpy()[..., None],
         rotvec(rot_b), t_b, rotvec(body[..., :3, :3]), body[..., :3, 3]], -1,
    )  # fmt: skip
    return out


# -- training --------------------------------------------------------------------------------------------


def train(cfg: MotionPriorConfig, sampler, out_dir: str | Path, *, cpu_minutes: float, eval_every: int = 200,
          progress: bool = True) -> Path:  # fmt: skip
    """Train from fresh problems ``sampler(rng, size, n_poses, noise) -> (normalized poses, truth rows)`` until
    ``cpu_minutes`` of this process's CPU time (cosine LR planned from the first steps' pace); writes
    ``last.pt`` (model, optimizer, step, config, history) and ``metrics.jsonl`` under ``out_dir``."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    torch.manual_seed(cfg.seed)
    rng = np.random.default_rng(cfg.seed)
    model = MotionPrior(cfg)
    opt = torch.optim.AdamW(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    val = []
    for n in cfg.n_poses:  # a fixed validation set per pose count (its own stream)
        poses, _ = sampler(np.random.default_rng([cfg.seed, 1, n]), 256, n, 0.0)
        axes = canonical_axes(poses)
        val.append((n, tokens_of(poses, axes), canonical_targets(poses, axes)))
    history, cpu0, step, total = [], time.process_time(), 0, None
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=round(cpu_minutes * 60), desc="motion prior", unit="cpu s")
    try:
        while True:
            cpu = time.process_time() - cpu0
            if cpu >= cpu_minutes * 60:
                break
            n = cfg.n_poses[step % len(cfg.n_poses)]
            noise = cfg.noise_levels[step % len(cfg.noise_levels)]
            poses, _ = sampler(rng, cfg.batch_size, n, noise)
            axes = canonical_axes(poses)
            model.train()
            err = profiled_errors(decode(model(tokens_of(poses, axes))), canonical_targets(poses, axes), cfg.grid)
            loss = loss_of(err, cfg.mean_weight)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            nn.utils.clip_grad_norm_(model.parameters(), 1.0)
            if step >= 50 and step % 50 == 0:  # plan the cosine over the budget from the pace so far, re-planned
                # as it changes (planned once at step 50, the shipped run's pace rose and its last 647 steps ran at lr 0)
                total = max(step + 1, int(step * cpu_minutes * 60 / max(cpu, 1e-3)))
            if total:
                for g in opt.param_groups:
                    g["lr"] = cfg.lr * 0.5 * (1.0 + math.cos(math.pi * min(1.0, (step - 50) / max(1, total - 50))))
            opt.step()
            step += 1
            if bar is not None:
                bar.n = min(round(cpu), bar.total)
                bar.set_postfix(step=step, loss=f"{loss.item():.4f}")
            if step % eval_every == 0:
                history.append(_evaluate(model, val, cfg, step, time.process_time() - cpu0, loss.item(), out))
        history.append(_evaluate(model, val, cfg, step, time.process_time() - cpu0, loss.item(), out))
    finally:
        if bar is not None:
            bar.close()
    last = out / "last.pt"
    torch.save({"format": FORMAT, "config": cfg.to_dict(), "model": model.state_dict(), "optimizer": opt.state_dict(),
                "step": step, "cpu_seconds": time.process_time() - cpu0, "history": history,
                "samples": step * cfg.batch_size, "cosine_steps": total}, last)  # fmt: skip
    return last


@torch.no_grad()
def _evaluate(model, val, cfg, step, cpu, loss, out: Path) -> dict:
    model.eval()
    row = {"step": step, "cpu_s": round(cpu, 1), "train_loss": loss}
    for n, tok, tgt in val:
        err = profiled_errors(decode(model(tok)), tgt, cfg.grid)
        row[f"n{n}_best_median"] = float(err.amin(-1).median())
    with open(out / "metrics.jsonl", "a") as log:
        log.write(json.dumps(row) + "\n")
    return row


# -- shipped checkpoints -----------------------------------------------------------------------------------

PRETRAINED = Path(__file__).parent / "pretrained"
DEFAULT = "motion-prior"


def export(run_dir: str | Path, name: str = DEFAULT, *, card: dict) -> Path:
    """Write a shipped checkpoint (weights and config, float32) and its card JSON (with the file's sha256)."""
    from ocon_env.files import write_bytes_atomic

    from .checkpoint import file_sha256, save_atomic

    ck = torch.load(Path(run_dir) / "last.pt", weights_only=False)
    path = PRETRAINED / f"{name}.pt"
    weights = {k: v.float() for k, v in ck["model"].items()}
    save_atomic({"format": FORMAT, "config": ck["config"], "model": weights, "card": card}, path)
    card = dict(card, sha256=file_sha256(path))
    write_bytes_atomic(PRETRAINED / f"{name}.json", (json.dumps(card, indent=2, sort_keys=True) + "\n").encode())
    return path


def available(name: str = DEFAULT) -> bool:
    return (PRETRAINED / f"{name}.pt").is_file()


def load(name_or_path: str | Path = DEFAULT) -> MotionPrior:
    """A shipped motion prior by name (``ocon_net/pretrained/<name>.pt``) or a checkpoint path, in eval mode."""
    path = Path(name_or_path)
    if not path.suffix:
        path = PRETRAINED / f"{name_or_path}.pt"
    ck = torch.load(path, weights_only=False, map_location="cpu")
    if ck.get("format") != FORMAT:
        raise ValueError(f"{path} is not a motion prior checkpoint (format {ck.get('format')!r}, want {FORMAT!r})")
    model = MotionPrior(MotionPriorConfig.from_dict(ck["config"]))
    model.load_state_dict({k: v.float() for k, v in ck["model"].items()}, strict=True)
    return model.eval()


__all__ = ["FORMAT", "MotionPrior", "MotionPriorConfig", "available", "canonical_axes", "chain_poses", "decode",
           "export", "hypotheses", "load", "profiled_errors", "tokens_of", "train"]  # fmt: skip
