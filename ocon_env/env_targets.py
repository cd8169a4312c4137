"""Bennett-v0's targets, loaded once per process: every env of a process on the same data and split shares them.

:func:`split_targets` resolves the env's ``dataset`` argument (None, a path, or a Dataset) through a process-wide
cache of datasets and, per (dataset, split, n_waypoints), one :class:`SplitTargets` of read-only arrays.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from . import dataset as D
from . import scoring


class SplitTargets:
    """The parameters (and phase-0 exact features) of one split, shared by every env of a process.

    Attributes:
        c99: the dataset's stage-2 divisor.
        a12n, alpha12: (M,) the split's true parameters.
        a12: (M,) raw a12 (a12 + a23 = 1).
        features: (M, N, 7) exact FK waypoint features at phase 0 (:func:`ocon_env.scoring.features`).
        positions: (M, N, 3) their positions, the scorer's targets.
        obs: (M, 7N) float32 one-shot observations.
    """

    def __init__(self, ds: D.Dataset, split: str, n_waypoints: int):
        if split not in D.SPLITS:
            raise ValueError(f"split must be one of {D.SPLITS}, got {split!r}")
        mask = ds.split_code == D.SPLITS.index(split)
        if not mask.any():
            raise ValueError(f"split {split!r} of this dataset is empty")
        self.c99 = float(ds.c99)
        self.a12n = np.ascontiguousarray(ds.a12n[mask], dtype=np.float64)
        self.alpha12 = np.ascontiguousarray(ds.alpha12[mask], dtype=np.float64)
        self.features = scoring.features(self.a12n, self.alpha12, self.c99, n_waypoints)  # exact FK, (M, N, 7)
        self.features.setflags(write=False)
        self.positions = np.ascontiguousarray(self.features[..., :3])  # (M, N, 3) scoring targets
        self.obs = self.features.reshape(len(self.a12n), -1).astype(np.float32)  # (M, 7N) one-shot obs
        rho = self.a12n * self.c99
        self.a12 = rho / (1.0 + rho)
        for arr in (self.positions, self.obs, self.a12):
            arr.setflags(write=False)


_DATASETS: dict = {}
_TARGETS: dict = {}


def split_targets(dataset, split: str, n_waypoints: int) -> SplitTargets:
    """The shared targets of ``split`` of ``dataset`` (None: the default dataset, a path, or a Dataset).

    Raises:
        ValueError: no file at the path, an unknown or empty split, or a ``dataset`` of another type.
    """
    if dataset is None:
        key = ("default",)
        if key not in _DATASETS:
            _DATASETS[key] = D.default()
        ds = _DATASETS[key]
    elif isinstance(dataset, (str, Path)):
        path = Path(dataset).expanduser().resolve()
        if not path.is_file():
            raise ValueError(f"dataset: no dataset file at {path}")
        key = ("path", str(path), path.stat().st_mtime_ns)
        if key not in _DATASETS:
            _DATASETS[key] = D.load(path)
        ds = _DATASETS[key]
    elif isinstance(dataset, D.Dataset):
        key = ("object", id(dataset))
        entry = _DATASETS.get(key)
        if entry is not dataset:  # keep a reference so the id is not reused
            _DATASETS[key] = dataset
        ds = dataset
    else:
        raise ValueError(f"dataset must be None, a path or an ocon_env.dataset.Dataset, got {type(dataset).__name__}")
    tkey = (key, split, n_waypoints)
    if tkey not in _TARGETS:
        _TARGETS[tkey] = SplitTargets(ds, split, n_waypoints)
    return _TARGETS[tkey]
