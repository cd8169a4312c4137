"""The task protocol: what a task (the paper's "bennett", "path" or "motion") tells the bench so that it plugs in.

The runner, the planner, the executors and the aggregation are shared; everything that depends on
the task comes from its protocol object (``benchmarks.suite.bennett.PROTOCOL``,
``benchmarks.suite.path.PROTOCOL``, ``benchmarks.suite.motion.PROTOCOL``). Adding a task is one subpackage with such an object and
one entry in :data:`TASK_MODULES`; its methods come from the registry (``agents.methods(task=...)``).
"""

from __future__ import annotations

import importlib
from typing import Any, Protocol

from .config import BenchConfig, Case
from .plan import Task

TASK_MODULES = {
    "bennett": "benchmarks.suite.bennett",
    "path": "benchmarks.suite.path",
    "motion": "benchmarks.suite.motion",
}
"""Each task's protocol module (its ``PROTOCOL``)."""


class TaskProtocol(Protocol):
    """One task's part of the bench, in the order a run uses it.

    Main process: ``cases`` -> ``context`` -> ``rows`` -> per case and seed ``make_problems`` and,
    per row, ``problem_count`` / ``batched`` / ``budget`` / ``shard_spec`` / ``inputs`` (the planner);
    after the shards ran, ``score`` and ``aggregate`` per (case, seed, row), ``per_problem`` rows for
    the CSV files. Worker: ``empty_result`` and ``run_shard``.
    """

    task: str
    """The registry task ("bennett" | "path" | "motion")."""
    protocols: tuple[str, ...]
    """The protocol names it serves."""
    fields: dict
    """Per-problem result fields of a shard and their value when the shard failed."""
    numeric: tuple[str, ...]
    """Aggregate columns averaged over seeds."""
    success_key: str
    """The aggregate column the speed ratio is taken at equal value of."""

    def cases(self, config: BenchConfig) -> list[Case]: ...
    def context(self, config: BenchConfig) -> dict: ...
    def knows(self, name: str) -> bool: ...
    def valid_names(self) -> list[str]: ...
    def rows(self, config: BenchConfig) -> tuple[list[str], str | None]: ...
    def make_problems(self, config: BenchConfig, case: Case, seed: int, n: int, ctx: dict) -> Any: ...
    def problem_count(self, config: BenchConfig, case: Case, row: str, ctx: dict) -> int: ...
    def batched(self, row: str) -> bool: ...
    def budget(self, config: BenchConfig, row: str) -> int | None: ...
    def single_timing(self, config: BenchConfig) -> int: ...
    def shard_spec(self, problems, idx) -> dict: ...
    def inputs(self, config: BenchConfig, problems, idx) -> Any: ...
    def empty_result(self, n: int) -> dict: ...
    def run_shard(self, task: Task, out: dict) -> None: ...
    def score(self, problems, row: str, merged: dict) -> dict: ...
    def aggregate(self, config: BenchConfig, case: Case, row: str, per: dict, merged: dict) -> dict: ...
    def per_problem(self, problems, row: str, per: dict, merged: dict) -> list[dict]: ...
    def family(self, row: str) -> str: ...
    def tier(self, row: str) -> str: ...
    def speed_references(self) -> tuple[str, ...]: ...
    def case_info(self, case: Case) -> dict: ...
    def run_info(self, config: BenchConfig, rows: list[dict], ctx: dict) -> dict: ...


def get(task: str) -> TaskProtocol:
    """The protocol object of ``task``."""
    if task not in TASK_MODULES:
        raise ValueError(f"unknown bench task {task!r}; valid: {', '.join(TASK_MODULES)}")
    return importlib.import_module(TASK_MODULES[task]).PROTOCOL


def for_config(config: BenchConfig) -> list[TaskProtocol]:
    """The protocols of the tasks the config's protocols belong to, in the order of :data:`TASK_MODULES`."""
    from .config import task_of

    wanted = {task_of(p) for p in config.protocols}
    return [get(t) for t in TASK_MODULES if t in wanted]
