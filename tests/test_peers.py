"""benchmarks.peers: the 5-point rational-linkages peer, its conversion to our Design, and the GPL fence."""

from __future__ import annotations

import math
import pathlib
import subprocess
import sys

import numpy as np
import pytest

from benchmarks import peers
from ocon_env import kinematics as K
from ocon_env import path as P
from ocon_env import path_data as PD

ROOT = pathlib.Path(__file__).resolve().parents[1]
needs_peer = pytest.mark.skipif(not peers.available(), reason=f"rational-linkages {peers.NOT_INSTALLED}")


def test_package_never_imports_the_peer():
    code = (
        "import sys, ocon_env, ocon_net, agents, benchmarks.peers, ocon_env.path_shapes; "
        "print('rational_linkages' in sys.modules)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=ROOT)
    assert out.stdout.strip() == "False"


@pytest.mark.parametrize("package", ["ocon_env", "ocon_net", "agents"])
def test_package_source_never_names_the_peer(package):
    named = [p.name for p in (ROOT / package).rglob("*.py") if "rational_linkages" in p.read_text()]
    assert named == []


def test_not_installed(monkeypatch):
    monkeypatch.setattr(peers, "available", lambda: False)
    r = peers.peer_rational_linkages(np.eye(5, 3) + np.arange(5)[:, None] * 0.1)
    assert (r["message"], r["design"], math.isnan(r["fit"])) == (peers.NOT_INSTALLED, None, True)


@pytest.mark.parametrize("shape", [(6, 3), (5, 2)])
def test_bad_waypoints(shape):
    with pytest.raises(ValueError, match=r"finite \(5, 3\) array"):
        peers.peer_rational_linkages(np.zeros(shape))


def _lines(design: P.Design, theta1: float):
    """The four joint axes (point, unit direction) of a design at theta1, in the world."""
    joints = design.joints(theta1)
    o2 = K.coupler_positions(theta1, design.a12, design.alpha12)
    axis3 = K.coupler_positions(theta1, design.a12, design.alpha12, [0.0, 0.0, 1.0]) - o2
    axes = [
        np.array([0.0, 0.0, 1.0]),
        K.dh_transform(theta1, design.a12, design.alpha12)[:3, 2],
        axis3,
        np.array([0.0, math.sin(design.alpha23), math.cos(design.alpha23)]),  # alpha41 = alpha23
    ]
    return [(joints[i], design.rotation @ axes[i]) for i in range(4)]


@pytest.mark.parametrize("i", range(4))
def test_design_from_lines_recovers_the_curve(i):
    truth = PD.generate(n_problems=4, n_waypoints=5, seed=3).design(i)
    theta1 = 0.7
    design, _ = peers.design_from_lines(*_lines(truth, theta1), truth.trace(theta1))
    curve = truth.trace(np.linspace(0.0, 2.0 * math.pi, 48, endpoint=False))
    assert np.max(peers.nearest_distances(design, curve)) <= 1e-9 * float(P.waypoint_radius(curve))


@pytest.mark.parametrize("i", range(4))
def test_design_from_lines_axis_mismatch_is_round_off(i):
    truth = PD.generate(n_problems=4, n_waypoints=5, seed=3).design(i)
    _, mismatch = peers.design_from_lines(*_lines(truth, 0.7), truth.trace(0.7))
    assert mismatch <= 1e-9


def test_dense_fit_of_the_truth():
    probs = PD.generate(n_problems=1, n_waypoints=5, seed=3)
    assert peers.dense_fit(probs.design(0), probs.waypoints[0]) <= 1e-12


@pytest.fixture(scope="module")
def peer_runs():
    probs = PD.generate(n_problems=3, n_waypoints=5, seed=11)
    return [peers.peer_rational_linkages(w) for w in probs.waypoints]


@needs_peer
@pytest.mark.parametrize("i", range(3))
def test_peer_solves(peer_runs, i):
    assert peer_runs[i]["fit"] <= 1e-9, peer_runs[i]["message"]


@needs_peer
@pytest.mark.parametrize("i", range(3))
def test_peer_design_is_its_linkage(peer_runs, i):
    assert peer_runs[i]["conversion_error"] <= 1e-8


@needs_peer
def test_peer_returns_a_design(peer_runs):
    assert all(isinstance(r["design"], P.Design) for r in peer_runs)
