"""O-ConNet (paper Section IV-A), its ablations (config fields) and the three neural baselines.

Every model maps waypoint features x (B, N, 7) to a dict of outputs:

    logits  (B, P)      merged parameter logits m = s + r; Bennett: P = 3, (m_a, m_sin, m_cos)
    sc      (B, P)      shortcut-branch logits s (for L_aux), or None
    traj    (B, 64, 3)  decoded trajectory in the dataset's normalized units, or None
    vel     (B, 64, 3)  decoded velocity field, or None

and decodes parameters as a12 = sigmoid(m_a) * A_max (normalized a12n = a12 / a23 / c99),
alpha12 = atan2(m_sin, m_cos) mod 2 pi. ``predict`` is the batched, no-grad numpy entry point.

Another family (``cfg.mechanism``) changes only the head's output size P: its ``ShapeSpace`` gives one
logit per length entry (sigmoid times that entry's maximum, as A_max) and a (sin, cos) pair per angle
entry (atan2), in the shape's entry order (:func:`head_layout`); Bennett's (a12, alpha12) is the paper's 3.
"""

from __future__ import annotations

import math
import warnings

import numpy as np
import torch
from torch import nn
from torch.nn import functional

from ocon_env.mechanisms import get as get_mechanism

from .config import OConNetConfig

TWO_PI = 2.0 * math.pi


def head_layout(cfg: OConNetConfig) -> tuple[tuple[str, float], ...]:
    """One entry per shape parameter of ``cfg.mechanism``: ("length", its maximum) or ("angle", 0.0).

    A length's maximum bounds its sigmoid (as A_max): the shape space's upper end, except Bennett's a12,
    whose target is the dataset's a12n = a12 / a23 / c99 (not the shape space's a12 in [0, 1]), bounded
    by ``cfg.a_max``.
    """
    space = get_mechanism(cfg.mechanism).shape_space
    bennett = cfg.mechanism == "bennett"
    return tuple(
        ("angle", 0.0) if angle else ("length", cfg.a_max if bennett else float(high))
        for angle, high in zip(space.is_angle, space.high, strict=True)
    )


def n_logits(cfg: OConNetConfig) -> int:
    """The head's output size P: 1 per length entry, 2 (sin, cos) per angle entry; Bennett: 3."""
    return sum(1 if kind == "length" else 2 for kind, _ in head_layout(cfg))


def decode_shape(logits: torch.Tensor, layout) -> torch.Tensor:
    """Shape targets (..., k) from logits (..., P) of :func:`head_layout` ``layout``: lengths
    sigmoid(m) * max, angles atan2(m_sin, m_cos) in [0, 2 pi). Bennett: (a12n, alpha12), as :func:`decode`."""
    out, j = [], 0
    for kind, top in layout:
        if kind == "length":
            out.append(torch.sigmoid(logits[..., j]) * top)
            j += 1
        else:
            out.append(torch.remainder(torch.atan2(logits[..., j], logits[..., j + 1]), TWO_PI))
            j += 2
    return torch.stack(out, dim=-1)


def decode(logits: torch.Tensor, a_max: float) -> tuple[torch.Tensor, torch.Tensor]:
    """(a12n, alpha12 in [0, 2 pi)) from logits (..., 3) (paper eqs. 11-12)."""
    a12 = torch.sigmoid(logits[..., 0]) * a_max
    alpha12 = torch.remainder(torch.atan2(logits[..., 1], logits[..., 2]), TWO_PI)
    return a12, alpha12


def sinusoidal_encoding(length: int, dim: int) -> torch.Tensor:
    """Fixed sinusoidal positional encodings (length, dim) (Vaswani et al.), the decoder's queries."""
    pos = torch.arange(length, dtype=torch.float32)[:, None]
    freq = torch.exp(torch.arange(0, dim, 2, dtype=torch.float32) * (-math.log(10000.0) / dim))
    pe = torch.zeros(length, dim)
    pe[:, 0::2] = torch.sin(pos * freq)
    pe[:, 1::2] = torch.cos(pos * freq[: dim // 2])
    return pe


def mlp(widths: tuple[int, ...], *, norm: bool, dropout: float) -> nn.Sequential:
    """Linear -> [LayerNorm] -> GELU -> [Dropout] for each consecutive pair of ``widths``."""
    layers: list[nn.Module] = []
    for a, b in zip(widths[:-1], widths[1:], strict=True):
        layers += [nn.Linear(a, b)] + ([nn.LayerNorm(b)] if norm else []) + [nn.GELU()]
        if dropout > 0:
            layers.append(nn.Dropout(dropout))
    return nn.Sequential(*layers)


class SetPool(nn.Module):
    """Permutation-invariant pooling over the point axis: attention (paper eq. 7), max, avg or pairs."""

    def __init__(self, dim: int, kind: str, attn_hidden: int):
        super().__init__()
        self.kinds = kind.split("+")
        if "attn" in self.kinds:
            self.score = nn.Sequential(nn.Linear(dim, attn_hidden), nn.Tanh(), nn.Linear(attn_hidden, 1))
        self.out_dim = dim * len(self.kinds)

    def forward(self, f: torch.Tensor) -> torch.Tensor:  # (B, N, D) -> (B, k D)
        pooled = []
        for kind in self.kinds:
            if kind == "attn":
                w = torch.softmax(self.score(f), dim=1)  # (B, N, 1)
                pooled.append((w * f).sum(dim=1))
            elif kind == "max":
                pooled.append(f.amax(dim=1))
            else:
                pooled.append(f.mean(dim=1))
        return torch.cat(pooled, dim=-1)


class SetEncoder(nn.Module):
    """Shared per-point MLP, pooling, projection to z (the 'Unordered Set Mapping Mechanism')."""

    def __init__(self, cfg: OConNetConfig):
        super().__init__()
        self.point = mlp((cfg.d_in, *cfg.enc_widths), norm=True, dropout=cfg.enc_dropout)
        self.pool = SetPool(cfg.enc_widths[-1], cfg.pooling, cfg.attn_hidden)
        self.proj = nn.Sequential(nn.Linear(self.pool.out_dim, cfg.latent), nn.LayerNorm(cfg.latent), nn.GELU())

    def forward(self, x: torch.Tensor) -> torch.Tensor:  # (B, N, 7) -> (B, latent)
        return self.proj(self.pool(self.point(x)))


def output_head(d: int, hidden: int, dropout: float) -> nn.Sequential:
    """LayerNorm -> Linear(d, hidden) -> GELU -> Dropout -> Linear(hidden, 3) (trajectory / velocity)."""
    return nn.Sequential(nn.LayerNorm(d), nn.Linear(d, hidden), nn.GELU(), nn.Dropout(dropout), nn.Linear(hidden, 3))


class Attention(nn.Module):
    """Multi-head attention on F.scaled_dot_product_attention (2x the CPU speed of nn.MultiheadAttention's
    training path, measured); same parameters as nn.MultiheadAttention: in-projection 3 d^2 + 3 d, out d^2 + d."""

    def __init__(self, d: int, n_heads: int, dropout: float):
        super().__init__()
        self.n_heads, self.dropout = n_heads, dropout
        self.q = nn.Linear(d, d)
        self.kv = nn.Linear(d, 2 * d)
        self.out = nn.Linear(d, d)

    def forward(self, x: torch.Tensor, memory: torch.Tensor, bias: torch.Tensor | None = None) -> torch.Tensor:
        b, lq, d = x.shape
        h = self.n_heads
        if memory.shape[1] == 1 and bias is None and not (self.training and self.dropout > 0):
            # one key: the softmax weight is exactly 1, so attention returns the value (same math, no SDPA)
            v = self.kv(memory)[..., d:]  # (B, 1, d)
            return self.out(v).expand(b, lq, d)
        q = self.q(x).view(b, lq, h, d // h).transpose(1, 2)  # (B, H, Lq, d/H)
        k, v = self.kv(memory).view(b, memory.shape[1], 2, h, d // h).permute(2, 0, 3, 1, 4)  # 2 x (B, H, Lk, d/H)
        y = functional.scaled_dot_product_attention(
            q, k, v, attn_mask=bias, dropout_p=self.dropout if self.training else 0.0
        )
        return self.out(y.transpose(1, 2).reshape(b, lq, d))


class DecoderBlock(nn.Module):
    """Pre-LN Transformer decoder layer: self-attention, cross-attention to memory, GELU FFN."""

    def __init__(self, cfg: OConNetConfig):
        super().__init__()
        d = cfg.d_model
        self.ln1, self.ln2, self.ln3 = nn.LayerNorm(d), nn.LayerNorm(d), nn.LayerNorm(d)
        self.self_attn = Attention(d, cfg.n_heads, cfg.dec_dropout)
        self.cross_attn = Attention(d, cfg.n_heads, cfg.dec_dropout)
        self.ff = nn.Sequential(nn.Linear(d, cfg.d_ff), nn.GELU(), nn.Dropout(cfg.dec_dropout), nn.Linear(cfg.d_ff, d))
        self.drop = nn.Dropout(cfg.dec_dropout)

    def forward(self, x: torch.Tensor, memory: torch.Tensor, bias: torch.Tensor | None) -> torch.Tensor:
        h = self.ln1(x)
        x = x + self.drop(self.self_attn(h, h, bias))
        x = x + self.drop(self.cross_attn(self.ln2(x), memory))
        return x + self.drop(self.ff(self.ln3(x)))


class TrajectoryDecoder(nn.Module):
    """Pre-LN Transformer decoder: 64 fixed sinusoidal queries cross-attending to a projection of z."""

    def __init__(self, cfg: OConNetConfig):
        super().__init__()
        self.cfg = cfg
        self.memory = nn.Linear(cfg.latent, cfg.memory_tokens * cfg.d_model)
        self.register_buffer("queries", sinusoidal_encoding(cfg.n_traj, cfg.d_model), persistent=False)
        self.blocks = nn.ModuleList(DecoderBlock(cfg) for _ in range(cfg.n_layers))
        self.traj_head = output_head(cfg.d_model, cfg.head_hidden, cfg.dec_dropout)
        self.vel_head = output_head(cfg.d_model, cfg.head_hidden, cfg.dec_dropout)
        if cfg.local_attn_bias:
            i = torch.arange(cfg.n_traj, dtype=torch.float32)
            d = torch.abs(i[:, None] - i[None, :])
            d = torch.minimum(d, cfg.n_traj - d)  # circular frame distance: the trajectory is closed
            self.register_buffer("local_bias", -(d**2) / (2.0 * cfg.local_attn_sigma**2), persistent=False)

    def forward(self, z: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:  # (B, latent) -> 2 x (B, L, 3)
        b = z.shape[0]
        memory = self.memory(z).view(b, self.cfg.memory_tokens, self.cfg.d_model)  # (B, M, D)
        mask = self.local_bias if (self.cfg.local_attn_bias and self.training) else None
        blocks = list(self.blocks)
        if not self.training and mask is None and self.cfg.memory_tokens == 1 and blocks:
            # inference: the first block's self-attention sees only the fixed queries, the same for every
            # sample, so run it once (batch 1) and broadcast; cross-attention to one token is per sample
            first = blocks.pop(0)
            q = self.queries.unsqueeze(0)  # (1, L, D)
            h = q + first.self_attn(first.ln1(q), first.ln1(q))  # (1, L, D), sample-independent
            h = h + first.cross_attn(first.ln2(h).expand(b, -1, -1), memory)  # (B, L, D)
            h = h + first.ff(first.ln3(h))
        else:
            h = self.queries.unsqueeze(0).expand(b, -1, -1)  # (B, L, D)
        for block in blocks:
            h = block(h, memory, mask)  # (B, L, D)
        return self.traj_head(h), self.vel_head(h)


class ResidualBranch(nn.Module):
    """Set encoder over the reconstructed points [p; v] (B, L, 6) -> refinement r (B, 3), zero-initialized."""

    def __init__(self, cfg: OConNetConfig):
        super().__init__()
        self.point = mlp((6, *cfg.res_widths), norm=True, dropout=0.0)
        self.mlp = mlp((cfg.res_widths[-1], *cfg.res_mlp), norm=False, dropout=0.0)
        self.out = nn.Linear(cfg.res_mlp[-1], n_logits(cfg))

    def forward(self, pv: torch.Tensor) -> torch.Tensor:
        f = self.point(pv)  # (B, L, W)
        return self.out(self.mlp(f.amax(dim=1) + f.mean(dim=1)))  # max + avg dual-path pooling


def shortcut_mlp(cfg: OConNetConfig) -> nn.Sequential:
    """512 -> 256 (LayerNorm, GELU, Dropout 0.1) -> 128 (GELU) -> P (3 for Bennett)."""
    first, *rest = cfg.shortcut_widths
    layers: list[nn.Module] = [nn.Linear(cfg.latent, first), nn.LayerNorm(first), nn.GELU(), nn.Dropout(cfg.sc_dropout)]
    prev = first
    for w in rest:
        layers += [nn.Linear(prev, w), nn.GELU()]
        prev = w
    return nn.Sequential(*layers, nn.Linear(prev, n_logits(cfg)))


class BennettNet(nn.Module):
    """Shared plumbing: standardization buffers, decoding, ``predict``, ``num_params``."""

    has_trajectory = False

    def __init__(self, cfg: OConNetConfig):
        super().__init__()
        self.cfg = cfg
        # standardization statistics (identity until set from a training split; always in the state dict)
        self.register_buffer("feat_mean", torch.zeros(cfg.d_in))
        self.register_buffer("feat_std", torch.ones(cfg.d_in))
        self.register_buffer("out_mean", torch.zeros(2, 3))  # rows: trajectory, velocity
        self.register_buffer("out_std", torch.ones(2, 3))

    # --- standardization -------------------------------------------------------------------------
    def set_standardization(self, stats: dict) -> None:
        """Copy training-split statistics (see ``standardization_stats``) into the buffers."""
        for name in ("feat_mean", "feat_std", "out_mean", "out_std"):
            getattr(self, name).copy_(torch.as_tensor(np.asarray(stats[name]), dtype=torch.float32))

    def init_a_bias(self, a12n_median: float) -> None:
        """Set the a-logit bias of every final parameter layer to logit(a12n_median / A_max) (Bennett)."""
        self.init_length_bias([a12n_median])

    def init_length_bias(self, medians) -> None:
        """Set each length logit's bias of every final parameter layer to logit(median / its maximum),
        one training-split median per length entry of :func:`head_layout` (a family without lengths: none)."""
        lengths = [(j, top) for j, (kind, top) in enumerate(self._logit_entries()) if kind == "length"]
        if len(medians) != len(lengths):
            raise ValueError(f"{len(lengths)} length medians expected, got {len(medians)}")
        with torch.no_grad():
            for (j, top), median in zip(lengths, medians, strict=True):
                p = min(max(float(median) / top, 1e-6), 1 - 1e-6)
                for layer in self.final_param_layers():
                    layer.bias[j] = math.log(p / (1.0 - p))

    def _logit_entries(self) -> list[tuple[str, float]]:
        """(kind, maximum) of each logit: a length's one logit, an angle's sin and cos."""
        out = []
        for kind, top in head_layout(self.cfg):
            out += [(kind, top)] if kind == "length" else [("angle-sin", 0.0), ("angle-cos", 0.0)]
        return out

    def final_param_layers(self) -> list[nn.Linear]:
        """The Linear layers that emit parameter logits (the zero-initialized residual excluded)."""
        return []

    def standardization(self) -> dict:
        return {k: getattr(self, k).detach().cpu().tolist() for k in ("feat_mean", "feat_std", "out_mean", "out_std")}

    def _inputs(self, x: torch.Tensor) -> torch.Tensor:
        return (x - self.feat_mean) / self.feat_std if self.cfg.standardize else x

    def _outputs(self, t: torch.Tensor, v: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Head outputs -> normalized units (heads predict standardized units when standardize is on)."""
        if not self.cfg.standardize:
            return t, v
        return t * self.out_std[0] + self.out_mean[0], v * self.out_std[1] + self.out_mean[1]

    # --- utilities -----------------------------------------------------------------------------
    def num_params(self) -> int:
        return sum(p.numel() for p in self.parameters())

    def _init_weights(self) -> None:
        """PyTorch defaults everywhere, except the residual head's last layer: zero (paper Sec. IV-A)."""
        res = getattr(self, "residual", None)
        if isinstance(res, ResidualBranch):
            nn.init.zeros_(res.out.weight)
            nn.init.zeros_(res.out.bias)

    @torch.no_grad()
    def predict(self, features, batch_size: int = 1024) -> dict:
        """Batched inference on features (B, N, 7) (numpy or tensor; (N, 7) is one problem).

        Returns a :class:`Prediction` of numpy arrays: a12n (normalized a12, (B,)), alpha12 in [0, 2 pi)
        (B,), trajectory and velocity (B, 64, 3) or None for models without a decoder. ``"a12"`` is a
        deprecated alias of ``"a12n"``. A model of another family (``cfg.mechanism``) returns ``"shape"``
        (B, k), the family's raw shape x (angles in [0, 2 pi)), in place of a12n and alpha12.
        """
        x = torch.as_tensor(np.asarray(features) if not torch.is_tensor(features) else features)
        single = x.dim() == 2
        if single:
            x = x.unsqueeze(0)
        if x.dim() != 3 or x.shape[-1] != self.cfg.d_in:
            raise ValueError(f"features must have shape (B, N, {self.cfg.d_in}), got {tuple(x.shape)}")
        device = next(self.parameters()).device
        was_training = self.training
        if was_training:  # toggling walks every module: skip it when already in eval mode (the common case)
            self.eval()
        bennett = self.cfg.mechanism == "bennett"
        layout = head_layout(self.cfg)
        names = ("a12n", "alpha12") if bennett else ("shape",)
        parts: dict[str, list] = {**{k: [] for k in names}, "trajectory": [], "velocity": []}
        try:
            for chunk in torch.split(x, batch_size):
                out = self(chunk.to(device=device, dtype=torch.float32))
                if bennett:
                    a12, alpha12 = decode(out["logits"].float(), self.cfg.a_max)
                    parts["a12n"].append(a12.cpu().numpy())
                    parts["alpha12"].append(alpha12.cpu().numpy())
                else:
                    parts["shape"].append(decode_shape(out["logits"].float(), layout).cpu().numpy())
                if out["traj"] is not None:
                    parts["trajectory"].append(out["traj"].float().cpu().numpy())
                    parts["velocity"].append(out["vel"].float().cpu().numpy())
        finally:
            if was_training:
                self.train()
        res = {k: (np.concatenate(v).astype(np.float64) if v else None) for k, v in parts.items()}
        if single:
            res = {k: (v[0] if v is not None else None) for k, v in res.items()}
        return Prediction(res)


class Prediction(dict):
    """What ``predict()`` returns: a12n, alpha12 (Bennett) or shape (another family), trajectory, velocity.

    ``prediction["a12"]`` still reads ``"a12n"`` with a ``DeprecationWarning`` (one release).
    """

    def __getitem__(self, key):
        if key == "a12":
            warnings.warn('predict()["a12"] is deprecated: use "a12n"', DeprecationWarning, stacklevel=2)
            key = "a12n"
        return super().__getitem__(key)

    def get(self, key, default=None):
        return self[key] if key in self or key == "a12" else default


class OConNet(BennettNet):
    """The full model: set encoder -> z -> (Transformer decoder -> T, V) and shortcut + residual head."""

    has_trajectory = True

    def __init__(self, cfg: OConNetConfig):
        super().__init__(cfg)
        self.encoder = SetEncoder(cfg)
        self.decoder = TrajectoryDecoder(cfg)
        self.shortcut = shortcut_mlp(cfg)
        self.residual = ResidualBranch(cfg) if cfg.residual else None
        self._init_weights()

    def final_param_layers(self) -> list[nn.Linear]:
        return [self.shortcut[-1]]

    def forward(self, x: torch.Tensor) -> dict:
        # x (B, N, 7) -> z (B, latent) -> T, V (B, L, 3); s, r (B, P), P = n_logits(cfg) (Bennett: 3)
        z = self.encoder(self._inputs(x))
        t_std, v_std = self.decoder(z)  # standardized units if cfg.standardize
        s = self.shortcut(z)
        m = s
        if self.residual is not None:
            m = s + self.residual(torch.cat([t_std, v_std], dim=-1))  # (B, L, 6) -> (B, P)
        traj, vel = self._outputs(t_std, v_std)
        return {"logits": m, "sc": s, "traj": traj, "vel": vel}


class MLPDirect(BennettNet):
    """Baseline: 4 fully connected layers on the flattened N x 7 input -> (m_a, m_sin, m_cos)."""

    def __init__(self, cfg: OConNetConfig):
        super().__init__(cfg)
        self.net = nn.Sequential(
            mlp((cfg.n_in * cfg.d_in, *cfg.mlp_widths), norm=False, dropout=cfg.enc_dropout),
            nn.Linear(cfg.mlp_widths[-1], n_logits(cfg)),
        )

    def final_param_layers(self) -> list[nn.Linear]:
        return [self.net[-1]]

    def forward(self, x: torch.Tensor) -> dict:
        if x.shape[1] != self.cfg.n_in:
            raise ValueError(f"MLP-Direct takes exactly n_in={self.cfg.n_in} waypoints, got {x.shape[1]}")
        return {"logits": self.net(self._inputs(x).flatten(1)), "sc": None, "traj": None, "vel": None}


class PointNetOnly(BennettNet):
    """Baseline: the encoder plus the parameter MLP from z; no decoder, no residual branch."""

    def __init__(self, cfg: OConNetConfig):
        super().__init__(cfg)
        self.encoder = SetEncoder(cfg)
        self.head = shortcut_mlp(cfg)

    def final_param_layers(self) -> list[nn.Linear]:
        return [self.head[-1]]

    def forward(self, x: torch.Tensor) -> dict:
        return {"logits": self.head(self.encoder(self._inputs(x))), "sc": None, "traj": None, "vel": None}


class LSTMSeq2Seq(BennettNet):
    """Baseline: 2-layer LSTM encoder over the waypoints, 2-layer LSTM decoder over 64 sinusoidal steps
    (all steps in parallel from the encoder's state, no autoregressive feedback), then a PointNet on the
    decoded [p; v] reads the parameters."""

    has_trajectory = True

    def __init__(self, cfg: OConNetConfig):
        super().__init__(cfg)
        h = cfg.lstm_hidden
        self.enc = nn.LSTM(cfg.d_in, h, cfg.lstm_layers, batch_first=True)
        self.dec = nn.LSTM(h, h, cfg.lstm_layers, batch_first=True)
        self.register_buffer("steps", sinusoidal_encoding(cfg.n_traj, h), persistent=False)
        self.traj_head = output_head(h, cfg.head_hidden, cfg.dec_dropout)
        self.vel_head = output_head(h, cfg.head_hidden, cfg.dec_dropout)
        self.reader = ResidualBranch(cfg)  # same PointNet shape; not zero-initialized here

    def final_param_layers(self) -> list[nn.Linear]:
        return [self.reader.out]

    def forward(self, x: torch.Tensor) -> dict:
        _, state = self.enc(self._inputs(x))  # (layers, B, H) x 2
        h, _ = self.dec(self.steps.unsqueeze(0).expand(x.shape[0], -1, -1), state)  # (B, L, H)
        t_std, v_std = self.traj_head(h), self.vel_head(h)
        logits = self.reader(torch.cat([t_std, v_std], dim=-1))
        traj, vel = self._outputs(t_std, v_std)
        return {"logits": logits, "sc": None, "traj": traj, "vel": vel}


_ARCH_CLASSES = {
    "oconnet": OConNet,
    "mlp-direct": MLPDirect,
    "pointnet-only": PointNetOnly,
    "lstm-seq2seq": LSTMSeq2Seq,
}


def from_config(cfg: OConNetConfig) -> BennettNet:
    """Instantiate the model class of ``cfg.arch``."""
    return _ARCH_CLASSES[cfg.arch](cfg)


def build(name: str = "oconnet-compact", **overrides) -> BennettNet:
    """A freshly initialized model by name (``ocon_net.model_names()``), with config overrides.

    >>> model = build("oconnet-compact/no-residual", n_layers=1)
    """
    from .config import get_config

    return from_config(get_config(name, **overrides))


def standardization_stats(ds, mechanism: str = "bennett") -> dict:
    """Per-feature mean/std of a (training) dataset's inputs and of its trajectory/velocity targets, and the
    median of each length target (Bennett: ``a12n_median``; another family: ``length_medians`` of the length
    entries of its raw shape ``ds.shape``, empty for an all-angle shape such as Goldberg 5R's)."""
    feats = np.asarray(ds.features, dtype=np.float64).reshape(-1, ds.features.shape[-1])
    t = np.asarray(ds.trajectory, dtype=np.float64).reshape(-1, 3)
    v = np.asarray(ds.velocity, dtype=np.float64).reshape(-1, 3)

    def safe(s):
        return np.maximum(s, 1e-12)

    if mechanism == "bennett":
        medians = {"a12n_median": float(np.median(ds.a12n))}
    else:
        angle = get_mechanism(mechanism).shape_space.is_angle
        shape = np.asarray(ds.shape, dtype=np.float64)
        medians = {"length_medians": [float(np.median(shape[:, i])) for i, a in enumerate(angle) if not a]}
    return {
        **medians,
        "feat_mean": feats.mean(0).tolist(),
        "feat_std": safe(feats.std(0)).tolist(),
        "out_mean": [t.mean(0).tolist(), v.mean(0).tolist()],
        "out_std": [safe(t.std(0)).tolist(), safe(v.std(0)).tolist()],
    }
