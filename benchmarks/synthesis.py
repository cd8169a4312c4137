"""``ocon bench``: every synthesis method on the same seeded problems, in one run, for both tasks.

The paper's task ("bennett": ``agents.synthesize`` on held-out rows of the paper's dataset, protocols
paper / random-phase / free-phase / noisy) and path synthesis ("path": ``agents.synthesize_path`` on
generated problems, protocols path / path-noisy / path-arc / path-base, DESIGN.md section 10) go through
the same runner, shards, executors and report; what differs per task lives in its protocol
(:mod:`benchmarks.suite.bennett`, :mod:`benchmarks.suite.path`). See :mod:`benchmarks.suite` for the
jobs and their one-way flow, and :mod:`benchmarks.report` for the files.

This module is the front door: :func:`run` runs the bench and writes its folder; the names the CLI and
the tests use are re-exported here.
"""

from __future__ import annotations

import json
import time

from . import report
from .suite.bennett import cases as bennett_cases
from .suite.bennett import make_problems
from .suite.config import BENNETT_PROTOCOLS, PATH_PROTOCOLS, PROTOCOLS, BenchConfig, Case
from .suite.path import cases as path_cases
from .suite.path import make_path_problems
from .suite.plan import json_default
from .suite.run import RunResult
from .suite.run import run as run_shards

__all__ = [
    "BENNETT_PROTOCOLS",
    "PATH_PROTOCOLS",
    "PROTOCOLS",
    "BenchConfig",
    "Case",
    "RunResult",
    "cases",
    "make_path_problems",
    "make_problems",
    "run",
]


def cases(config: BenchConfig) -> list[Case]:
    """Every case of a run: the paper's task's (its main case first), then the path cases."""
    return bennett_cases(config) + path_cases(config)


def run(config: BenchConfig, out, *, argv: list[str] | None = None) -> RunResult:
    """Run the bench into folder ``out`` and write every output file; returns what it wrote."""
    t0 = time.perf_counter()
    result = run_shards(config, out, argv=argv)
    result.files = report.write_all(result, figures=config.figures)
    result.config["wall_s_with_report"] = time.perf_counter() - t0
    (result.out / "config.json").write_text(json.dumps(result.config, indent=2, default=json_default))
    return result
