"""``SolverOutput``: what every solver returns to ``synthesize()``, built in one place.

A solver proposes parameters for B problems in normalized units; the registry then wraps alpha12,
replaces non-finite proposals (:func:`fallback`), re-scores them with the shared scorer and returns a
``SynthesisResult``. Solvers never build a ``SynthesisResult`` themselves.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .problem import TWO_PI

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
        a12n: (B,) normalized a12.
        alpha12: (B,) alpha12 in radians (the registry wraps it into [0, 2 pi)).
        nfev: (B,) FK evaluations per problem.
        nit: (B,) iterations per problem (method-specific).
        messages: B strings, why the solver stopped.
        converged: (B,) the solver's own convergence flag.
        extras: per-method additions, copied into ``SynthesisResult.extras``.
    """

    a12n: np.ndarray
    alpha12: np.ndarray
    nfev: np.ndarray
    nit: np.ndarray
    messages: list[str]
    converged: np.ndarray
    extras: dict = field(default_factory=dict)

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
