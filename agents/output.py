"""The solver contract: what every solver returns to its front door, which builds the result in one place.

* :class:`SolverOutput` (the paper's task): a solver proposes parameters for B problems in normalized
  units; the registry then wraps alpha12, replaces non-finite proposals (:func:`fallback`), re-scores
  them with the shared scorer and returns a ``SynthesisResult``. A family other than Bennett proposes raw
  shapes ``x`` (B, k) instead (``a12n``, ``alpha12`` None), re-scored by ``ocon_env.protocol.Protocol``.
* :class:`PathSolverOutput` (path synthesis): a solver hands back one problem's distinct solutions
  (``agents.path_solutions``), its evaluations and starts; ``synthesize_path`` builds the ``PathResult``.

Solvers never build a result themselves.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .problem import TWO_PI
from .result import PathSolution

FALLBACK_NOTE = "non-finite parameters replaced by a12 = 0.5, alpha12 = pi/2"


def fallback(a12n, alpha12, ok, c99: float) -> tuple[np.ndarray, np.ndarray]:
    """Where ``ok`` is False, the domain's centre instead: raw a12 = 0.5 (a12n = 1 / c99), alpha12 = pi/2."""
    return np.where(ok, a12n, 1.0 / c99), np.where(ok, alpha12, 0.5 * np.pi)


def join_note(note: str, message: str) -> str:
    """A solver's stop message with a note about its start (``"message; note"``), or the message alone."""
    return f"{message}; {note}" if note else message


@dataclass
class SolverOutput:
    """Proposals of one solver for B problems, before the registry verifies and scores them.

    Attributes:
        a12n: (B,) normalized a12 (Bennett; None for another family).
        alpha12: (B,) alpha12 in radians (the registry wraps it into [0, 2 pi)) (Bennett; None otherwise).
        nfev: (B,) FK evaluations per problem.
        nit: (B,) iterations per problem (method-specific).
        messages: B strings, why the solver stopped.
        converged: (B,) the solver's own convergence flag.
        extras: per-method additions, copied into ``SynthesisResult.extras``.
        x: (B, k) raw shapes of a family other than Bennett (``agents.family_problem``), else None.
    """

    a12n: np.ndarray | None
    alpha12: np.ndarray | None
    nfev: np.ndarray
    nit: np.ndarray
    messages: list[str]
    converged: np.ndarray
    extras: dict = field(default_factory=dict)
    x: np.ndarray | None = None

    @classmethod
    def empty(cls, n: int) -> SolverOutput:
        """An output for ``n`` problems to fill one problem at a time with :meth:`set`."""
        return cls(
            a12n=np.zeros(n),
            alpha12=np.zeros(n),
            nfev=np.zeros(n, int),
            nit=np.zeros(n, int),
            messages=[""] * n,
            converged=np.zeros(n, bool),
        )

    @classmethod
    def failed(cls, n: int, c99: float, message: str) -> SolverOutput:
        """The output of a solver that raised: the :func:`fallback` proposal for all ``n`` problems."""
        a12n, alpha12 = fallback(np.zeros(n), np.zeros(n), np.zeros(n, bool), c99)
        return cls(
            a12n=a12n,
            alpha12=alpha12,
            nfev=np.zeros(n, int),
            nit=np.zeros(n, int),
            messages=[message] * n,
            converged=np.zeros(n, bool),
        )

    def set(self, i: int, a12n, alpha12, nfev, nit, message: str, converged) -> None:
        """Problem ``i``'s proposal and counts (alpha12 wrapped into [0, 2 pi))."""
        self.a12n[i], self.alpha12[i] = a12n, np.mod(alpha12, TWO_PI)
        self.nfev[i], self.nit[i], self.messages[i], self.converged[i] = nfev, nit, message, converged


@dataclass
class PathSolverOutput:
    """What a path solver returns for one problem, before ``synthesize_path`` builds the ``PathResult``.

    Attributes:
        solutions: the distinct solutions found, best first (built by ``agents.path_solutions``).
        nfev: design evaluations, counted exactly (rankings, searches and LM together).
        starts: the starting points refined (0 for a method that only proposes).
        extras: per-method additions (``polished``, ``hypotheses``, ``status``, ...), copied into
            ``PathResult.extras`` after ``starts``.
    """

    solutions: list[PathSolution]
    nfev: int
    starts: int
    extras: dict = field(default_factory=dict)
