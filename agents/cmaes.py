"""The one CMA-ES driver (pycma, ask/tell) with IPOP or BIPOP restarts, for both tasks' searches
(``agents.search``'s ``cma`` and ``agents.path_search``'s ``cma``).

The search runs in the unit box [0, 1]^d; the caller scores a whole generation in one call. pycma is
driven through its ask/tell interface with random numbers from the caller's generator (pycma's ``randn``
option; its ``seed`` option would reseed numpy's global generator), ``verb_log=0`` (else it writes
``outcmaes/`` into the working directory) and no output (DESIGN.md section 9).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np


@dataclass
class Run:
    """One CMA-ES run: its regime ("large": the IPOP sequence, "small": BIPOP's small populations), its
    population, why it stopped (pycma's reasons, or "budget"), its best point (unit box) and value, and
    the evaluations it spent."""

    regime: str
    popsize: int
    stop: str
    best: np.ndarray | None
    best_f: float
    evaluations: int


def options(
    popsize: int, rng: np.random.Generator, *, tolfun: float, tolx: float, ftarget: float | None = None
) -> dict:
    """pycma's options for one run in the unit box: quiet, no files, random numbers from ``rng``."""
    opts = {"bounds": [0.0, 1.0], "popsize": popsize, "randn": lambda *shape: rng.standard_normal(shape),
            "seed": np.nan, "verb_log": 0, "verbose": -9, "verb_disp": 0, "tolfun": tolfun, "tolx": tolx,
            "maxfevals": np.inf}  # fmt: skip
    if ftarget is not None:
        opts["ftarget"] = ftarget
    return opts


def restarts(
    score: Callable[[np.ndarray], np.ndarray],
    dim: int,
    rng: np.random.Generator,
    *,
    room: Callable[[], float],
    after_run: Callable[[Run], bool],
    first_mean=None,
    sigma0: float = 0.3,
    popsize: int | None = None,
    restarts: int = 9,
    restart: str = "ipop",
    incpopsize: float = 2.0,
    tolfun: float = 1e-11,
    tolx: float = 1e-11,
    ftarget: float | None = None,
) -> tuple[list[Run], int]:
    """CMA-ES runs until ``restarts`` runs after the first, ``after_run(run)`` says stop, or ``room()``
    (evaluations still allowed) cannot pay for the next run's first generation.

    Args:
        score: values (lam,) of a generation (lam, dim) of unit-box points, in one call.
        room: evaluations the search may still spend (read before each generation).
        after_run: called after each run with its :class:`Run`; True ends the search.
        first_mean: the first run's mean (unit box); later runs start from a uniform mean.
        sigma0: initial step (unit box); popsize: the first population (default pycma's 4 + 3 ln d).
        restart: "ipop" (each run doubles the population, ``incpopsize``) or "bipop" (Hansen 2009: the run
            goes to whichever regime has spent fewer evaluations, the large one (the IPOP sequence) or the
            small one (population lam0 (lam_large / (2 lam0))^(U^2), step sigma0 10^(-2 U), U uniform)).
        tolfun, tolx, ftarget: pycma's stopping tests.

    Returns:
        (runs, generations).
    """
    import cma

    if restart not in ("bipop", "ipop"):
        raise ValueError(f"cma: restart must be 'bipop' or 'ipop', got {restart!r}")
    lam0 = int(popsize) if popsize is not None else 4 + int(3 * math.log(dim))
    runs: list[Run] = []
    generations, n_large = 0, 0
    used_by = {"large": 0, "small": 0}  # BIPOP's bookkeeping: evaluations per regime
    for k in range(int(restarts) + 1):
        if k == 0:
            regime, lam, sigma = "large", lam0, sigma0
        elif restart == "ipop" or used_by["large"] <= used_by["small"]:
            n_large += 1
            regime, lam, sigma = "large", int(round(lam0 * incpopsize**n_large)), sigma0
        else:
            u, lam_large = rng.random(), lam0 * incpopsize**n_large
            lam = max(2, int(lam0 * (0.5 * lam_large / lam0) ** (u * u)))
            regime, sigma = "small", sigma0 * 10 ** (-2.0 * u)
        if room() < lam:
            break
        mean = first_mean if (k == 0 and first_mean is not None) else rng.random(dim)
        es = cma.CMAEvolutionStrategy(mean, sigma, options(lam, rng, tolfun=tolfun, tolx=tolx, ftarget=ftarget))
        best_f, best, spent = math.inf, None, 0
        while not es.stop() and room() >= lam:
            ys = es.ask()
            f = np.asarray(score(np.asarray(ys)))
            es.tell(ys, f.tolist())
            generations += 1
            spent += lam
            j = int(np.argmin(f))
            if f[j] < best_f:
                best_f, best = float(f[j]), np.asarray(ys[j])
        used_by[regime] += spent
        run = Run(regime, lam, ",".join(es.stop()) or "budget", best, best_f, spent)
        runs.append(run)
        if after_run(run):
            break
    return runs, generations


__all__ = ["Run", "options", "restarts"]
