"""The two compiled functions a family supplies to the generic scorer, as numba function types.

``consts(params, out) -> float``: the per-design constants of a shape and coupler point (``params``:
the k shape numbers then q (3,)) written to ``out`` (at most :data:`MAX_CONSTS`); returns a value < 0
for a feasible shape, else the fit penalty's excess (>= 0: the design scores INFEASIBLE_FIT + it).

``point(c, theta, level, out)``: the tracked point of the family's coupler frame in the base frame at
input angle theta, from the constants ``c``: level 0 writes p (out[0:3]); level 1 also dp/dtheta
(out[3:6]) and d2p/dtheta2 (out[6:9]); level 2 also dp/dshape_j (out[9 + 3 j : 12 + 3 j], j < k) and
dp/dq_i (out[9 + 3 k + 3 i : 12 + 3 k + 3 i]).

Both are ``numba.cfunc`` (C function pointers): the scorer and the LM take them as arguments, so one
compiled (and cached) kernel serves every family.
"""

from __future__ import annotations

from numba import types

MAX_CONSTS = 64
MAX_SHAPE = 6
POINT_SIZE = 9 + 3 * (MAX_SHAPE + 3)
CONSTS_SIG = types.float64(types.CPointer(types.float64), types.CPointer(types.float64))
POINT_SIG = types.void(types.CPointer(types.float64), types.float64, types.int64, types.CPointer(types.float64))
