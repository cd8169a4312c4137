"""``SynthesisResult``: what every synthesis method returns, shaped like scipy's ``OptimizeResult``."""

from __future__ import annotations

from dataclasses import dataclass, field, fields
from typing import Any

import numpy as np

_CORE = ("a12", "alpha12", "a12n", "fit", "success", "message", "nfev", "nit")


@dataclass
class SynthesisResult:
    """The mechanism a method proposes for a waypoint problem, verified by forward kinematics.

    For one problem every field is a scalar; for a batch of B problems (``waypoints`` of shape
    (B, N, k)) the per-problem fields are arrays of shape (B,) and ``message`` is a list of B strings.
    ``result[i]`` gives the i-th problem's result; ``len(result)`` is B.

    Attributes:
        a12: raw a12 (the scale a12 + a23 = 1).
        alpha12: twist alpha12 in radians, in [0, 2 pi).
        a12n: normalized a12 / a23 / c99 (the dataset's and O-ConNet's units).
        fit: waypoint fit of the returned mechanism (RMS distance, normalized units), recomputed
            by ``ocon_env.scoring.waypoint_fit`` after the method returned; infeasible mechanisms
            score ``INFEASIBLE_FIT + excess``.
        success: the mechanism is feasible and ``fit <= fit_tol`` (default 1e-9).
        message: why the method stopped, and whether the fit tolerance was met.
        nfev: FK evaluations (one proposal scored on all waypoints counts once), summed over stages.
        nit: iterations (method-specific: generations, LM steps, ...).
        wall_time: seconds for the whole call (a batch: for all problems together).
        method: the registry name that produced the result.
        extras: per-method additions (``feasible``, ``converged``, ``x0``, ``twin_ambiguous``,
            ``stages``, ...), also readable as attributes.
    """

    a12: Any
    alpha12: Any
    a12n: Any
    fit: Any
    success: Any
    message: Any
    nfev: Any
    nit: Any
    wall_time: float
    method: str
    extras: dict = field(default_factory=dict)

    def __getattr__(self, name: str):
        # only reached for names that are not fields: read them from extras
        extras = self.__dict__.get("extras", {})
        if name in extras:
            return extras[name]
        raise AttributeError(f"SynthesisResult has no field or extra {name!r}")

    @property
    def batched(self) -> bool:
        return np.ndim(self.a12) > 0

    def __len__(self) -> int:
        if not self.batched:
            raise TypeError("a single-problem SynthesisResult has no len()")
        return int(np.shape(self.a12)[0])

    def __getitem__(self, i: int) -> SynthesisResult:
        """The i-th problem of a batched result, as a single-problem result."""
        if not self.batched:
            raise TypeError("a single-problem SynthesisResult cannot be indexed")
        values = {k: _item(getattr(self, k), i) for k in _CORE}
        extras = {k: _item(v, i, len(self)) for k, v in self.extras.items()}
        return SynthesisResult(**values, wall_time=self.wall_time, method=self.method, extras=extras)

    def keys(self) -> list[str]:
        return [f.name for f in fields(self) if f.name != "extras"] + list(self.extras)

    def __repr__(self) -> str:
        width = max(len(k) for k in self.keys())
        lines = []
        for k in self.keys():
            v = getattr(self, k)
            text = np.array2string(v, threshold=8, precision=6) if isinstance(v, np.ndarray) else repr(v)
            if isinstance(v, list) and len(v) > 4:
                text = repr(v[:3])[:-1] + f", ... ({len(v)} items)]"
            lines.append(f"{k.rjust(width)}: {text}")
        return "\n".join(lines)


def _item(value, i: int, n: int | None = None):
    if isinstance(value, np.ndarray) and value.ndim > 0 and (n is None or value.shape[0] == n):
        out = value[i]
        return out.item() if isinstance(out, np.generic) else out
    if isinstance(value, list) and (n is None or len(value) == n):
        return value[i]
    return value
