"""Executors: run tasks in this process, in a local process pool, or on Ray, yielding results as they finish.

Every executor calls :func:`benchmarks.suite.worker.run_task` (looked up when the run starts, so a
test can replace it). A worker that dies is recorded as a failed shard (and re-run by Ray up to
:data:`RAY_MAX_RETRIES` times first); the run goes on.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from contextlib import contextmanager

from . import worker
from .config import BenchConfig
from .plan import Task

RAY_MAX_RETRIES = 3
"""Re-runs of a shard whose Ray worker process died (Ray's system-failure retries)."""


def execute(tasks: list[Task], config: BenchConfig) -> Iterator[tuple[Task, dict]]:
    """Yield (task, result) as tasks finish: in-process (``workers`` 1), a process pool, or Ray."""
    if not tasks:
        return
    if config.executor == "ray":
        yield from _execute_ray(tasks, config)
    elif config.workers <= 1:
        yield from _execute_serial(tasks)
    else:
        yield from _execute_pool(tasks, config.workers)


def _failed(task: Task, what: str, exc: BaseException) -> dict:
    return dict(method=task.method, idx=list(task.idx), error=f"{what}: {type(exc).__name__}: {exc}")


_BLAS_THREADS = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")


@contextmanager
def _one_blas_thread():
    """One worker per core, each with a one-thread BLAS: spawned children read these variables when they
    import numpy. Two workers with OpenBLAS's default thread count oversubscribe 2 cores, and the LM's
    batched SVDs then ran up to 200x slower (measured on a loaded 2-core machine). A value the user set is
    kept; this process's environment is restored after."""
    saved = {v: os.environ.get(v) for v in _BLAS_THREADS}
    for v in _BLAS_THREADS:
        os.environ.setdefault(v, "1")
    try:
        yield
    finally:
        for v, old in saved.items():
            if old is None:
                os.environ.pop(v, None)


def _execute_serial(tasks):
    run_task = worker.run_task
    for t in tasks:
        yield t, run_task(t)


def _execute_pool(tasks, workers: int):
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor, as_completed

    run_task = worker.run_task
    pool = ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("spawn"))
    try:
        with _one_blas_thread():  # the workers start while the shards are submitted
            futures = {pool.submit(run_task, t): t for t in tasks}
        for fut in as_completed(futures):
            t = futures[fut]
            try:
                res = fut.result()
            except Exception as exc:  # noqa: BLE001 - a dead worker: record, go on
                res = _failed(t, "worker failed", exc)
            yield t, res
    finally:  # on Ctrl-C (or any error) drop the queued shards at once; finished ones are saved already
        pool.shutdown(wait=False, cancel_futures=True)


def ray_module():
    """The ``ray`` module, or a ValueError that says how to install it."""
    try:
        import ray
    except ImportError:
        raise ValueError(
            "--executor ray needs Ray, which is not installed: `pip install ray` (the optional extra 'ray')"
        ) from None
    return ray


def _execute_ray(tasks, config):
    ray = ray_module()
    started = False
    if not ray.is_initialized():
        address = os.environ.get("RAY_ADDRESS")
        ray.init(
            address=address, num_cpus=None if address else config.workers, include_dashboard=False, log_to_driver=False
        )
        started = True
    try:
        # a worker that dies (killed, out of memory, node lost) has its shard re-run elsewhere by Ray;
        # exceptions raised by the shard itself are results (recorded, retried on resume), not retried here
        remote = ray.remote(max_retries=RAY_MAX_RETRIES, retry_exceptions=False)(worker.run_task)
        refs = {remote.remote(t): t for t in tasks}
        pending = list(refs)
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            for ref in done:
                t = refs[ref]
                try:
                    res = ray.get(ref)
                except Exception as exc:  # noqa: BLE001
                    res = _failed(t, "ray task failed", exc)
                yield t, res
    finally:
        if started:
            ray.shutdown()
