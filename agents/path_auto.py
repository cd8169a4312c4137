"""``ocon synthesize-path``'s default method, ``auto``: the learned starts first, the search last, each stage
only while the problem is unsolved and while the fit still falls.

1. ``oconnet+lm``: the path prior's hypotheses refined by LM (a tenth of a second to a second);
2. ``atlas+lm``: the path atlas's nearest designs refined by LM; the atlas (:data:`AUTO_ATLAS_SIZE`
   entries) is built once, with a progress bar, and cached;
3. ``multistart_lm`` from the best design so far, then random starts.

The stopping rule, with its reason written: the fit no longer falls. Inside every LM stage a row stops
once its fit falls less than ``stall[1]`` x over ``stall[0]`` of its iterations
(:class:`agents.lm_engine.FitStalls`): a row converging to a solution falls by orders of magnitude in a
few iterations, a row crawling towards a limit it cannot reach does not (measured: six collinear points,
whose fit only nears 0 as the design's scale grows without bound, fell as 1 / evaluations from 5e-4 to
7e-7 in 8,000 evaluations and 7 s; the rule ends that in about 1 s). The atlas is still tried after the
prior (its starts are others), but once the best design of the learned stages ended that way,
``multistart_lm`` is not run: it would start from that design (measured on the collinear points: 200
starts, 277,000 evaluations and 4 minutes for a fit of 1.3e-7). The cost, measured on 50 held-out
problems at N = 6 (seed 77000, a 100,000-entry atlas): 49 solved in 134 s against 50 in 284 s without
the rule; the one lost was a near miss (fit 7.4e-8 whose LM fell 2x per 2,000 evaluations, like the
collinear points' crawl) that multistart_lm's random starts solved after 142 s. The message says how to
search on.

Without the path prior (not shipped in this install) only ``multistart_lm`` runs. Waypoints whose
canonical frame the points do not fix (collinear, a circle, a plane of symmetry: ``Canonical.degeneracy``)
get a one-line note first: the learned starts are drawn in that frame.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from ocon_env import path as P

from . import path_atlas
from .path_prior import path_prior_available
from .path_solutions import n_solved
from .path_synthesis import synthesize_path

AUTO_ATLAS_SIZE = 100_000
"""Entries of the atlas ``auto`` builds on first need: about 20 s on two cores (a million: about 3
minutes; ``agents.path_atlas.ATLAS_SIZE``, the methods' default, which ``ocon bench --full`` uses). The
README's study, 100 held-out problems a size: after LM, 100,000 entries do as well as a million
(``atlas+lm`` 89 % / 96 % solved at N = 6 / 8 against 86 % / 98 %; ``oconnet+atlas+lm`` 95 % / 100 %
against 94 % / 99 %)."""
ATLAS_RATE = 5_000
"""Atlas entries built per second on two cores (for the message before a build)."""
STALL = (200, 2.0)
"""(window, factor) of the LM stages' stopping rule (module docstring). Measured on 50 held-out problems
(seed 77000) with ``oconnet+lm`` alone: 38 -> 37 solved at N = 6 and 42 -> 41 at N = 8, in half the time
(31 -> 16 s and 22 -> 16 s for the 50); (100, 2.0) lost 2 and 7."""


def synthesize_path_auto(
    waypoints,
    *,
    timing: str = "free",
    frame: str = "world",
    n_solutions: int = 1,
    rng=0,
    budget: int | None = None,
    starts: int = 200,
    progress: bool = False,
    atlas_size: int = AUTO_ATLAS_SIZE,
    stall: tuple | None = STALL,
    report: Callable[[str], None] = print,
):
    """The ``auto`` pipeline (module docstring) on waypoints (N, 3); ``report`` gets one line per stage and
    per stopping decision. Returns the best stage's ``PathResult`` (lowest fit).

    Args:
        timing, frame, n_solutions, rng, budget: as ``agents.synthesize_path`` (``budget`` per stage).
        starts, progress: ``multistart_lm``'s random starts at most, and its progress bar.
        atlas_size: entries of the atlas ``atlas+lm`` uses (built once, then cached).
        stall: the LM stages' (window, factor), or None for no stall rule.
    """
    w = np.asarray(waypoints, dtype=np.float64)
    kw = dict(timing=timing, frame=frame, n_solutions=n_solutions, rng=rng, budget=budget)
    note = P.canonicalize(w).degeneracy if w.ndim == 2 and len(w) >= 2 else ""
    if note:
        report(f"note: {note}")
    best = None
    if path_prior_available():
        for method, opts in (("oconnet+lm", {}), ("atlas+lm", {"size": int(atlas_size)})):
            if best is not None:
                report(f"auto: {best.method} left it unsolved (best fit {best.fit:.3g}): trying the path atlas")
                _announce_atlas(int(atlas_size), report)
            res = synthesize_path(w, method, stall=stall, **kw, **opts)
            report(_line(method, res))
            if n_solved(res.solutions) >= n_solutions:
                return res
            best = res if best is None or res.fit < best.fit else best
        if getattr(best, "extras", {}).get("stalled"):
            report(
                f"auto: stopped: the best design's fit ({best.fit:.3g}, {best.method}) no longer falls under LM (less "
                f"than {stall[1]:g}x in its last {stall[0]} iterations), so multistart_lm, which would start from it, is "
                "not run (--method multistart_lm searches on from random starts)"
            )
            return best
    else:
        report("oconnet+lm: the path prior is not shipped in this install; searching with multistart_lm")
    x0 = None if best is None else best.design
    res = synthesize_path(w, "multistart_lm", x0=x0, starts=starts, progress=progress, **kw)
    report(_line("multistart_lm", res))
    return res if best is None or res.fit <= best.fit else best


def _announce_atlas(size: int, report) -> None:
    """A line before the atlas is built (it is cached afterwards; the build shows a progress bar)."""
    if not path_atlas.cache_path(size, 0, path_atlas.DEFAULT_PRIOR).is_file():
        report(
            f"atlas+lm: building the path atlas ({size:,} designs, about {max(size // ATLAS_RATE, 1)} s, once; then "
            "cached; --atlas-size sets its size)"
        )


def _line(method: str, res) -> str:
    return f"{method}: {res.message} ({res.nfev} design evaluations, {res.wall_time:.2f} s)"


__all__ = ["AUTO_ATLAS_SIZE", "STALL", "synthesize_path_auto"]
