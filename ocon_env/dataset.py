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
from . import kinematics
from .config_io import DictConfig
from .files import write_atomic

FORMAT_VERSION = 1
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
        return _content_hash(_arrays(self), self.c99)

    def save(self, path) -> Path:
        """Write one ``.npz`` atomically (temporary name, then rename); byte-identical for one config."""
        return save(self, path)

    def summary(self) -> str:
        lines = [f"samples: {len(self)} (c99 = {self.c99:.4f}, hash {self.content_hash[:16]})"]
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

    a23 = 1.0 - a12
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
        "package_version": __version__,
        "config": config.to_dict(),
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
    code = np.empty(alpha12.size, dtype=np.int8)
    in_dist = np.ones(alpha12.size, dtype=bool)
    if config.ood_band_deg is not None:
        lo, hi = config.ood_band_deg
        deg = np.degrees(alpha12)
        in_dist = ~((deg >= lo) & (deg <= hi))
        code[~in_dist] = SPLITS.index("ood")
    idx = np.flatnonzero(in_dist)
    perm = np.random.default_rng(config.seed).permutation(idx.size)
    n_train = int(round(config.fractions[0] * idx.size))
    n_val = int(round(config.fractions[1] * idx.size))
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


def _npy_bytes(arr: np.ndarray) -> bytes:
    buf = io.BytesIO()
    np.lib.format.write_array(buf, np.ascontiguousarray(arr), allow_pickle=False)
    return buf.getvalue()


def save(ds: Dataset, path) -> Path:
    """Write ``ds`` to ``path`` (.npz) atomically; fixed zip timestamps make the bytes reproducible."""
    path = Path(path)
    if path.suffix != ".npz":
        raise ValueError(f"dataset files end in .npz, got {path}")
    meta = dict(ds.meta, content_hash=ds.content_hash, c99=ds.c99)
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
            return load(path)
        except ValueError:
            pass  # stale or corrupted cache: regenerate below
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

    def write(tmp: Path) -> None:
        with zipfile.ZipFile(tmp, "w", compression=zipfile.ZIP_DEFLATED) as zf:
            for name, arr in arrays.items():
                zf.writestr(zipfile.ZipInfo(f"{name}.npy", date_time=stamp), _npy_bytes(arr))
            zf.writestr(zipfile.ZipInfo("meta.json", date_time=stamp), json.dumps(meta, sort_keys=True, indent=1))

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
