"""``ocon data``: generate, inspect and plot datasets."""

from __future__ import annotations

import argparse
from pathlib import Path

from ocon_cli.args import CLIError

from .config_args import add_dataclass, build

_SHARED = ("n_frames", "n_traj", "n_waypoints", "cutoff", "jump_ratio", "jump_window", "fractions", "seed")
"""Options of ``ocon data generate`` that Bennett's and the families' configs share (same defaults)."""
_BENNETT_ONLY = ("a12_range", "alpha12_range_deg", "converge_fraction", "solver", "lm_tol", "workers", "ood_band_deg")


def register(sub) -> None:
    from .dataset import DatasetConfig
    from .family_data import FamilyDataConfig

    data = sub.add_parser(
        "data",
        help="generate, inspect and plot datasets (Algorithms 1-2; Bennett, or --mechanism NAME)",
        description="Generate, inspect and plot Bennett datasets (the paper's Algorithms 1 and 2).",
    )
    dsub = data.add_subparsers(dest="data_command", metavar="ACTION")

    gen = dsub.add_parser(
        "generate",
        help="run the pipeline and write one .npz file",
        description="Run the candidate grid, the three gates, the low-pass filter, the 64-frame "
        "subsampling, both normalization stages and the splits; write one .npz file.",
    )
    gen.add_argument(
        "--out", type=Path, default=None, help="output file (.npz) (default: data/MECHANISM.npz, data/bennett.npz)"
    )
    gen.add_argument(
        "--mechanism",
        default="bennett",
        metavar="NAME",
        help="the family (ocon_env.mechanisms.names(): bennett, goldberg5r, ...). bennett (default): the "
        "paper's dataset, exactly as without this option; any other: the same pipeline over that family's "
        "shape and tracked point (ocon_env.family_data), --grid-size per shape axis (default: the family's), "
        "the Bennett-only options (--solver, --a12-range, ...) refused",
    )
    add_dataclass(gen, DatasetConfig)
    fam = gen.add_argument_group("family datasets (--mechanism other than bennett)", "ocon_env.family_data")
    add_dataclass(fam, FamilyDataConfig, skip=(*_SHARED, "mechanism", "grid_size"))
    path = gen.add_argument_group("path synthesis (--task path)", "a fixed problem set of ocon_env.path_data.SETS")
    gen.add_argument(
        "--task", choices=("bennett", "path"), default="bennett", help="bennett: the paper's dataset; path: problems"
    )
    path.add_argument("--path-set", choices=("val", "test"), default="val", help="which fixed set (default: val)")
    path.add_argument("--n-problems", type=int, default=None, help="override the set's problem count (500)")
    path.add_argument("--arc-deg", type=str, default=None, help="arc mode: waypoint span range LO,HI in degrees")
    path.add_argument("--noise-std", type=float, default=None, help="waypoint noise relative to rho (default 0)")
    gen.set_defaults(handler=_generate)

    info = dsub.add_parser(
        "info", help="counts, c99, ranges and the gate table of a dataset file (Bennett's, a family's or path problems)"
    )
    info.add_argument("file", type=Path, help="a dataset .npz written by `ocon data generate`")
    info.set_defaults(handler=_info)

    plot = dsub.add_parser("plot", help="draw sample trajectories in 3D coloured by speed (the paper's Fig. 2)")
    plot.add_argument("file", type=Path, nargs="?", help="dataset .npz (default: the cached default dataset)")
    plot.add_argument(
        "--out", type=Path, default=Path("fig2_samples.png"), help="output PNG (default: fig2_samples.png)"
    )
    plot.add_argument("--n", type=int, default=6, help="number of samples (default: 6)")
    plot.add_argument("--seed", type=int, default=0, help="which samples (default: 0)")
    plot.set_defaults(handler=_plot)
    data.set_defaults(handler=lambda ns: data.print_help() or 2)


def _generate(ns: argparse.Namespace) -> int:
    import time

    from .dataset import DatasetConfig, generate

    if ns.out is None:
        ns.out = Path(f"data/{ns.mechanism}.npz")
    if ns.out.suffix != ".npz":
        raise CLIError(f"--out must end in .npz, got {ns.out}")
    if ns.mechanism != "bennett":
        return _generate_family(ns)
    if ns.task == "path":
        return _generate_path(ns)
    config = build(DatasetConfig, ns)
    t0 = time.perf_counter()
    ds = generate(config, progress=True)
    elapsed = time.perf_counter() - t0
    try:
        ds.save(ns.out)
    except OSError as exc:
        raise CLIError(f"cannot write {ns.out}: {exc.strerror or exc}") from None
    print(ds.summary())
    print(f"generated in {elapsed:.2f} s -> {ns.out}")
    return 0


def _generate_family(ns: argparse.Namespace) -> int:
    import time

    from .dataset import DatasetConfig
    from .family_data import FamilyDataConfig, generate, save

    if ns.task != "bennett":
        raise CLIError(f"--task {ns.task} is Bennett's only; leave it out with --mechanism {ns.mechanism}")
    bennett = DatasetConfig()
    moved = [f"--{k.replace('_', '-')}" for k in _BENNETT_ONLY if getattr(ns, k) != getattr(bennett, k)]
    if moved:
        raise CLIError(f"{', '.join(moved)} apply to the Bennett dataset only, not to --mechanism {ns.mechanism}")
    grid = None if ns.grid_size == bennett.grid_size else ns.grid_size  # Bennett's default: the family's own
    config = build(FamilyDataConfig, ns, mechanism=ns.mechanism, grid_size=grid)
    t0 = time.perf_counter()
    ds = generate(config, progress=True)
    elapsed = time.perf_counter() - t0
    try:
        save(ds, ns.out)
    except OSError as exc:
        raise CLIError(f"cannot write {ns.out}: {exc.strerror or exc}") from None
    print(ds.summary())
    print(f"generated in {elapsed:.2f} s -> {ns.out}")
    return 0


def _generate_path(ns: argparse.Namespace) -> int:
    import dataclasses
    import time

    from . import path_data

    overrides = {}
    if ns.n_problems is not None:
        overrides["n_problems"] = ns.n_problems
    if ns.noise_std is not None:
        overrides["noise_std"] = ns.noise_std
    if ns.arc_deg is not None:
        try:
            overrides["arc_deg"] = tuple(float(v) for v in ns.arc_deg.replace(",", " ").split())
        except ValueError:
            raise CLIError(f"--arc-deg must be two numbers LO,HI, got {ns.arc_deg!r}") from None
    try:
        config = dataclasses.replace(path_data.SETS[ns.path_set], **overrides)
    except (ValueError, TypeError) as exc:
        raise CLIError(str(exc)) from None
    t0 = time.perf_counter()
    probs = path_data.generate(config)
    elapsed = time.perf_counter() - t0
    try:
        probs.save(ns.out)
    except OSError as exc:
        raise CLIError(f"cannot write {ns.out}: {exc.strerror or exc}") from None
    print(probs.summary())
    print(f"generated in {elapsed:.2f} s -> {ns.out}")
    return 0


def _info(ns: argparse.Namespace) -> int:
    from .dataset import load, read_archive

    try:
        _, meta = read_archive(ns.file, ())
    except ValueError:
        meta = {}
    if meta.get("task") == "family":
        from .family_data import load as load_family

        ds = load_family(ns.file)
        print(f"{ns.file}  (family dataset, format {ds.meta['format_version']}, versions {ds.meta.get('versions')})")
        print(ds.summary())
        return 0
    if meta.get("task") == "path":
        from .path_data import load as load_problems

        probs = load_problems(ns.file)
        print(
            f"{ns.file}  (path problems, format {probs.meta['format_version']}, ocon_env {probs.meta.get('package_version')})"
        )
        print(probs.summary())
        return 0
    ds = load(ns.file)
    print(f"{ns.file}  (format {ds.meta['format_version']}, ocon_env {ds.meta.get('package_version')})")
    print(ds.summary())
    return 0


def _plot(ns: argparse.Namespace) -> int:
    from .dataset import default, load
    from .plots import plot_samples

    ds = load(ns.file) if ns.file else default()
    path = plot_samples(ds, ns.out, n=ns.n, seed=ns.seed)
    print(f"wrote {path}")
    return 0
