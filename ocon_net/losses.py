"""The paper's loss (Section IV-B) with the Table-I ablation switches.

    L = sum_{i in t, v, p} (1/2 exp(-s_i) L_i + 1/2 s_i) + lambda_aux L_aux

    L_t   = MSE(T_hat, T)
    L_v   = (1 - mean cos(V_hat, V)) + L1(log|V_hat|, log|V|)
    L_p   = MSE(a_hat, a) + 0.5 L1(log a_hat, log a)
            + SmoothL1(delta alpha / 2 pi, 0; beta = 0.1) + lambda_sc (|s_hat - s*|^2 + |c_hat - c*|^2)
    L_aux = MSE(a_sc, a) + SmoothL1(delta alpha_sc / 2 pi, 0; beta = 0.1)

Another family sums L_p and L_aux over its shape's entries: each length as a, each angle as alpha.
delta alpha = ((alpha_hat - alpha + pi) mod 2 pi) - pi. The s_i are learnable log-variances
(initialized 0, 0, -2) held by ``OConNetLoss`` and optimized with the model. Tasks a model does not
have (no decoder: no T, V) simply drop out of the sum.
"""

from __future__ import annotations

import math

import torch
from torch import nn
from torch.nn import functional

from .config import OConNetConfig
from .model import TWO_PI, decode_shape, head_layout

_EPS = 1e-8  # inside log|v|, log a: velocities reach ~1e-5 in normalized units, a12n >= 5e-4


def wrapped_delta(pred: torch.Tensor, true: torch.Tensor) -> torch.Tensor:
    """(pred - true) folded into [-pi, pi) (paper Sec. IV-B)."""
    return torch.remainder(pred - true + math.pi, TWO_PI) - math.pi


def angle_loss(pred: torch.Tensor, true: torch.Tensor, periodic: bool) -> torch.Tensor:
    """SmoothL1(delta / 2 pi, 0; beta 0.1), delta wrapped (paper) or plain (the w/o-periodic ablation)."""
    delta = wrapped_delta(pred, true) if periodic else pred - true
    return functional.smooth_l1_loss(delta / TWO_PI, torch.zeros_like(delta), beta=0.1)


def trajectory_loss(pred: torch.Tensor, true: torch.Tensor) -> torch.Tensor:
    return functional.mse_loss(pred, true)


def velocity_loss(pred: torch.Tensor, true: torch.Tensor) -> torch.Tensor:
    """Direction (1 - mean cosine over B x L) plus magnitude (L1 of log norms) (paper Sec. IV-B)."""
    cos = functional.cosine_similarity(pred, true, dim=-1, eps=_EPS).mean()
    log_norm = functional.l1_loss(torch.log(pred.norm(dim=-1) + _EPS), torch.log(true.norm(dim=-1) + _EPS))
    return (1.0 - cos) + log_norm


def shape_targets(target: dict) -> torch.Tensor:
    """The batch's shape targets (B, k): ``target["shape"]``, or Bennett's (a12n, alpha12) stacked."""
    if "shape" in target:
        return target["shape"]
    return torch.stack([target["a12n"], target["alpha12"]], dim=-1)


def parameter_loss(logits: torch.Tensor, a12: torch.Tensor, alpha12: torch.Tensor, cfg: OConNetConfig) -> torch.Tensor:
    """L_p on merged logits (paper Sec. IV-B) or, for ``param_loss='mse'``, MSE on a12 and on (sin, cos)."""
    return shape_parameter_loss(logits, torch.stack([a12, alpha12], dim=-1), cfg)


def shape_parameter_loss(logits: torch.Tensor, shape: torch.Tensor, cfg: OConNetConfig) -> torch.Tensor:
    """L_p summed over the shape's entries (:func:`ocon_net.model.head_layout`): each length as Bennett's a12
    (MSE + 0.5 L1 of logs; 'mse': MSE), each angle as its alpha12 (wrapped SmoothL1 + lambda_sc (sin, cos)
    L2; 'mse': the (sin, cos) L2). Bennett's (a12n, alpha12) is the paper's L_p."""
    layout = head_layout(cfg)
    pred = decode_shape(logits, layout)
    loss, j = logits.new_zeros(()), 0
    for i, (kind, _) in enumerate(layout):
        hat, true = pred[..., i], shape[..., i]
        if kind == "length":
            loss = loss + functional.mse_loss(hat, true)
            if cfg.param_loss != "mse":
                loss = loss + 0.5 * functional.l1_loss(torch.log(hat + _EPS), torch.log(true))
            j += 1
            continue
        s_err = (logits[..., j] - torch.sin(true)) ** 2 + (logits[..., j + 1] - torch.cos(true)) ** 2
        j += 2
        if cfg.param_loss == "mse":
            loss = loss + s_err.mean()
            continue
        loss = loss + angle_loss(hat, true, periodic=cfg.use_periodic_loss)  # the switch picks the wrapping
        if cfg.use_sincos_loss:
            loss = loss + cfg.lambda_sc * s_err.mean()
    return loss


def aux_loss(sc: torch.Tensor, a12: torch.Tensor, alpha12: torch.Tensor, cfg: OConNetConfig) -> torch.Tensor:
    """L_aux on the shortcut branch's own predictions (paper Sec. IV-B)."""
    return shape_aux_loss(sc, torch.stack([a12, alpha12], dim=-1), cfg)


def shape_aux_loss(sc: torch.Tensor, shape: torch.Tensor, cfg: OConNetConfig) -> torch.Tensor:
    """L_aux summed over the shape's entries: MSE per length, the angle loss per angle."""
    layout = head_layout(cfg)
    pred = decode_shape(sc, layout)
    loss = sc.new_zeros(())
    for i, (kind, _) in enumerate(layout):
        if kind == "length":
            loss = loss + functional.mse_loss(pred[..., i], shape[..., i])
        else:
            loss = loss + angle_loss(pred[..., i], shape[..., i], periodic=cfg.use_periodic_loss)
    return loss


class OConNetLoss(nn.Module):
    """The total loss with learnable uncertainty weights s = (s_t, s_v, s_p)."""

    def __init__(self, cfg: OConNetConfig):
        super().__init__()
        self.cfg = cfg
        self.s = nn.Parameter(torch.tensor(cfg.s_init, dtype=torch.float32))

    def forward(self, out: dict, target: dict) -> tuple[torch.Tensor, dict]:
        """``target``: shape (B, k) (or Bennett's a12n and alpha12, (B,) each), traj and vel (B, L, 3).
        Returns (loss, parts)."""
        cfg = self.cfg
        logits = out["logits"].float()
        shape = shape_targets(target)
        parts: dict[str, torch.Tensor] = {"L_p": shape_parameter_loss(logits, shape, cfg)}
        if out.get("traj") is not None:
            parts["L_t"] = trajectory_loss(out["traj"].float(), target["traj"])
            if cfg.use_vel_loss:
                parts["L_v"] = velocity_loss(out["vel"].float(), target["vel"])
        if cfg.param_loss == "mse" and len(parts) == 1:
            total = parts["L_p"]  # the plain-MLP reference: no uncertainty weighting
        else:
            total = logits.new_zeros(())
            for i, key in enumerate(("L_t", "L_v", "L_p")):
                if key in parts:
                    total = total + 0.5 * torch.exp(-self.s[i]) * parts[key] + 0.5 * self.s[i]
        if cfg.use_aux_loss and out.get("sc") is not None:
            parts["L_aux"] = shape_aux_loss(out["sc"].float(), shape, cfg)
            total = total + cfg.lambda_aux * parts["L_aux"]
        parts = {k: float(v.detach()) for k, v in parts.items()}
        return total, parts
