"""``ocon synthesize --mechanism goldberg5r`` end to end: a waypoint file in, the shape by its names out,
a design file that reads back and passes through the waypoints."""

import json

import numpy as np
import pytest

from ocon_cli.main import main
from ocon_env import design_file, family_data
from ocon_env.protocol import Protocol

FIT_TOL = 1e-9
"""The CLI's default success threshold (agents.result.SUCCESS_FIT); the design must meet it again."""


@pytest.fixture(scope="module")
def target():
    ds = family_data.default("goldberg5r")
    x = ds.split("test").shape[5]
    return x, Protocol("goldberg5r", ds.c99).features(x), ds.c99


def test_synthesize_goldberg_from_a_file(tmp_path, target, capsys):
    x, w, c99 = target
    src, out = tmp_path / "w.npy", tmp_path / "design.json"
    np.save(src, w)
    assert main(["synthesize", "--mechanism", "goldberg5r", "--waypoints", str(src), "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "mechanism  goldberg5r" in text and "success True" in text
    assert all(f"{n} = " in text for n in ("beta", "alpha", "gamma"))
    f = design_file.read(out)
    assert (f.mechanism, f.task, f.method) == ("goldberg5r", "bennett", "analytic")
    assert f.fit <= FIT_TOL
    # the placed linkage, read back, traces the waypoints at the paper's angles (the file's theta):
    # the fit (RMS over 3 waypoints) bounds each waypoint's distance by sqrt(3) x fit, plus round-off
    gap = np.linalg.norm(f.placed.trace(f.theta) - w[:, :3], axis=-1)
    assert gap.max() <= np.sqrt(3.0) * FIT_TOL + 1e-12
    np.testing.assert_allclose(f.waypoints, w[:, :3], rtol=0, atol=0)  # stored as given


def test_synthesize_goldberg_index_json_and_list(target, capsys):
    x, _, _ = target
    assert main(["synthesize", "--mechanism", "goldberg5r", "--index", "5", "--method", "oconnet+lm", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["mechanism"] == "goldberg5r" and out["shape_names"] == ["beta", "alpha", "gamma"]
    np.testing.assert_allclose(out["true_x"], x, rtol=0, atol=0)
    assert out["success"] and out["fit"] <= FIT_TOL
    assert main(["synthesize", "--mechanism", "goldberg5r", "--index", "0", "1", "2"]) == 0
    assert "3 of 3 solved" in capsys.readouterr().out
    assert main(["synthesize", "--mechanism", "goldberg5r", "--list"]) == 0
    listed = capsys.readouterr().out.split()
    assert {"analytic", "oconnet+lm", "sb3_ppo", "sb3_sac"} <= set(listed)


def test_synthesize_goldberg_refuses_bennett_parameters(tmp_path, capsys):
    assert main(["synthesize", "--mechanism", "goldberg5r", "--a12", "0.3", "--alpha12", "1.0"]) == 2
    assert "Bennett's parameters" in capsys.readouterr().err
    assert main(["synthesize", "--mechanism", "nope", "--index", "0"]) == 2
    batch_out = ["synthesize", "--mechanism", "goldberg5r", "--index", "0", "1", "--out", str(tmp_path / "d.json")]
    assert main(batch_out) == 2
    assert "one problem" in capsys.readouterr().err
