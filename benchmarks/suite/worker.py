"""The worker side: :func:`run_task` runs one task in any process (this one, a pool worker, a Ray worker).

It sets the torch thread count, hands the task to its protocol's ``run_shard`` and turns any failure
into the result's ``error`` (for the whole shard; one bad problem is a per-problem message instead).
"""

from __future__ import annotations

import os
import time
import traceback

from . import protocol
from .plan import Task


def run_task(task: Task) -> dict:
    """Run one method on one shard of problems; returns predictions, counts and timings (JSON-able).

    Never raises: a failure becomes ``error`` (for the whole shard) or a per-problem message.
    """
    t_start = time.perf_counter()
    if task.threads:
        import torch

        torch.set_num_threads(int(task.threads))
    proto = protocol.get(task.task)
    out = dict(method=task.method, idx=list(task.idx))
    out.update(proto.empty_result(len(task)))
    out.update(ms_batched=None, batched_repeats=[], error=None, pid=os.getpid())
    try:
        proto.run_shard(task, out)
    except Exception as exc:  # noqa: BLE001 - recorded, the bench goes on
        out["error"] = f"{type(exc).__name__}: {exc}"
        out["traceback"] = traceback.format_exc(limit=6)
    out["task_seconds"] = time.perf_counter() - t_start
    return out


def is_method_error(exc: Exception) -> bool:
    """The method cannot run at all (missing artefact, unknown name or option), as opposed to one bad problem."""
    try:
        from agents.prior import MethodUnavailable
    except ImportError:
        MethodUnavailable = ()  # noqa: N806
    return (
        (MethodUnavailable and isinstance(exc, MethodUnavailable))
        or "unknown method" in str(exc)
        or "unknown option" in str(exc)
        or "unknown path method" in str(exc)
    )
