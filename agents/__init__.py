"""Bennett linkage synthesis: one ``synthesize()`` over exact, search, local, amortized and prior methods.

>>> import agents
>>> from ocon_env.scoring import features
>>> w = features(0.3, 1.0, c99=41.0)              # (3, 7) waypoint features of a known mechanism
>>> r = agents.synthesize(w, "analytic", c99=41.0)
>>> bool(r.success), round(float(r.a12n), 12), round(float(r.alpha12), 12)
(True, 0.3, 1.0)
"""

from __future__ import annotations

from .output import SolverOutput
from .path_solutions import PathSolution
from .path_synthesis import path_methods, synthesize_path
from .prior import MethodUnavailable
from .problem import Problem, make_problem
from .registry import DEFAULT_FIT_TOL, describe, get_method, methods, synthesize
from .result import PathResult, SynthesisResult

__all__ = [
    "DEFAULT_FIT_TOL",
    "MethodUnavailable",
    "Problem",
    "SolverOutput",
    "SynthesisResult",
    "describe",
    "get_method",
    "make_problem",
    "methods",
    "synthesize",
    "OConNetPolicy",
    "PathResult",
    "PathSolution",
    "path_methods",
    "synthesize_path",
]


def __getattr__(name: str):
    if name == "OConNetPolicy":
        from .policy import OConNetPolicy

        return OConNetPolicy
    if name == "policy":
        import importlib

        return importlib.import_module(".policy", __name__)
    raise AttributeError(f"module 'agents' has no attribute {name!r}")
