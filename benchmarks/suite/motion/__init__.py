"""Motion synthesis ("motion", DESIGN.md section 12, issue 22): ``agents.synthesize_motion`` on generated poses.

:data:`PROTOCOL` is what the bench runner reads (:class:`benchmarks.suite.protocol.TaskProtocol`); the
problems, the worker side and the scoring are in :mod:`.problems`, :mod:`.runner` and :mod:`.scoring`.

Rows: every motion method of the registry (``agents.motion.motion_methods()``: ``analytic`` on the 3-pose
case only, being exact for three poses), the references ``ref:truth`` (the generating linkage: 0 on exact
poses, the noise floor on noisy ones) and ``ref:random`` (a random design of the least squares' start
distribution, each pose at its best input: what a method must beat to have done anything), and on the
3-pose case the rational-linkages peer (:data:`.runner.PEER`, where it imports). DESIGN.md section 4's
other reference rows have no motion counterpart: there is no training set for a nearest neighbour or a
median design, and the shipped prior is the only learned model. Every row runs one call per problem. How
many problems a row runs depends on its cost (:data:`QUICK_COUNTS`, :data:`FULL_COUNTS`): the closed form
and the references on the most, the least squares and the prior on fewer, the global searches (``de``,
``cma``) on the fewest, with an evaluation budget in --quick (:data:`QUICK_BUDGET`) and only on the main case.
"""

from __future__ import annotations

import dataclasses

from .. import plan
from ..config import MOTION_PROTOCOLS, BenchConfig, Case
from . import runner, scoring
from .problems import CASE_N, NOISE, MotionProblems, make_motion_problems

__all__ = ["PROTOCOL", "MotionProblems", "MotionProtocol", "cases"]

CODE_FILES = ("agents/*.py", "ocon_env/mechanisms/**/*.py", "ocon_env/placed.py", "ocon_env/pose_error.py")
"""Sources outside the bench that determine this task's results (part of its shards' code hash)."""
REFERENCES = ("ref:truth", "ref:random")
QUICK_COUNTS = {"fast": (30, 10), "medium": (10, 5), "slow": (2, 0)}
"""--quick problem counts per tier: (the main case, the other motion cases)."""
FULL_COUNTS = {"fast": 200, "medium": 100, "slow": 10}
PEER_COUNTS = (10, 50)
"""Peer problems (--quick, --full) on the 3-pose case."""
QUICK_BUDGET = 20_000
"""--quick: evaluations per problem for the global searches (about 2-4 s each here; --full: their own limits)."""


def cases(config: BenchConfig) -> list[Case]:
    """The motion cases of a run; ``motion`` at N = 3 is the main case."""
    out: list[Case] = []
    for proto in config.protocols:
        if proto in MOTION_PROTOCOLS:
            noise = NOISE if proto == "motion-noisy" else 0.0
            out += [Case(proto, n, noise, main=(proto == "motion" and n == 3)) for n in CASE_N[proto]]
    return out


def _entry(row: str):
    try:
        from agents.registry import MOTION_PREFIX, REGISTRY
    except ImportError:
        return None
    return REGISTRY.get(MOTION_PREFIX + row)


def _methods() -> tuple[list[str], str | None]:
    try:
        from agents.motion import motion_methods
    except Exception as exc:  # noqa: BLE001 - any import failure becomes a message in the table
        return [], f"agents could not be imported: {type(exc).__name__}: {exc}"
    return list(motion_methods()), None


class MotionProtocol:
    """Motion synthesis for the bench runner (see :class:`benchmarks.suite.protocol.TaskProtocol`)."""

    task = "motion"
    protocols = MOTION_PROTOCOLS
    fields = runner.FIELDS
    numeric = scoring.NUMERIC
    success_key = "solved"

    def cases(self, config: BenchConfig) -> list[Case]:
        return cases(config)

    def context(self, config: BenchConfig) -> dict:
        return dict(
            code_hash=plan.code_hash(plan.SUITE_FILES + ("benchmarks/suite/motion/*.py",) + CODE_FILES),
            artefacts=plan.artefact_hashes(),
        )

    def knows(self, name: str) -> bool:
        return name in self.valid_names()

    def valid_names(self) -> list[str]:
        return _methods()[0] + list(REFERENCES) + [runner.PEER]

    def rows(self, config: BenchConfig) -> tuple[list[str], str | None]:
        """Registry motion methods (or those of ``config.methods`` that are motion rows), the references
        and the peer."""
        registered, why = _methods()
        wanted = list(registered) if config.methods is None else [m for m in config.methods if m in registered]
        if config.references:
            wanted += list(REFERENCES)
        if config.methods is None or runner.PEER in config.methods:
            wanted.append(runner.PEER)
        return wanted, why

    def make_problems(self, config: BenchConfig, case: Case, seed: int, n: int, ctx: dict) -> MotionProblems:
        return make_motion_problems(case, seed, n)

    def problem_count(self, config: BenchConfig, case: Case, row: str, ctx: dict) -> int:
        if row == runner.PEER or row == "analytic":
            if case.protocol != "motion" or case.n_waypoints != 3:
                return 0
            if row == runner.PEER:
                return PEER_COUNTS[0 if config.quick else 1]
        t = self.tier(row)
        if config.quick:
            return QUICK_COUNTS[t][0 if case.main else 1]
        return FULL_COUNTS[t]

    def single_timing(self, config: BenchConfig) -> int:
        return 0

    def batched(self, row: str) -> bool:
        return False

    def budget(self, config: BenchConfig, row: str) -> int | None:
        return QUICK_BUDGET if config.quick and self.tier(row) == "slow" else None

    def family(self, row: str) -> str:
        if row == runner.PEER:
            return "peer"
        if row.startswith("ref:"):
            return "reference"
        m = _entry(row)
        return m.family if m is not None else "search"

    def tier(self, row: str) -> str:
        """ "fast": the closed form and the references; "slow": the global searches (registry ``slow``);
        "medium": the rest (the least squares, the prior + LM, the peer)."""
        if row.startswith("ref:") or row == "analytic":
            return "fast"
        m = _entry(row)
        return "slow" if m is not None and m.slow else "medium"

    def shard_spec(self, problems: MotionProblems, idx) -> dict:
        return dict(problems=plan.sha(problems.poses[idx].tolist()))

    def inputs(self, config: BenchConfig, problems: MotionProblems, idx) -> runner.MotionInputs:
        return runner.MotionInputs(poses=problems.poses[idx], truth_poses=problems.truth_poses[idx])

    def empty_result(self, n: int) -> dict:
        return runner.empty_result(n)

    def run_shard(self, task, out: dict) -> None:
        runner.run_shard(task, out)

    def score(self, problems: MotionProblems, row: str, merged: dict) -> dict:
        return scoring.score(problems, row, merged)

    def aggregate(self, config: BenchConfig, case: Case, row: str, per: dict, merged: dict) -> dict:
        return scoring.aggregate(case, row, per, merged, self.family(row), self.budget(config, row))

    def per_problem(self, problems: MotionProblems, row: str, per: dict, merged: dict) -> list[dict]:
        return scoring.per_problem(problems, row, per, merged, self.family(row))

    def speed_references(self) -> tuple[str, ...]:
        """The searches (registry kind "search"): the speed ratio's references."""
        return tuple(n for n in _methods()[0] if (m := _entry(n)) is not None and m.kind == "search")

    def case_info(self, case: Case) -> dict:
        return dataclasses.asdict(case) | {
            "key": case.key,
            "label": case.label + (f", noise {case.noise:g}" if case.noise else ""),
            "twin_aware": False,
            "positions_fix_alpha": True,
            "task": self.task,
            "solved_rule": scoring.solved_rule(case),
        }

    def run_info(self, config: BenchConfig, rows: list[dict], ctx: dict) -> dict:
        """Entries of config.json that only this task has."""
        import importlib.util

        return dict(
            motion=dict(
                generator="agents.motion_problems.make_problem (seed per problem: benchmarks.suite.motion.problems)",
                noise=NOISE,
                counts=QUICK_COUNTS if config.quick else FULL_COUNTS,
                search_budget=QUICK_BUDGET if config.quick else None,
                peer_installed=importlib.util.find_spec("rational_linkages") is not None,
            )
        )


PROTOCOL = MotionProtocol()
