"""The synthesis reference rows of ``ocon evaluate`` and ``ocon table``: ``agents.synthesize`` on the model's inputs.

``agents`` sits above ``ocon_net`` in the data flow (kinematics -> dataset -> model -> agents -> benchmarks), so
``ocon_net.evaluate`` does not import it: the command line passes :func:`synthesis_rows` in
(``ocon_net.evaluate.run(..., synthesis_rows=...)``, ``ocon_net.table.run_table(..., synthesis_rows=...)``).
"""

from __future__ import annotations

import numpy as np

from .registry import synthesize

SYNTHESIS_REFERENCES = (
    ("ref: nearest neighbour + LM (agents atlas+lm)", "atlas+lm"),
    ("ref: analytic inverse (agents analytic)", "analytic"),
)
"""(row label, registry method) of each synthesis reference row, in table order."""


def synthesis_reference(method: str, ds) -> dict:
    """The metrics of ``synthesize(ds.features, method)`` on a dataset split (``ocon_env.metrics.summary``).

    The inputs are the dataset's stored (low-passed) features, exactly what the model sees, so these rows are
    not the round-off figures of ``ocon bench`` (exact FK targets).
    """
    from ocon_env.metrics import summary

    res = synthesize(ds.features, method=method, c99=ds.c99)
    return summary({"a12n": np.asarray(res.a12n), "alpha12": np.asarray(res.alpha12)}, ds)


def synthesis_rows(ds) -> dict[str, dict]:
    """Every synthesis reference row on a dataset split, label -> metrics, in table order."""
    return {label: synthesis_reference(method, ds) for label, method in SYNTHESIS_REFERENCES}
