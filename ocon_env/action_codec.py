"""Bennett-v0's action codec: an action u in [-1, 1]^3 <-> structural parameters (a12n, alpha12).

Agents (and O-ConNet used as a policy) encode their proposals with :func:`encode_action`; the env decodes
them with :func:`decode_action` (arrays) or :func:`decode_one` (one action, the env's hot path: the same
formula in ``math``). ``ocon_env.env`` re-exports every name here.
"""

from __future__ import annotations

import math

import numpy as np

A12N_MIN = 1e-4
"""Smallest normalized a12 an action can propose (action channel 0 = -1); the data start at 8.6e-4."""
A12N_MAX = 2.0
"""Largest normalized a12 (channel 0 = +1): the paper's A_max, headroom over the data's 1.19 (c99 = 41)."""

_LOG_MIN = math.log(A12N_MIN)
_LOG_SPAN = math.log(A12N_MAX / A12N_MIN)
_TWO_PI = 2.0 * math.pi


def decode_action(action) -> tuple[np.ndarray, np.ndarray]:
    """Action(s) (..., 3) in [-1, 1] -> (a12n, alpha12), float64.

    a12n = exp(ln A12N_MIN + (u0 + 1) / 2 * ln(A12N_MAX / A12N_MIN)) (log-uniform over the box, so
    a Gaussian policy explores the data's right-skewed a12n range evenly); alpha12 = atan2(u1, u2)
    mod 2 pi in [0, 2 pi) (u1, u2 need not be unit length; u1 = u2 = 0 decodes to alpha12 = 0).
    No validation: the env checks its actions itself.
    """
    u = np.asarray(action, dtype=np.float64)
    a12n = np.exp(_LOG_MIN + 0.5 * (u[..., 0] + 1.0) * _LOG_SPAN)
    alpha12 = np.mod(np.arctan2(u[..., 1], u[..., 2]), _TWO_PI)
    return a12n, np.where(alpha12 >= _TWO_PI, 0.0, alpha12)


def decode_one(u0: float, u1: float, u2: float) -> tuple[float, float]:
    """One action's channels -> (a12n, alpha12) as Python floats: :func:`decode_action`'s formula in ``math``."""
    a12n = math.exp(_LOG_MIN + 0.5 * (u0 + 1.0) * _LOG_SPAN)
    alpha12 = math.atan2(u1, u2) % _TWO_PI
    return a12n, 0.0 if alpha12 >= _TWO_PI else alpha12


def encode_action(a12n, alpha12, dtype=np.float32) -> np.ndarray:
    """(a12n, alpha12) -> action(s) (..., 3), the inverse of :func:`decode_action`.

    u0 = 2 ln(a12n / A12N_MIN) / ln(A12N_MAX / A12N_MIN) - 1, (u1, u2) = (sin, cos) alpha12, so
    ``decode_action(encode_action(a, b)) == (a, b)`` to round-off of ``dtype`` for a12n in
    [A12N_MIN, A12N_MAX] (outside, a12n is clipped into it) and any alpha12 (returned mod 2 pi).
    float32 (the action space's dtype) keeps a12n to ~3e-7 relative; pass ``dtype=np.float64`` for
    full precision (the env accepts float64 actions).

    Raises:
        ValueError: a NaN or Inf parameter.
    """
    a12n = np.asarray(a12n, dtype=np.float64)
    alpha12 = np.asarray(alpha12, dtype=np.float64)
    if not (np.all(np.isfinite(a12n)) and np.all(np.isfinite(alpha12))):
        raise ValueError("encode_action: a12n and alpha12 must be finite")
    a12n, alpha12 = np.broadcast_arrays(a12n, alpha12)
    u0 = 2.0 * (np.log(np.clip(a12n, A12N_MIN, A12N_MAX)) - _LOG_MIN) / _LOG_SPAN - 1.0
    u = np.stack([np.clip(u0, -1.0, 1.0), np.sin(alpha12), np.cos(alpha12)], axis=-1)
    return u.astype(dtype)


def action_channels(action) -> tuple[float, float, float]:
    """A validated action's three channels as Python floats.

    Raises:
        ValueError: not numeric, not of shape (3,), NaN or Inf, or outside the box [-1, 1]^3.
    """
    if type(action) is np.ndarray and action.shape == (3,) and action.dtype.kind == "f":
        u = action.tolist()  # the common case, kept lean for the env's step
    else:
        try:
            arr = np.asarray(action, dtype=np.float64)
        except (TypeError, ValueError):
            raise ValueError(f"action must be a numeric array of shape (3,), got {type(action).__name__}") from None
        if arr.shape != (3,):
            raise ValueError(f"action must have shape (3,), got {arr.shape}")
        u = arr.tolist()
    u0, u1, u2 = u
    if not (-1.0 <= u0 <= 1.0 and -1.0 <= u1 <= 1.0 and -1.0 <= u2 <= 1.0):
        if not all(math.isfinite(x) for x in u):
            raise ValueError(f"action must be finite, got {list(u)}")
        raise ValueError(f"action must lie in the box [-1, 1]^3, got {list(u)}")
    return u0, u1, u2


def check_action(action, size: int) -> np.ndarray:
    """A validated action (size,) as float64.

    Raises:
        ValueError: not numeric, the wrong shape, NaN or Inf, or outside the box [-1, 1]^size.
    """
    try:
        u = np.asarray(action, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"action must be a numeric array of shape ({size},), got {type(action).__name__}") from None
    if u.shape != (size,):
        raise ValueError(f"action must have shape ({size},), got {u.shape}")
    if not float(np.max(np.abs(u))) <= 1.0:  # NaN fails this too
        if not np.all(np.isfinite(u)):
            raise ValueError(f"action must be finite, got {u.tolist()}")
        raise ValueError(f"action must lie in the box [-1, 1]^{size}, got {u.tolist()}")
    return u
