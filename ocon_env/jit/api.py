"""The compiled kernels' Python entry points: the families (:data:`FAMILIES`) and :func:`fit`.

Import this module only where numba is present (``ocon_env.jit.enabled()``).
"""

from __future__ import annotations

import os
import warnings
from dataclasses import dataclass

import numba
import numpy as np
from numba.core.errors import NumbaExperimentalFeatureWarning

from .. import path as P
from . import cache

cache.check()  # before the kernels load from numba's cache

from . import bennett, goldberg5r  # noqa: E402
from .scorer import score_batch, score_serial  # noqa: E402

if "NUMBA_THREADING_LAYER" not in os.environ:
    # numba's OpenMP layer leaves its threads spinning after each parallel region, which on 2 cores starved
    # the path prior's torch forward pass (its layer_norm and gelu calls took 20 ms each: 3.5 s of a 4.6 s
    # profile of five oconnet+atlas+lm calls); the workqueue layer's threads sleep. Chosen before any
    # parallel region starts; NUMBA_THREADING_LAYER overrides it.
    numba.config.THREADING_LAYER = "workqueue"

_NOTE = """The kernels take the families' functions as first-class function values, which numba calls
experimental and warns about on each compile; it is what lets one cached kernel serve every family."""


@dataclass(frozen=True)
class Family:
    """A family's compiled functions for the generic kernels (:mod:`.signatures`).

    Attributes:
        name: the registry name (``ocon_env.mechanisms.get``).
        consts, point: its cfuncs; k: its shape size (designs are k + 10 numbers).
        n_samples: the dense grid its numpy scorer uses (Bennett's ``ocon_env.path``: 64;
            ``ocon_env.family_path``: 128).
    """

    name: str
    consts: object
    point: object
    k: int
    n_samples: int


FAMILIES = {
    "bennett": Family("bennett", bennett.consts, bennett.point, bennett.SHAPE_SIZE, P.N_SAMPLES),
    "goldberg5r": Family("goldberg5r", goldberg5r.consts, goldberg5r.point, goldberg5r.SHAPE_SIZE, 128),
}
"""The families with a closed-form curve point (Bricard has none: see the package docstring)."""


PARALLEL_MIN = 16
"""Designs (or LM rows) below which a call runs in the calling thread: starting a parallel region costs tens
of microseconds on a quiet machine and milliseconds on an oversubscribed one (measured here: one design's
evaluation took 4.7 ms through the parallel kernel at load 11 on 2 cores, against 0.8 ms of numpy)."""


def family(name: str) -> Family:
    if name not in FAMILIES:
        raise ValueError(f"no compiled path kernel for family {name!r}; families: {sorted(FAMILIES)}")
    return FAMILIES[name]


def fit(designs, waypoints, frame: str = "world", *, family_name: str = "bennett", jacobian: bool = False,
        n_samples: int | None = None, newton_steps: int = P.NEWTON_STEPS) -> P.PathFit:  # fmt: skip
    """The compiled twin of ``ocon_env.path.fit(designs, waypoints, "free", frame, jacobian=...)`` for any
    family of :data:`FAMILIES`: designs (..., k + 10), waypoints (..., N, 3), broadcast; a :class:`PathFit`
    (``phase`` None; ``jacobian`` (..., N, 3, k + 10))."""
    fam = family(family_name)
    if frame not in P.FRAMES:
        raise ValueError(f"frame must be one of {P.FRAMES}, got {frame!r}")
    nx = fam.k + 10
    x = np.asarray(designs, dtype=np.float64)
    w = np.asarray(waypoints, dtype=np.float64)
    if x.shape[-1:] != (nx,) or w.ndim < 2 or w.shape[-1] != 3:
        raise ValueError(f"designs must be (..., {nx}) and waypoints (..., N, 3), got {x.shape} and {w.shape}")
    if not (np.isfinite(x).all() and np.isfinite(w).all()):
        raise ValueError("designs and waypoints must be finite")
    n = w.shape[-2]
    batch = np.broadcast_shapes(x.shape[:-1], w.shape[:-2])
    xb = np.ascontiguousarray(np.broadcast_to(x, batch + (nx,)).reshape(-1, nx))
    wb = np.ascontiguousarray(np.broadcast_to(w, batch + (n, 3)).reshape(-1, n, 3))
    rho = P.waypoint_radius(wb)
    if not (rho > 0.0).all():
        raise ValueError("waypoints must not all coincide (rho = 0): the relative fit is undefined")
    samples = fam.n_samples if n_samples is None else int(n_samples)
    if samples < 5 or int(newton_steps) < 0:
        raise ValueError(f"n_samples must be >= 5 and newton_steps >= 0, got {samples}, {newton_steps}")
    m = len(xb)
    fits, ok = np.empty(m), np.empty(m, dtype=np.bool_)
    theta, res = np.empty((m, n)), np.empty((m, n, 3))
    jac = np.empty((m, n, 3, nx) if jacobian else (m, 1, 3, nx))
    jt = np.empty((m, n, 3) if jacobian else (m, 1, 3))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", NumbaExperimentalFeatureWarning)  # see _NOTE
        kernel = score_batch if m >= PARALLEL_MIN else score_serial
        kernel(fam.consts, fam.point, fam.k, xb, wb, rho, samples, int(newton_steps), frame == "world", jacobian,
               fits, ok, theta, res, jac, jt)  # fmt: skip
    return P.PathFit(
        fit=fits.reshape(batch), feasible=ok.reshape(batch), theta=theta.reshape(batch + (n,)),
        residuals=res.reshape(batch + (n, 3)), rho=rho.reshape(batch), phase=None,
        jacobian=jac.reshape(batch + (n, 3, nx)) if jacobian else None,
        jacobian_theta=jt.reshape(batch + (n, 3)) if jacobian else None,
    )  # fmt: skip


def lm_solve(waypoints, rows, z, branch, *, frame: str = "world", max_nfev: int = 2000, lam0: float = 1e-3,
             xtol: float = 1e-15, ftol: float = 1e-15, fit_stop: float = 1e-15, min_gain: float = 1e-4,
             stop_after: int | None = None, solved_fit: float = 0.0, stall: tuple | None = None) -> dict:  # fmt: skip
    """Bennett's compiled Nielsen LM (:func:`.lm.solve`) on rows of problems: waypoints (B, N, 3), ``rows``
    (R,) each row's problem, z (R, 12) full Gate-1-safe coordinates and ``branch`` (R,) (both copied).

    Returns a dict of z, branch, cost, nfev, nit, status (R,) (``agents.lm_engine.Status`` values).
    ``stall``: (window, factor) of ``agents.lm_engine.FitStalls``, or None.
    """
    from .lm import solve

    fam = FAMILIES["bennett"]
    w = np.ascontiguousarray(waypoints, dtype=np.float64)
    rows = np.ascontiguousarray(rows, dtype=np.int64)
    z = np.array(z, dtype=np.float64, order="C")
    branch = np.array(branch, dtype=np.int64)
    free = np.arange(12) if frame == "world" else np.array([0, 1, 3, 4, 5])
    rho = P.waypoint_radius(w)
    n_rows = len(z)
    cost, nfev, nit = np.empty(n_rows), np.empty(n_rows, dtype=np.int64), np.empty(n_rows, dtype=np.int64)
    status = np.empty(n_rows, dtype=np.int64)
    window, factor = (0, 2.0) if stall is None else (int(stall[0]), float(stall[1]))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", NumbaExperimentalFeatureWarning)  # see _NOTE
        solve(fam.consts, fam.point, w, rho, rows, z, branch, free, frame == "world", fam.n_samples,
              P.NEWTON_STEPS, max(int(max_nfev), 1), float(lam0), float(xtol), float(ftol), float(fit_stop),
              -np.inf if min_gain is None else float(min_gain), 0 if stop_after is None else int(stop_after),
              float(solved_fit), window, factor, PARALLEL_MIN, cost, nfev, nit, status)  # fmt: skip
    return {"z": z, "branch": branch, "cost": cost, "nfev": nfev, "nit": nit, "status": status}
