"""The paper's dataset pipeline (Algorithms 1 and 2) and the one-file dataset format.

Pipeline: candidate grid -> Gate 1 (real alpha23) -> solve 360 frames (closed form, or the paper's
LM) -> Gate 2 (>= 80 % of frames converged) -> DFT low-pass (harmonics <= 72 kept) -> Gate 3
(branch jump) -> 64 frames -> stage-1 normalization (a23 = 1) -> split -> c99 from the training
split -> stage-2 normalization -> periodic velocities and 7-d waypoint features.

Gate 3, our reading. The paper's test, max step > 3 std of the steps, rejects every sample
(Bennett speeds vary by orders of magnitude along one cycle, so the largest step is always many
standard deviations out), and max step > mean + 3 std still rejects 9 % of clean closed-form
trajectories. A branch jump is a step far larger than the steps *around it*; we reject a trajectory
whose largest ratio of a step to the smallest step in its +-5-frame neighbourhood exceeds 3 (the
low-pass smears a jump over about five frames, so the neighbourhood reaches past it). On the 42,516
closed-form trajectories this rejects none, and it catches 97 % of injected offsets of 2-30 % of the
trajectory's extent (``tests/test_dataset.py``, ``benchmarks/bench_gate3.py``).

Splits: train/val/test 80/10/10 (the paper's 8:2 train/rest, with the rest halved so a test split
exists that model selection never touches), seeded; optionally an alpha12 band is held out of all
three into an ``ood`` split.

Identity. A dataset file carries two hashes. ``content_hash`` is the sha256 of its stored arrays and c99:
it identifies the bytes of one file and is checked on every load. It is not an identity across machines:
numpy's vectorized sin/cos differ in the last bit between CPUs (an Intel Xeon and an AMD EPYC give two
content hashes for the default config). ``config_hash`` is the sha256 of what generate() was asked to do:
every field of :class:`DatasetConfig` that can move a value (all but ``workers``) and
:data:`GENERATOR_VERSION`, the version of the algorithm; it is the same on every CPU. Two datasets are
the same data when their config hashes are equal and their values agree within :data:`VALUE_RTOL`
(:func:`fingerprint`, :func:`compare_values`); ``ocon_net.checkpoint.check_data`` applies that rule to a
checkpoint and the data it is evaluated or resumed on.
"""

from __future__ import annotations

import dataclasses
import hashlib
import io
import json
import os
import warnings
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import features as F
from . import kinematics, mechanisms
from .config_io import DictConfig
from .files import write_atomic

FORMAT_VERSION = 1
GENERATOR_VERSION = 1
"""Version of generate()'s algorithm (gates and their reading, low-pass, frame and waypoint indices, both
normalization stages, velocities, features, split rule). It enters :func:`config_hash`: bump it with any
change that moves the values one config gives. Files that predate it record none and are version 1."""
_NOT_IDENTITY = ("workers",)
"""Config fields that change how a dataset is computed, never its values (each LM solve is independent of
the process it runs in): left out of the config hash."""
VALUE_RTOL = 2.0**-40
"""Two generations of one config agree within this, relative to max(1, |value|) (normalized values are
O(1) by construction; c99 and alpha12 are compared relatively). Derivation: the CPUs' sin/cos differ by
at most 1 ulp (eps = 2**-52). Moving every sin/cos/arcsin/arctan2 output of generate() by a random +-1 ulp
moves trajectory and velocity entries by at most 6 eps, the speed ratios by at most 109 eps (a ratio of
small speeds is the most sensitive value), c99 by 0 and every mean / rms / std by at most 0.5 eps. The
bound taken is a sensitivity of 2**12 = 4096 eps (9.1e-13): 37 x the worst element measured, and above the
pairwise-summation error of the moments (log2(8e6) = 23 eps); the whole :func:`fingerprint` of such a
perturbed generation moves by 2 eps. A real change of data moves it by far more: harmonic cutoff 72 -> 71
moves a moment by 5e-6 (6e6 x the tolerance); another grid, seed or split fraction changes the sampled rows."""
LEGACY_DEFAULT_CONFIG_HASH = "f235bcb214da97f5dbbdb82d5170477c7c9044a5af92143e7241af20a10ff89c"
"""config_hash of ``DatasetConfig()`` at generator version 1: the data of a checkpoint that predates config
hashes and was trained on the default dataset (its train config says ``data: ""``). Fixed here, not
recomputed, so that a later change of the defaults does not move it (tests check it still equals today's)."""
SPLITS = ("train", "val", "test", "ood")
_ARRAYS = ("a12", "alpha12", "a12_norm", "trajectory", "velocity", "features", "split_code")
"""The arrays of a dataset file, by their archive names (fixed: they enter the content hash)."""
_FIELD = {"a12_norm": "a12n"}
"""Archive name -> ``Dataset`` attribute, where they differ (the file format predates the name ``a12n``)."""


def _arrays(ds: Dataset) -> dict:
    """The dataset's arrays by archive name."""
    return {name: getattr(ds, _FIELD.get(name, name)) for name in _ARRAYS}


def _from_arrays(arrays: dict, c99: float, meta: dict) -> Dataset:
    return Dataset(**{_FIELD.get(k, k): v for k, v in arrays.items()}, c99=c99, meta=meta)


@dataclass(frozen=True)
class DatasetConfig(DictConfig):
    """Everything that determines a dataset's bytes."""

    KIND = "dataset config"  # names the config in from_dict's errors (a class attribute, not a field)

    grid_size: int = 263
    """Candidates per axis; 263 x 263 = 69,169 (the first interval of each union gets the extra point)."""
    a12_range: tuple[float, float, float, float] = (0.02, 0.48, 0.52, 0.98)
    """a12 in [lo1, hi1] U [lo2, hi2] (the paper's domain)."""
    alpha12_range_deg: tuple[float, float, float, float] = (5.0, 178.0, 185.0, 355.0)
    """alpha12 in degrees, [lo1, hi1] U [lo2, hi2]."""
    n_frames: int = F.N_FRAMES
    """Driving angles solved per sample."""
    n_traj: int = F.N_TRAJ
    """Frames kept as the dense target."""
    n_waypoints: int = F.N_IN
    """Waypoints in the features."""
    cutoff: int = 72
    """DFT low-pass: harmonics 0..cutoff of the n_frames signal are kept."""
    jump_ratio: float = 3.0
    """Gate 3: reject if a step exceeds this multiple of the smallest step in its neighbourhood."""
    jump_window: int = 5
    """Gate 3: half-width, in frames, of that neighbourhood."""
    converge_fraction: float = 0.8
    """Gate 2: fraction of frames that must converge."""
    solver: str = "closed-form"
    """'closed-form' or 'lm' (the paper's Levenberg-Marquardt, multiprocess)."""
    lm_tol: float = 1e-6
    """LM convergence tolerance (paper: 1e-6)."""
    workers: int = 0
    """Processes for the LM path (0: all cores)."""
    seed: int = 0
    """Seed of the split permutation."""
    fractions: tuple[float, float, float] = (0.8, 0.1, 0.1)
    """train / val / test fractions."""
    ood_band_deg: tuple[float, float] | None = None
    """If set, samples with alpha12 (deg) in this band go to the 'ood' split only."""

    def __post_init__(self):
        if self.solver not in ("closed-form", "lm"):
            raise ValueError(f"solver must be 'closed-form' or 'lm', got {self.solver!r}")
        if self.grid_size < 2:
            raise ValueError(f"grid_size must be >= 2, got {self.grid_size}")
        if abs(sum(self.fractions) - 1.0) > 1e-9 or min(self.fractions) < 0:
            raise ValueError(f"fractions must be non-negative and sum to 1, got {self.fractions}")
        if not 0 < self.cutoff < self.n_frames // 2:
            raise ValueError(f"cutoff must be in (0, n_frames/2), got {self.cutoff}")


@dataclass
class Dataset:
    """Normalized samples with their raw parameters.

    Attributes:
        a12, alpha12: raw parameters (a12 + a23 = 1), shape (N,).
        a12n: a12 after both normalization stages, a12 / a23 / c99 (the model's target); ``a12_norm``
            is its deprecated alias.
        c99: the stage-2 divisor, from the training split.
        trajectory, velocity: (N, 64, 3), normalized.
        features: (N, n_in, 7) waypoint features (p, v, r).
        split_code: (N,) index into ``SPLITS``.
        meta: config, gate counts, version, hash.
    """

    a12: np.ndarray
    alpha12: np.ndarray
    a12n: np.ndarray
    trajectory: np.ndarray
    velocity: np.ndarray
    features: np.ndarray
    split_code: np.ndarray
    c99: float
    meta: dict = field(default_factory=dict)

    def __len__(self) -> int:
        return int(self.a12.shape[0])

    @property
    def a12_norm(self) -> np.ndarray:
        """Deprecated alias of :attr:`a12n` (kept for one release)."""
        warnings.warn("Dataset.a12_norm is deprecated: use Dataset.a12n", DeprecationWarning, stacklevel=2)
        return self.a12n

    @property
    def config(self) -> DatasetConfig:
        return DatasetConfig.from_dict(self.meta["config"])

    def split(self, name: str) -> Dataset:
        """The samples of one split ('train', 'val', 'test' or 'ood')."""
        if name not in SPLITS:
            raise ValueError(f"split must be one of {SPLITS}, got {name!r}")
        return self.subset(self.split_code == SPLITS.index(name))

    def subset(self, index) -> Dataset:
        arrays = {k: v[index] for k, v in _arrays(self).items()}
        return _from_arrays(arrays, self.c99, self.meta)

    @property
    def content_hash(self) -> str:
        """sha256 of the arrays and c99: the bytes of one generation (it differs between CPUs)."""
        return _content_hash(_arrays(self), self.c99)

    @property
    def generator_version(self) -> int:
        return int(self.meta.get("generator_version", 1))

    @property
    def config_hash(self) -> str:
        """sha256 of the generation config and the generator version: the same on every CPU."""
        return config_hash(self.meta["config"], self.generator_version)

    def save(self, path) -> Path:
        """Write one ``.npz`` atomically (temporary name, then rename); byte-identical for one config."""
        return save(self, path)

    def summary(self) -> str:
        lines = [
            f"samples: {len(self)} (c99 = {self.c99:.4f}, hash {self.content_hash[:16]}, config {self.config_hash[:16]})"
        ]
        for name in SPLITS:
            n = int(np.sum(self.split_code == SPLITS.index(name)))
            if n:
                lines.append(f"  {name:<5} {n}")
        gates = self.meta.get("gates", {})
        if gates:
            lines.append("gates:")
            lines += [f"  {k:<28} {v}" for k, v in gates.items()]
        lines.append(f"a12 raw in [{self.a12.min():.4f}, {self.a12.max():.4f}], normalized up to {self.a12n.max():.4f}")
        lines.append(f"alpha12 in [{np.degrees(self.alpha12.min()):.2f}, {np.degrees(self.alpha12.max()):.2f}] deg")
        inside = np.mean(np.abs(self.trajectory) <= 1.0)
        lines.append(f"normalized coordinates inside [-1, 1]: {100 * inside:.2f} %")
        return "\n".join(lines)


def candidate_grid(config: DatasetConfig = DatasetConfig()) -> tuple[np.ndarray, np.ndarray]:
    """Flattened (a12, alpha12) candidates over the union domain, a12-major."""
    a12 = _union_axis(config.a12_range, config.grid_size)
    alpha12 = np.radians(_union_axis(config.alpha12_range_deg, config.grid_size))
    a, b = np.meshgrid(a12, alpha12, indexing="ij")
    return a.ravel(), b.ravel()


def _union_axis(bounds, n: int) -> np.ndarray:
    lo1, hi1, lo2, hi2 = bounds
    return np.concatenate([np.linspace(lo1, hi1, (n + 1) // 2), np.linspace(lo2, hi2, n // 2)])


def lowpass(traj: np.ndarray, cutoff: int) -> np.ndarray:
    """Keep DFT harmonics 0..cutoff along the frame axis (-2) of a periodic trajectory."""
    import scipy.fft

    spec = scipy.fft.rfft(traj, axis=-2, workers=-1)
    spec[..., cutoff + 1 :, :] = 0.0
    return scipy.fft.irfft(spec, n=traj.shape[-2], axis=-2, workers=-1)


def _norm3(x: np.ndarray) -> np.ndarray:
    """Euclidean norm over the last axis (size 3), without linalg.norm's temporaries."""
    return np.sqrt(np.einsum("...i,...i->...", x, x))


def jump_ratio(traj: np.ndarray, window: int = 5) -> np.ndarray:
    """Largest ratio of a step to the smallest step within +-window frames, per trajectory (...,)."""
    from scipy.ndimage import minimum_filter1d

    steps = _norm3(np.roll(traj, -1, axis=-2) - traj)
    local = minimum_filter1d(steps, 2 * window + 1, axis=-1, mode="wrap")
    return (steps / np.maximum(local, np.finfo(float).tiny)).max(axis=-1)


def solve_closed_form(a12, alpha12, n_frames: int) -> tuple[np.ndarray, np.ndarray]:
    """(trajectory, converged-frame count) from the closed form: every frame closes exactly."""
    return kinematics.trajectory(a12, alpha12, n_frames), np.full(np.shape(a12), n_frames)


def generate(config: DatasetConfig | None = None, *, progress: bool = False, **overrides) -> Dataset:
    """Run Algorithms 1 and 2; returns the normalized dataset with per-gate counts in ``meta``."""
    config = dataclasses.replace(config or DatasetConfig(), **overrides)
    a12, alpha12 = candidate_grid(config)
    gates = {"candidates": int(a12.size)}

    ok = kinematics.alpha23(a12, alpha12)[1]
    gates["gate1_rejected_no_real_alpha23"] = int(np.sum(~ok))
    a12, alpha12 = a12[ok], alpha12[ok]

    if config.solver == "lm":
        from .lm_solver import solve_many

        traj, n_ok = solve_many(
            a12, alpha12, config.n_frames, tol=config.lm_tol, workers=config.workers, progress=progress
        )
    else:
        traj, n_ok = solve_closed_form(a12, alpha12, config.n_frames)
    ok = n_ok >= config.converge_fraction * config.n_frames
    gates["gate2_rejected_unassemblable"] = int(np.sum(~ok))
    if not ok.all():
        a12, alpha12, traj = a12[ok], alpha12[ok], traj[ok]

    traj = lowpass(traj, config.cutoff)
    ok = jump_ratio(traj, config.jump_window) <= config.jump_ratio
    gates["gate3_rejected_branch_jump"] = int(np.sum(~ok))
    if not ok.all():
        a12, alpha12, traj = a12[ok], alpha12[ok], traj[ok]
    gates["kept"] = int(a12.size)

    a23 = mechanisms.get("bennett").unit_length(np.stack([a12, alpha12], -1))  # a23 = 1 - a12
    traj = traj[:, F.traj_frame_indices(config.n_frames, config.n_traj)]
    traj /= a23[:, None, None]  # stage 1: a23 = 1
    split_code = _split_codes(alpha12, config)
    train = split_code == SPLITS.index("train")
    if not np.any(train):
        raise ValueError("the training split is empty: enlarge the grid or change fractions/ood_band_deg")
    c99 = float(np.percentile(_norm3(traj[train]), 99))
    traj /= c99  # stage 2: 99 % of training points inside the unit ball
    vel = F.periodic_velocity(traj)
    feats = F.waypoint_features(traj, vel, config.n_waypoints)
    from ._version import __version__

    meta = {
        "format_version": FORMAT_VERSION,
        "generator_version": GENERATOR_VERSION,
        "package_version": __version__,
        "config": config.to_dict(),
        "config_hash": config_hash(config),
        "gates": gates,
    }
    ds = Dataset(
        a12=a12,
        alpha12=alpha12,
        a12n=a12 / a23 / c99,
        trajectory=traj,
        velocity=vel,
        features=feats,
        split_code=split_code,
        c99=c99,
        meta=meta,
    )
    ds.meta["content_hash"] = ds.content_hash
    return ds


def _split_codes(alpha12: np.ndarray, config: DatasetConfig) -> np.ndarray:
    ood = None
    if config.ood_band_deg is not None:
        lo, hi = config.ood_band_deg
        deg = np.degrees(alpha12)
        ood = (deg >= lo) & (deg <= hi)
    return split_codes(alpha12.size, config.fractions, config.seed, ood)


def split_codes(n: int, fractions, seed: int, ood: np.ndarray | None = None) -> np.ndarray:
    """Split codes (n,) int8, indices into :data:`SPLITS`: the rows marked ``ood`` go to 'ood', the others
    to train / val / test in ``fractions`` by a permutation seeded with ``seed`` (every family's rule)."""
    code = np.empty(n, dtype=np.int8)
    in_dist = np.ones(n, dtype=bool)
    if ood is not None:
        in_dist = ~np.asarray(ood, dtype=bool)
        code[~in_dist] = SPLITS.index("ood")
    idx = np.flatnonzero(in_dist)
    perm = np.random.default_rng(seed).permutation(idx.size)
    n_train = int(round(fractions[0] * idx.size))
    n_val = int(round(fractions[1] * idx.size))
    code[idx[perm[:n_train]]] = 0
    code[idx[perm[n_train : n_train + n_val]]] = 1
    code[idx[perm[n_train + n_val :]]] = 2
    return code


def _content_hash(arrays: dict, c99: float) -> str:
    h = hashlib.sha256()
    for name in _ARRAYS:
        a = np.ascontiguousarray(arrays[name])
        h.update(name.encode() + str(a.dtype).encode() + str(a.shape).encode() + a.tobytes())
    h.update(repr(float(c99)).encode())
    return h.hexdigest()


def config_hash(config: DatasetConfig | dict, generator_version: int = GENERATOR_VERSION) -> str:
    """sha256 of a generation config (every field but :data:`_NOT_IDENTITY`, as sorted JSON) and the
    generator version: a dataset's identity independent of the CPU that computed it."""
    if not isinstance(config, DatasetConfig):
        config = DatasetConfig.from_dict(config)  # normalizes lists / tuples; unknown fields fail
    return fields_hash({k: v for k, v in config.to_dict().items() if k not in _NOT_IDENTITY}, generator_version)


def fields_hash(fields: dict, generator_version: int) -> str:
    """sha256 of config fields (sorted JSON) with the generator version: the CPU-independent identity of
    what a generator was asked to do (every family's dataset hashes its config this way)."""
    text = json.dumps({"generator_version": int(generator_version), "config": fields}, sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()


def config_differences(a: DatasetConfig | dict, b: DatasetConfig | dict) -> list[str]:
    """'field a != b' for every identity field in which two configs differ."""
    a = a if isinstance(a, DatasetConfig) else DatasetConfig.from_dict(a)
    b = b if isinstance(b, DatasetConfig) else DatasetConfig.from_dict(b)
    da, db = a.to_dict(), b.to_dict()
    return [f"{k} {da[k]!r} != {db[k]!r}" for k in da if k not in _NOT_IDENTITY and da[k] != db[k]]


N_SAMPLE_ROWS = 8
"""Rows of a dataset that :func:`fingerprint` records (evenly spaced over the file order)."""


def fingerprint(ds: Dataset) -> dict:
    """Values that identify a dataset's contents up to round-off, small enough for a checkpoint (JSON):
    c99, the size of every split, mean and root-mean-square of every array per split, and a fixed sample of
    :data:`N_SAMPLE_ROWS` rows (a12, alpha12, split, waypoint positions and velocities). Compare two with
    :func:`compare_values`; the speed ratios enter only through the moments (their round-off is the
    largest, see :data:`VALUE_RTOL`)."""
    n = len(ds)
    rows = np.unique(np.round(np.linspace(0, n - 1, N_SAMPLE_ROWS)).astype(int)) if n else np.zeros(0, int)
    counts = {s: int(np.sum(ds.split_code == i)) for i, s in enumerate(SPLITS)}
    moments = {}
    for i, split in enumerate(SPLITS):
        if not counts[split]:
            continue
        part = ds.split_code == i
        moments[split] = {}
        for name, arr in _arrays(ds).items():
            if name != "split_code":
                a = np.asarray(arr[part], dtype=np.float64).ravel()
                moments[split][name] = [float(np.mean(a)), float(np.sqrt(np.dot(a, a) / a.size))]
    return {
        "c99": float(ds.c99),
        "n": counts,
        "moments": moments,
        "rows": {
            "index": rows.tolist(),
            "a12": ds.a12[rows].tolist(),
            "alpha12": ds.alpha12[rows].tolist(),
            "split": ds.split_code[rows].tolist(),
            "waypoints": ds.features[rows, :, :6].tolist(),
        },
    }


def identity(ds: Dataset) -> dict:
    """What a checkpoint records about its training data: both hashes, the config and the fingerprint."""
    return {
        "content_hash": ds.content_hash,
        "config_hash": ds.config_hash,
        "generator_version": ds.generator_version,
        "config": dict(ds.meta["config"]),
        "fingerprint": fingerprint(ds),
    }


def compare_values(recorded, measured, rtol: float = VALUE_RTOL) -> tuple[float, str, int]:
    """Compare two nested structures of numbers (dicts, lists): (worst deviation in units of the tolerance
    ``rtol * max(1, |recorded|)``, where it is, numbers compared). A structural difference (keys, lengths)
    is deviation ``inf``. The values agree when the worst deviation is <= 1."""
    worst, where, count = 0.0, "", 0

    def walk(a, b, path):
        nonlocal worst, where, count
        if isinstance(a, dict) and isinstance(b, dict):
            if set(a) != set(b):
                worst, where = float("inf"), f"{path or 'top'}: keys {sorted(set(a) ^ set(b))} differ"
                return
            for k in a:
                walk(a[k], b[k], f"{path}.{k}" if path else str(k))
        elif isinstance(a, (list, tuple)) and isinstance(b, (list, tuple)):
            if len(a) != len(b):
                worst, where = float("inf"), f"{path}: {len(a)} values recorded, {len(b)} here"
                return
            for i, (x, y) in enumerate(zip(a, b, strict=True)):
                walk(x, y, f"{path}[{i}]")
        elif isinstance(a, (int, float)) and isinstance(b, (int, float)):
            count += 1
            dev = abs(float(a) - float(b)) / (rtol * max(1.0, abs(float(a))))
            if not dev <= worst:  # also catches nan
                worst, where = (dev if dev == dev else float("inf")), f"{path}: recorded {a!r}, here {b!r}"
        else:
            worst, where = float("inf"), f"{path}: recorded {type(a).__name__}, here {type(b).__name__}"

    walk(recorded, measured, "")
    return worst, where, count


def _npy_bytes(arr: np.ndarray) -> bytes:
    buf = io.BytesIO()
    np.lib.format.write_array(buf, np.ascontiguousarray(arr), allow_pickle=False)
    return buf.getvalue()


def save(ds: Dataset, path) -> Path:
    """Write ``ds`` to ``path`` (.npz) atomically; fixed zip timestamps make the bytes reproducible."""
    path = Path(path)
    if path.suffix != ".npz":
        raise ValueError(f"dataset files end in .npz, got {path}")
    meta = dict(
        ds.meta,
        content_hash=ds.content_hash,
        c99=ds.c99,
        generator_version=ds.generator_version,
        config_hash=ds.config_hash,
    )
    return write_archive(path, _arrays(ds), meta)


def load(path) -> Dataset:
    """Read a dataset file; a missing field, another format version or a hash mismatch fails clearly."""
    arrays, meta = read_archive(path, _ARRAYS, kind="dataset")
    if meta.get("format_version") != FORMAT_VERSION:
        raise ValueError(
            f"{path} has dataset format {meta.get('format_version')!r}; this version reads {FORMAT_VERSION}: regenerate it with `ocon data generate`"
        )
    for key in ("c99", "content_hash", "config", "gates"):
        if key not in meta:
            raise ValueError(f"{path} metadata lacks {key!r}")
    c99 = float(meta.pop("c99"))
    if _content_hash(arrays, c99) != meta["content_hash"]:
        raise ValueError(f"{path} failed its content-hash check: the file is corrupted or was edited")
    ds = _from_arrays(arrays, c99, meta)
    DatasetConfig.from_dict(meta["config"])  # a config from another version fails here
    if "config_hash" in meta and meta["config_hash"] != ds.config_hash:  # files before it: computed
        raise ValueError(f"{path} failed its config-hash check: its metadata was edited or is inconsistent")
    return ds


def cache_dir() -> Path:
    """Where generated default datasets are cached (``$OCON_CACHE_DIR`` or ~/.cache/ocon)."""
    return Path(os.environ.get("OCON_CACHE_DIR", Path.home() / ".cache" / "ocon"))


def default(**overrides) -> Dataset:
    """The default paper dataset (or a variant by config overrides), generated and cached on first use."""
    config = dataclasses.replace(DatasetConfig(), **overrides)
    path = cache_dir() / f"bennett-v{FORMAT_VERSION}-{config.key()}.npz"
    if path.is_file():
        try:
            cached = load(path)
            if cached.generator_version == GENERATOR_VERSION:
                return cached
        except ValueError:
            pass  # stale or corrupted cache (or an older generator's): regenerate below
    ds = generate(config)
    try:
        save(ds, path)
    except OSError:
        pass  # a read-only cache still gives a usable dataset
    return ds


# -- generic archive helpers (public: the path-synthesis problem sets use the same format rules) ------


def array_hash(arrays: dict, extra: str = "") -> str:
    """sha256 over arrays (in key order: name, dtype, shape, bytes) and an extra string."""
    h = hashlib.sha256()
    for name, arr in arrays.items():
        a = np.ascontiguousarray(arr)
        h.update(name.encode() + str(a.dtype).encode() + str(a.shape).encode() + a.tobytes())
    h.update(extra.encode())
    return h.hexdigest()


def write_archive(path, arrays: dict, meta: dict) -> Path:
    """Write arrays + ``meta.json`` to one ``.npz`` atomically (temporary name, then rename), fixed zip
    timestamps, so the same content gives the same bytes (the rules of :func:`save`)."""
    path = Path(path)
    if path.suffix != ".npz":
        raise ValueError(f"archive files end in .npz, got {path}")
    stamp = (1980, 1, 1, 0, 0, 0)

    def member(name: str) -> zipfile.ZipInfo:
        info = zipfile.ZipInfo(name, date_time=stamp)
        info.compress_type = zipfile.ZIP_DEFLATED  # writestr(ZipInfo) ignores the archive's compression
        return info

    def write(tmp: Path) -> None:
        with zipfile.ZipFile(tmp, "w", compression=zipfile.ZIP_DEFLATED) as zf:
            for name, arr in arrays.items():
                zf.writestr(member(f"{name}.npy"), _npy_bytes(arr))
            zf.writestr(member("meta.json"), json.dumps(meta, sort_keys=True, indent=1))

    return write_atomic(path, write)


def read_archive(path, names, kind: str = "archive") -> tuple[dict, dict]:
    """(arrays, meta) of a :func:`write_archive` file; ``ValueError`` (naming ``kind``) if missing,
    truncated or incomplete."""
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"no {kind} file at {path}")
    incomplete = f"{path} is not a complete {kind} file"
    try:
        with zipfile.ZipFile(path) as zf:
            present = set(zf.namelist())
            missing = [n for n in (*[f"{a}.npy" for a in names], "meta.json") if n not in present]
            if missing:
                raise ValueError(f"{incomplete}: missing {missing}")
            meta = json.loads(zf.read("meta.json"))
            arrays = {a: np.lib.format.read_array(io.BytesIO(zf.read(f"{a}.npy")), allow_pickle=False) for a in names}
    except (zipfile.BadZipFile, OSError, EOFError, json.JSONDecodeError, zipfile.LargeZipFile) as exc:
        raise ValueError(f"{path} is not a readable {kind} file (truncated or corrupted?): {exc}") from None
    except (ValueError, KeyError) as exc:
        if str(exc).startswith(incomplete):
            raise
        raise ValueError(f"{path} is corrupted: {exc}") from None
    if not isinstance(meta, dict):
        raise ValueError(f"{path} is corrupted: meta.json is not an object")
    return arrays, meta
