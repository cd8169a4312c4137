"""Torch twin of :mod:`ocon_env.mechanisms.bennett`: the same closed-form formulas, batched and differentiable.

Any device, float32 or float64 (the dtype of ``a12``). Gradients flow to a12 and alpha12 through
alpha23 = arcsin((a23/a12) sin alpha12); at the Gate-1 boundary that derivative is infinite, so
callers that optimize clamp the ratio (``clamp_ratio``) or penalize infeasibility themselves.
"""

from __future__ import annotations

import math

import torch

TWO_PI = 2.0 * math.pi


def _as_tensor(name: str, value, like: torch.Tensor | None = None) -> torch.Tensor:
    if not torch.is_tensor(value):
        dtype = like.dtype if like is not None else torch.get_default_dtype()
        device = like.device if like is not None else None
        value = torch.as_tensor(value, dtype=dtype, device=device)
    if not torch.is_floating_point(value):
        raise ValueError(f"{name} must be a floating-point tensor, got {value.dtype}")
    if not bool(torch.isfinite(value).all()):
        raise ValueError(f"{name} must be finite")
    return value


def alpha23(a12, alpha12, clamp_ratio: float | None = None) -> tuple[torch.Tensor, torch.Tensor]:
    """alpha23 (principal branch) and the Gate-1 mask, as in the numpy twin.

    Args:
        clamp_ratio: if given, clamp the Bennett ratio to [-c, c] (c < 1 keeps gradients finite).
    """
    a12 = _as_tensor("a12", a12)
    alpha12 = _as_tensor("alpha12", alpha12, like=a12)
    if bool(((a12 <= 0) | (a12 >= 1)).any()):
        raise ValueError("a12 must lie in the open interval (0, 1) (a12 + a23 = 1)")
    ratio = (1.0 - a12) / a12 * torch.sin(alpha12)
    feasible = ratio.abs() <= 1.0
    c = 1.0 if clamp_ratio is None else float(clamp_ratio)
    return torch.asin(ratio.clamp(-c, c)), feasible


def driving_angles(n_frames: int = 360, phase: float = 0.0, *, dtype=None, device=None) -> torch.Tensor:
    if not isinstance(n_frames, int) or n_frames < 1:
        raise ValueError(f"n_frames must be an integer >= 1, got {n_frames!r}")
    return phase + TWO_PI * torch.arange(n_frames, dtype=dtype, device=device) / n_frames


def _theta2_cs(theta1, a12, alpha12, twist23) -> tuple[torch.Tensor, torch.Tensor]:
    """(cos theta2, sin theta2) from the half-angle rational form, no trig of theta2.

    K = N / D with N = 1, D = a23 cos(alpha12) - a12 cos(alpha23) (numpy twin: closure_constant).
    """
    d = (1.0 - a12) * torch.cos(alpha12) - a12 * torch.cos(twist23)
    a = d * torch.sin(0.5 * theta1)
    b = torch.cos(0.5 * theta1)
    inv = 1.0 / (a * a + b * b)
    return (a * a - b * b) * inv, 2.0 * a * b * inv


def _joint3(a12, twist23, cos2, sin2) -> torch.Tensor:
    return torch.stack(
        [-(1.0 - a12) - a12 * cos2, -a12 * torch.cos(twist23) * sin2, a12 * torch.sin(twist23) * sin2], dim=-1
    )


def joint3_at(theta1: torch.Tensor, a12: torch.Tensor, alpha12: torch.Tensor, twist23: torch.Tensor) -> torch.Tensor:
    """Joint-3 position (..., 3) at driving angle theta1 (all arguments broadcast).

    Same circle form as the numpy twin: p = (-a23 - a12 cos theta2, -a12 cos(alpha23) sin theta2,
    a12 sin(alpha23) sin theta2), theta2 from the half-angle rational form.
    """
    return _joint3(a12, twist23, *_theta2_cs(theta1, a12, alpha12, twist23))


def _rotate(c, s, ca, sa, v: torch.Tensor) -> torch.Tensor:
    """R(theta, alpha) v for the D-H rotation Rz(theta) Rx(alpha), elementwise over the batch."""
    v0, v1, v2 = v.unbind(-1)
    return torch.stack(
        [c * v0 - s * ca * v1 + s * sa * v2, s * v0 + c * ca * v1 - c * sa * v2, sa * v1 + ca * v2], dim=-1
    )


def coupler_at(theta1, a12, alpha12, twist23, point) -> torch.Tensor:
    """Position (..., 3) of a point fixed in the coupler frame (link 23, the frame of T1 T2).

    p = o3 + Rz(theta1) Rx(alpha12) Rz(theta2) Rx(alpha23) q, with o3 the joint-3 circle point and
    theta2 from the same half-angle rational form (the numpy twin: ``kinematics.coupler_positions``).
    """
    cos2, sin2 = _theta2_cs(theta1, a12, alpha12, twist23)
    q = point.expand(cos2.shape + (3,))
    local = _rotate(cos2, sin2, torch.cos(twist23), torch.sin(twist23), q)
    world = _rotate(torch.cos(theta1), torch.sin(theta1), torch.cos(alpha12), torch.sin(alpha12), local)
    return _joint3(a12, twist23, cos2, sin2) + world


def trajectory(a12, alpha12, n_frames: int = 360, phase: float = 0.0, clamp_ratio: float | None = None, point=None):
    """Trajectory (..., n_frames, 3) of the traced point in raw units; differentiable in a12 and alpha12.

    ``point``: coordinates (3,) of the traced point in the coupler frame (None: joint 3), as in the
    numpy twin. Raises ``ValueError`` on any infeasible pair unless ``clamp_ratio`` is given (then
    infeasible pairs are evaluated at the clamped ratio and the caller is responsible for the mask).
    """
    a12 = _as_tensor("a12", a12)
    alpha12 = _as_tensor("alpha12", alpha12, like=a12)
    a12, alpha12 = torch.broadcast_tensors(a12, alpha12)
    twist23, ok = alpha23(a12, alpha12, clamp_ratio)
    if clamp_ratio is None and not bool(ok.all()):
        raise ValueError(f"{int((~ok).sum())} infeasible (a12, alpha12) pair(s) (Gate 1)")
    theta = driving_angles(n_frames, phase, dtype=a12.dtype, device=a12.device)
    args = (theta, a12[..., None], alpha12[..., None], twist23[..., None])
    if point is None:
        return joint3_at(*args)
    q = _as_tensor("point", point, like=a12)
    if q.shape != (3,):
        raise ValueError(f"point must be a length-3 vector in the coupler frame, got shape {tuple(q.shape)}")
    return coupler_at(*args, q)
