"""Input validation shared by the numpy kinematics, the dataset and the scorer.

Every public function validates here, so a bad argument fails with one message that names it
instead of a NaN deep inside a formula.
"""

from __future__ import annotations

import numpy as np


def as_finite(name: str, value, *, dtype=np.float64) -> np.ndarray:
    """``value`` as a float array; ``ValueError`` naming ``name`` if it holds NaN or Inf."""
    try:
        arr = np.asarray(value, dtype=dtype)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be numeric, got {type(value).__name__}: {exc}") from None
    if not np.all(np.isfinite(arr)):
        bad = int(np.size(arr) - np.count_nonzero(np.isfinite(arr)))
        raise ValueError(f"{name} must be finite; {bad} of {arr.size} values are NaN or Inf")
    return arr


def bennett_params(a12, alpha12) -> tuple[np.ndarray, np.ndarray]:
    """Validate raw Bennett parameters (a12 in (0, 1), any finite alpha12) and broadcast them."""
    a12 = as_finite("a12", a12)
    alpha12 = as_finite("alpha12", alpha12)
    if np.any((a12 <= 0.0) | (a12 >= 1.0)):
        lo, hi = float(a12.min()), float(a12.max())
        raise ValueError(f"a12 must lie in the open interval (0, 1) (a12 + a23 = 1); got range [{lo}, {hi}]")
    try:
        return np.broadcast_arrays(a12, alpha12)
    except ValueError:
        raise ValueError(f"a12 shape {a12.shape} and alpha12 shape {alpha12.shape} do not broadcast") from None


def last_dim(name: str, arr: np.ndarray, size: int) -> None:
    """``ValueError`` unless ``arr`` has ``size`` entries on its last axis."""
    if arr.ndim == 0 or arr.shape[-1] != size:
        raise ValueError(f"{name} must have shape (..., {size}), got {arr.shape}")


def positive_int(name: str, value, minimum: int = 1) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum:
        raise ValueError(f"{name} must be an integer >= {minimum}, got {value!r}")
    return int(value)


def finite_option_array(name: str, value) -> np.ndarray:
    """An environment option as a finite float64 array (a copy); ``ValueError`` naming the option otherwise."""
    try:
        arr = np.array(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"option {name!r} must be a numeric array, got {type(value).__name__}") from None
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"option {name!r} must be finite; it holds NaN or Inf")
    return arr


def finite_option_scalar(name: str, value) -> float:
    """An environment option as a finite float; ``ValueError`` naming the option otherwise."""
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"option {name!r} must be a number, got {type(value).__name__}") from None
    if arr.shape != ():
        raise ValueError(f"option {name!r} must be a scalar, got shape {arr.shape}")
    if not np.isfinite(arr):
        raise ValueError(f"option {name!r} must be finite, got {float(arr)}")
    return float(arr)
