"""One evaluation counter and one budget exception for every solver that scores inside a foreign loop
(scipy's optimizers, pycma's ask/tell, MINPACK): the count is exact and the best point is kept, so a
search stopped by its budget still returns what it found."""

from __future__ import annotations

import math

import numpy as np


class BudgetExhausted(Exception):
    """The evaluation budget is spent (raised from inside a foreign loop, caught by the solver)."""


class Evaluations:
    """An exact count of evaluations against a cap, and the best point scored so far.

    Attributes:
        cap: evaluations allowed (inf: no cap); nfev: evaluations charged.
        best_f, best: the lowest value offered and its point (None before the first).
    """

    def __init__(self, cap: float | None = None):
        self.cap = math.inf if cap is None else cap
        self.nfev = 0
        self.best_f = math.inf
        self.best = None

    @property
    def left(self) -> float:
        """Evaluations that may still be charged."""
        return self.cap - self.nfev

    def take(self, count: int = 1) -> int:
        """Charge ``count`` evaluations, or as many as are left: how many were charged.

        Raises:
            BudgetExhausted: none is left (nothing is charged).
        """
        n = min(int(count), self.left)
        if n <= 0:
            raise BudgetExhausted
        self.nfev += int(n)
        return int(n)

    def offer(self, f: float, x) -> None:
        """Keep ``x`` as the best point when its value ``f`` is the lowest so far."""
        if f < self.best_f:
            self.best_f, self.best = float(f), np.array(x, copy=True)
