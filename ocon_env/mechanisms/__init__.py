"""Over-constrained spatial linkages behind one :class:`Mechanism` interface (DESIGN.md sections 11, 13).

    >>> from ocon_env import mechanisms
    >>> mechanisms.names()
    ['bennett', 'goldberg5r', 'bricard-line', 'bricard-plane']
    >>> m = mechanisms.get("bennett")
    >>> x = m.sample(0, 5)                      # (5, 2) feasible shapes
    >>> m.loop_residual(x, 0.3).max() < 1e-12   # a plain D-H product closes
    True

Adding a family is one module here: subclass :class:`Mechanism` (shape space, feasibility, D-H table,
joint angles and rates, sampler, symmetries), create one instance and add it to ``_FAMILIES`` below;
tests/test_mechanisms.py then checks it like every other member.
"""

from __future__ import annotations

from .base import Mechanism, ShapeSpace, Symmetry, chain_frames, dh_transform, loop_residual_of
from .bennett import BENNETT
from .bricard import BRICARD_LINE, BRICARD_PLANE
from .goldberg5r import GOLDBERG5R

_FAMILIES: dict[str, Mechanism] = {m.name: m for m in (BENNETT, GOLDBERG5R, BRICARD_LINE, BRICARD_PLANE)}


def names() -> list[str]:
    """The registered family names, e.g. ``["bennett"]``."""
    return list(_FAMILIES)


def get(name) -> Mechanism:
    """The family called ``name`` (a :class:`Mechanism` passes through); ``ValueError`` listing the names."""
    if isinstance(name, Mechanism):
        return name
    try:
        return _FAMILIES[name]
    except (KeyError, TypeError):
        raise ValueError(f"unknown mechanism {name!r}; choose one of {names()}") from None


__all__ = ["Mechanism", "ShapeSpace", "Symmetry", "chain_frames", "dh_transform", "get", "loop_residual_of", "names"]
