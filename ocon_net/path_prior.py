"""O-ConNet for path synthesis: a set encoder that maps N waypoints to K candidate Bennett designs.

The waypoints enter in their canonical frame (``ocon_env.path.canonicalize``: centroid 0, RMS radius 1,
principal axes with signs fixed by third moments), so the network never sees the user's frame or
units; each hypothesis is a design in that frame, mapped back exactly (``Canonical.vector_to_world``).

Network. A per-point MLP, ``blocks`` self-attention blocks without positional encoding (so the map is
permutation-equivariant, as free timing needs), the paper's attention pooling (eq. 7,
``ocon_net.model.SetPool``), then a head with K hypotheses of 16 numbers each:
u (a12 = sigmoid u), an angle v (2 numbers), log s, q (3), a rotation in the 6-D Gram-Schmidt form (6),
t (3). The shape uses the Gate-1-safe map of ``agents.path_coordinates`` (sin alpha12 = c sin v), with the
margin this network was trained with (:func:`gate1_factor`: c = min(1, a12 / a23) x (1 - 1e-6), where the
LM's coordinates have c = 1 from a23 on), whose two branches (alpha12 near 0 or near pi) cannot be joined
continuously: hypothesis k takes branch k mod 2. Every decoded design passes Gate 1 by construction and
lies inside the LM's coordinates (tests/test_path_synthesis.py).

Loss: the target is multimodal (DESIGN.md section 8): the parametrization's symmetry group (loop
reversal, axis flip) gives four parameter vectors per curve, and N = 6 points can lie on several
distinct curves. ``loss="curve"`` scores each hypothesis on the curve it traces, not on its
parameters: the symmetric Chamfer distance between its curve and the true curve (64 samples each) plus
the mean distance from the waypoints to its curve. A curve is invariant under the whole symmetry group,
so this is the min over the group without enumerating it; the min over hypotheses (plus
``mean_weight`` x their mean, so no hypothesis is left untrained) handles distinct solutions.
``loss="param"`` is the plain regression the design notes measured (L1 on a fixed embedding of the 12
numbers against the generator's representative), kept as the alternative the choice is measured against.

Training draws fresh problems from ``ocon_env.path_data`` every step (an infinite stream, seeded and
resumable), a mix of waypoint counts, whole-cycle and arc sets, and noise levels.
"""

from __future__ import annotations

import dataclasses
import json
import math
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from torch import nn

from ocon_env import mechanisms
from ocon_env import path as P
from ocon_env import path_data as PD
from ocon_env.config_io import DictConfig
from ocon_env.kinematics_torch import coupler_at

from .model import SetPool, mlp

_COORDS = mechanisms.get("bennett").path_kernel.coordinates  # the Bennett member's Gate-1 coordinates

FORMAT = "ocon_net-path-prior-v1"
OUT_PER_HYPOTHESIS = 16
GATE1_INSIDE = 1.0 - 1e-6
"""The relative Gate-1 margin of the decoded shape, at every a12: the one the shipped prior was trained
with (it keeps asin's derivative finite). ``agents.path_coordinates`` (the LM's) has 1 - 1e-9 below a23
and none from a23 on, so this decode stops up to 1.4e-3 rad short of the fold at +-pi/2 that the LM
crosses. Decoding with the LM's margin instead changes the shipped prior's hypotheses: measured, the same
38 / 42 of 50 held-out problems solved by oconnet+lm at N = 6 / 8 (seed 77000), but 2 of the quick
bench's 100 path-n6 / path-n8 problems lost (fits 4e-16 -> 6e-3): one definition waits for a prior
trained with it."""
_RATIO_CLAMP = 1.0 - 1e-4  # alpha23's ratio clamp in the loss only (gradients near the Gate-1 boundary)


@dataclass(frozen=True)
class PathPriorConfig(DictConfig):
    """The network and its training recipe (everything the checkpoint needs to rebuild and resume)."""

    KIND = "path prior config"

    width: int = 128
    """Feature width of the per-point MLP and the attention blocks."""
    blocks: int = 3
    """Self-attention blocks over the waypoints (0: the paper's encoder, per-point MLP + pooling only)."""
    heads: int = 4
    """Attention heads per block."""
    hypotheses: int = 8
    """K candidate designs per input."""
    loss: str = "curve"
    """'curve' (Chamfer to the true curve + waypoint distance; symmetry-free) or 'param' (plain L1)."""
    mean_weight: float = 0.05
    """Weight of the mean over hypotheses next to their min."""
    curve_samples: int = 64
    """Samples of each curve in the loss."""
    n_waypoints: tuple[int, ...] = (6, 7, 8)
    """Waypoint counts drawn in training (one per batch, cycled)."""
    arc_fraction: float = 0.25
    """Share of batches over arcs of 90-180 degrees instead of the whole cycle."""
    noise_levels: tuple[float, ...] = (0.0, 0.0, 1e-3, 1e-2)
    """Noise std / rho drawn per batch (cycled)."""
    wide_fraction: float = 0.0
    """Share of batches from the wider generator (``ocon_env.path_data.wide``: far points, the fold, small
    links, short and bunched arcs, scales 1e-3..1e3; spread evenly over the steps); 0: the original mix only."""
    wide_n_waypoints: tuple[int, ...] = (6, 7, 8, 9, 10, 11, 12)
    """Waypoint counts of the wider batches (cycled)."""
    init: str | None = None
    """Fine-tune: start from this path prior's weights (a shipped name or a checkpoint path); none: from scratch."""
    batch_size: int = 256
    lr: float = 1e-3
    weight_decay: float = 1e-4
    seed: int = 0

    def __post_init__(self):
        if self.loss not in ("curve", "param"):
            raise ValueError(f"loss must be 'curve' or 'param', got {self.loss!r}")
        if self.hypotheses < 1 or self.width < 8 or self.blocks < 0 or self.width % self.heads:
            raise ValueError("need hypotheses >= 1, width >= 8 divisible by heads, blocks >= 0")
        if not self.n_waypoints or min(self.n_waypoints) < 3:
            raise ValueError(f"n_waypoints must be >= 3, got {self.n_waypoints}")
        if not 0.0 <= self.wide_fraction <= 1.0:
            raise ValueError(f"wide_fraction must be in [0, 1], got {self.wide_fraction}")
        if not self.wide_n_waypoints or min(self.wide_n_waypoints) < 3:
            raise ValueError(f"wide_n_waypoints must be >= 3, got {self.wide_n_waypoints}")


class AttentionBlock(nn.Module):
    """Pre-norm self-attention + MLP over the point axis (no positions: permutation-equivariant)."""

    def __init__(self, d: int, heads: int):
        super().__init__()
        self.norm1, self.norm2 = nn.LayerNorm(d), nn.LayerNorm(d)
        self.attn = nn.MultiheadAttention(d, heads, batch_first=True)
        self.ff = nn.Sequential(nn.Linear(d, 2 * d), nn.GELU(), nn.Linear(2 * d, d))

    def forward(self, f: torch.Tensor) -> torch.Tensor:
        h = self.norm1(f)
        f = f + self.attn(h, h, h, need_weights=False)[0]
        return f + self.ff(self.norm2(f))


class PathPrior(nn.Module):
    """Canonical waypoints (B, N, 3) -> raw hypotheses (B, K, 16); :func:`decode` makes them designs."""

    def __init__(self, cfg: PathPriorConfig):
        super().__init__()
        self.cfg = cfg
        d = cfg.width
        self.point = mlp((3, d, d), norm=True, dropout=0.0)
        self.blocks = nn.ModuleList(AttentionBlock(d, cfg.heads) for _ in range(cfg.blocks))
        self.pool = SetPool(d, "attn+max", d)
        self.head = nn.Sequential(
            nn.Linear(self.pool.out_dim, 2 * d), nn.LayerNorm(2 * d), nn.GELU(), nn.Linear(2 * d, 2 * d), nn.GELU(),
            nn.Linear(2 * d, cfg.hypotheses * OUT_PER_HYPOTHESIS),
        )  # fmt: skip

    def encode(self, y: torch.Tensor) -> torch.Tensor:
        """The pooled set embedding (B, pool.out_dim) of canonical waypoints (B, N, 3): order-free."""
        f = self.point(y)
        for block in self.blocks:
            f = block(f)
        return self.pool(f)

    def forward(self, y: torch.Tensor) -> torch.Tensor:
        out = self.head(self.encode(y))
        return out.view(y.shape[0], self.cfg.hypotheses, OUT_PER_HYPOTHESIS)

    def num_params(self) -> int:
        return sum(p.numel() for p in self.parameters())


# -- decoding ---------------------------------------------------------------------------------------------


def rotation_6d(r: torch.Tensor) -> torch.Tensor:
    """Gram-Schmidt of two 3-vectors -> rotation matrices (..., 3, 3) with those columns (Zhou et al.)."""
    a, b = r[..., :3], r[..., 3:6]
    e1 = a / a.norm(dim=-1, keepdim=True).clamp_min(1e-8)
    b = b - (e1 * b).sum(-1, keepdim=True) * e1
    e2 = b / b.norm(dim=-1, keepdim=True).clamp_min(1e-8)
    return torch.stack([e1, e2, torch.cross(e1, e2, dim=-1)], dim=-1)


def gate1_factor(a12: torch.Tensor) -> torch.Tensor:
    """c(a12) = min(1, a12 / a23) x :data:`GATE1_INSIDE` (sin alpha12 = c sin v keeps the shape inside Gate 1):
    the trained counterpart of ``agents.path_coordinates.gate1_factor``, never above it."""
    return _COORDS.torch_gate1_factor(a12, GATE1_INSIDE)


def decode(raw: torch.Tensor) -> dict:
    """Raw hypotheses (B, K, 16) -> design parts, canonical frame: a12, alpha12, twist23 (clamped for
    gradients), log_s, q (3), rotation (3, 3), t (3). Hypothesis k is on shape branch k mod 2."""
    k = raw.shape[-2]
    a12 = torch.sigmoid(raw[..., 0]).clamp(1e-4, 1 - 1e-4)
    v = torch.atan2(raw[..., 1], raw[..., 2])
    c = gate1_factor(a12)
    s = c * torch.sin(v)
    principal = torch.asin(s)
    branch = (torch.arange(k, device=raw.device) % 2).to(raw.dtype)
    alpha12 = principal + branch * (math.pi - 2.0 * principal)  # branch 1: pi - asin(c sin v)
    return {
        "a12": a12,
        "alpha12": alpha12,
        "twist23": _COORDS.torch_twist23(a12, s, _RATIO_CLAMP),
        "log_s": raw[..., 3],
        "q": raw[..., 4:7],
        "rotation": rotation_6d(raw[..., 7:13]),
        "t": raw[..., 13:16],
    }


def curves(parts: dict, theta: torch.Tensor) -> torch.Tensor:
    """World (here: canonical) positions (B, K, M, 3) of decoded hypotheses at theta (M,)."""
    a12, alpha12, tw = (parts[n][..., None] for n in ("a12", "alpha12", "twist23"))
    p = coupler_at(theta, a12, alpha12, tw, parts["q"][..., None, :])  # (B, K, M, 3)
    rot = parts["rotation"]
    return torch.exp(parts["log_s"])[..., None, None] * (p @ rot.transpose(-1, -2)) + parts["t"][..., None, :]


def design_vectors(parts: dict) -> np.ndarray:
    """Decoded hypotheses -> flat design vectors (B, K, 12) in float64 (the rotation as a rotation vector).

    Decode in float64 (``decode(raw.double())``) for designs: float32's pi - asin(.) misses the Gate-1
    margin by far at small a12 (a 1e-7 error against a margin of 1e-6 x a12)."""
    rot = parts["rotation"].detach().double().cpu().numpy()
    x = np.empty(rot.shape[:-2] + (12,))
    x[..., 0] = parts["a12"].detach().double().cpu().numpy()
    x[..., 1] = parts["alpha12"].detach().double().cpu().numpy()
    x[..., 2] = parts["log_s"].detach().double().cpu().numpy()
    x[..., 3:6] = parts["q"].detach().double().cpu().numpy()
    x[..., 6:9] = P.rotation_vector(rot)
    x[..., 9:12] = parts["t"].detach().double().cpu().numpy()
    return x


# -- the loss ---------------------------------------------------------------------------------------------


def _sq_distances(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Squared distances (..., Ma, Mb) between the points of a (..., Ma, 3) and b (..., Mb, 3)."""
    return (a * a).sum(-1)[..., :, None] + (b * b).sum(-1)[..., None, :] - 2.0 * a @ b.transpose(-1, -2)


def _gather(points: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
    """points (..., M, 3) at indices idx (..., L) -> (..., L, 3)."""
    return torch.gather(points, -2, idx[..., None].expand(*idx.shape, 3))


def _to_nearest(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Mean over the points of a of the distance to the nearest point of b (both (..., M, 3)).

    The nearest indices are found without gradient and the distances recomputed on the chosen pairs:
    the same value and the same (sub)gradient as a min over all pairs, without back-propagating
    through the full (M_a, M_b) matrix (3x faster per step, measured)."""
    with torch.no_grad():
        idx = _sq_distances(a, b).argmin(-1)
    return torch.sqrt(((a - _gather(b, idx)) ** 2).sum(-1) + 1e-12).mean(-1)  # 1e-12: sqrt's gradient at 0


def curve_loss(parts: dict, y: torch.Tensor, true_curve: torch.Tensor, theta: torch.Tensor) -> torch.Tensor:
    """Per hypothesis (B, K): Chamfer(pred curve, true curve) + mean distance of the waypoints y to it."""
    pred = curves(parts, theta)  # (B, K, M, 3)
    truth = true_curve[:, None].expand_as(pred)
    way = y[:, None].expand(-1, pred.shape[1], -1, -1)
    return _to_nearest(pred, truth) + _to_nearest(truth, pred) + _to_nearest(way, pred)


def param_embedding(a12, alpha12, log_s, q, rotation, t) -> torch.Tensor:
    """A fixed embedding of the 12 numbers for the plain-regression loss: (a12, cos, sin alpha12, log s,
    q, the rotation's 9 entries, t): 19 numbers, continuous in the design."""
    flat = rotation.reshape(*rotation.shape[:-2], 9)
    return torch.cat(
        [a12[..., None], torch.cos(alpha12)[..., None], torch.sin(alpha12)[..., None], log_s[..., None], q, flat, t],
        dim=-1,
    )


def param_loss(parts: dict, target: torch.Tensor) -> torch.Tensor:
    """Per hypothesis (B, K): L1 between the embedding of each hypothesis and the target's (B, 19)."""
    emb = param_embedding(parts["a12"], parts["alpha12"], parts["log_s"], parts["q"], parts["rotation"], parts["t"])
    return (emb - target[:, None]).abs().mean(-1)


def loss_of(per_hypothesis: torch.Tensor, mean_weight: float) -> torch.Tensor:
    """min over hypotheses + mean_weight x mean over hypotheses, averaged over the batch."""
    return per_hypothesis.amin(-1).mean() + mean_weight * per_hypothesis.mean()


# -- batches from the generator -------------------------------------------------------------------------


@dataclass
class Batch:
    """One training or evaluation batch, canonical frame, float32 tensors (and the frames, float64)."""

    y: torch.Tensor  # (B, N, 3) canonical waypoints
    true_curve: torch.Tensor  # (B, M, 3) the true design's curve, canonical frame
    target: torch.Tensor  # (B, 19) the true design's parameter embedding, canonical frame
    frames: list  # Canonical per problem (maps predictions back to the world)


def canonical_batch(waypoints: np.ndarray, x_true: np.ndarray | None, curve_samples: int) -> Batch:
    """Canonicalize each waypoint set; with true designs, their curves and embeddings in that frame."""
    frames = [P.canonicalize(w) for w in waypoints]
    y = np.stack([f.points for f in frames])
    b = len(frames)
    if x_true is None:
        z = torch.zeros(b, 0)
        return Batch(torch.as_tensor(y, dtype=torch.float32), z, z, frames)
    theta = np.linspace(0.0, 2.0 * math.pi, curve_samples, endpoint=False)
    base = P.base_positions(x_true, np.broadcast_to(theta, (b, curve_samples)))
    rot = P.rotation_matrix(x_true[:, 6:9])
    world = np.exp(x_true[:, 2])[:, None, None] * np.einsum("bij,bmj->bmi", rot, base) + x_true[:, None, 9:12]
    curve = np.stack([f.points_to_canonical(c) for f, c in zip(frames, world, strict=True)])
    xc = np.stack([f.vector_to_canonical(x) for f, x in zip(frames, x_true, strict=True)])
    rc = P.rotation_matrix(xc[:, 6:9])
    target = np.concatenate(
        [xc[:, :1], np.cos(xc[:, 1:2]), np.sin(xc[:, 1:2]), xc[:, 2:6], rc.reshape(b, 9), xc[:, 9:12]], axis=1
    )
    as32 = lambda a: torch.as_tensor(np.ascontiguousarray(a), dtype=torch.float32)  # noqa: E731
    return Batch(as32(y), as32(curve), as32(target), frames)


def is_wide(cfg: PathPriorConfig, step: int) -> bool:
    """Whether step ``step`` draws from the wider generator: ``wide_fraction`` of the steps, evenly spread
    (step s is wide when floor((s + 1) f) > floor(s f))."""
    f = cfg.wide_fraction
    return f > 0.0 and math.floor((step + 1) * f + 1e-9) > math.floor(step * f + 1e-9)


def draw_batch(cfg: PathPriorConfig, step: int, rng: np.random.Generator) -> tuple[Batch, dict]:
    """Fresh problems for one step: waypoint count, arc mode and noise cycle with the step; a wider step
    (:func:`is_wide`) draws from ``ocon_env.path_data.wide`` with its own short and bunched arcs instead."""
    noise = cfg.noise_levels[step % len(cfg.noise_levels)]
    if is_wide(cfg, step):
        n = cfg.wide_n_waypoints[step % len(cfg.wide_n_waypoints)]
        probs = PD.generate(PD.wide(n_problems=cfg.batch_size, n_waypoints=n, noise_std=noise), rng=rng)
        info = {"n": n, "arc": False, "noise": noise, "wide": True}
        return canonical_batch(probs.waypoints, probs.x, cfg.curve_samples), info
    n = cfg.n_waypoints[step % len(cfg.n_waypoints)]
    arc = (step // len(cfg.n_waypoints)) % max(1, round(1 / cfg.arc_fraction)) == 0 if cfg.arc_fraction > 0 else False
    pcfg = PD.ProblemConfig(
        n_problems=cfg.batch_size, n_waypoints=n, arc_deg=(90.0, 180.0) if arc else None, noise_std=noise
    )
    probs = PD.generate(pcfg, rng=rng)
    return canonical_batch(probs.waypoints, probs.x, cfg.curve_samples), {"n": n, "arc": arc, "noise": noise}


# -- training ---------------------------------------------------------------------------------------------


def _theta(cfg: PathPriorConfig) -> torch.Tensor:
    return torch.linspace(0.0, 2.0 * math.pi, cfg.curve_samples + 1)[:-1]


def batch_loss(model: PathPrior, batch: Batch) -> tuple[torch.Tensor, torch.Tensor]:
    """(training loss, per-hypothesis curve loss (B, K)) of one batch; 'param' models train on L1."""
    parts = decode(model(batch.y))
    curve = curve_loss(parts, batch.y, batch.true_curve, _theta(model.cfg))
    train = curve if model.cfg.loss == "curve" else param_loss(parts, batch.target)
    return loss_of(train, model.cfg.mean_weight), curve


def validation_set(
    n_problems: int = 512, n_waypoints: int = 6, seed: int = 77_000, curve_samples: int = 64
) -> tuple[Batch, PD.Problems]:
    """A fixed held-out set from another seed than any training stream (whole cycle, no noise): the shipped
    file where one ships (``ocon_env.path_data.SHIPPED``: 512 and 100 problems at N = 6 and 8, what the card
    and the study evaluate; identical on every CPU), else generated."""
    config = PD.ProblemConfig(n_problems=n_problems, n_waypoints=n_waypoints, seed=seed)
    probs = PD.shipped(config)
    if probs is None:
        probs = PD.generate(config)
    return canonical_batch(probs.waypoints, probs.x, curve_samples), probs


def hypotheses(model: PathPrior, waypoints: np.ndarray) -> np.ndarray:
    """World-frame design vectors (B, K, 12) for waypoint sets (B, N, 3) (each set in its own frame)."""
    batch = canonical_batch(np.asarray(waypoints, dtype=np.float64), None, model.cfg.curve_samples)
    with torch.no_grad():
        xc = design_vectors(decode(model(batch.y).double()))
    return np.stack([f.vector_to_world(x) for f, x in zip(batch.frames, xc, strict=True)])


def embeddings(model: PathPrior, waypoints: np.ndarray, chunk: int = 8192) -> tuple[np.ndarray, list]:
    """The encoder's set embeddings (B, D) (float32) of waypoint sets (B, N, 3), each in its canonical
    frame, and those frames (the descriptor of ``agents.path_atlas``)."""
    batch = canonical_batch(np.asarray(waypoints, dtype=np.float64), None, model.cfg.curve_samples)
    with torch.no_grad():
        parts = [model.encode(batch.y[i : i + chunk]).numpy() for i in range(0, len(batch.y), chunk)]
    return np.concatenate(parts).astype(np.float32, copy=False), batch.frames


def ranked_hypotheses(model: PathPrior, waypoints: np.ndarray, timing: str = "free", frame: str = "world"):
    """Per problem, the K hypotheses sorted by their fit to the waypoints: (designs (B, K, 12), fits (B, K))."""
    x = hypotheses(model, waypoints)
    fits = np.stack([P.fit(xi, wi, timing, frame).fit for xi, wi in zip(x, waypoints, strict=True)])
    order = np.argsort(fits, axis=1, kind="stable")
    return np.take_along_axis(x, order[..., None], 1), np.take_along_axis(fits, order, 1)


def prior_metrics(model: PathPrior, problems: PD.Problems) -> dict:
    """Prior alone on a problem set: the best hypothesis's relative fit (median, p90) and the single
    (first-hypothesis-by-fit) design's, plus the curve loss."""
    _, fits = ranked_hypotheses(model, problems.waypoints)
    return {
        "best_fit_median": float(np.median(fits[:, 0])),
        "best_fit_p90": float(np.quantile(fits[:, 0], 0.9)),
        "worst_fit_median": float(np.median(fits[:, -1])),
    }


@dataclass
class TrainState:
    step: int = 0
    cpu_seconds: float = 0.0
    wall_seconds: float = 0.0
    history: list = dataclasses.field(default_factory=list)


def _save(path: Path, model, opt, state: TrainState, cfg: PathPriorConfig, rng, extra: dict) -> None:
    from .checkpoint import save_atomic

    save_atomic(
        {
            "format": FORMAT,
            "config": cfg.to_dict(),
            "model": model.state_dict(),
            "optimizer": opt.state_dict(),
            "state": dataclasses.asdict(state),
            "rng": json.dumps(rng.bit_generator.state),
            "torch_rng": torch.get_rng_state(),
            **extra,
        },
        path,
    )


def train(
    cfg: PathPriorConfig,
    out: str | Path,
    *,
    cpu_minutes: float,
    threads: int = 1,
    eval_every: int = 500,
    save_every_s: float = 120.0,
    progress: bool = True,
    val_problems: int = 256,
) -> Path:
    """Train until ``cpu_minutes`` of this process's CPU time (resumes from ``out/last.pt``); returns the
    path of the last checkpoint. The learning rate follows a cosine over the step count the budget is
    expected to reach (estimated from the first 50 steps, fixed from then on for reproducibility; re-planned
    from the CPU time per step so far when a run resumes with another budget)."""
    torch.set_num_threads(threads)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    last = out / "last.pt"
    torch.manual_seed(cfg.seed)
    model = initial_model(cfg)
    opt = torch.optim.AdamW(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    rng = np.random.default_rng(cfg.seed)
    state = TrainState()
    total_steps = None
    if last.is_file():
        ck = torch.load(last, weights_only=False)
        if ck.get("config") != cfg.to_dict():
            raise ValueError(f"{last} was trained with another config; use a new --out or the same config")
        model.load_state_dict(ck["model"])
        opt.load_state_dict(ck["optimizer"])
        state = TrainState(**ck["state"])
        rng.bit_generator.state = json.loads(ck["rng"])
        torch.set_rng_state(ck["torch_rng"])
        total_steps = ck.get("total_steps")
        if total_steps is not None and ck.get("cpu_minutes") != cpu_minutes and state.cpu_seconds > 0:
            # a resumed run with another budget: re-plan the cosine's length from the CPU time per step so far
            total_steps = max(state.step, int(state.step * cpu_minutes * 60 / state.cpu_seconds))
    val_batch, val_probs = validation_set(val_problems, curve_samples=cfg.curve_samples)
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(
            total=round(cpu_minutes * 60), desc="path prior (CPU s)", unit="s", initial=round(state.cpu_seconds),
            mininterval=10.0,
        )  # fmt: skip
    try:
        t_cpu, t_wall, t_saved = time.process_time(), time.perf_counter(), time.perf_counter()
        base_cpu, base_wall = state.cpu_seconds, state.wall_seconds
        while state.cpu_seconds < cpu_minutes * 60:
            if total_steps is not None:
                frac = min(1.0, state.step / total_steps)
                for g in opt.param_groups:
                    g["lr"] = cfg.lr * (0.02 + 0.98 * 0.5 * (1 + math.cos(math.pi * frac)))
            batch, info = draw_batch(cfg, state.step, rng)
            model.train()
            loss, _ = batch_loss(model, batch)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            nn.utils.clip_grad_norm_(model.parameters(), 1.0)
            opt.step()
            state.step += 1
            state.cpu_seconds = base_cpu + time.process_time() - t_cpu
            if total_steps is None and state.step == 50:
                total_steps = int(50 * cpu_minutes * 60 / max(state.cpu_seconds, 1e-3))
            if bar is not None:
                bar.n = min(round(state.cpu_seconds), bar.total)
                bar.set_postfix(step=state.step, loss=f"{loss.item():.4f}")
            if state.step % eval_every == 0 or state.cpu_seconds >= cpu_minutes * 60:
                model.eval()
                with torch.no_grad():
                    _, curve = batch_loss(model, val_batch)
                row = {
                    "step": state.step,
                    "cpu_s": round(state.cpu_seconds, 1),
                    "train_loss": loss.item(),
                    "val_curve_min": float(curve.amin(-1).mean()),
                    **prior_metrics(model, val_probs),
                }
                state.history.append(row)
                with open(out / "metrics.jsonl", "a") as log:
                    log.write(json.dumps(row) + "\n")
            if time.perf_counter() - t_saved > save_every_s:
                _save(last, model, opt, state, cfg, rng, {"total_steps": total_steps, "cpu_minutes": cpu_minutes})
                t_saved = time.perf_counter()
        state.wall_seconds = base_wall + time.perf_counter() - t_wall  # summed over resumed runs
        _save(last, model, opt, state, cfg, rng, {"total_steps": total_steps, "cpu_minutes": cpu_minutes})
    finally:
        if bar is not None:
            bar.close()
    return last


def initial_model(cfg: PathPriorConfig) -> PathPrior:
    """The network training starts from: fresh weights (torch's seeded init), or with ``cfg.init`` the
    weights of that earlier prior (fine-tuning; it must be the same network)."""
    model = PathPrior(cfg)
    if cfg.init is not None:
        start = load(cfg.init)
        if _network(start.cfg) != _network(cfg):
            raise ValueError(f"init {cfg.init!r} is another network ({_network(start.cfg)}) than this config's")
        model.load_state_dict(start.state_dict())
    return model


def _network(cfg: PathPriorConfig) -> dict:
    """The fields that fix the network's weights' shapes (what an ``init`` checkpoint must share)."""
    return {k: getattr(cfg, k) for k in ("width", "blocks", "heads", "hypotheses")}


# -- shipped checkpoints -----------------------------------------------------------------------------------

PRETRAINED = Path(__file__).parent / "pretrained"
DEFAULT = "path-prior"


def export(run_dir: str | Path, name: str = DEFAULT, *, card: dict) -> Path:
    """Write a shipped checkpoint (weights and config only, float32) and its card JSON from a run; the JSON
    card also records the checkpoint file's sha256 (which the copy inside the checkpoint cannot)."""
    from .checkpoint import file_sha256, save_atomic

    ck = torch.load(Path(run_dir) / "last.pt", weights_only=False)
    path = PRETRAINED / f"{name}.pt"
    weights = {k: v.float() for k, v in ck["model"].items()}
    save_atomic({"format": FORMAT, "config": ck["config"], "model": weights, "card": card}, path)
    from ocon_env.files import write_bytes_atomic

    card = dict(card, sha256=file_sha256(path))
    write_bytes_atomic(PRETRAINED / f"{name}.json", (json.dumps(card, indent=2, sort_keys=True) + "\n").encode())
    return path


def load(name_or_path: str | Path = DEFAULT) -> PathPrior:
    """A shipped path prior by name (``ocon_net/pretrained/<name>.pt``) or a checkpoint path, in eval mode."""
    path = Path(name_or_path)
    if not path.suffix:
        path = PRETRAINED / f"{name_or_path}.pt"
    if not path.is_file():
        shipped = sorted(p.stem for p in PRETRAINED.glob("path-*.pt"))
        raise ValueError(f"no path prior at {path}; shipped: {shipped or 'none'}")
    ck = torch.load(path, weights_only=False, map_location="cpu")
    if ck.get("format") != FORMAT:
        raise ValueError(f"{path} is not a path-prior checkpoint (format {ck.get('format')!r})")
    model = PathPrior(PathPriorConfig.from_dict(ck["config"]))
    model.load_state_dict(ck["model"])
    model.card = ck.get("card", {})
    return model.eval()


def card_for(run_dir: str | Path, command: str) -> dict:
    """The shipped checkpoint's card: config, generator, training budget, and the prior-alone figures on
    fixed held-out sets (N = 6 and 8, seed 77000, 512 problems each: shipped data files, recorded by name
    and the sha256 of their stored bytes), measured now."""
    import hashlib
    import inspect

    run_dir = Path(run_dir)
    ck = torch.load(run_dir / "last.pt", weights_only=False)
    cfg = PathPriorConfig.from_dict(ck["config"])
    model = PathPrior(cfg)
    model.load_state_dict(ck["model"])
    model.eval()
    metrics = {}
    for n in (6, 8):
        _, probs = validation_set(512, n_waypoints=n)
        metrics[f"n{n}"] = {
            "problems": len(probs),
            "problems_file": probs.meta["file"],
            "problems_sha256": probs.meta["sha256"][:16],
            **prior_metrics(model, probs),
        }
    if cfg.wide_fraction > 0:  # the wider generator it trained on, at a seed no training stream draws
        for n in (6, 12):
            probs = PD.generate(PD.wide(n_problems=512, n_waypoints=n, seed=77_000))
            metrics[f"wide-n{n}"] = {"problems": len(probs), "generated": "path_data.wide(seed=77000)",
                                     **prior_metrics(model, probs)}  # fmt: skip
    state = ck["state"]
    return {
        "name": DEFAULT,
        "format": FORMAT,
        "config": cfg.to_dict(),
        "parameters": model.num_params(),
        "generator": {
            "module": "ocon_env.path_data",
            "source_sha256": hashlib.sha256(inspect.getsource(PD).encode()).hexdigest()[:16],
            "default_problem_config": PD.ProblemConfig().to_dict(),
            "mix": "per step: n_waypoints cycles over config.n_waypoints, arcs of 90-180 deg on 1 step in "
            "round(1 / arc_fraction), noise_std cycles over config.noise_levels; a wide_fraction share of the "
            "steps (evenly spread) draws from path_data.wide() at N cycling over config.wide_n_waypoints",
            "wide_problem_config": PD.wide().to_dict() if cfg.wide_fraction > 0 else None,
        },
        "training": {
            "command": command,
            "steps": state["step"],
            "samples": state["step"] * cfg.batch_size,
            "cpu_seconds": round(state["cpu_seconds"], 1),
            "threads": 1,
            "cosine_steps": ck.get("total_steps"),
        },
        "heldout_prior_alone": metrics,
        "history": state["history"],
    }


def main(argv=None) -> int:
    """``python -m ocon_net.path_prior --out runs/path-prior --cpu-minutes 45``: train (resumable)."""
    import argparse

    ap = argparse.ArgumentParser(
        prog="python -m ocon_net.path_prior",
        description="Train the O-ConNet path prior on the generator's stream, within a CPU-time budget "
        "(resumes from OUT/last.pt; the config must match).",
    )
    ap.add_argument("--out", required=True, help="run folder (checkpoint last.pt, metrics.jsonl)")
    ap.add_argument("--cpu-minutes", type=float, default=45.0, help="budget in this process's CPU minutes")
    ap.add_argument("--threads", type=int, default=1, help="torch threads (1: the budget is one core's time)")
    ap.add_argument("--loss", default="curve", choices=("curve", "param"))
    ap.add_argument("--hypotheses", type=int, default=8)
    ap.add_argument("--blocks", type=int, default=3)
    ap.add_argument("--width", type=int, default=128)
    ap.add_argument("--batch-size", type=int, default=256)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--lr", type=float, default=1e-3, help="peak learning rate (cosine to 2 %% of it)")
    ap.add_argument(
        "--wide-fraction", type=float, default=0.0, help="share of batches from ocon_env.path_data.wide (0: none)"
    )
    ap.add_argument("--init", default=None, help="fine-tune from this path prior (shipped name or checkpoint path)")
    ap.add_argument("--eval-every", type=int, default=250)
    ap.add_argument(
        "--export", metavar="NAME", help="do not train: ship OUT/last.pt as ocon_net/pretrained/NAME.pt + .json"
    )
    ap.add_argument("--command", default="", help="with --export: the training command to record on the card")
    a = ap.parse_args(argv)
    if a.export:
        card = card_for(a.out, a.command)
        card["name"] = a.export
        print(f"shipped: {export(a.out, a.export, card=card)}")
        print(json.dumps(card["heldout_prior_alone"], indent=1))
        return 0
    cfg = PathPriorConfig(
        loss=a.loss, hypotheses=a.hypotheses, blocks=a.blocks, width=a.width, batch_size=a.batch_size, seed=a.seed,
        lr=a.lr, wide_fraction=a.wide_fraction, init=a.init,
    )  # fmt: skip
    path = train(cfg, a.out, cpu_minutes=a.cpu_minutes, threads=a.threads, eval_every=a.eval_every)
    print(f"checkpoint: {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
