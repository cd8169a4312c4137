"""Another family's data and metrics for O-ConNet: what training and evaluation need beyond Bennett's.

Bennett keeps its dataset (``ocon_env.dataset``) and metrics (``ocon_env.metrics``). Any other family
(``ocon_env.mechanisms``) comes from ``ocon_env.family_data`` (a dataset with the raw shape ``shape``
(N, k), trajectory and velocity (N, 64, 3), features (N, 3, 7), splits and c99) and is scored through the
one protocol every method shares (``ocon_env.protocol.Protocol``):

* per-entry MAE of the predicted shape: a length's plain error, an angle's periodic one (radians; the
  ``_deg`` keys in degrees, as the paper reports alpha12);
* Param-MAE: the mean of the entries' MAE (Bennett's eq. 17, the mean of its a12 and alpha12 MAE);
* Traj-MAE / Vel-MAE of the decoded curves, Kin-Traj-MAE of the predicted shape's curve (the protocol's
  positions at the 64 frames), over the feasible predictions (an infeasible shape has no curve;
  ``feasible_fraction`` says how many), and the median waypoint fit (``Protocol.waypoint_fit``: an
  infeasible prediction scores its constant ``INFEASIBLE_FIT``).

``protocol_dataset`` builds a small dataset of the same form straight from the protocol (no generator
gates) for tests.

**The model's targets** (:func:`targets`): a family's raw shape, except that a *signed* length (a shape
entry that is not an angle and whose box starts below 0: Bricard's offsets d in [-2, 2]) is moved into the
sigmoid branch's range (0, high) affinely, t = (x - low) high / (high - low). ``ocon_net.model.head_layout``
bounds a length's sigmoid by (0, high) and L_p compares the logs of lengths, which a negative offset has not;
with the map, sigmoid(m) high = t is exactly the bounded branch low + sigmoid(m) (high - low) over the
whole box, so the architecture is unchanged. Every family without signed lengths (Goldberg's angles,
Bricard's a2, a3) has the identity map. A family model's ``predict()["shape"]`` is therefore in target
coordinates: :func:`shapes_of_targets` gives the raw shape (``agents.family_prior`` and the benchmarks read
it that way), and :func:`summary` takes predictions in target coordinates.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, field

import numpy as np

from ocon_env import features as F
from ocon_env.family_path import drivable as env_drivable  # not family_env: it imports gymnasium
from ocon_env.mechanisms import get as get_mechanism
from ocon_env.metrics import wrap_angle
from ocon_env.protocol import INFEASIBLE_FIT, Protocol

SPLITS = ("train", "val", "test")


def load_dataset(mechanism: str, path: str = ""):
    """The family's dataset: ``ocon_env.family_data.load(path)``, or its cached default."""
    from ocon_env import family_data  # the family generator (another package's module; numpy only)

    return family_data.load(path) if path else family_data.default(mechanism)


def content_hash(ds) -> str:
    """The dataset's own ``content_hash``, else the sha256 of its arrays and c99 (a stand-in's identity)."""
    own = getattr(ds, "content_hash", None)
    if isinstance(own, str):
        return own
    h = hashlib.sha256()
    for name in ("shape", "trajectory", "velocity", "features", "split_code"):
        h.update(np.ascontiguousarray(getattr(ds, name)).tobytes())
    h.update(repr(float(ds.c99)).encode())
    return h.hexdigest()


def identity(ds, mechanism: str) -> dict:
    """What a checkpoint records about a family's training data (its content hash identifies it)."""
    return {
        "mechanism": mechanism,
        "content_hash": content_hash(ds),
        "config_hash": getattr(ds, "config_hash", None),
        "n": int(len(ds.shape)),
        "c99": float(ds.c99),
    }


def subset(ds, index):
    """Rows ``index`` of a family dataset (its own ``subset`` where it has one)."""
    if hasattr(ds, "subset"):
        return ds.subset(index)
    return ProtocolDataset(
        **{k: getattr(ds, k)[index] for k in ("shape", "trajectory", "velocity", "features", "split_code")},
        c99=ds.c99,
        meta=dict(getattr(ds, "meta", {}) or {}),
    )


def targets(ds, mechanism: str) -> np.ndarray:
    """The model's shape targets (N, k): Bennett's (a12n, alpha12), another family's raw shape in target
    coordinates (:func:`to_targets`)."""
    if mechanism == "bennett":
        return np.stack([ds.a12n, ds.alpha12], axis=-1)
    return to_targets(ds.shape, mechanism)


def _signed_lengths(mechanism: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(mask, low, high) (k,) of the shape entries that are signed lengths (module docstring)."""
    space = get_mechanism(mechanism).shape_space
    low, high = np.asarray(space.low, dtype=np.float64), np.asarray(space.high, dtype=np.float64)
    return ~np.asarray(space.is_angle) & (low < 0), low, high


def to_targets(shape, mechanism: str) -> np.ndarray:
    """Raw shapes (..., k) -> the model's target coordinates: signed lengths moved into (0, high)."""
    mask, low, high = _signed_lengths(mechanism)
    x = np.asarray(shape, dtype=np.float64)
    return np.where(mask, (x - low) * high / np.where(mask, high - low, 1.0), x)


def shapes_of_targets(t, mechanism: str) -> np.ndarray:
    """The inverse of :func:`to_targets`: a family model's ``predict()["shape"]`` -> raw shapes (..., k)."""
    mask, low, high = _signed_lengths(mechanism)
    t = np.asarray(t, dtype=np.float64)
    return np.where(mask, low + t * (high - low) / np.where(mask, high, 1.0), t)


def drivable(mechanism: str, shape) -> np.ndarray:
    """Mask (N,) of shapes (N, k) the protocol can trace through a revolution: feasible, and an input that
    turns fully (``ocon_env.family_path.drivable``; a Bricard shape whose input rocks has no configuration
    at some angles). ``feasible`` runs on the batch first, tracing the uncached shapes together."""
    mech = get_mechanism(mechanism)
    shape = np.asarray(shape, dtype=np.float64)
    ok = mech.feasible(shape)
    if ok.any() and callable(getattr(mech, "cycles", None)):
        ok[ok] = [env_drivable(mech, row) for row in shape[ok]]
    return ok


def _positions(proto: Protocol, shape: np.ndarray, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The protocol's points (N, F, 3) of drivable shapes (N, k) at theta (F,) or (N, F), and which rows have
    a configuration at every angle: a continuation family may lack one at a frame (a polish that does not
    close to 1e-12; the protocol raises), so a batch that raises is scored row by row (NaN rows: False)."""
    try:
        return proto.positions(shape, theta), np.ones(len(shape), dtype=bool)
    except ValueError:
        pass
    th = np.broadcast_to(theta, shape.shape[:1] + np.shape(theta)[-1:])
    out, ok = np.full(th.shape + (3,), np.nan), np.zeros(len(shape), dtype=bool)
    for i in range(len(shape)):
        try:
            out[i], ok[i] = proto.positions(shape[i], th[i]), True
        except ValueError:
            pass
    return out, ok


def kin_trajectory(shape, mechanism: str, c99: float) -> tuple[np.ndarray, np.ndarray]:
    """The protocol's curve (N, 64, 3) of shapes (N, k) at the dataset's 64 frames, and the mask of the
    shapes that have one (:func:`drivable`, and a configuration at every frame); the other rows are NaN."""
    proto = Protocol(mechanism, c99)
    shape = np.asarray(shape, dtype=np.float64)
    ok = drivable(mechanism, shape)
    theta = 2.0 * np.pi * F.traj_frame_indices() / F.N_FRAMES
    traj = np.full(shape.shape[:-1] + (len(theta), 3), np.nan)
    if ok.any():
        idx = np.flatnonzero(ok)
        traj[idx], ok[idx] = _positions(proto, shape[idx], theta)
    return traj, ok


def waypoint_fit(shape, targets, mechanism: str, c99: float) -> np.ndarray:
    """RMS waypoint distance (N,) of shapes (N, k) to target positions (N, n, 3) at the paper's input
    angles (``Protocol.waypoint_fit``); a shape the protocol cannot score scores ``INFEASIBLE_FIT``."""
    proto = Protocol(mechanism, c99)
    shape = np.asarray(shape, dtype=np.float64)
    fit = np.full(len(shape), INFEASIBLE_FIT)
    ok = drivable(mechanism, shape)
    if ok.any():
        idx = np.flatnonzero(ok)
        p, good = _positions(proto, shape[idx], F.waypoint_angles(targets.shape[-2]))
        d = np.sqrt(np.mean(np.sum((p - targets[idx]) ** 2, axis=-1), axis=-1))
        fit[idx[good]] = d[good]
    return fit


def entry_errors(pred, true, mechanism: str) -> np.ndarray:
    """|error| (N, k) of each shape entry: plain for a length, wrapped into [0, pi] for an angle."""
    angle = np.asarray(get_mechanism(mechanism).shape_space.is_angle)
    d = np.asarray(pred, dtype=np.float64) - np.asarray(true, dtype=np.float64)
    return np.where(angle, np.abs(wrap_angle(d)), np.abs(d))


def summary(pred: dict, ds, mechanism: str, *, with_kin: bool = True) -> dict:
    """All metrics (module docstring) of predictions ``pred`` (``shape`` (N, k) in target coordinates, as a
    model predicts it (:func:`to_targets`); optional ``trajectory`` and ``velocity``) on a family dataset
    ``ds``; every metric is of the raw shape."""
    space = get_mechanism(mechanism).shape_space
    pred = dict(pred, shape=shapes_of_targets(pred["shape"], mechanism))
    err = entry_errors(pred["shape"], ds.shape, mechanism)
    out = {}
    for i, (name, angle) in enumerate(zip(space.names, space.is_angle, strict=True)):
        out[f"{name}_mae"] = float(err[:, i].mean())
        if angle:
            out[f"{name}_mae_deg"] = float(np.degrees(err[:, i].mean()))
    out["param_mae"] = float(err.mean(axis=0).mean())
    if pred.get("trajectory") is not None:
        out["traj_mae"] = float(np.mean(np.abs(pred["trajectory"] - ds.trajectory)))
    if pred.get("velocity") is not None:
        out["vel_mae"] = float(np.mean(np.abs(pred["velocity"] - ds.velocity)))
    if with_kin:
        kin, ok = kin_trajectory(pred["shape"], mechanism, ds.c99)
        out["kin_traj_mae"] = float(np.mean(np.abs(kin[ok] - ds.trajectory[ok]))) if ok.any() else float("nan")
        fit = waypoint_fit(pred["shape"], ds.features[..., :3], mechanism, ds.c99)
        out["waypoint_fit_median"] = float(np.median(fit))
        out["feasible_fraction"] = float(np.mean(ok))
    return out


# --- a dataset straight from the protocol (tests) ----------------------------------------------------


@dataclass(frozen=True)
class ProtocolDataset:
    """A family dataset of the ``ocon_env.family_data`` form: raw shapes, 64-frame trajectory and velocity,
    waypoint features, split codes (0 train, 1 val, 2 test) and c99."""

    shape: np.ndarray
    trajectory: np.ndarray
    velocity: np.ndarray
    features: np.ndarray
    split_code: np.ndarray
    c99: float
    meta: dict = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.shape)

    def split(self, name: str) -> ProtocolDataset:
        if name not in SPLITS:
            raise ValueError(f"split must be one of {SPLITS}, got {name!r}")
        return subset(self, self.split_code == SPLITS.index(name))


def protocol_dataset(mechanism: str, n: int, seed: int = 0, fractions=(0.8, 0.1)) -> ProtocolDataset:
    """``n`` shapes of the family's sampler through the protocol: positions at the 64 frames (stage 1: the
    family's unit length; stage 2: c99, the 99th percentile of the training points' norms, as the
    paper's), the periodic central velocity, the exact waypoint features; a random train / val / test split."""
    mech = get_mechanism(mechanism)
    rng = np.random.default_rng(seed)
    shape = mech.sample(rng, n)
    code = np.searchsorted(np.cumsum(fractions), rng.uniform(size=n), side="right").astype(np.int8)
    theta = 2.0 * np.pi * F.traj_frame_indices() / F.N_FRAMES
    raw = Protocol(mech, 1.0).positions(shape, theta)
    c99 = float(np.percentile(np.linalg.norm(raw[code == 0], axis=-1), 99))
    traj = raw / c99
    return ProtocolDataset(
        shape=shape,
        trajectory=traj,
        velocity=F.periodic_velocity(traj),
        features=Protocol(mech, c99).features(shape),
        split_code=code,
        c99=c99,
        meta={"mechanism": mech.name, "source": "ocon_net.family.protocol_dataset", "n": n, "seed": seed},
    )


# --- reference rows (DESIGN.md section 4's, for another family) ---------------------------------------


def median_shape(train, ds, mechanism: str) -> dict:
    """The training split's per-entry median shape for every problem (as Bennett's median a12n, alpha12)."""
    pred = {"shape": to_targets(np.broadcast_to(np.median(train.shape, axis=0), ds.shape.shape), mechanism)}
    return summary(pred, ds, mechanism)


def nearest_neighbour(train, ds, mechanism: str) -> dict:
    """Shape and curves of the nearest training sample in the flattened waypoint features (cKDTree)."""
    from scipy.spatial import cKDTree

    tree = cKDTree(train.features.reshape(len(train), -1))
    _, idx = tree.query(ds.features.reshape(len(ds), -1), k=1, workers=1)
    pred = {"shape": to_targets(train.shape[idx], mechanism), "trajectory": train.trajectory[idx],
            "velocity": train.velocity[idx]}  # fmt: skip
    return summary(pred, ds, mechanism)
