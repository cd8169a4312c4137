"""Bennett linkage synthesis: one ``synthesize()`` over exact, search, local, amortized and prior methods.

>>> import agents
>>> from ocon_env.scoring import features
>>> w = features(0.3, 1.0, c99=41.0)              # (3, 7) waypoint features of a known mechanism
>>> r = agents.synthesize(w, "analytic", c99=41.0)
>>> bool(r.success), round(float(r.a12n), 12), round(float(r.alpha12), 12)
(True, 0.3, 1.0)

The public names load on first use (PEP 562), so ``import agents.cli`` (``ocon synthesize --help``) does not
import numpy; ``from agents import synthesize`` and ``agents.registry`` work as with eager imports.
"""

from __future__ import annotations

import importlib
import importlib.util

# public name -> the submodule that defines it
_NAMES = {
    "SolverOutput": "output",
    "PathSolution": "path_solutions",
    "path_methods": "path_synthesis",
    "synthesize_path": "path_synthesis",
    "MethodUnavailable": "prior",
    "Problem": "problem",
    "make_problem": "problem",
    "DEFAULT_FIT_TOL": "registry",
    "describe": "registry",
    "get_method": "registry",
    "methods": "registry",
    "synthesize": "registry",
    "PathResult": "result",
    "SynthesisResult": "result",
    "OConNetPolicy": "policy",  # imports torch
    "MOTION_METHODS": "motion",
    "MotionResult": "motion",
    "MotionSolution": "motion",
    "synthesize_motion": "motion",
}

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
    "MOTION_METHODS",
    "MotionResult",
    "MotionSolution",
    "synthesize_motion",
]


def __getattr__(name: str):
    if name in _NAMES:
        value = getattr(importlib.import_module(f".{_NAMES[name]}", __name__), name)
        globals()[name] = value  # later look-ups skip this function
        return value
    if not name.startswith("_") and importlib.util.find_spec(f"{__name__}.{name}") is not None:
        return importlib.import_module(f".{name}", __name__)  # a submodule, e.g. agents.registry
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__():
    return sorted({*globals(), *__all__})
