"""Torch twin of :mod:`ocon_env.path`: world positions of a design's traced point, differentiable.

``trace(theta1, x)`` takes the flat design vectors of :mod:`ocon_env.path`
(x = [a12, alpha12, log s, q (3), rotation vector (3), t (3)]) and gives gradients for all twelve
numbers and theta1, on any device, in the dtype of ``x``. The shape kinematics is the torch twin of the
path kernel (``torch_twist``, ``torch_coupler`` of :mod:`ocon_env.mechanisms.bennett_path`); the twist
has an infinite derivative on the Gate-1 boundary, so callers that optimize keep inside it (``clamp_ratio``).
"""

from __future__ import annotations

import torch

from .path.kernel import KERNEL

_SMALL = 0.1  # |r| below which the Rodrigues coefficients use their series (no cancellation)


def rotation_matrix(rotvec: torch.Tensor) -> torch.Tensor:
    """R = I + A [r]x + B [r]x^2 (..., 3, 3), with gradients everywhere (the series near r = 0)."""
    t2 = (rotvec * rotvec).sum(-1)
    small = t2 < _SMALL * _SMALL
    t2s = torch.where(small, torch.ones_like(t2), t2)  # the double-where trick: no NaN gradients at 0
    t = torch.sqrt(t2s)
    a = torch.where(small, 1 - t2 / 6 * (1 - t2 / 20 * (1 - t2 / 42 * (1 - t2 / 72))), torch.sin(t) / t)
    half = 0.5 * t
    b = torch.where(
        small, 0.5 * (1 - t2 / 12 * (1 - t2 / 30 * (1 - t2 / 56 * (1 - t2 / 90)))), 0.5 * (torch.sin(half) / half) ** 2
    )
    r0, r1, r2 = rotvec.unbind(-1)
    z = torch.zeros_like(r0)
    k = torch.stack([torch.stack([z, -r2, r1], -1), torch.stack([r2, z, -r0], -1), torch.stack([-r1, r0, z], -1)], -2)
    eye = torch.eye(3, dtype=rotvec.dtype, device=rotvec.device)
    return eye + a[..., None, None] * k + b[..., None, None] * (k @ k)


def trace(theta1: torch.Tensor, x: torch.Tensor, clamp_ratio: float | None = None) -> torch.Tensor:
    """World positions (..., 3) at theta1 (...) of designs x (..., 12) (both broadcast).

    Args:
        clamp_ratio: clamp the shape's Gate-1 ratio to [-c, c]; None requires every design to pass Gate 1.

    Raises:
        ValueError: a wrong last dimension, a12 outside (0, 1), or (without ``clamp_ratio``) Gate 1.
    """
    if x.shape[-1:] != (12,):
        raise ValueError(f"x must have shape (..., 12), got {tuple(x.shape)}")
    log_s = x[..., 2]
    twist = KERNEL.torch_twist(x[..., 0], x[..., 1], clamp_ratio)  # validates the shapes (a12 range, Gate 1)
    theta1 = torch.as_tensor(theta1, dtype=x.dtype, device=x.device)
    shape = torch.broadcast_shapes(theta1.shape, x.shape[:-1])
    theta1 = theta1.expand(shape)
    xb = x.expand(shape + (12,))
    q = xb[..., 3:6]
    p = KERNEL.torch_coupler(theta1, xb[..., 0], xb[..., 1], twist.expand(shape), q)
    rot = rotation_matrix(xb[..., 6:9])
    return torch.exp(log_s).expand(shape)[..., None] * (rot @ p[..., None])[..., 0] + xb[..., 9:12]
