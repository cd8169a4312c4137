"""The D-H product in torch: frames and traced points of any family, differentiable in its shape.

Imported only by a family's torch twin (torch is an optional, heavy dependency of this package).
"""

from __future__ import annotations

import torch


def dh_transform(theta: torch.Tensor, a: torch.Tensor, alpha: torch.Tensor, d: torch.Tensor) -> torch.Tensor:
    """``Rz(theta) Tz(d) Tx(a) Rx(alpha)``, shape (..., 4, 4); all arguments broadcast."""
    theta, a, alpha, d = torch.broadcast_tensors(theta, a, alpha, d)
    ct, st, ca, sa = torch.cos(theta), torch.sin(theta), torch.cos(alpha), torch.sin(alpha)
    zero, one = torch.zeros_like(ct), torch.ones_like(ct)
    rows = [
        torch.stack([ct, -st * ca, st * sa, a * ct], -1),
        torch.stack([st, ct * ca, -ct * sa, a * st], -1),
        torch.stack([zero, sa, ca, d], -1),
        torch.stack([zero, zero, zero, one], -1),
    ]
    return torch.stack(rows, -2)


def trace(dh: torch.Tensor, joints: torch.Tensor, point: torch.Tensor, link: int) -> torch.Tensor:
    """Position (..., 3) in frame 0 of ``point`` fixed in frame ``link``: (T_1 ... T_link) [point, 1].

    Args:
        dh: (..., n, 3) rows [a, alpha, d]; joints: (..., n), broadcasting against ``dh[..., 0]``.
    """
    t = dh_transform(joints, dh[..., 0], dh[..., 1], dh[..., 2])  # (..., n, 4, 4)
    frame = t[..., 0, :, :]
    for j in range(1, link):
        frame = frame @ t[..., j, :, :]
    return (frame[..., :3, :3] @ point.unsqueeze(-1)).squeeze(-1) + frame[..., :3, 3]
