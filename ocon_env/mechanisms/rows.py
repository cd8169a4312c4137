"""Named rows of one array: the container a family's path kernel keeps its per-design constants in."""

from __future__ import annotations

import numpy as np


class Rows:
    """Named rows of one array: ``r.d2`` is ``r.rows[0]`` and so on. Per-design constants and per-phase
    state live this way so that one fancy index expands or gathers all of them (:meth:`take`): on the
    small batches of a least-squares solver, the count of numpy calls, not their size, is the cost."""

    def __init__(self, names: tuple, rows: np.ndarray):
        self.names, self.rows = names, rows
        self.__dict__.update(zip(names, rows, strict=True))

    def take(self, idx) -> Rows:
        """The same rows at columns ``idx`` (an index array, or a mask)."""
        return Rows(self.names, self.rows[:, idx])

    def broadcast(self, extra: int) -> Rows:
        """Views with ``extra`` unit axes appended, to broadcast against arrays of that many more dimensions."""
        return Rows(self.names, self.rows[(...,) + (None,) * extra])
