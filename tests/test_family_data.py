"""ocon_env.family_data: the paper's pipeline over any family (Goldberg 5R first), on small grids."""

import io
import zipfile

import numpy as np
import pytest

from ocon_env import family_data as FD
from ocon_env import features as F
from ocon_env import mechanisms
from ocon_env.dataset import SPLITS, lowpass
from ocon_env.protocol import Protocol

GOLDBERG = mechanisms.get("goldberg5r")
GRID = 9  # 2 x 9^3 = 1,458 candidates: every part of Gate 1 bites (measured: 385 kept) in ~0.3 s


@pytest.fixture(scope="module")
def ds():
    return FD.generate(grid_size=GRID)


def test_gates_counted(ds):
    g = ds.meta["gates"]
    assert g["candidates"] == 2 * GRID**3
    rejected = [v for k, v in g.items() if "rejected" in k]
    assert g["candidates"] == sum(rejected) + g["kept"]
    assert g["kept"] == len(ds) > 0
    for gate in ("gate1_rejected_infeasible", "gate1_rejected_length_range", "gate1_rejected_twin"):
        assert g[gate] > 0, gate  # each Goldberg gate of Gate 1 bites on this grid
    assert GOLDBERG.feasible(ds.shape).all()
    a, c = GOLDBERG.lengths(ds.shape)
    lo, hi = ds.config.length_range
    assert (a >= lo).all() and (a <= hi).all() and (c >= lo).all() and (c <= hi).all()
    # Gate 2: the closed form closes; the recorded worst residual is round-off (links up to 3 + 3 long).
    assert ds.meta["gate2_max_loop_residual"] <= ds.config.loop_tol
    counts = [int(np.sum(ds.split_code == i)) for i in range(len(SPLITS))]
    assert counts[3] == 0 and abs(counts[0] - 0.8 * len(ds)) <= 1
    assert ds.shape.dtype == np.float64 and ds.split_code.dtype == np.int8
    assert ds.trajectory.shape == ds.velocity.shape == (len(ds), 64, 3)
    assert ds.features.shape == (len(ds), 3, 7)
    assert len(ds.split("train")) == counts[0]
    assert "gate1_rejected_twin" in ds.summary()


def test_twins_have_identical_features():
    """The quartics' roots are shapes whose tracked point is the same at every input angle (checked through
    Protocol at 24 angles, independent of the quartic), on both plane orientations. Tolerance 1e-9: twins
    agree to 2.5e-12 (measured, 4,520 pairs), distinct shapes of the default grid differ by >= 1.3e-3."""
    x = GOLDBERG.sample(3, 60)
    roots = FD.goldberg_twins(x)
    assert roots.shape == (60, 8, 3)
    proto = Protocol(GOLDBERG)
    theta = 2 * np.pi * np.arange(0, 360, 15) / 360
    n_twins = [0, 0]  # on the plane (S, K_B), on the flipped plane (S + pi, -K_B)
    for xi, rs in zip(x, roots, strict=True):
        assert np.min(np.abs(rs[:4] - xi).max(axis=-1)) < 1e-9  # x is one of its own roots
        for k, y in enumerate(rs):
            if GOLDBERG.feasible(y) and np.abs(y - xi).max() > 1e-6:
                if np.abs(proto.positions(y, theta) - proto.positions(xi, theta)).max() < 1e-9:
                    n_twins[k // 4] += 1
    assert min(n_twins) > 20  # both orientations hold twins (measured: 95 % of draws have one in range)


def test_fundamental_region(ds):
    """Kept shapes have no in-domain twin with a smaller beta; the unrestricted set has exact twins."""
    assert not FD._twin_mask(GOLDBERG, ds.shape, ds.config).any()
    full = FD.generate(grid_size=GRID, fundamental=False)
    assert len(full) == ds.meta["gates"]["kept"] + ds.meta["gates"]["gate1_rejected_twin"]
    assert FD._twin_mask(GOLDBERG, full.shape, full.config).sum() == ds.meta["gates"]["gate1_rejected_twin"]
    assert FD.in_fundamental_region(ds.shape).all()
    assert FD.in_fundamental_region(full.shape).sum() == len(ds)
    # exact twins on the unrestricted grid (features equal to round-off, measured 1e-16), none left on the
    # region: its closest far pair is 0.012 apart on this grid, 1e-6 is 1e10 x the twins' round-off
    assert FD.ambiguity(full)["min_feature_distance_of_far_nn"] < 1e-12
    assert FD.ambiguity(ds)["min_feature_distance_of_far_nn"] > 1e-6


def _feature_bound(shape, c99, mech):
    """Per sample, how far the low-pass may move the stored features from the exact protocol's.

    The low-pass is the only step between them (same 64 frames, same stencil). It moves a position by at
    most s = max |lowpass(p) - p| over the sample's 360 frames; a central difference (p+ - p-) / 2 by at
    most (s + s) / 2 = s; a speed ratio |v_i| / max |v_j| by at most 2 s / (max |v_j| - s). Plus 1e-12 of
    round-off (O(1) values after ~100 flops, the FFT's error ~ log2(360) eps)."""
    theta = 2 * np.pi * np.arange(360) / 360
    raw = Protocol(mech, c99).positions(shape, theta)
    s = np.abs(lowpass(raw, 72) - raw).max(axis=(-1, -2))
    v = Protocol(mech, c99).features(shape)[..., 3:6]
    vmax = np.linalg.norm(v, axis=-1).max(axis=-1)
    return s + 1e-12, 2 * s / (vmax - s) + 1e-12, s


@pytest.mark.parametrize("mech, grid", [("goldberg5r", GRID), ("bennett", 15)])
def test_features_equal_protocol(mech, grid, ds):
    data = ds if mech == "goldberg5r" else FD.generate(mechanism=mech, grid_size=grid)
    m = mechanisms.get(mech)
    exact = Protocol(m, data.c99).features(data.shape)
    pv_bound, r_bound, shift = _feature_bound(data.shape, data.c99, m)
    dev = np.abs(data.features - exact)
    assert (dev[..., :6].max(axis=(-1, -2)) <= pv_bound).all()
    assert (dev[..., 6].max(axis=-1) <= r_bound).all()
    assert shift.max() < 1e-1  # a small correction (measured on kept samples: Goldberg default grid 3.7e-4)
    # the stored trajectory is the traced curve too: the 64 kept frames of 360
    theta = 2 * np.pi * F.traj_frame_indices() / 360
    pos = Protocol(m, data.c99).positions(data.shape, theta)
    assert (np.abs(data.trajectory - pos).max(axis=(-1, -2)) <= pv_bound).all()


def test_save_load_round_trip_and_hash(ds, tmp_path):
    path = FD.save(ds, tmp_path / "g.npz")
    back = FD.load(path)
    assert back.mechanism == "goldberg5r" and back.c99 == ds.c99
    for name in FD._ARRAYS:
        assert np.array_equal(getattr(back, name), getattr(ds, name))
    assert back.content_hash == ds.content_hash and back.config_hash == ds.config_hash
    assert back.meta["gates"] == ds.meta["gates"]
    # an edited array with the old metadata fails the content hash
    edited = tmp_path / "edited.npz"
    with zipfile.ZipFile(path) as src, zipfile.ZipFile(edited, "w") as dst:
        for item in src.namelist():
            data = src.read(item)
            if item == "shape.npy":
                arr = np.load(src.open(item))
                arr[0, 0] += 1e-3
                buf = io.BytesIO()
                np.save(buf, arr)
                data = buf.getvalue()
            dst.writestr(item, data)
    with pytest.raises(ValueError, match="content-hash"):
        FD.load(edited)
    with pytest.raises(ValueError, match="no family dataset file"):
        FD.load(tmp_path / "missing.npz")


def test_config_hash_stable(ds):
    again = FD.generate(grid_size=GRID, chunk=37)  # chunking is not identity: same hash, same values
    assert again.config_hash == ds.config_hash == FD.config_hash(ds.meta["config"])
    assert again.meta["gates"] == ds.meta["gates"]
    # 1e-12: the same arithmetic per sample, only FFT batch sizes differ (round-off ~ log2(360) eps on O(1) values)
    assert np.abs(again.features - ds.features).max() <= 1e-12
    assert FD.generate(grid_size=GRID, seed=1).config_hash != ds.config_hash
    assert FD.FamilyDataConfig(grid_size=GRID).grid_size == (GRID,) * 3


def test_errors():
    with pytest.raises(ValueError, match="no goldberg5r candidate passes Gate 1"):
        FD.generate(grid_size=2)
    with pytest.raises(ValueError, match="grid_size must be 3 integers >= 2"):
        FD.FamilyDataConfig(grid_size=(9, 9))
    with pytest.raises(ValueError, match="unknown mechanism"):
        FD.FamilyDataConfig(mechanism="bricard")
    with pytest.raises(ValueError, match="training split is empty"):
        FD.generate(grid_size=4, fractions=(0.0, 0.5, 0.5))


def test_default_is_cached(tmp_path, monkeypatch):
    monkeypatch.setenv("OCON_CACHE_DIR", str(tmp_path))
    first = FD.default("goldberg5r", grid_size=5)
    files = list(tmp_path.glob("goldberg5r-v1-*.npz"))
    assert len(files) == 1 and first.config_hash[:16] in files[0].name
    assert FD.default("goldberg5r", grid_size=5).content_hash == first.content_hash


def test_cli_generate(tmp_path, capsys):
    from ocon_cli.main import main

    out = tmp_path / "g.npz"
    assert main(["data", "generate", "--mechanism", "goldberg5r", "--grid-size", "6", "--out", str(out)]) == 0
    ds = FD.load(out)
    assert ds.config.grid_size == (6, 6, 6) and ds.meta["gates"]["candidates"] == 2 * 6**3
    assert main(["data", "info", str(out)]) == 0
    assert "gate1_rejected_twin" in capsys.readouterr().out
    assert main(["data", "generate", "--mechanism", "goldberg5r", "--solver", "lm", "--out", str(out)]) == 2


def test_model_targets_map_signed_lengths_into_the_sigmoid_range():
    # Bricard's offsets d in [-2, 2] reach the length branch's (0, 2) affinely; every other entry (its
    # lengths a2, a3 in (0, 1), every angle, all of Goldberg) is the identity; the inverse undoes it
    from ocon_net.family import shapes_of_targets, to_targets

    rng = np.random.default_rng(0)
    for name in ("bricard-line", "bricard-plane", "goldberg5r"):
        space = mechanisms.get(name).shape_space
        lo, hi = np.array(space.low), np.array(space.high)
        x = lo + (hi - lo) * rng.uniform(size=(100, space.size))
        t = to_targets(x, name)
        signed = ~np.array(space.is_angle) & (lo < 0)
        assert np.array_equal(t[:, ~signed], x[:, ~signed])
        assert np.all((t[:, signed] >= 0) & (t[:, signed] <= hi[signed]))
        assert np.allclose(shapes_of_targets(t, name), x, rtol=0, atol=1e-15)  # two affine maps: round-off
