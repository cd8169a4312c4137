"""Training, resume, checkpoints and the pretrained loader (tiny data, tiny models)."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

import ocon_net
from ocon_net import checkpoint as C
from ocon_net.losses import OConNetLoss
from ocon_net.pretrained import export, load_pretrained
from ocon_net.train import TrainConfig, to_tensors, train

torch.set_num_threads(1)  # the CPU is shared; oversubscribed threads make tiny models crawl

TINY = json.dumps(
    dict(
        enc_widths=[8, 16],
        attn_hidden=8,
        latent=16,
        d_model=16,
        n_layers=1,
        n_heads=2,
        d_ff=16,
        head_hidden=8,
        shortcut_widths=[16, 8],
        res_widths=[8, 16],
        res_mlp=[8, 4],
    )
)


@pytest.fixture(scope="module")
def ds():
    from ocon_env.dataset import generate

    return generate(grid_size=30)  # 580 samples: 464 / 58 / 58


def run_cfg(tmp, **kw):
    base = dict(overrides=TINY, epochs=2, batch_size=64, out=str(tmp), progress=False, log_step_losses=True)
    return TrainConfig(**{**base, **kw})


def read_log(path):
    return [json.loads(line) for line in (path / "metrics.jsonl").read_text().splitlines()]


def test_library_modules_do_not_import_agents():
    """The data flow runs kinematics -> dataset -> model -> agents -> benchmarks: no ocon_net module but its
    command line (which wires agents' reference rows into ``ocon evaluate``) imports ``agents``."""
    import ast
    from pathlib import Path

    for path in sorted(Path(ocon_net.__file__).parent.glob("*.py")):
        if path.name == "cli.py":
            continue
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                imported = [alias.name for alias in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0:
                imported = [node.module or ""]
            else:
                continue
            for name in imported:
                assert name.split(".")[0] != "agents", (path.name, name)


def test_tiny_model_overfits_one_batch(ds):
    torch.manual_seed(0)
    model = ocon_net.build("oconnet-compact", **json.loads(TINY))
    from ocon_net.model import standardization_stats

    model.set_standardization(standardization_stats(ds.split("train")))
    model.init_a_bias(float(np.median(ds.a12n)))
    crit = OConNetLoss(model.cfg)
    batch = {k: v[:16] for k, v in to_tensors(ds.split("train"), "cpu").items()}
    opt = torch.optim.Adam(list(model.parameters()) + list(crit.parameters()), lr=3e-3)
    model.train()

    def param_err():
        res = model.predict(batch["x"])
        a = np.abs(res["a12n"] - batch["a12n"].numpy()).mean()
        d = np.angle(np.exp(1j * (res["alpha12"] - batch["alpha12"].numpy())))
        return a + np.abs(d).mean()

    before = param_err()
    for _ in range(300):
        loss, _ = crit(model(batch["x"]), batch)
        opt.zero_grad()
        loss.backward()
        opt.step()
    after = param_err()
    assert after < 0.05 * before, (before, after)


def test_train_writes_checkpoints_metrics_and_config(ds, tmp_path):
    res = train(run_cfg(tmp_path, epochs=1), ds)
    assert (tmp_path / "last.pt").is_file()
    assert (tmp_path / "best.pt").is_file()
    rec = read_log(tmp_path)
    assert len(rec) == 1
    assert rec[0]["epoch"] == 1
    assert len(rec[0]["step_losses"]) == 8
    for key in ("param_mae", "a12_mae", "alpha12_mae", "traj_mae", "vel_mae", "kin_traj_mae"):
        assert np.isfinite(rec[0]["val"][key])
    cfg = json.loads((tmp_path / "config.json").read_text())
    assert cfg["data_hash"] == ds.content_hash
    assert cfg["model_name"] == "oconnet-compact"
    assert res["epochs_done"] == 1
    ckpt = C.read(tmp_path / "last.pt")
    for key in ("optimizer", "scheduler", "criterion", "rng", "c99", "data_hash", "standardization", "step"):
        assert key in ckpt
    assert ckpt["c99"] == ds.c99
    assert not any(p.name.endswith(".tmp") for p in tmp_path.iterdir())


def test_kill_and_resume_continues_exactly(ds, tmp_path):
    full = tmp_path / "full"
    part = tmp_path / "part"
    kw = dict(overrides=TINY.replace("}", ', "enc_dropout": 0.1}'))  # dropout: the RNG state must resume too
    train(run_cfg(full, **kw), ds)
    # the same run, "killed" after epoch 1, then resumed in a fresh call
    train(run_cfg(part, stop_after=1, **kw), ds)
    train(run_cfg(part, resume=True, **kw), ds)
    a, b = read_log(full), read_log(part)
    assert [r["epoch"] for r in b] == [1, 2]
    assert a[1]["step_losses"][0] == b[1]["step_losses"][0]  # the next step after the kill
    assert a[1]["step_losses"] == b[1]["step_losses"]
    sa, sb = C.read(full / "last.pt")["model"], C.read(part / "last.pt")["model"]
    assert all(torch.equal(sa[k], sb[k]) for k in sa)


def test_resume_refuses_other_data_or_config(ds, tmp_path):
    from ocon_env.dataset import generate

    train(run_cfg(tmp_path, epochs=1), ds)
    with pytest.raises(ValueError, match="data"):
        train(run_cfg(tmp_path, resume=True), generate(grid_size=31))
    with pytest.raises(ValueError, match="config"):
        train(run_cfg(tmp_path, resume=True, overrides=TINY.replace("}", ', "residual": false}')), ds)


def test_checkpoint_round_trip_is_strict(ds, tmp_path):
    train(run_cfg(tmp_path, epochs=1), ds)
    model, ckpt = C.load_model(tmp_path / "best.pt")
    assert not model.training
    again, _ = C.load_model(tmp_path / "best.pt")
    x = ds.split("test").features
    np.testing.assert_array_equal(model.predict(x)["a12n"], again.predict(x)["a12n"])
    # a missing weight or an edited config fails clearly
    broken = dict(ckpt, model={k: v for k, v in ckpt["model"].items() if not k.startswith("residual.out")})
    C.save_atomic(broken, tmp_path / "broken.pt")
    with pytest.raises(ValueError, match="do not match"):
        C.load_model(tmp_path / "broken.pt")
    other = dict(ckpt, model_config=dict(ckpt["model_config"], latent=32))
    C.save_atomic(other, tmp_path / "other.pt")
    with pytest.raises(ValueError, match="do not match"):
        C.load_model(tmp_path / "other.pt")
    with pytest.raises(ValueError, match="no checkpoint"):
        C.load_model(tmp_path / "missing.pt")


def test_corrupted_checkpoint_and_pretrained_errors(ds, tmp_path):
    train(run_cfg(tmp_path / "run", epochs=1), ds)
    bad = tmp_path / "bad.pt"
    bad.write_bytes((tmp_path / "run" / "best.pt").read_bytes()[:1000])
    with pytest.raises(ValueError, match="corrupted"):
        C.load_model(bad)
    shipped = tmp_path / "pretrained"
    export(tmp_path / "run" / "best.pt", "tiny", directory=shipped)
    model = load_pretrained("tiny", directory=shipped)
    assert model.c99 == ds.c99
    assert model.data_hash == ds.content_hash
    with pytest.raises(ValueError, match="no pretrained"):
        load_pretrained("nothing", directory=shipped)
    raw = bytearray((shipped / "tiny.pt").read_bytes())
    raw[len(raw) // 2] ^= 0xFF
    (shipped / "tiny.pt").write_bytes(bytes(raw))
    with pytest.raises(ValueError, match="sha256"):
        load_pretrained("tiny", directory=shipped)


def test_shipped_compact_checkpoint_loads_and_predicts():
    model = load_pretrained()
    assert model.cfg.standardize
    assert model.num_params() < 1e6
    res = model.predict(np.zeros((2, 3, 7)))
    assert np.all(np.isfinite(res["a12n"]))
    assert res["trajectory"].shape == (2, 64, 3)


def _float64_outputs(model, features: np.ndarray) -> dict:
    """``model.predict``'s fields computed by a float64 copy of the model (the float32 model's exact value)."""
    import copy

    from ocon_net.model import decode

    twin = copy.deepcopy(model).double().eval()
    with torch.no_grad():
        out = twin(torch.as_tensor(features, dtype=torch.float64))
        a12n, alpha12 = decode(out["logits"], model.cfg.a_max)
    return {
        "a12n": a12n.numpy(),
        "alpha12": alpha12.numpy(),
        "trajectory": out["traj"].numpy(),
        "velocity": out["vel"].numpy(),
    }


def test_shipped_card_metrics_reproduce():
    """The card's test-split MAEs, within the float32 band another CPU can move them by.

    An MAE is 1-Lipschitz in its predictions: |MAE(p) - MAE(q)| <= mean |p - q|. This CPU's float32 outputs
    sit mean |p32 - p64| from the exact (float64) ones, another CPU's about as far, so two CPUs differ by
    at most ~2x that; 2x safety: 4 mean |p32 - p64| per field (angles wrapped).
    """
    from ocon_env import dataset as D
    from ocon_env.metrics import summary, wrap_angle

    model = load_pretrained()
    test = D.default().split("test")
    pred = model.predict(test.features)
    got = summary(pred, test, with_kin=False)
    exact = _float64_outputs(model, test.features)
    band = {
        "a12_mae": 4 * np.mean(np.abs(pred["a12n"] - exact["a12n"])),
        "alpha12_mae": 4 * np.mean(np.abs(wrap_angle(pred["alpha12"] - exact["alpha12"]))),
        "traj_mae": 4 * np.mean(np.abs(pred["trajectory"] - exact["trajectory"])),
        "vel_mae": 4 * np.mean(np.abs(pred["velocity"] - exact["velocity"])),
    }
    band["param_mae"] = 0.5 * (band["a12_mae"] + band["alpha12_mae"])
    rec = model.card["metrics"]["test"]
    for key, tol in band.items():
        assert abs(got[key] - rec[key]) <= tol, (key, got[key], rec[key], tol)
    # tight enough to catch a real change: the shipped reference MLP, or inputs moved by 1e-4 relative
    other = summary(load_pretrained("mlp-reference").predict(test.features), test, with_kin=False)
    assert abs(other["param_mae"] - rec["param_mae"]) > band["param_mae"]
    nudged = summary(model.predict(test.features * (1 + 1e-4)), test, with_kin=False)
    assert abs(nudged["param_mae"] - rec["param_mae"]) > band["param_mae"]


# -- the data a checkpoint was trained on: config hash + values, not the bits of one CPU ---------------


def _regenerated_elsewhere(ds):
    from test_dataset import regenerated_elsewhere

    return regenerated_elsewhere(ds)


def test_checkpoint_loads_on_data_regenerated_on_another_cpu(ds, tmp_path, capsys):
    """Content hash differs (last bits of the stored arrays moved, hash recomputed), config and values
    agree: evaluation and resume go on, with one line saying so."""
    from ocon_env import dataset as D
    from ocon_net import evaluate

    train(run_cfg(tmp_path / "run", epochs=1), ds)
    ckpt = C.read(tmp_path / "run" / "best.pt")
    assert ckpt["data_identity"]["content_hash"] == ckpt["data_hash"] == ds.content_hash
    assert ckpt["data_identity"]["config_hash"] == ds.config_hash
    other = _regenerated_elsewhere(ds)
    assert other.content_hash != ds.content_hash and other.config_hash == ds.config_hash
    note = C.check_data(C.data_record(ckpt), other)
    assert "regenerated on another CPU" in note and "\n" not in note
    assert C.check_data(C.data_record(ckpt), ds) is None  # the very data: silent
    path = D.save(other, tmp_path / "elsewhere.npz")
    capsys.readouterr()
    res = evaluate.run(tmp_path / "run" / "best.pt", ("val",), data=str(path), references=False, speed=False)
    assert res["data_hash"] == other.content_hash and "regenerated on another CPU" in res["data_note"]
    noted = [line for line in evaluate.report(res).splitlines() if "another CPU" in line]
    assert noted == [f"note: {res['data_note']}"]
    assert np.isfinite(res["splits"]["val"][next(iter(res["splits"]["val"]))]["param_mae"])
    train(run_cfg(tmp_path / "run", epochs=2, resume=True), other)  # resume too
    assert "regenerated on another CPU" in capsys.readouterr().err
    # exported: the card and the slim .pt keep the identity
    export(tmp_path / "run" / "best.pt", "tiny", directory=tmp_path / "pretrained")
    model = load_pretrained("tiny", directory=tmp_path / "pretrained")
    assert model.card["data_config_hash"] == ds.config_hash
    assert "regenerated on another CPU" in C.check_data(model.data_record, other)


def test_checkpoint_from_another_dataset_config_is_refused(ds, tmp_path):
    from ocon_env.dataset import generate
    from ocon_net import evaluate

    train(run_cfg(tmp_path / "run", epochs=1), ds)
    path = generate(grid_size=31).save(tmp_path / "other.npz")
    with pytest.raises(ValueError, match="trained on another dataset") as err:
        evaluate.run(tmp_path / "run" / "best.pt", ("val",), data=str(path), references=False, speed=False)
    message = str(err.value)
    assert "\n" not in message and "grid_size 30 != 31" in message and "--data FILE" in message
    # the same config, values moved beyond round-off (a generator change nobody versioned): refused too
    ckpt = C.read(tmp_path / "run" / "best.pt")
    moved = _regenerated_elsewhere(ds)
    moved.trajectory = moved.trajectory * (1 + 1e-9)
    with pytest.raises(ValueError, match="differ beyond round-off"):
        C.check_data(C.data_record(ckpt), moved)


def test_checkpoints_before_the_config_hash(ds, tmp_path):
    """A checkpoint that records only the content hash (the shipped ones): trained on the default dataset
    (train config ``data: ""``), it is the default config's at generator version 1 and its c99 and
    standardization statistics must agree; trained on a file, only that very file is its data."""
    from ocon_env import dataset as D

    train(run_cfg(tmp_path / "run", epochs=1), ds)
    ckpt = C.read(tmp_path / "run" / "best.pt")
    old = {k: v for k, v in ckpt.items() if k != "data_identity"}
    other = _regenerated_elsewhere(ds)
    assert C.check_data(C.data_record(old), ds) is None  # the same bytes
    # trained on data "" = the default dataset, which this small one is not
    with pytest.raises(ValueError, match="trained on the default dataset"):
        C.check_data(C.data_record(old), other)
    # trained on a file: no config recorded, only the identical file
    on_file = dict(old, train_config=dict(old["train_config"], data="some.npz"))
    with pytest.raises(ValueError, match="records no dataset config"):
        C.check_data(C.data_record(on_file), other)
    # the rule for the default dataset, on this small one: a legacy record whose config is ds's
    record = dict(C.data_record(old), config_hash=ds.config_hash)
    assert "regenerated on another CPU" in C.check_data(record, other)
    bad = dict(record, values=dict(record["values"], c99=ds.c99 * (1 + 1e-9)))
    with pytest.raises(ValueError, match="differ beyond round-off"):
        C.check_data(bad, other)
    assert D.LEGACY_DEFAULT_CONFIG_HASH == D.config_hash(D.DatasetConfig())


def test_shipped_checkpoints_accept_the_default_dataset_of_this_cpu():
    """The shipped cards record data 396ba4ae2f8b (an Intel Xeon's generation) and c99 = 41.0189...; the
    default dataset generated here is accepted whatever its content hash, and nothing else is."""
    from ocon_env import dataset as D

    default = D.default()
    for name in ("oconnet-compact", "mlp-reference"):
        model = load_pretrained(name)
        record = model.data_record
        assert record["config_hash"] == D.LEGACY_DEFAULT_CONFIG_HASH
        note = C.check_data(record, default, name)
        assert note is None or "regenerated on another CPU" in note
    with pytest.raises(ValueError, match="another dataset"):
        C.check_data(load_pretrained().data_record, D.generate(grid_size=30))


# --- another family (issue 20 item 5): the same train.py, the family's data, metrics and head --------------


@pytest.fixture(scope="module")
def gds():
    from ocon_net import family

    return family.protocol_dataset("goldberg5r", 300, seed=2)  # about 240 / 30 / 30, from the protocol


def test_family_metrics_of_the_truth_and_of_a_wrapped_truth(gds):
    from ocon_net import family

    test = gds.split("test")
    exact = {"shape": test.shape, "trajectory": test.trajectory, "velocity": test.velocity}
    got = family.summary(exact, test, "goldberg5r")
    assert got["param_mae"] == 0.0 and got["traj_mae"] == 0.0 and got["feasible_fraction"] == 1.0
    # the stand-in's curves are the protocol's own positions: Kin-Traj-MAE and fit are round-off of O(1)
    # normalized coordinates (a 5-link D-H product, ~1e-15; 1e-12 leaves 1000x)
    assert got["kin_traj_mae"] < 1e-12 and got["waypoint_fit_median"] < 1e-12
    # angles are periodic: the truth moved by whole turns is the truth; a quarter turn on beta is 90 degrees
    turned = family.summary({"shape": test.shape + 2 * np.pi * np.array([1, -2, 3])}, test, "goldberg5r")
    assert turned["param_mae"] < 1e-12
    off = family.summary({"shape": np.mod(test.shape + [np.pi / 2, 0, 0], 2 * np.pi)}, test, "goldberg5r")
    # wrapping a difference of values in [0, 2 pi) costs a few ulps of 2 pi: 1e-9 degrees is far above it
    assert abs(off["beta_mae_deg"] - 90.0) < 1e-9 and off["alpha_mae"] < 1e-12
    assert abs(off["param_mae"] - np.pi / 6) < 1e-12  # the mean of the three entries' MAE


def test_tiny_goldberg_training_run_end_to_end(gds, tmp_path):
    cfg = run_cfg(tmp_path, mechanism="goldberg5r", lr=3e-3, epochs=3)
    res = train(cfg, gds)
    assert res["epochs_done"] == 3
    log = read_log(tmp_path)
    assert {"beta_mae_deg", "alpha_mae_deg", "gamma_mae_deg", "kin_traj_mae", "waypoint_fit_median"} <= set(
        log[-1]["val"]
    )
    model, ckpt = C.load_model(tmp_path / "best.pt")
    assert model.cfg.mechanism == "goldberg5r" and ckpt["data_identity"]["mechanism"] == "goldberg5r"
    assert ckpt["standardization"]["length_medians"] == []  # three angles, no length
    pred = model.predict(gds.split("test").features)
    assert pred["shape"].shape == (len(gds.split("test")), 3)
    # evaluate_model scores it with the family's metrics; the Bennett evaluation table refuses it
    from ocon_net import evaluate as E
    from ocon_net import family as FAM

    assert E.evaluate_model(model, gds.split("test")) == FAM.summary(pred, gds.split("test"), "goldberg5r")
    with pytest.raises(ValueError, match="goldberg5r model: benchmarks/family_transfer.py"):
        E.run(tmp_path / "best.pt", references=False, speed=False)
    # the card's path: export, then load by name strictly with its sha256 check
    export(tmp_path / "best.pt", "tiny-goldberg", directory=tmp_path)
    shipped = load_pretrained("tiny-goldberg", directory=tmp_path)
    np.testing.assert_array_equal(shipped.predict(gds.features[:5])["shape"], model.predict(gds.features[:5])["shape"])
    # resuming on other data of the family is refused; the same data resumes to the end
    from ocon_net import family

    other = family.protocol_dataset("goldberg5r", 300, seed=3)
    with pytest.raises(ValueError, match="other goldberg5r data"):
        train(run_cfg(tmp_path, mechanism="goldberg5r", lr=3e-3, epochs=4, resume=True), other)
    assert train(run_cfg(tmp_path, mechanism="goldberg5r", lr=3e-3, epochs=4, resume=True), gds)["epochs_done"] == 4


def test_family_option_contradicting_overrides_is_refused(gds, tmp_path):
    with pytest.raises(ValueError, match="contradicts"):
        train(run_cfg(tmp_path, mechanism="goldberg5r", overrides='{"mechanism": "bennett"}'), gds)


def test_shipped_bennett_configs_predate_the_mechanism_field_and_load_strict():
    for name in ("oconnet-compact", "oconnet-paper", "mlp-reference"):
        model = load_pretrained(name)
        assert "mechanism" not in model.card["model_config"]  # written before the field: the default applies
        assert model.cfg.mechanism == "bennett"
        assert model(torch.zeros(2, 3, 7))["logits"].shape == (2, 3)


def test_training_imports_without_gymnasium_sb3_or_cvxpy():
    """The GPU machine's image has torch, numpy, scipy, matplotlib and tqdm only: training (Bennett's and every
    family's, and the path and motion priors) must import none of the env / agent extras (a fresh process, so
    that modules other tests loaded do not count)."""
    import subprocess
    import sys

    code = (
        "import sys; import ocon_net.train, ocon_net.family, ocon_net.path_prior, ocon_net.motion_prior; "
        "print(sorted({'gymnasium', 'stable_baselines3', 'cvxpy'} & set(sys.modules)))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]", out.stdout + out.stderr
