"""Path synthesis problems (DESIGN.md section 8): seeded sets from the shared generator.

Every problem comes from :func:`ocon_env.path_data.generate`: problem ``i`` of a case is problem
``i % CHUNK`` of ``generate(ProblemConfig(n_problems=CHUNK, n_waypoints=N, seed=S_k, arc_deg=..., noise_std=...))``
with ``k = i // CHUNK`` and ``S_k`` derived from the run seed, the waypoint count and whether the
waypoints span the whole cycle or an arc (the seeds are in problems.csv.gz). So problem sets are nested
(a slow method's problems are the first of a fast method's), do not depend on how many a run asks for,
and the noisy cases share the clean designs of ``path`` at the same N (only the noise differs; the same
Gaussian draws scaled by each level).

* ``path``: world frame (scale, rotation and translation unknown), free timing (each waypoint's theta1
  unknown), N = 6 (finitely many solutions) and N = 8 (least squares with an exact solution);
* ``path-noisy``: N = 8 with Gaussian noise of std level x rho per coordinate; ``clean`` keeps the exact
  waypoints;
* ``path-arc``: N = 8 waypoints on an arc of theta1 spanning 90-180 degrees (a designer's points rarely
  go round the whole cycle);
* ``path-base``: N = 3 waypoints in the base frame (units a12 + a23 = 1; only shape and coupler point
  unknown): the generated designs' base-frame positions at their own theta1;
* ``path-peer``: N = 5 (the rational-linkages peer's 5-point interpolation beside our methods);
* ``path-wide``: not generated at bench time: N = 6, 8 and 12 problems of the separate generator family
  :mod:`ocon_env.path_wide` (designs drawn in world geometry, waypoints by arc length; neither the path
  prior's training nor the atlas draws from it), stored once in ``data/path-wide-n{N}.npz`` with their
  card ``data/path-wide.json`` (:data:`WIDE_CARD`: each file's sha256, config and gate counts). Problem i
  is the file's problem i at every run seed (a second seed reruns the same problems); at most
  :data:`WIDE_SIZE` per case;
* ``path-shapes``: not generated: problem i is the i-th target of ``BenchConfig.path_shapes``
  (:func:`ocon_env.path_shapes.shape_targets`, 20 points each: capital letters wrapped on a cylinder, a
  helix arc). No Bennett linkage traces them exactly and there is no true design (``x`` is nan).

Shipped sets. The generator's (and ``shape_targets``') last bits depend on the CPU's vector sin, cos and
exp (:mod:`ocon_env.path_data`), so the sets the committed results evaluate are data files in
``benchmarks/suite/path/data/`` (:data:`DATA_DIR`): the first set (problems 0-49) of every generated case
of the default config at run seed 0, as the methods see it (path-base: the base-frame points), and the
default shape targets; each hashed once over its stored bytes in ``path_sets.json`` and read only after
that check (:func:`ocon_env.path_data.read_shipped_file`). A set whose case, set seed and generator config
match a shipped file is that file; any other set (later sets of a longer run, other seeds, other noise
levels or arcs) is generated. Rewritten only deliberately, by :func:`write_shipped`.
"""

from __future__ import annotations

import dataclasses
import functools
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ocon_env import path as P
from ocon_env import path_data, path_wide

from ..config import BenchConfig, Case, seed_sequence

CHUNK = 50
"""Problems per generated set (problem i is in set i // CHUNK)."""
TIMING = "free"
"""Every path protocol leaves each waypoint's theta1 unknown (DESIGN.md section 10)."""
CASE_N = {"path-noisy": 8, "path-arc": 8, "path-base": 3, "path-peer": 5, "path-shapes": 20}
"""Waypoint counts of the path protocols other than ``path`` and ``path-wide`` (``BenchConfig.path_n_waypoints``)."""
WIDE_N = (6, 8, 12)
"""path-wide's cases: its stored sets' waypoint counts (``ocon_env.path_wide.SETS``)."""
WIDE_FILE = "path-wide-n{n}.npz"
"""A stored path-wide set, at ``n`` waypoints."""
WIDE_CARD = "path-wide.json"
"""The card of the stored path-wide sets: each file's sha256, generator config and gate counts."""
WIDE_SIZE = 100
"""Problems per stored path-wide set."""
DATA_DIR = Path(__file__).resolve().parent / "data"
"""The shipped sets (module docstring) and their manifest (``ocon_env.path_data.MANIFEST``)."""
SHAPES_FILE = "path-shapes-n{n}.npz"
"""The shipped shape targets at ``n`` points (one array per target name)."""


@dataclass
class PathProblems:
    """The seeded path problems of one case.

    Attributes:
        x: (B, 12) the true designs (flat, :mod:`ocon_env.path`).
        theta: (B, N) their theta1 at the waypoints.
        waypoints: (B, N, 3) what every method sees (noisy in path-noisy; base frame in path-base).
        clean: (B, N, 3) the exact waypoints.
        truth_fit: (B,) the true design's fit against ``waypoints`` (the noise floor in path-noisy).
        set_seed, set_index: (B,) the generated set each problem comes from and its position there.
    """

    case: Case
    seed: int
    x: np.ndarray
    theta: np.ndarray
    waypoints: np.ndarray
    clean: np.ndarray
    truth_fit: np.ndarray
    set_seed: np.ndarray
    set_index: np.ndarray
    names: tuple[str, ...] = ()
    """path-shapes: each problem's target name (empty for generated problems)."""

    def __len__(self) -> int:
        return len(self.x)

    @property
    def timing(self) -> str:
        return TIMING

    @property
    def frame(self) -> str:
        return self.case.frame

    def fit(self, design, i: int, clean: bool = False) -> tuple[float, bool]:
        """(fit, feasible) of one design (flat (12,)) on problem ``i``: the shared scorer, as the methods call it."""
        target = self.clean[i] if clean else self.waypoints[i]
        res = P.fit(np.asarray(design, dtype=np.float64), target, self.timing, self.frame)
        return float(res.fit), bool(res.feasible)


def generator_config(config: BenchConfig, case: Case, seed: int) -> path_data.ProblemConfig:
    """The generator's config of one set of a case (``seed``: that set's seed)."""
    noise = case.noise if case.protocol == "path-noisy" else 0.0
    arc = config.path_arc_deg if case.protocol == "path-arc" else None
    return path_data.ProblemConfig(
        n_problems=CHUNK, n_waypoints=case.n_waypoints, seed=seed, arc_deg=arc, noise_std=noise
    )


def set_seed(seed: int, case: Case, k: int) -> int:
    """Seed of the case's k-th generated set: shared by cases with the same N and span (path / path-noisy)."""
    span = "arc" if case.protocol == "path-arc" else "cycle"
    return int(seed_sequence(seed, "path-problems", span, case.n_waypoints, k).generate_state(1, np.uint32)[0])


def make_path_problems(config: BenchConfig, case: Case, seed: int, n: int) -> PathProblems:
    """The first ``n`` problems of ``case`` for run seed ``seed`` (module docstring)."""
    n = max(int(n), 1)
    if case.protocol == "path-shapes":
        return shape_problems(config, case, seed)
    if case.protocol == "path-wide":
        return wide_problems(case, seed, n)
    parts = []
    for k in range(-(-n // CHUNK)):
        s = set_seed(seed, case, k)
        parts.append((s, case_set(config, case, s)))
    x = np.concatenate([p.x for _, p in parts])[:n]
    theta = np.concatenate([p.theta for _, p in parts])[:n]
    waypoints = np.concatenate([p.waypoints for _, p in parts])[:n]
    clean = np.concatenate([p.clean for _, p in parts])[:n]
    seeds = np.concatenate([np.full(CHUNK, s, dtype=np.int64) for s, _ in parts])[:n]
    index = np.tile(np.arange(CHUNK), len(parts))[:n]
    probs = PathProblems(case, seed, x, theta, waypoints, clean, np.zeros(n), seeds, index)
    probs.truth_fit = np.array([probs.fit(x[i], i)[0] for i in range(n)])
    return probs


def case_set(config: BenchConfig, case: Case, seed: int) -> path_data.Problems:
    """The set of ``case`` with set seed ``seed`` as the methods see it: the shipped file where one matches
    (module docstring), else :func:`generated_set`."""
    name = f"{case.key}-set{seed}.npz"
    entry = _manifest().get(name)
    want = path_data.config_json(generator_config(config, case, seed))
    if entry is not None and entry["config"] == want and entry["frame"] == case.frame:
        return path_data.problems_from_file(DATA_DIR / name, entry["sha256"])
    return generated_set(config, case, seed)


def generated_set(config: BenchConfig, case: Case, seed: int) -> path_data.Problems:
    """The generator's set of ``case`` with set seed ``seed``; path-base: the same designs' points in their
    base frame (units a12 + a23 = 1) as ``waypoints`` and ``clean``."""
    probs = path_data.generate(generator_config(config, case, seed))
    if case.frame == "base":
        base = P.base_positions(probs.x, probs.theta)
        probs = dataclasses.replace(probs, waypoints=base, clean=base.copy())
    return probs


@functools.lru_cache(maxsize=1)
def _manifest() -> dict:
    return path_data.read_manifest(DATA_DIR)


def wide_problems(case: Case, seed: int, n: int) -> PathProblems:
    """path-wide: the first ``n`` problems of the stored set at the case's N (module docstring)."""
    stored = wide_set(case.n_waypoints)
    if n > len(stored):
        raise ValueError(f"path-wide stores {len(stored)} problems at N = {case.n_waypoints}, {n} were asked for")
    sl = slice(0, n)
    probs = PathProblems(
        case, seed, stored.x[sl], stored.theta[sl], stored.waypoints[sl], stored.clean[sl], np.zeros(n),
        np.full(n, stored.meta["config"]["seed"], dtype=np.int64), np.arange(n),
    )  # fmt: skip
    probs.truth_fit = np.array([probs.fit(probs.x[i], i)[0] for i in range(n)])
    return probs


def read_wide_card(directory=None) -> dict:
    """The path-wide card (:data:`WIDE_CARD`); a ``ValueError`` when it is missing."""
    path = Path(directory or DATA_DIR) / WIDE_CARD
    if not path.is_file():
        raise ValueError(f"the path-wide card {path} is missing (a broken checkout or install?)")
    return json.loads(path.read_text())


def wide_set(n_waypoints: int, directory=None) -> path_data.Problems:
    """The stored path-wide set at ``n_waypoints``, read after the sha256 check of its bytes against the card."""
    directory = Path(directory or DATA_DIR)
    name = WIDE_FILE.format(n=int(n_waypoints))
    entry = read_wide_card(directory)["files"].get(name)
    if entry is None:
        raise ValueError(f"no path-wide set at N = {n_waypoints}; stored: {sorted(read_wide_card(directory)['files'])}")
    arrays, meta = path_data.read_shipped_file(directory / name, entry["sha256"], ("x", "theta", "waypoints"))
    if meta.get("generator") != path_wide.GENERATOR or meta.get("task") != "path":
        raise ValueError(f"{directory / name} is not a path-wide set (generator {meta.get('generator')!r})")
    meta = dict(meta, file=name, sha256=entry["sha256"])
    return path_data.Problems(clean=arrays["waypoints"].copy(), meta=meta, **arrays)


def write_wide(directory=None) -> dict:
    """(Re)write the stored path-wide sets (``ocon_env.path_wide.SETS``) and their card; ``{file: sha256}``.
    Only for a deliberate change: results evaluate these bytes. Written by ``python -c "from
    benchmarks.suite.path import problems; problems.write_wide()"``."""
    import platform

    from ocon_env.files import write_bytes_atomic

    directory = Path(directory) if directory is not None else DATA_DIR
    files = {}
    for n, cfg in path_wide.SETS.items():
        if n not in WIDE_N or cfg.n_problems != WIDE_SIZE:
            raise ValueError(f"path_wide.SETS[{n}] is not a path-wide case of {WIDE_SIZE} problems")
        probs = path_wide.generate(cfg)
        name = WIDE_FILE.format(n=n)
        arrays = {"x": probs.x, "theta": probs.theta, "waypoints": probs.waypoints}
        digest = path_data.write_shipped_file(directory / name, arrays, probs.meta)
        files[name] = dict(
            sha256=digest, n_waypoints=n, problems=len(probs), config=cfg.to_dict(), gates=probs.meta["gates"],
            truth_fit_max=float(P.fit(probs.x, probs.waypoints).fit.max()), bytes=(directory / name).stat().st_size,
        )  # fmt: skip
    card = {
        "note": "path-wide: held-out path problems of ocon_env.path_wide (designs in world geometry, waypoints "
        "by arc length), written once by benchmarks.suite.path.problems.write_wide(); no training or atlas "
        "draws from this generator; free timing, world frame, noise-free",
        "generator": path_wide.GENERATOR,
        "written_on": {"cpu": path_data._cpu_name() or platform.processor(), "numpy": np.__version__},
        "files": files,
    }
    write_bytes_atomic(directory / WIDE_CARD, (json.dumps(card, indent=1, sort_keys=True) + "\n").encode())
    return {k: v["sha256"] for k, v in files.items()}


def shape_problems(config: BenchConfig, case: Case, seed: int) -> PathProblems:
    """path-shapes: the targets of ``config.path_shapes``, one problem each, no true design."""
    targets = shape_set(config.path_shapes, case.n_waypoints)
    w = np.stack([targets[k] for k in config.path_shapes]).astype(np.float64)
    n = len(w)
    nan = np.full((n, 12), np.nan)
    return PathProblems(
        case,
        seed,
        nan,
        np.full(w.shape[:2], np.nan),
        w,
        w.copy(),
        np.full(n, np.nan),
        np.zeros(n, dtype=np.int64),
        np.arange(n),
        names=tuple(config.path_shapes),
    )


def shape_set(names, n_points: int) -> dict[str, np.ndarray]:
    """The targets ``names`` at ``n_points``: the shipped ones (module docstring), the others from
    :func:`ocon_env.path_shapes.shape_targets`."""
    from ocon_env.path_shapes import shape_targets

    name = SHAPES_FILE.format(n=n_points)
    entry = _manifest().get(name)
    stored = {}
    if entry is not None:
        have = [k for k in names if k in entry["shapes"]]
        if have:
            stored, _ = path_data.read_shipped_file(DATA_DIR / name, entry["sha256"], have)
    rest = [k for k in names if k not in stored]
    return stored | (shape_targets(names=rest, n_points=n_points) if rest else {})


def write_shipped(config: BenchConfig, path_cases: list[Case], directory=None) -> dict:
    """(Re)write the shipped sets (module docstring: ``path_cases`` of ``config`` at run seed 0, set 0, and
    ``config.path_shapes``) from the generator and ``shape_targets``, and their manifest; ``{file: sha256}``.
    Only for a deliberate change: committed results evaluate these sets. The shipped ones were written by
    ``python -c "from benchmarks.suite.config import BenchConfig, PATH_PROTOCOLS as P; from benchmarks.suite.path
    import cases, problems; c = BenchConfig(protocols=P); problems.write_shipped(c, cases(c))"``."""
    from ocon_env.path_shapes import shape_targets

    directory = Path(directory) if directory is not None else DATA_DIR
    files = {}
    for case in path_cases:
        if case.protocol == "path-shapes":
            continue
        s = set_seed(0, case, 0)
        name = f"{case.key}-set{s}.npz"
        digest = path_data.write_problems_file(generated_set(config, case, s), directory / name, frame=case.frame)
        files[name] = dict(
            sha256=digest,
            case=case.key,
            frame=case.frame,
            run_seed=0,
            set_index=0,
            config=path_data.config_json(generator_config(config, case, s)),
            bytes=(directory / name).stat().st_size,
        )
    n = CASE_N["path-shapes"]
    name = SHAPES_FILE.format(n=n)
    targets = shape_targets(names=config.path_shapes, n_points=n)
    digest = path_data.write_shipped_file(directory / name, targets, {"n_points": n, "source": "shape_targets"})
    files[name] = dict(sha256=digest, shapes=list(targets), n_points=n, bytes=(directory / name).stat().st_size)
    path_data.write_manifest(
        directory, files, "bench path sets: benchmarks.suite.path.problems.write_shipped() (run seed 0, set 0)"
    )
    _manifest.cache_clear()
    return {k: v["sha256"] for k, v in files.items()}
