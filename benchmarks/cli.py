"""``ocon bench``: the synthesis benchmark (every method on the same held-out problems)."""

from __future__ import annotations

import argparse
import textwrap
from pathlib import Path

from ocon_cli.args import CLIError
from ocon_env.config_args import add_dataclass, build

DEFAULT_FAMILIES = ("bennett", "goldberg5r")
"""The families ``ocon bench`` runs by default (another family only where the paper protocol runs)."""
FULL_FAMILIES = DEFAULT_FAMILIES + ("bricard-line", "bricard-plane")
"""The families of ``ocon bench --full``: Bricard's paper task has a continuation solve in every scoring
(about 25 minutes a kind on 2 loaded cores), too slow for the quick run."""

_DESCRIPTION = """\
Run every synthesis method of the registry on the same seeded problems, for both tasks, with the shipped
checkpoints and policies and the reference rows, and write a run folder: table.md, results.csv.gz (one
row per method x problem), problems.csv.gz (each problem's truth), results.json (aggregates over seeds
and per seed), config.json (command line, versions, data and checkpoint hashes, machine) and PNG figures.

The paper's task (agents.methods(), protocols paper, random-phase, free-phase, noisy): held-out test
problems, reference rows median parameters, zero trajectory, nearest neighbour, nearest neighbour + LM,
analytic inverse. Path synthesis (agents.path_methods(), protocols path, path-noisy, path-arc,
path-base; DESIGN.md section 10): generated problems, reference rows the true design, a random design,
LM from one random start.

{coverage}

--quick (the default; target: 5 minutes on 2 cores with the default workers; measured 296 s with 2 workers and
340 s with 1 on an AMD EPYC 2-core that other jobs shared, load average 3.5): the paper's fast
(vectorized) methods on 2,000 problems (300 outside the main case), per-problem methods on 100 (25), global searches on 10 (and
outside the paper protocol only DE); path searches on 3 problems per case of `path` (outside it only
multistart_lm, on 2) with a budget of 2,500 design evaluations each, vectorized path methods and the references on 50 (10),
other path methods on 10 (4), the path atlas rows on a 100,000-entry atlas (atlas[100k], built once in
about 20 s). --full uses the whole test split
for every method except the global searches (200 problems each unless --slow-problems 0) and 3 seeds,
path searches on 20 problems with their own limits, the million-entry atlas (built once in about 3
minutes, then cached); it takes hours on 2 cores.

Rerunning with the same --out resumes: finished shards whose configuration hash matches are reused.

--mechanisms (default bennett,goldberg5r; bennett alone when --protocols leaves out paper) picks the families: bennett is everything above, goldberg5r the
Goldberg 5R's paper task (agents.synthesize(..., mechanism="goldberg5r"): every method that serves it on the test split
of its default dataset, exact features; --quick: vectorized methods on 300 problems and 20 single calls,
de and cma on 8, about half a minute) into <out>/goldberg5r/ and a section of table.md; --mechanisms bennett
runs Bennett's alone. --full also benches bricard-line and bricard-plane (Bricard's paper task: 24 / 22 test
problems, DE and CMA-ES capped at 600 scored shapes; about 25 minutes a kind on 2 loaded cores, so not in
--quick; --mechanisms bricard-line runs one alone).
"""

_EPILOG = """\
examples:
  ocon bench                                   # quick run into runs/bench-quick
  ocon bench --protocol paper --methods analytic atlas atlas+lm de --out /tmp/b
  ocon bench --protocols path,path-noisy --methods multistart_lm de --out /tmp/p
  ocon bench --full --out runs/bench-full      # on every core this process may use
  ocon bench --quick --workers 1 --out /tmp/q1 # in one process (cleanest timings)
  ocon bench --mechanisms goldberg5r --out /tmp/g   # the Goldberg 5R's paper task only
"""


def _coverage() -> str:
    """--help's paragraph on what each mode runs and on how many processes (from the config's own lists)."""
    from .suite.config import DEFAULT_PROTOCOLS, FULL_ONLY_PROTOCOLS, OPT_IN_PROTOCOLS, available_cores

    asked = [p for p in OPT_IN_PROTOCOLS if p not in FULL_ONLY_PROTOCOLS]
    return textwrap.fill(
        f"What runs: --quick runs the protocols {', '.join(DEFAULT_PROTOCOLS)}; --full adds "
        f"{', '.join(FULL_ONLY_PROTOCOLS) or 'nothing'}; {', '.join(asked)} run only when named in --protocols. "
        f"Shards run on --workers processes, by default the cores this process may use ({available_cores()} here, "
        "os.sched_getaffinity); --workers 1 runs them in this process (the cleanest timings). The accuracy columns "
        "do not depend on the count: every shard is seeded per problem.",
        width=104,
        break_on_hyphens=False,
    )


def _protocol_list(text: str) -> list[str]:
    return [p for p in text.replace(",", " ").split() if p]


def register(sub) -> None:
    from .suite.config import OPT_IN_PROTOCOLS, PROTOCOLS, BenchConfig

    p = sub.add_parser(
        "bench",
        help="benchmark every synthesis method on the same held-out problems (table, CSV/JSON, figures)",
        description=_DESCRIPTION.format(coverage=_coverage()),
        epilog=_EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    mode = p.add_mutually_exclusive_group()
    mode.add_argument("--quick", dest="mode", action="store_const", const="quick", help="the quick run (default)")
    mode.add_argument("--full", dest="mode", action="store_const", const="full", help="whole test split, 3 seeds")
    p.set_defaults(mode="quick")
    p.add_argument("--out", type=Path, default=None, help="run folder (default: runs/bench-quick or runs/bench-full)")
    p.add_argument(
        "--protocol",
        "--protocols",
        dest="protocols",
        nargs="+",
        type=_protocol_list,
        default=None,
        metavar="NAME",
        help=f"protocols to run (space or comma separated), among {', '.join(PROTOCOLS)} (default: all but the opt-in {', '.join(OPT_IN_PROTOCOLS)})",
    )
    p.add_argument(
        "--n-waypoints",
        nargs="+",
        type=int,
        default=[2, 3, 5],
        metavar="N",
        help="waypoint counts of the paper's task (default: 2 3 5; in --quick the sweep runs on the paper protocol only; path: --path-n-waypoints)",
    )
    p.add_argument(
        "--noise-levels",
        nargs="+",
        type=float,
        default=[1e-4, 1e-3, 1e-2],
        metavar="SIGMA",
        help="noisy protocol: noise std relative to the trajectory size (default: 1e-4 1e-3 1e-2)",
    )
    p.add_argument(
        "--methods",
        nargs="+",
        default=None,
        metavar="NAME",
        help="registry methods to run (default: all; `ocon bench --list-methods` lists them); references stay unless --no-references",
    )
    p.add_argument(
        "--mechanisms",
        type=_protocol_list,
        default=None,
        metavar="NAMES",
        help="families to bench (comma separated; default: bennett,goldberg5r when the paper protocol runs, "
        "with --full also bricard-line,bricard-plane, else bennett; bennett: the paper's task and path synthesis; "
        "another family: its paper task)",
    )
    p.add_argument(
        "--list-methods", action="store_true", help="print the registry's methods and their families, then exit"
    )
    add_dataclass(p, BenchConfig, skip=("mode", "protocols", "n_waypoints", "noise_levels", "methods", "progress"))
    p.add_argument("--no-progress", dest="progress", action="store_false", help="no progress bars")
    p.set_defaults(handler=_bench, progress=True)


def _bench(ns: argparse.Namespace) -> int:
    import sys

    from . import methods, synthesis
    from .suite.config import DEFAULT_PROTOCOLS, PROTOCOLS

    if ns.list_methods:
        names, why = methods.registry_methods()
        if why:
            raise CLIError(why)
        print("paper's task (agents.methods()):")
        for m in names:
            print(f"  {m:16s} {methods.family(m):14s} {methods.tier(m)}")
        for v in methods.shipped_variants():
            print(
                f"  {v:16s} {methods.family(v):14s} {methods.tier(v)} "
                f"(registry method {methods.base(v)} with {methods.VARIANTS[v][1]})"
            )
        for m, label in methods.REFERENCES.items():
            print(f"  {m:16s} {'reference':14s} {label}")
        print("path synthesis (agents.path_methods()):")
        for m in methods.registry_methods(task="path")[0]:
            note = " (not run by the bench: needs a start x0)" if methods.needs_start(m, "path") else ""
            print(f"  {m:16s} {methods.family(m, 'path'):14s} {methods.tier(m, 'path')}{note}")
        for m, label in methods.PATH_REFERENCES.items():
            print(f"  {m:16s} {'reference':14s} {label}")
        for mech in (m for m in ns.mechanisms or DEFAULT_FAMILIES if m != "bennett"):
            print(f"{mech}'s paper task (agents.methods(mechanism={mech!r})):")
            for m in methods.family_rows(mech)[0]:
                print(f"  {m:16s} {methods.family(m):14s} {methods.tier(m)}")
        return 0
    from ocon_env import mechanisms as families

    protocols = DEFAULT_PROTOCOLS if ns.protocols is None else tuple(p for group in ns.protocols for p in group)
    # another family has only the paper's task: by default it joins whenever that protocol runs
    families_of_mode = FULL_FAMILIES if ns.mode == "full" else DEFAULT_FAMILIES
    wanted = ns.mechanisms or (families_of_mode if "paper" in protocols else ("bennett",))
    try:
        mechs = tuple(dict.fromkeys(families.get(m).name for m in wanted))
    except ValueError as exc:
        raise CLIError(str(exc)) from None
    unknown = sorted(set(protocols) - set(PROTOCOLS))
    if unknown:
        raise CLIError(f"unknown protocol(s) {unknown}; valid: {', '.join(PROTOCOLS)}")
    try:
        config = build(
            synthesis.BenchConfig,
            ns,
            protocols=protocols,
            n_waypoints=tuple(ns.n_waypoints),
            noise_levels=tuple(ns.noise_levels),
            methods=None if ns.methods is None else tuple(ns.methods),
        )
    except (TypeError, ValueError) as exc:
        raise CLIError(str(exc)) from None
    out = ns.out if ns.out is not None else Path("runs") / f"bench-{config.mode}"
    argv = sys.argv[2:] if len(sys.argv) > 2 and sys.argv[1] == "bench" else None
    done = synthesis.run_mechanisms(config, out, mechs, argv=argv)
    for mech in (m for m in mechs if m != "bennett"):
        from .report_family import family_section

        print(family_section(done[mech]["summary"]).rstrip())
        print()
    if "bennett" not in done:
        print(f"wrote {sum(len(d['files']) for d in done.values()) + 1} files to {out} (table: {out / 'table.md'})")
        return 0
    result = done["bennett"]
    text = (out / "table.md").read_text()
    head = text.split("\n## ", 2)
    print(("\n## ".join(head[:2]) if len(head) > 1 else text).rstrip())  # the header and the targets
    print()
    for title, ends in (("## Main table", ("\n## ",)), ("### Across path cases", ("\n## ", "\n### "))):
        if title in text:
            section = title + text.split(title, 1)[1]
            for end in ends:
                section = section.split(end, 1)[0]
            print(section.rstrip())
            print()
    print(f"wrote {len(result.files) + 1} files to {out} in {result.wall_s:.1f} s (table: {out / 'table.md'})")
    return 0
