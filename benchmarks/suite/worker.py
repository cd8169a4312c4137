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


def run_each(n: int, call, out: dict, record, warmup=None) -> None:
    """The per-problem loop both tasks' runners share: an optional burn-in call (imports, model loading;
    its problem-level failure is left to the real call), then ``call(j)`` for each problem j, timed into
    ``out["wall_ms"]`` and passed to ``record(out, j, result)``. A problem that raises is recorded as an
    error message (unsolved); a method that cannot run at all re-raises; every problem failing raises."""
    import time

    if warmup is not None:
        try:
            warmup()
        except Exception as exc:  # noqa: BLE001 - a problem-level failure is reported by the real call below
            if is_method_error(exc):
                raise
    failures = []
    for j in range(n):
        t0 = time.perf_counter()
        try:
            r = call(j)
        except Exception as exc:  # noqa: BLE001 - one problem failed: recorded as unsolved
            if is_method_error(exc):
                raise
            out["message"][j] = f"error: {type(exc).__name__}: {exc}"
            failures.append(out["message"][j])
            continue
        out["wall_ms"][j] = 1e3 * (time.perf_counter() - t0)
        record(out, j, r)
    if n and len(failures) == n:
        raise RuntimeError(f"every problem of the shard failed; first: {failures[0]}")
