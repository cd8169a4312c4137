"""The one multistart driver, for both tasks' ``multistart_lm`` (``agents.search``: the paper's task,
``agents.path_search``: path synthesis): random starts refined by LM in blocks until the starts, the
budget, or the task's need for solutions runs out.

A task supplies how a block of starts is drawn and how it is refined: the paper's task draws all its
starts in one block and refines them in one batched ``lm_batch`` call (a share of the budget each); path
synthesis draws one start at a time and refines it with scipy's ``lm`` until it holds ``n_solutions``
distinct solved designs.
"""

from __future__ import annotations

import math
from collections.abc import Callable


def multistart(
    draw: Callable[[int, bool], object],
    refine: Callable[[object, float], int],
    *,
    starts: int,
    block: int,
    budget: float = math.inf,
    enough: Callable[[], bool] = lambda: False,
) -> tuple[int, int]:
    """Blocks of starts, each drawn by ``draw(k, first)`` (``first``: the first block, where a given x0 goes)
    and refined by ``refine(block, left) -> evaluations used`` (``left``: what the budget still allows),
    until ``starts`` starts are refined, the budget is spent, or ``enough()``.

    Returns:
        (starts refined, evaluations).
    """
    done = spent = 0
    while done < starts and spent < budget:
        k = min(int(block), int(starts) - done)
        spent += refine(draw(k, done == 0), budget - spent)
        done += k
        if enough():
            break
    return done, spent


__all__ = ["multistart"]
