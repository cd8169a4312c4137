"""Distinct solutions per problem at N = 6 (issue 11): how many does multistart LM find, how many of them the prior.

    python -m benchmarks.distinct --problems 3 --starts 200 --out benchmarks/results/distinct

Six waypoints in the world frame with free timing determine finitely many designs (DESIGN.md section 8),
and more than one can pass through the same points. For each of the first ``problems`` rows of
``ocon_env.path_data.problem_set("test")``:

* multistart LM: ``agents.synthesize_path(w, "multistart_lm", n_solutions=10**6, starts=S)``, run as
  ``chunks`` blocks of S / chunks starts (seeds ``seed + 1000 i + block``) whose solutions are merged by the
  curve test, so the table also shows whether the count still grows with the starts (the discovery curve);
  a solution counts when its fit is <= 1e-9 (``agents.path_synthesis.SUCCESS_FIT``);
* the learned prior: ``agents.synthesize_path(w, prior_method, n_solutions=10**6, exhaustive=True)`` (its
  top-k hypotheses, each refined), if that method is registered (``agents.path_methods()``); otherwise its
  columns say why they are empty;
* matching: two solutions are one when their curves coincide (symmetric Hausdorff distance over the cycle
  <= 1e-6 rho: ``agents.path_synthesis.curve_distance``, ``SAME_CURVE``); the generator's true design is
  matched the same way ("truth found").

Writes ``distinct.json`` (config, command, per-problem rows with each solution's fit, compactness, a12,
alpha12) and ``distinct.md`` (the table and the command) into ``out``. One LM start costs 0.1-1 s here, so
the issue's 1,000 starts per problem are an option (``--starts 1000``), not the default.
"""

from __future__ import annotations

import argparse
import json
import math
import shlex
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

ALL = 10**6  # n_solutions: "every distinct solution the run meets"


@dataclass(frozen=True)
class DistinctConfig:
    """Every option of the study (each is a ``--kebab-name`` flag)."""

    problems: int = 3
    """Problems: the first rows of problem_set('test') (N = 6, world, free)."""
    starts: int = 200
    """multistart LM random starts per problem (the issue asks 1,000; one start costs 0.1-1 s here)."""
    chunks: int = 4
    """Blocks the starts run in (the discovery curve: distinct solutions after each block)."""
    seed: int = 0
    """Base seed of the random starts."""
    prior_method: str = "oconnet+lm"
    """The learned prior's method (skipped, saying why, when not registered)."""
    out: str = "benchmarks/results/distinct"
    """Folder for distinct.json and distinct.md."""
    reuse: str = ""
    """An earlier distinct.json with the same problems, starts, chunks and seed: its multistart rows are reused
    (only the prior's columns are recomputed)."""

    def __post_init__(self):
        if self.problems < 1 or self.starts < 1 or not 1 <= self.chunks <= self.starts:
            raise ValueError(
                f"need problems >= 1, starts >= 1 and 1 <= chunks <= starts, got {self.problems}, "
                f"{self.starts}, {self.chunks}"
            )


def _same(a, b, w) -> bool:
    from agents.path_synthesis import SAME_CURVE, curve_distance
    from ocon_env import path as P

    return curve_distance(a, b) <= SAME_CURVE * float(P.waypoint_radius(w))


def _solved(solutions) -> list:
    from agents.path_synthesis import SUCCESS_FIT

    return [s for s in solutions if s.fit <= SUCCESS_FIT]


def _describe(sol) -> dict:
    d = sol.design
    return {
        "fit": sol.fit,
        "compactness": sol.compactness,
        "a12": d.a12,
        "alpha12": d.alpha12,
        "scale": d.scale,
        "x": d.to_vector().tolist(),
    }


def _reused(row: dict, w) -> dict:
    """A multistart record read back from an earlier run's row (its solutions rebuilt from their vectors)."""
    from agents.path_synthesis import make_solution

    m = row["multistart"]
    sols = [make_solution(np.asarray(s["x"]), w) for s in m["solutions"]]
    return {
        "solutions": sols,
        "curve": m["discovery_curve"],
        "starts_per_chunk": m["starts_per_chunk"],
        "nfev": m["nfev"],
        "wall_s": m["wall_s"],
    }


def multistart(w, starts: int, chunks: int, seed: int) -> dict:
    """Multistart LM in ``chunks`` blocks, merged by the curve test: the solved designs and the discovery curve."""
    import agents
    from agents.path_synthesis import add_distinct

    sizes = [starts // chunks + (i < starts % chunks) for i in range(chunks)]
    found: list = []
    curve, nfev, wall = [], 0, 0.0
    for block, size in enumerate(sizes):
        r = agents.synthesize_path(w, method="multistart_lm", n_solutions=ALL, starts=size, rng=seed + block)
        nfev += r.nfev
        wall += r.wall_time
        for sol in _solved(r.solutions):
            found = add_distinct(found, sol, w)
        curve.append(len(found))
    return {"solutions": found, "curve": curve, "starts_per_chunk": sizes, "nfev": nfev, "wall_s": wall}


def prior(w, method: str) -> dict:
    """The prior's solved designs, or a message saying why there are none."""
    import agents

    if method not in agents.path_methods():
        return {"solutions": None, "message": f"{method!r} is not registered (agents.path_methods())"}
    t0 = time.perf_counter()
    try:
        r = agents.synthesize_path(w, method=method, n_solutions=ALL, exhaustive=True)
    except (ValueError, agents.MethodUnavailable) as err:  # e.g. no checkpoint, or no `exhaustive` option yet
        return {"solutions": None, "message": f"{method}: {err}"}
    return {"solutions": _solved(r.solutions), "nfev": r.nfev, "wall_s": time.perf_counter() - t0, "message": ""}


def study(config: DistinctConfig, progress: bool = True) -> dict:
    """Run the study (module docstring) and return its JSON-ready record."""
    from ocon_env import path_data as PD

    probs = PD.problem_set("test")
    earlier = _earlier_rows(config)
    rows = []
    for i in range(min(config.problems, len(probs))):
        w = probs.waypoints[i]
        truth = probs.design(i)
        if i in earlier:
            ms = _reused(earlier[i], w)
        else:
            ms = multistart(w, config.starts, config.chunks, config.seed + 1000 * i)
        pr = prior(w, config.prior_method)
        row = {
            "problem": i,
            "multistart": {
                "distinct_solved": len(ms["solutions"]),
                "discovery_curve": ms["curve"],
                "starts_per_chunk": ms["starts_per_chunk"],
                "truth_found": any(_same(s.design, truth, w) for s in ms["solutions"]),
                "nfev": ms["nfev"],
                "wall_s": ms["wall_s"],
                "solutions": [_describe(s) for s in ms["solutions"]],
            },
            "prior": {"method": config.prior_method, "message": pr["message"]},
        }
        if pr["solutions"] is not None:
            ps = pr["solutions"]
            row["prior"].update(
                distinct_solved=len(ps),
                of_multistart=sum(any(_same(m.design, p.design, w) for p in ps) for m in ms["solutions"]),
                not_in_multistart=sum(not any(_same(p.design, m.design, w) for m in ms["solutions"]) for p in ps),
                truth_found=any(_same(p.design, truth, w) for p in ps),
                nfev=pr["nfev"],
                wall_s=pr["wall_s"],
                solutions=[_describe(s) for s in ps],
            )
        rows.append(row)
        if progress:
            print(_row_line(row), file=sys.stderr, flush=True)
    return {"config": asdict(config), "test_set_hash": probs.content_hash, "rows": rows}


def _earlier_rows(config: DistinctConfig) -> dict:
    """Rows of ``config.reuse`` by problem index, after checking it ran the same multistart."""
    if not config.reuse:
        return {}
    old = json.loads(Path(config.reuse).read_text())
    keys = ("starts", "chunks", "seed")
    if any(old["config"][k] != getattr(config, k) for k in keys):
        mine = {k: getattr(config, k) for k in keys}
        theirs = {k: old["config"][k] for k in keys}
        raise ValueError(f"--reuse {config.reuse} ran {theirs}, this run asks {mine}")
    return {r["problem"]: r for r in old["rows"]}


def _row_line(row: dict) -> str:
    m, p = row["multistart"], row["prior"]
    prior_text = p["message"] or f"prior {p['distinct_solved']} ({p['of_multistart']} of multistart's)"
    return f"problem {row['problem']}: multistart {m['distinct_solved']} distinct solved ({m['wall_s']:.0f} s); {prior_text}"


def markdown(record: dict, command: str) -> str:
    """The table of ``record`` (from :func:`study`), with the command that made it."""
    c = record["config"]
    lines = [
        f"# Distinct solutions at N = 6 (problem_set('test'), first {c['problems']} problems)",
        "",
        f"Command: `{command}`",
        "",
        f"multistart LM: {c['starts']} random starts per problem in {c['chunks']} blocks (the discovery curve:",
        "distinct solved designs after each block); solved: fit <= 1e-9; one solution per curve (Hausdorff <= 1e-6 rho).",
        f"prior: `{c['prior_method']}` with exhaustive=True.",
        "",
        "| problem | multistart distinct | discovery curve | truth found | multistart time (s) "
        "| prior distinct | of multistart's | prior only | prior truth found | prior time (s) |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    notes = []
    for row in record["rows"]:
        m, p = row["multistart"], row["prior"]
        left = (
            f"| {row['problem']} | {m['distinct_solved']} | {' / '.join(map(str, m['discovery_curve']))} "
            f"| {'yes' if m['truth_found'] else 'no'} | {m['wall_s']:.0f} "
        )
        if "distinct_solved" in p:
            right = (
                f"| {p['distinct_solved']} | {p['of_multistart']} of {m['distinct_solved']} | {p['not_in_multistart']} "
                f"| {'yes' if p['truth_found'] else 'no'} | {p['wall_s']:.2f} |"
            )
        else:
            right = "| - | - | - | - | - |"
            notes.append(p["message"])
        lines.append(left + right)
    if notes:
        lines += ["", f"Prior columns empty: {sorted(set(notes))[0]}."]
    total = sum(r["multistart"]["distinct_solved"] for r in record["rows"])
    lines += ["", f"Total distinct solved designs found by multistart: {total} over {len(record['rows'])} problems."]
    return "\n".join(lines) + "\n"


def write(record: dict, out: Path, command: str) -> tuple[Path, Path]:
    out.mkdir(parents=True, exist_ok=True)
    js, md = out / "distinct.json", out / "distinct.md"
    js.write_text(json.dumps({**record, "command": command}, indent=1, default=_json_default) + "\n")
    md.write_text(markdown(record, command))
    return js, md


def _json_default(v):
    if isinstance(v, np.generic):
        return v.item()
    raise TypeError(f"not JSON-serializable: {type(v).__name__}")


def main(argv: list[str] | None = None) -> int:
    from ocon_env.config_args import add_dataclass, build

    ap = argparse.ArgumentParser(
        description=__doc__.splitlines()[0], epilog=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    add_dataclass(ap, DistinctConfig)
    ap.add_argument("--no-progress", dest="progress", action="store_false", help="no per-problem lines on stderr")
    ns = ap.parse_args(argv)
    config = build(DistinctConfig, ns)
    args = sys.argv[1:] if argv is None else argv
    command = "python -m benchmarks.distinct " + " ".join(shlex.quote(a) for a in args)
    t0 = time.perf_counter()
    record = study(config, progress=ns.progress)
    record["wall_s"] = time.perf_counter() - t0
    js, md = write(record, Path(config.out), command.strip())
    print(md.read_text())
    print(f"wrote {js} and {md} ({math.ceil(record['wall_s'])} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
