"""The family path synthesis runs on, read through the :class:`~ocon_env.mechanisms.Mechanism` interface.

``MECHANISM`` is the Bennett member and ``KERNEL`` its path kernel (:mod:`ocon_env.mechanisms.bennett_path`):
the curve constants, curve points, their theta and shape derivatives and the scalar twins. No module of
this package writes a formula of the family itself.
"""

from __future__ import annotations

from .. import mechanisms

MECHANISM = mechanisms.get("bennett")
KERNEL = MECHANISM.path_kernel
