"""One config dataclass for O-ConNet, its Table-I ablations and the three neural baselines.

Every ablation is a field, not a copy of the model (nanoGPT style). Named configs:

* ``paper``: exactly the paper's Section IV-A / IV-B (raw inputs, no standardization);
* ``compact``: the same code with smaller widths and depth, sized to train on one CPU core in under an
  hour, with input standardization on (DESIGN.md section 4: the paper's inputs are tiny and a model
  fed them raw learns very slowly).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

from ocon_env.config_io import DictConfig
from ocon_env.mechanisms import names as mechanism_names

ARCHS = ("oconnet", "mlp-direct", "pointnet-only", "lstm-seq2seq")
POOLINGS = ("attn", "max+attn", "max", "max+avg")
PARAM_LOSSES = ("paper", "mse")


@dataclass(frozen=True)
class OConNetConfig(DictConfig):
    """Architecture and loss switches; ``dataclasses.replace(cfg, **overrides)`` makes a variant."""

    KIND = "model config"  # names the config in from_dict's errors (a class attribute, not a field)

    arch: str = "oconnet"
    """One of ARCHS: the full model or a baseline (MLP-Direct, PointNet-Only, LSTM-Seq2Seq)."""
    mechanism: str = "bennett"
    """The over-constrained family (``ocon_env.mechanisms.names()``) whose shape the head predicts: its
    ``ShapeSpace`` sizes the head (a length: one sigmoid logit; an angle: a (sin, cos) pair), nothing else
    changes. 'bennett' (the paper; configs and checkpoints without this field) keeps the paper's 3 logits."""

    # --- input -------------------------------------------------------------------------------
    n_in: int = 3
    """Waypoints per problem. The encoder takes any N; MLP-Direct flattens exactly n_in x 7."""
    d_in: int = 7
    """Per-waypoint feature (p, v, r)."""
    n_traj: int = 64
    """Decoded trajectory length L (the paper's 64 frames)."""
    standardize: bool = False
    """Per-feature standardization of inputs (and of the decoder's output units) by training-split
    statistics stored as buffers. Off = the paper. On: median |coordinate| is 0.023 and z-velocities
    ~1e-3 in the paper's normalization, so raw inputs make every first-layer pre-activation tiny."""

    # --- encoder (paper: MLP 7 -> 64 -> 128 -> 256, AttnPool, Linear 256 -> 512) ----------------
    enc_widths: tuple[int, ...] = (64, 128, 256)
    """Shared per-point MLP widths; LayerNorm, GELU, Dropout after each layer."""
    enc_dropout: float = 0.1
    """The paper says 'Dropout at each layer' without a rate; 0.1 as in its parameter head."""
    pooling: str = "attn"
    """One of POOLINGS: attention pooling (paper), MaxPool+AttnPool, MaxPool only, MaxPool+AvgPool.
    Two pooled vectors are concatenated and projected (hence the ablations' extra parameters)."""
    attn_hidden: int = 128
    """g = MLP 256 -> 128 -> 1 with Tanh, scoring each point for the softmax weights."""
    latent: int = 512
    """z in R^512 after Linear, LayerNorm, GELU."""

    # --- decoder (paper: 4-layer Pre-LN Transformer decoder, 8 heads, width 256, FFN 1024) ------
    d_model: int = 256
    n_layers: int = 4
    n_heads: int = 8
    d_ff: int = 1024
    dec_dropout: float = 0.1
    """Dropout inside the decoder layers and the output heads (rate not given by the paper)."""
    memory_tokens: int = 1
    """z -> Linear -> this many memory tokens of width d_model. The paper: 'a linear layer', i.e. one
    token (with a single memory token cross-attention reduces to a learned z-dependent bias)."""
    head_hidden: int = 128
    """Trajectory and velocity heads: LayerNorm -> Linear(d_model, 128) -> GELU -> Dropout -> Linear(128, 3)."""
    local_attn_bias: bool = False
    """Ablation 'w/ Local Attn. Bias': Gaussian bias in log space on the decoder self-attention,
    -d(i, j)^2 / (2 sigma^2) over circular frame distance, active in training only (as in the paper)."""
    local_attn_sigma: float = 4.0
    """Width, in frames, of that Gaussian (the paper gives none)."""

    # --- parameter head ------------------------------------------------------------------------
    shortcut_widths: tuple[int, ...] = (256, 128)
    """Shortcut MLP 512 -> 256 -> 128 -> 3; LayerNorm + GELU + Dropout(0.1) after the first layer."""
    sc_dropout: float = 0.1
    """The shortcut's Dropout after its first hidden layer (paper: 0.1)."""
    residual: bool = True
    """ResNet-style residual branch over the reconstructed [p; v] (ablation 'w/o ResNet Residual')."""
    res_widths: tuple[int, ...] = (64, 128, 256)
    """Residual branch per-point MLP 6 -> 64 -> 128 -> 256, then max + avg pooling (summed)."""
    res_mlp: tuple[int, ...] = (128, 64)
    """Residual branch MLP 256 -> 128 -> 64, then a zero-initialized Linear(64, 3)."""
    init_a_bias: bool = False
    """Start the final layer's a-logit bias at logit(median a12n / A_max) of the training split. Off = the
    paper (bias 0: every first prediction is a12n = 1.0, ~35x the median 0.03, and Adam moves one bias
    by about lr per step, so ~10^4 steps go into un-learning it)."""
    a_max: float = 2.0
    """a12 = sigmoid(m_a) * A_max: the paper's normalized a12 reaches 1.66 (ours: 1.19), so 2.0 leaves
    headroom without saturating the sigmoid."""

    # --- baselines -----------------------------------------------------------------------------
    mlp_widths: tuple[int, ...] = (256, 256, 128)
    """MLP-Direct: 4 Linear layers on the flattened 3 x 7 input -> 3 logits (a, sin, cos); 0.10 M."""
    lstm_hidden: int = 331
    """LSTM-Seq2Seq: hidden size of the 2-layer encoder and decoder LSTMs (331: 3.26 M, the paper's 3.25 M)."""
    lstm_layers: int = 2

    # --- loss (Section IV-B) -------------------------------------------------------------------
    param_loss: str = "paper"
    """'paper' (eq. 13) or 'mse' (MSE on a12 and on (sin, cos): the plain-MLP reference row)."""
    lambda_aux: float = 10.0
    """Fixed weight of L_aux on the shortcut branch (paper default)."""
    lambda_sc: float = 1.0
    """Weight of the sin/cos L2 term in L_p (paper default)."""
    s_init: tuple[float, float, float] = (0.0, 0.0, -2.0)
    """Initial log-variances (s_t, s_v, s_p); s_p = -2 gives the parameter task a higher initial weight."""
    use_aux_loss: bool = True
    """Ablation 'w/o Aux. Branch Loss'."""
    use_vel_loss: bool = True
    """Ablation 'w/o Velocity Loss' (the velocity head is still built and reported)."""
    use_periodic_loss: bool = True
    """Ablation 'w/o Periodic Angle Loss': the SmoothL1 on delta alpha / 2 pi uses the plain difference
    instead of the wrapped one (the paper: errors 'concentrated near 0 or pi where the 2 pi wrap-around
    is most disruptive', which only a non-wrapped angle loss produces)."""
    use_sincos_loss: bool = True
    """Ablation 'w/o sin/cos Supervision': drops lambda_sc (|s - s*|^2 + |c - c*|^2)."""

    def __post_init__(self):
        if self.arch not in ARCHS:
            raise ValueError(f"arch must be one of {ARCHS}, got {self.arch!r}")
        if self.pooling not in POOLINGS:
            raise ValueError(f"pooling must be one of {POOLINGS}, got {self.pooling!r}")
        if self.param_loss not in PARAM_LOSSES:
            raise ValueError(f"param_loss must be one of {PARAM_LOSSES}, got {self.param_loss!r}")
        if self.mechanism not in mechanism_names():
            raise ValueError(f"mechanism must be one of {mechanism_names()}, got {self.mechanism!r}")
        if self.d_model % self.n_heads:
            raise ValueError(f"d_model ({self.d_model}) must be divisible by n_heads ({self.n_heads})")


PAPER = OConNetConfig()

COMPACT = OConNetConfig(
    standardize=True,
    # No dropout: the task is deterministic and noise-free with 34k samples, so dropout buys no
    # generalization but caps the precision of a regression (and its Bernoulli masks on the decoder's
    # attention weights took 24 % of a CPU step, measured).
    enc_dropout=0.0,
    dec_dropout=0.0,
    sc_dropout=0.0,
    init_a_bias=True,
    enc_widths=(32, 64, 128),
    attn_hidden=64,
    latent=256,
    # The decoder runs over 64 tokens and costs ~80 % of a CPU step; the parameters come from the
    # shortcut + residual head, so width goes to the encoder and the decoder stays small.
    d_model=32,
    n_layers=2,
    n_heads=4,
    d_ff=64,
    head_hidden=32,
    shortcut_widths=(128, 64),
    res_widths=(32, 64, 128),
    res_mlp=(64, 32),
)

BASE_CONFIGS = {"paper": PAPER, "compact": COMPACT}

# Table I ablations: one factor each, on top of either base config ("oconnet-compact/no-residual").
ABLATIONS: dict[str, dict] = {
    "maxpool-attnpool": {"pooling": "max+attn"},
    "maxpool": {"pooling": "max"},
    "maxpool-avgpool": {"pooling": "max+avg"},
    "no-residual": {"residual": False},
    "no-aux": {"use_aux_loss": False},
    "no-vel-loss": {"use_vel_loss": False},
    "no-periodic": {"use_periodic_loss": False},
    "no-sincos": {"use_sincos_loss": False},
    "local-attn-bias": {"local_attn_bias": True},
    # not in Table I: the standardization switch, both ways
    "raw-inputs": {"standardize": False},
    "standardized": {"standardize": True},
    "default-init": {"init_a_bias": False},
}

# Baselines at the paper's sizes (0.11 M, 0.48 M, 3.25 M reported), and the plain-MLP reference row.
BASELINES: dict[str, dict] = {
    "mlp-direct": {"arch": "mlp-direct"},
    "pointnet-only": {"arch": "pointnet-only", "residual": False},
    "lstm-seq2seq": {"arch": "lstm-seq2seq"},
    "mlp-reference": {
        "arch": "mlp-direct",
        "mlp_widths": (512, 512, 512),
        "standardize": True,
        "param_loss": "mse",
        "enc_dropout": 0.0,
        "init_a_bias": True,
    },
}


def model_names() -> list[str]:
    """Every name ``ocon_net.build`` accepts."""
    names = ["oconnet-paper", "oconnet-compact"]
    for base in ("oconnet-paper", "oconnet-compact"):
        names += [f"{base}/{a}" for a in ABLATIONS]
    return names + list(BASELINES)


def get_config(name: str, **overrides) -> OConNetConfig:
    """The config of a model name (see ``model_names()``), with field overrides applied last."""
    base, _, ablation = name.partition("/")
    if base in BASELINES and not ablation:
        cfg = dataclasses.replace(PAPER, **BASELINES[base])
    elif base in ("oconnet-paper", "oconnet-compact"):
        cfg = BASE_CONFIGS[base.split("-")[1]]
        if ablation:
            if ablation not in ABLATIONS:
                raise ValueError(f"unknown ablation {ablation!r}; valid: {sorted(ABLATIONS)}")
            cfg = dataclasses.replace(cfg, **ABLATIONS[ablation])
    else:
        raise ValueError(f"unknown model name {name!r}; valid names: {', '.join(model_names())}")
    names = {f.name for f in dataclasses.fields(OConNetConfig)}
    unknown = set(overrides) - names
    if unknown:
        raise ValueError(f"unknown model config field(s): {sorted(unknown)}")
    overrides = {k: tuple(v) if isinstance(v, list) else v for k, v in overrides.items()}
    return dataclasses.replace(cfg, **overrides)
