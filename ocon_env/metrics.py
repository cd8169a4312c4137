"""The paper's metrics (eqs. 15-19) plus Kin-Traj-MAE and waypoint fit, in normalized units.

a12 here is always the *normalized* a12n = a12 / a23 / c99 (what the model predicts); alpha12 in
radians. Every function takes arrays of shape (B,) or (B, T, 3) and returns a float.
"""

from __future__ import annotations

import warnings

import numpy as np

from . import features, scoring


def wrap_angle(delta) -> np.ndarray:
    """Fold an angle difference into (-pi, pi] (paper eq. 16)."""
    wrapped = np.mod(np.asarray(delta, dtype=np.float64) + np.pi, 2.0 * np.pi) - np.pi
    return np.where(wrapped == -np.pi, np.pi, wrapped)


def a12_mae(pred, true) -> float:
    return float(np.mean(np.abs(np.asarray(pred) - np.asarray(true))))


def alpha12_mae(pred, true) -> float:
    return float(np.mean(np.abs(wrap_angle(np.asarray(pred) - np.asarray(true)))))


def alpha12_twin_error(pred, true) -> np.ndarray:
    """|wrap| error up to the twin {alpha12, pi - alpha12} (protocols that cannot tell them apart)."""
    pred, true = np.asarray(pred), np.asarray(true)
    return np.minimum(np.abs(wrap_angle(pred - true)), np.abs(wrap_angle(pred - (np.pi - true))))


def param_mae(a12_pred, alpha12_pred, a12_true, alpha12_true) -> float:
    """Mean of a12-MAE and alpha12-MAE (paper eq. 17), the composite ranking metric."""
    return 0.5 * (a12_mae(a12_pred, a12_true) + alpha12_mae(alpha12_pred, alpha12_true))


def traj_mae(pred, true) -> float:
    """Mean absolute coordinate error over T x 3 (paper eqs. 18-19; also Vel-MAE)."""
    return float(np.mean(np.abs(np.asarray(pred) - np.asarray(true))))


vel_mae = traj_mae


def kin_trajectory(a12n, alpha12, c99: float) -> tuple[np.ndarray, np.ndarray]:
    """FK trajectory (B, 64, 3) of predicted parameters in normalized units, and the feasible mask.

    Infeasible predictions get the trajectory of the nearest feasible alpha23 (clipped ratio) so the
    metric stays finite; the mask says which rows those are.
    """
    frames = features.traj_frame_indices()
    theta = 2.0 * np.pi * frames / features.N_FRAMES
    a12n = np.asarray(a12n, dtype=np.float64)
    alpha12 = np.asarray(alpha12, dtype=np.float64)
    _, ok, _ = scoring.alpha23(a12n, alpha12, c99)
    traj = scoring.joint3(np.maximum(a12n, 1e-12)[..., None], alpha12[..., None], theta, c99)
    return traj, ok


def kin_traj_mae(a12n_pred, alpha12_pred, traj_true, c99: float) -> float:
    """Traj-MAE of the FK trajectory of the predicted parameters against the truth (the 'Kin' curve)."""
    traj, _ = kin_trajectory(a12n_pred, alpha12_pred, c99)
    return traj_mae(traj, traj_true)


def _a12n(pred: dict):
    if "a12n" in pred:
        return pred["a12n"]
    warnings.warn(
        'summary(pred): pred["a12"] is deprecated: name normalized a12 "a12n"', DeprecationWarning, stacklevel=3
    )
    return pred["a12"]


def summary(pred: dict, ds, *, with_kin: bool = True) -> dict:
    """All metrics of predictions ``pred`` (a12n, alpha12, optional trajectory/velocity) on ``ds``."""
    a12n = _a12n(pred)
    out = {
        "a12_mae": a12_mae(a12n, ds.a12n),
        "alpha12_mae": alpha12_mae(pred["alpha12"], ds.alpha12),
    }
    out["param_mae"] = 0.5 * (out["a12_mae"] + out["alpha12_mae"])
    if pred.get("trajectory") is not None:
        out["traj_mae"] = traj_mae(pred["trajectory"], ds.trajectory)
    if pred.get("velocity") is not None:
        out["vel_mae"] = vel_mae(pred["velocity"], ds.velocity)
    if with_kin:
        out["kin_traj_mae"] = kin_traj_mae(a12n, pred["alpha12"], ds.trajectory, ds.c99)
        fit, ok = scoring.waypoint_fit(np.maximum(a12n, 1e-12), pred["alpha12"], ds.features[..., :3], ds.c99)
        out["waypoint_fit_median"] = float(np.median(fit))
        out["feasible_fraction"] = float(np.mean(ok))
    return out
