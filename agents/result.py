"""What every synthesis method returns, for both tasks, shaped like scipy's ``OptimizeResult``.

:class:`Result` is the base: the per-method ``extras`` read as attributes, ``keys()``, and the success
threshold :data:`SUCCESS_FIT`. :class:`SynthesisResult` answers the paper's task (``agents.synthesize``),
:class:`PathResult` path synthesis (``agents.synthesize_path``); each front door builds its result in one
place from what the solver returned (``agents.output``).
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields
from typing import Any

import numpy as np

from ocon_env.path import Design

SUCCESS_FIT = 1e-9
"""A noise-free problem is solved at a fit <= this, in either task (the paper's task: ``synthesize``'s
default ``fit_tol``; path synthesis: relative fit, DESIGN.md section 8)."""

_CORE = ("a12", "alpha12", "a12n", "fit", "success", "message", "nfev", "nit")
_SHAPE = ("x",)  # per-problem fields after the core ones


class Result:
    """The base of both result types: ``fit``, ``success``, ``message``, ``nfev``, ``wall_time`` and
    ``method`` are fields of every result, and ``extras`` (per-method additions) read as attributes."""

    extras: dict

    def __getattr__(self, name: str):
        # only reached for names that are not fields: read them from extras
        extras = self.__dict__.get("extras", {})
        if name in extras:
            return extras[name]
        raise AttributeError(f"{type(self).__name__} has no field or extra {name!r}")

    def keys(self) -> list[str]:
        return [f.name for f in fields(self) if f.name != "extras"] + list(self.extras)


@dataclass
class SynthesisResult(Result):
    """The mechanism a method proposes for a waypoint problem, verified by forward kinematics.

    For one problem every field is a scalar; for a batch of B problems (``waypoints`` of shape
    (B, N, k)) the per-problem fields are arrays of shape (B,) and ``message`` is a list of B strings.
    ``result[i]`` gives the i-th problem's result; ``len(result)`` is B.

    Attributes:
        a12: raw a12 (the scale a12 + a23 = 1); None for another family.
        alpha12: twist alpha12 in radians, in [0, 2 pi); None for another family.
        a12n: normalized a12 / a23 / c99 (the dataset's and O-ConNet's units); None for another family.
        fit: waypoint fit of the returned mechanism (RMS distance, normalized units), recomputed
            by ``ocon_env.scoring.waypoint_fit`` after the method returned (another family:
            ``ocon_env.protocol.Protocol(mechanism, c99).waypoint_fit``); infeasible mechanisms
            score ``INFEASIBLE_FIT + excess`` (another family: ``INFEASIBLE_FIT``).
        success: the mechanism is feasible and ``fit <= fit_tol`` (default :data:`SUCCESS_FIT`).
        message: why the method stopped, and whether the fit tolerance was met.
        nfev: FK evaluations (one proposal scored on all waypoints counts once), summed over stages.
        nit: iterations (method-specific: generations, LM steps, ...).
        wall_time: seconds for the whole call (a batch: for all problems together).
        method: the registry name that produced the result.
        extras: per-method additions (``feasible``, ``converged``, ``x0``, ``twin_ambiguous``,
            ``stages``, ...), also readable as attributes.
        x: the raw shape in the family's shape space, (k,) or (B, k): Bennett's (a12, alpha12), Goldberg's
            (beta, alpha, gamma), ...
        mechanism: the family's name (``ocon_env.mechanisms.names()``).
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
    x: Any = None
    mechanism: str = "bennett"

    @property
    def batched(self) -> bool:
        return np.ndim(self.fit) > 0

    def __len__(self) -> int:
        if not self.batched:
            raise TypeError("a single-problem SynthesisResult has no len()")
        return int(np.shape(self.fit)[0])

    def __getitem__(self, i: int) -> SynthesisResult:
        """The i-th problem of a batched result, as a single-problem result."""
        if not self.batched:
            raise TypeError("a single-problem SynthesisResult cannot be indexed")
        values = {k: _item(getattr(self, k), i) for k in _CORE + _SHAPE}
        extras = {k: _item(v, i, len(self)) for k, v in self.extras.items()}
        return SynthesisResult(
            **values, wall_time=self.wall_time, method=self.method, extras=extras, mechanism=self.mechanism
        )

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


@dataclass(frozen=True)
class PathSolution:
    """One distinct solution of a path problem: the design, its relative fit, the theta1 of each waypoint,
    and its compactness (largest link length / rho: how big the linkage is against the task)."""

    design: Design
    fit: float
    theta: np.ndarray
    compactness: float


@dataclass
class PathResult(Result):
    """``synthesize_path``'s answer for one waypoint set (DESIGN.md section 10), the best solution first.

    Attributes:
        design: the best design (None when the method returned none).
        fit: its relative fit (section 8), recomputed on the Design object itself.
        success: ``fit <= SUCCESS_FIT``.
        theta: each waypoint's theta1 on the best design's curve.
        solutions: the distinct solutions found, best first (:class:`PathSolution`).
        nfev: design evaluations, counted exactly.
        wall_time: seconds (a batch solved in one call: the batch's time / B).
        message: whether it was solved, how many starts and evaluations it took.
        method: the path method's name; timing, frame: the problem's.
        extras: ``starts`` and the method's own additions (``polished``, ``hypotheses``, ``batch``, ...).
    """

    design: Design | None
    fit: float
    success: bool
    theta: np.ndarray | None
    solutions: list[PathSolution]
    nfev: int
    wall_time: float
    message: str
    method: str
    timing: str
    frame: str
    extras: dict = field(default_factory=dict)

    def __repr__(self) -> str:
        d = self.design
        shape = "none" if d is None else f"a12={d.a12:.6g}, alpha12={d.alpha12:.6g}, scale={d.scale:.6g}"
        return (
            f"PathResult(method={self.method!r}, fit={self.fit:.3g}, success={self.success}, {shape}, "
            f"solutions={len(self.solutions)}, nfev={self.nfev}, wall_time={self.wall_time:.3g} s, "
            f"message={self.message!r})"
        )


def _item(value, i: int, n: int | None = None):
    if isinstance(value, np.ndarray) and value.ndim > 0 and (n is None or value.shape[0] == n):
        out = value[i]
        return out.item() if isinstance(out, np.generic) else out
    if isinstance(value, list) and (n is None or len(value) == n):
        return value[i]
    return value
