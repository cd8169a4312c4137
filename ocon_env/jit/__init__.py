"""Compiled kernels (numba) for path synthesis's hot path: the path scorer, its Jacobian and a batched LM.

numba is optional: every module of the package imports without it, and :func:`enabled` says whether the
compiled path is used (numba importable and the environment variable ``OCON_JIT`` not ``0``); where it
is absent the callers keep the numpy reference (:mod:`ocon_env.path`, ``agents.lm_engine``) and
:func:`enabled` prints a one-line note once.

The modules (imported only when numba is present; each imports only those listed before it):

    signatures  the two function types a family supplies (its constants, its curve point)
    rotation    rotation vectors -> R and the left Jacobian J_l (the scalar formulas of ocon_env.path)
    bennett     Bennett's curve point (closed form of ocon_env.mechanisms.bennett_path) and its
                Gate-1-safe coordinates (agents.path_coordinates' map)
    goldberg5r  Goldberg 5R's point on its coupler link 3 (closed form through the loop: (T4 T5)^-1)
    scorer      the generic scorer of one design (free timing: dense samples, the quartic vertex,
                Newton on theta kept in one cell, the sample check, residuals, fit, Jacobian), over
                a batch with prange
    lm          Levenberg-Marquardt (Nielsen damping from the SVD of the column-scaled Jacobian) over
                (problem, start) rows in Bennett's Gate-1-safe coordinates, with lm_engine's statuses,
                EnoughSolved, FitStalls and the fold crossing
    cache       numba's cache of the kernels dropped when any file they read changed
    api         the Python entry points: FAMILIES, fit, lm_solve (import it only where numba is present)

Bricard has no closed form for its curve (DESIGN.md section 11: it is traced by continuation), so it
has no compiled point function here; its scorer stays ocon_env.family_path's.
"""

from __future__ import annotations

import importlib.util
import os
import sys

AVAILABLE = importlib.util.find_spec("numba") is not None
"""Whether numba can be imported (it is a dependency; old installs and the GPU image may lack it)."""
ENV = "OCON_JIT"
"""Environment variable: ``0`` forces the numpy reference even where numba is present."""

_NOTED = []


def enabled() -> bool:
    """Whether the compiled kernels are used: numba present and ``OCON_JIT`` not ``0``."""
    if os.environ.get(ENV, "1").strip() == "0":
        return False
    if not AVAILABLE and not _NOTED:
        _NOTED.append(True)
        print("ocon_env.jit: numba is not installed; path synthesis runs on its numpy reference", file=sys.stderr)
    return AVAILABLE


__all__ = ["AVAILABLE", "ENV", "enabled"]
