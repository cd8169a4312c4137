"""Parameter-only O-ConNet inference in numpy: the prior a designer's one-problem call needs.

For one problem PyTorch's per-module dispatch (about 95 module calls of 5-10 us), not arithmetic, is the
cost of a forward pass (about 1 ms on one thread). A prior for least squares needs no trajectory, so
this path runs only the set encoder and the shortcut parameter head (no decoder, no residual branch),
on weights held as float32 arrays: no module walks, no tensor conversions, no checkpoint checks per call.
Checked against ``model(x)["sc"]`` in tests/test_model.py.

:func:`param_predictor` returns None for models it does not cover (baselines, other poolings); callers
then use ``model.predict``.
"""

from __future__ import annotations

import math

import numpy as np
import torch
from torch.nn import functional as torch_functional

_SQRT_HALF = np.float32(math.sqrt(0.5))
_SMALL = 8192  # elements: below, scipy's erf ufunc (16 ns an element, ~1 us a call) beats a torch round trip
# (~15 us a call); above, torch's vectorized erf wins


def _gelu(x: np.ndarray) -> np.ndarray:
    """Exact (erf) GELU, as nn.GELU(), in float32."""
    if x.size <= _SMALL:
        from scipy.special import erf

        return (0.5 * x * (1.0 + erf(x * _SQRT_HALF))).astype(np.float32, copy=False)
    return torch_functional.gelu(torch.from_numpy(np.ascontiguousarray(x))).numpy()


class _Linear:
    def __init__(self, layer):
        self.w = layer.weight.detach().cpu().numpy().astype(np.float32).T.copy()  # (in, out)
        self.b = layer.bias.detach().cpu().numpy().astype(np.float32)

    def __call__(self, x: np.ndarray) -> np.ndarray:
        return x @ self.w + self.b


class _LayerNorm:
    def __init__(self, layer):
        self.w = layer.weight.detach().cpu().numpy().astype(np.float32)
        self.b = layer.bias.detach().cpu().numpy().astype(np.float32)
        self.eps = np.float32(layer.eps)

    def __call__(self, x: np.ndarray) -> np.ndarray:
        inv_d = np.float32(1.0 / x.shape[-1])
        c = x - np.add.reduce(x, axis=-1, keepdims=True) * inv_d
        var = np.add.reduce(c * c, axis=-1, keepdims=True) * inv_d
        return c / np.sqrt(var + self.eps) * self.w + self.b


def _sequential(seq) -> list:
    """nn.Sequential of Linear / LayerNorm / GELU / Tanh / Dropout -> list of numpy callables."""
    from torch import nn

    out = []
    for layer in seq:
        if isinstance(layer, nn.Linear):
            out.append(_Linear(layer))
        elif isinstance(layer, nn.LayerNorm):
            out.append(_LayerNorm(layer))
        elif isinstance(layer, nn.GELU):
            if layer.approximate != "none":
                raise NotImplementedError("tanh-approximate GELU")
            out.append(_gelu)
        elif isinstance(layer, nn.Tanh):
            out.append(np.tanh)
        elif isinstance(layer, nn.Dropout):
            continue  # identity at inference
        else:
            raise NotImplementedError(f"layer {type(layer).__name__}")
    return out


def _run(layers: list, x: np.ndarray) -> np.ndarray:
    for f in layers:
        x = f(x)
    return x


def _softmax(x: np.ndarray, axis: int) -> np.ndarray:
    e = np.exp(x - x.max(axis=axis, keepdims=True))
    return e / e.sum(axis=axis, keepdims=True)


class ParamPredictor:
    """(a12n, alpha12) from the encoder and the shortcut branch of an eval-mode O-ConNet, numpy float32.

    The shortcut branch is the paper's coarse parameter head (trained by the auxiliary loss); the full
    model adds the decoder's residual correction. As a prior for least squares the correction buys
    nothing (measured on the 4,251 test problems: ``lm_batch`` from either solves 100 % to fit 1e-9 in a
    median of 5 evaluations) and costs most of a forward pass, so priors use this path.
    """

    def __init__(self, model):
        cfg = model.cfg
        self.a_max = float(cfg.a_max)
        self.standardize = bool(cfg.standardize)
        self.feat_mean = model.feat_mean.detach().cpu().numpy().astype(np.float32)
        self.feat_std = model.feat_std.detach().cpu().numpy().astype(np.float32)
        enc = model.encoder
        self.point = _sequential(enc.point)
        self.pool_kinds = enc.pool.kinds
        self.score = _sequential(enc.pool.score) if "attn" in self.pool_kinds else None
        self.proj = _sequential(enc.proj)
        self.shortcut = _sequential(model.shortcut)

    def logits(self, x: np.ndarray) -> np.ndarray:
        """(B, N, 7) features -> (B, 3) shortcut logits, the same float32 math as ``model(x)["sc"]``."""
        x = np.asarray(x, dtype=np.float32)
        if self.standardize:
            x = (x - self.feat_mean) / self.feat_std
        f = _run(self.point, x)  # (B, N, W)
        pooled = []
        for kind in self.pool_kinds:
            if kind == "attn":
                w = _softmax(_run(self.score, f), axis=1)  # (B, N, 1)
                pooled.append(np.add.reduce(w * f, axis=1))
            elif kind == "max":
                pooled.append(np.maximum.reduce(f, axis=1))
            else:
                pooled.append(np.add.reduce(f, axis=1) * np.float32(1.0 / f.shape[1]))
        z = _run(self.proj, np.concatenate(pooled, axis=-1))  # (B, latent)
        return _run(self.shortcut, z)  # (B, 3)

    def predict(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(a12n (B,), alpha12 (B,) in [0, 2 pi)) in float64, decoded as ``ocon_net.model.decode``."""
        m = self.logits(x).astype(np.float64)
        a12n = self.a_max / (1.0 + np.exp(-m[:, 0]))
        alpha12 = np.mod(np.arctan2(m[:, 1], m[:, 2]), 2.0 * math.pi)
        return a12n, alpha12


def param_predictor(model) -> ParamPredictor | None:
    """The numpy twin of ``model``'s parameter path, or None where this module does not cover the model."""
    from .model import OConNet

    if type(model) is not OConNet or not set(model.cfg.pooling.split("+")) <= {"attn", "max", "avg"}:
        return None
    try:
        return ParamPredictor(model)
    except NotImplementedError:
        return None
