"""The dataset pipeline (Algorithms 1-2), its file format and its gates."""

import json
import os
import zipfile

import numpy as np
import pytest

from ocon_env import dataset as D
from ocon_env import features as F
from ocon_env import kinematics as K
from ocon_env import scoring as S


@pytest.fixture(scope="module")
def small():
    return D.generate(grid_size=41)


def test_default_grid_matches_design_counts():
    a12, alpha12 = D.candidate_grid()
    assert a12.size == 69_169
    assert int(K.alpha23(a12, alpha12)[1].sum()) == 42_516  # DESIGN.md section 3


def test_full_default_dataset(tmp_path):
    ds = D.generate()
    g = ds.meta["gates"]
    assert g["candidates"] == 69_169
    assert g["kept"] == len(ds) == 42_516
    assert g["gate1_rejected_no_real_alpha23"] == 69_169 - 42_516
    assert g["gate3_rejected_branch_jump"] == 0  # our Gate-3 reading rejects no clean sample
    assert ds.trajectory.shape == (42_516, 64, 3)
    assert ds.features.shape == (42_516, 3, 7)
    counts = [int(np.sum(ds.split_code == i)) for i in range(3)]
    assert abs(counts[0] / len(ds) - 0.8) < 1e-3
    assert abs(counts[1] - counts[2]) <= 1
    tr = ds.split("train")
    inside = np.mean(np.linalg.norm(tr.trajectory, axis=-1) <= 1.0)
    assert abs(inside - 0.99) < 1e-3  # c99 is the 99th percentile of training point norms
    assert 40.0 < ds.c99 < 42.0  # uniform grid, joint-3 point (DESIGN.md: about 41)
    assert ds.a12n.max() == pytest.approx(0.98 / 0.02 / ds.c99)


def test_same_config_gives_identical_bytes(tmp_path, small):
    again = D.generate(grid_size=41)
    assert again.content_hash == small.content_hash
    p1, p2 = small.save(tmp_path / "a.npz"), again.save(tmp_path / "b.npz")
    assert p1.read_bytes() == p2.read_bytes()
    assert D.generate(grid_size=41, seed=1).content_hash != small.content_hash


def test_round_trip(tmp_path, small):
    back = D.load(small.save(tmp_path / "d.npz"))
    assert back.content_hash == small.content_hash
    assert back.c99 == small.c99
    assert back.config == small.config
    assert back.meta["gates"] == small.meta["gates"]


def test_features_follow_the_pinned_indices(small):
    assert F.traj_frame_indices()[:5].tolist() == [0, 6, 11, 17, 22]  # 22.5 rounds to even: 22
    assert F.waypoint_indices(3).tolist() == [0, 21, 43]
    i = 5
    np.testing.assert_allclose(small.features[i, :, :3], small.trajectory[i, [0, 21, 43]])
    np.testing.assert_allclose(small.velocity[i, 1], 0.5 * (small.trajectory[i, 2] - small.trajectory[i, 0]))
    assert small.features[..., 6].max() == pytest.approx(1.0)
    assert np.all(small.features[..., 6].max(-1) == 1.0)


def test_trajectory_is_the_normalized_fk(small):
    frames = F.traj_frame_indices()
    raw = K.trajectory(small.a12, small.alpha12)[:, frames]
    norm = raw / (1 - small.a12)[:, None, None] / small.c99
    # the low-pass filter moves a few near-singular samples; the rest are the exact FK
    err = np.abs(norm - small.trajectory).max(axis=(1, 2))
    assert np.median(err) < 1e-12
    assert err.max() < 1e-2
    exact = S.features(small.a12n, small.alpha12, small.c99)
    close = err < 1e-12
    np.testing.assert_allclose(exact[close], small.features[close], atol=1e-10)


def test_lowpass_keeps_harmonics_up_to_cutoff():
    t = np.linspace(0, 2 * np.pi, 360, endpoint=False)
    low = np.stack([np.cos(72 * t), np.sin(3 * t), np.ones_like(t)], -1)
    high = np.stack([np.cos(73 * t), np.zeros_like(t), np.zeros_like(t)], -1)
    np.testing.assert_allclose(D.lowpass(low + high, 72), low, atol=1e-12)


def test_gate3_catches_injected_jump_and_passes_clean():
    rng = np.random.default_rng(0)
    a12, alpha12 = D.candidate_grid(D.DatasetConfig(grid_size=61))
    ok = K.alpha23(a12, alpha12)[1]
    clean = D.lowpass(K.trajectory(a12[ok], alpha12[ok]), 72)
    clean_ratio = D.jump_ratio(clean)
    assert np.mean(clean_ratio > 3.0) < 0.01
    jumped = K.trajectory(a12[ok][:200], alpha12[ok][:200])
    extent = np.linalg.norm(jumped.max(1) - jumped.min(1), axis=-1)
    for i in range(len(jumped)):  # a branch jump: the solver leaves the curve for a stretch of frames
        start, length = rng.integers(360), rng.integers(5, 90)
        direction = rng.normal(size=3)
        jumped[i, (start + np.arange(length)) % 360] += 0.2 * extent[i] * direction / np.linalg.norm(direction)
    caught = D.jump_ratio(D.lowpass(jumped, 72)) > 3.0
    assert caught.mean() > 0.95


def test_ood_band_is_held_out():
    ds = D.generate(grid_size=41, ood_band_deg=(80.0, 100.0))
    ood = ds.split("ood")
    assert len(ood) > 0
    deg = np.degrees(ood.alpha12)
    assert np.all((deg >= 80) & (deg <= 100))
    for name in ("train", "val", "test"):
        d = np.degrees(ds.split(name).alpha12)
        assert not np.any((d >= 80) & (d <= 100))


def test_lm_path_runs_the_same_pipeline():
    small_lm = dict(grid_size=6, n_frames=120, cutoff=30)
    cf = D.generate(**small_lm)
    lm = D.generate(**small_lm, solver="lm", workers=1)
    assert len(lm) > 5
    assert lm.meta["gates"] == cf.meta["gates"]
    np.testing.assert_allclose(lm.trajectory, cf.trajectory, atol=1e-8)


@pytest.mark.parametrize(
    "kw, match",
    [
        ({"solver": "newton"}, "solver"),
        ({"grid_size": 1}, "grid_size"),
        ({"fractions": (0.5, 0.5, 0.5)}, "fractions"),
        ({"cutoff": 500}, "cutoff"),
    ],
)
def test_bad_config(kw, match):
    with pytest.raises(ValueError, match=match):
        D.DatasetConfig(**kw)


def test_split_name_checked(small):
    with pytest.raises(ValueError, match="split"):
        small.split("training")


def _rewrite(src, dst, *, drop=None, meta_edit=None, flip=None):
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w") as zout:
        for item in zin.infolist():
            data = zin.read(item.filename)
            if item.filename == drop:
                continue
            if item.filename == "meta.json" and meta_edit:
                meta = json.loads(data)
                meta_edit(meta)
                data = json.dumps(meta).encode()
            if item.filename == flip:
                data = bytearray(data)
                data[-9] ^= 0x10
                data = bytes(data)
            zout.writestr(item, data)


def test_load_rejects_bad_files(tmp_path, small):
    good = small.save(tmp_path / "good.npz")
    with pytest.raises(ValueError, match="no dataset file"):
        D.load(tmp_path / "missing.npz")
    (tmp_path / "text.npz").write_text("hello")
    with pytest.raises(ValueError, match="not a readable dataset"):
        D.load(tmp_path / "text.npz")
    truncated = tmp_path / "trunc.npz"
    truncated.write_bytes(good.read_bytes()[: good.stat().st_size // 2])
    with pytest.raises(ValueError, match="truncated or corrupted"):
        D.load(truncated)
    _rewrite(good, tmp_path / "nofield.npz", drop="velocity.npy")
    with pytest.raises(ValueError, match="missing"):
        D.load(tmp_path / "nofield.npz")
    _rewrite(good, tmp_path / "flip.npz", flip="trajectory.npy")
    with pytest.raises(ValueError, match="hash"):
        D.load(tmp_path / "flip.npz")
    _rewrite(good, tmp_path / "version.npz", meta_edit=lambda m: m.update(format_version=99))
    with pytest.raises(ValueError, match="format"):
        D.load(tmp_path / "version.npz")
    _rewrite(good, tmp_path / "config.npz", meta_edit=lambda m: m["config"].update(colour="blue"))
    with pytest.raises(ValueError, match="config"):
        D.load(tmp_path / "config.npz")


def test_save_is_atomic(tmp_path, small, monkeypatch):
    path = small.save(tmp_path / "d.npz")
    before = path.read_bytes()

    def boom(*a, **k):
        raise KeyboardInterrupt("killed mid-write")

    monkeypatch.setattr(D, "_npy_bytes", boom)
    with pytest.raises(KeyboardInterrupt, match="killed mid-write"):
        small.save(path)
    assert path.read_bytes() == before
    assert [p.name for p in tmp_path.iterdir()] == ["d.npz"]


def test_default_is_cached(tmp_path, monkeypatch):
    monkeypatch.setenv("OCON_CACHE_DIR", str(tmp_path))
    first = D.default(grid_size=21)
    files = list(tmp_path.glob("*.npz"))
    assert len(files) == 1
    assert D.default(grid_size=21).content_hash == first.content_hash
    files[0].write_bytes(b"corrupt")  # a corrupted cache is regenerated, not trusted
    assert D.default(grid_size=21).content_hash == first.content_hash


def test_stale_temporaries_of_killed_writers_are_swept(tmp_path, small):
    import subprocess

    from ocon_env.files import sweep_stale, temp_path

    target = tmp_path / "d.npz"
    dead = subprocess.Popen(["true"])
    dead.wait()  # a finished process: its pid is free, like a writer killed before its rename
    stale = tmp_path / f".d.npz.{dead.pid}.tmp"
    stale.write_bytes(b"half a file")
    live = tmp_path / f".d.npz.{os.getppid()}.tmp"  # a running process's file is never touched
    live.write_bytes(b"in progress")
    other = tmp_path / f".e.npz.{dead.pid}.tmp"  # another target's leftovers are not this write's business
    other.write_bytes(b"x")
    D.save(small, target)
    assert not stale.exists()
    assert live.exists()
    assert other.exists()
    assert not temp_path(target).exists()
    assert sweep_stale(tmp_path / "e.npz") == [other]


def test_a12_norm_is_a_deprecated_alias_of_a12n(small):
    with pytest.warns(DeprecationWarning, match="Dataset.a12_norm is deprecated: use Dataset.a12n"):
        old = small.a12_norm
    assert old is small.a12n


def test_stale_temporaries_with_the_target_suffix_are_swept(tmp_path):
    """Writers that need the format suffix (animations) leave .NAME.PID.tmp.SUFFIX; those are swept too."""
    import subprocess

    from ocon_env.files import temp_path, write_bytes_atomic

    target = tmp_path / "a.gif"
    dead = subprocess.Popen(["true"])
    dead.wait()
    stale = tmp_path / f".a.gif.{dead.pid}.tmp.gif"
    stale.write_bytes(b"half")
    assert temp_path(target, keep_suffix=True).name.endswith(".tmp.gif")
    write_bytes_atomic(target, b"GIF89a")
    assert not stale.exists()
    assert target.read_bytes() == b"GIF89a"


# -- identity: the config hash (CPU-independent) beside the content hash (one file's bytes) ----------


def regenerated_elsewhere(ds, seed: int = 0):
    """``ds`` as another CPU computes it: the same config, the last bit of about half the stored floats of
    every computed array moved (the sin/cos of two CPUs differ by 1 ulp), so the content hash differs."""
    import dataclasses

    rng = np.random.default_rng(seed)

    def nudge(a):
        up = rng.random(a.shape) < 0.5
        return np.where(up, np.nextafter(a, np.inf), a)

    return dataclasses.replace(
        ds,
        a12n=nudge(ds.a12n),
        trajectory=nudge(ds.trajectory),
        velocity=nudge(ds.velocity),
        features=nudge(ds.features),
        meta={k: v for k, v in ds.meta.items() if k != "content_hash"},
    )


def test_config_hash_is_the_generation_config_not_its_bits(tmp_path, small):
    h = small.config_hash
    assert small.meta["config_hash"] == h == D.config_hash(D.DatasetConfig(grid_size=41))
    assert D.config_hash(D.DatasetConfig(grid_size=41, workers=3)) == h  # how it is computed, not what
    for kw in (
        dict(grid_size=42),
        dict(seed=1),
        dict(fractions=(0.7, 0.2, 0.1)),
        dict(cutoff=71),
        dict(n_frames=720),
        dict(jump_ratio=4.0),
        dict(solver="lm"),
        dict(ood_band_deg=(90.0, 100.0)),
    ):
        assert D.config_hash(D.DatasetConfig(**{"grid_size": 41, **kw})) != h, kw
    assert D.config_hash(D.DatasetConfig(grid_size=41), generator_version=2) != h
    # the shipped checkpoints' default dataset (fixed in dataset.py): still today's default config
    assert D.LEGACY_DEFAULT_CONFIG_HASH == D.config_hash(D.DatasetConfig())
    # stored beside the content hash, and the same for data regenerated on another CPU
    other = regenerated_elsewhere(small)
    assert other.content_hash != small.content_hash
    assert other.config_hash == h
    back = D.load(other.save(tmp_path / "other.npz"))
    meta = json.loads(zipfile.ZipFile(tmp_path / "other.npz").read("meta.json"))
    assert meta["config_hash"] == h and meta["content_hash"] == other.content_hash
    assert meta["generator_version"] == D.GENERATOR_VERSION
    assert back.config_hash == h and back.content_hash == other.content_hash
    assert f"config {h[:16]}" in back.summary()


def test_files_before_the_config_hash_load_and_an_edited_one_is_refused(tmp_path, small):
    good = small.save(tmp_path / "good.npz")

    def strip(m):
        del m["config_hash"], m["generator_version"]

    _rewrite(good, tmp_path / "old.npz", meta_edit=strip)
    old = D.load(tmp_path / "old.npz")
    assert old.generator_version == 1 and old.config_hash == small.config_hash
    _rewrite(good, tmp_path / "edited.npz", meta_edit=lambda m: m.update(config_hash="0" * 64))
    with pytest.raises(ValueError, match="config-hash"):
        D.load(tmp_path / "edited.npz")


def test_fingerprint_agrees_across_cpus_and_not_across_configs(small):
    fp = D.fingerprint(small)
    assert json.loads(json.dumps(fp)) == fp  # plain JSON (a checkpoint stores it)
    worst, where, count = D.compare_values(fp, D.fingerprint(regenerated_elsewhere(small)))
    assert worst <= 1.0, where
    assert count > 100
    assert D.compare_values(fp, fp)[0] == 0.0
    moved = small.subset(slice(None))
    moved.trajectory = small.trajectory * (1 + 1e-9)  # far below any real change of data, far above round-off
    assert D.compare_values(fp, D.fingerprint(moved))[0] > 1.0
    for kw in (dict(seed=1), dict(cutoff=71)):
        assert D.compare_values(fp, D.fingerprint(D.generate(grid_size=41, **kw)))[0] > 1e3, kw
    assert D.compare_values({"a": [1.0, 2.0]}, {"a": [1.0]})[0] == float("inf")
    assert D.compare_values({"a": 1.0}, {"b": 1.0})[0] == float("inf")
    assert D.compare_values({"a": 1.0}, {"a": float("nan")})[0] == float("inf")


def test_archives_are_compressed_and_stored_files_still_load(tmp_path, small):
    path = small.save(tmp_path / "d.npz")
    with zipfile.ZipFile(path) as zf:
        infos = zf.infolist()
    assert {i.compress_type for i in infos} == {zipfile.ZIP_DEFLATED}
    assert sum(i.compress_size for i in infos) < 0.9 * sum(i.file_size for i in infos)
    # a file written before the fix (members stored uncompressed) reads the same
    stored = tmp_path / "stored.npz"
    with zipfile.ZipFile(path) as zin, zipfile.ZipFile(stored, "w", compression=zipfile.ZIP_STORED) as zout:
        for item in zin.infolist():
            zout.writestr(zipfile.ZipInfo(item.filename, date_time=item.date_time), zin.read(item.filename))
    assert {i.compress_type for i in zipfile.ZipFile(stored).infolist()} == {zipfile.ZIP_STORED}
    assert D.load(stored).content_hash == small.content_hash
