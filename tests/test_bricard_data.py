"""Bricard datasets by the paper's protocol (family_data, candidates="sampled"): gates, arrays, files, CLI."""

from __future__ import annotations

import numpy as np
import pytest

from ocon_env import family_data as FD
from ocon_env import features as F
from ocon_env import mechanisms
from ocon_env.protocol import Protocol

# Sizes: ~20 % (line) and ~5 % (plane) of assembled draws are cranks (bricard docstring), so these give
# a few dozen (line) and about ten (plane) samples in about a second each.
_N = {"bricard-line": 120, "bricard-plane": 300}
_SAMPLER_KEYS = ("condition", "parallel", "proportions", "near_rigid", "not_traced")


@pytest.fixture(scope="module", params=sorted(_N))
def tiny(request):
    return FD.generate(mechanism=request.param, n_candidates=_N[request.param])


def test_sampled_is_the_bricard_default_and_grid_families_hash_as_before():
    for name in _N:
        cfg = FD.FamilyDataConfig(mechanism=name)
        assert cfg.candidates == "sampled" and cfg.n_candidates == FD._DEFAULT_N_CANDIDATES[name]
    gold = FD.FamilyDataConfig()
    assert gold.candidates == "grid" and gold.n_candidates == 0
    # the config hash is of the config's fields only (no float computation): the same on every CPU; this is
    # Goldberg's default before the sampled option existed, which must not move
    assert FD.config_hash(gold) == "57bc9df5df8d0f11e5c00a463f9ac10bbe4ccd73773d5c07b763ee187f56d0cd"


def test_bad_candidate_options_are_refused():
    with pytest.raises(ValueError, match="candidates"):
        FD.FamilyDataConfig(mechanism="bricard-line", candidates="random")
    with pytest.raises(ValueError, match="n_candidates"):
        FD.FamilyDataConfig(mechanism="bricard-line", n_candidates=0)
    with pytest.raises(ValueError, match="sample_with_counts"):
        FD.FamilyDataConfig(mechanism="goldberg5r", candidates="sampled", n_candidates=10)


def test_gates_count_every_candidate(tiny):
    g = tiny.meta["gates"]
    name = tiny.mechanism
    assert g["sampled_assembled"] == _N[name]
    assert g["candidates"] == g["sampled_assembled"] + g["sampler_surplus_unused"] + sum(
        g[f"sampler_rejected_{k}"] for k in _SAMPLER_KEYS
    )
    after_crank = g["sampled_assembled"] - g["gate1_rejected_rocking_input"] - g["gate1_rejected_input_turns_back"]
    rejected_later = sum(
        g[k]
        for k in (
            "gate1_rejected_infeasible",
            "gate1_rejected_length_range",
            "gate1_rejected_twin",
            "gate2_rejected_not_full_cycle",
            "gate2_rejected_loop_residual",
            "gate3_rejected_branch_jump",
        )
    )
    assert g["kept"] == after_crank - rejected_later == len(tiny) > 0
    # every kept shape is a crank, traced closed to the continuation's 1e-12 contract
    assert tiny.meta["gate2_max_loop_residual"] <= 1e-12
    m = mechanisms.get(name)
    _, _, turns = m.input_range(tiny.shape[0])
    assert turns


def test_arrays_are_the_protocols(tiny):
    n = len(tiny)
    assert tiny.trajectory.shape == (n, 64, 3) and tiny.velocity.shape == (n, 64, 3)
    assert tiny.features.shape == (n, 3, 7) and np.isfinite(tiny.features).all()
    assert set(np.unique(tiny.split_code)) <= {0, 1, 2}
    # stored trajectories are low-passed (harmonics <= 72 of 360 frames), exact protocol positions are not:
    # they differ by at most the measured low-pass shift (meta, normalized units) plus round-off
    frames = 2 * np.pi * F.traj_frame_indices(360, 64) / 360  # the 64 kept frames of the 360 traced
    exact = Protocol(tiny.mechanism, tiny.c99).positions(tiny.shape, frames)
    assert np.abs(exact - tiny.trajectory).max() <= tiny.meta["lowpass_max_shift"] + 1e-12


def test_save_load_round_trip(tiny, tmp_path):
    path = FD.save(tiny, tmp_path / "b.npz")
    back = FD.load(path)
    assert back.mechanism == tiny.mechanism and back.config == tiny.config
    assert back.content_hash == tiny.content_hash and back.config_hash == tiny.config_hash
    np.testing.assert_array_equal(back.shape, tiny.shape)


@pytest.mark.parametrize("name", sorted(_N))
def test_tracked_point_sees_every_shape_parameter(name):
    m = mechanisms.get(name)
    proto = Protocol(name)
    x = m.sample(3, 4)
    base = proto.features(x)
    for j in range(m.shape_space.size):
        moved = x.copy()
        moved[:, j] += 1e-3
        keep = np.array([m.input_range(r)[2] for r in moved])  # cranks stay cranks under a small change
        assert keep.any()
        # a 1e-3 change of one parameter moves the features by O(1e-3) (rates O(1) on the sampled box);
        # 1e-6 is far above the 1e-12 closure contract and far below the effect
        assert (np.abs(proto.features(moved[keep]) - base[keep]).max(axis=(1, 2)) > 1e-6).all()


def test_cli_generates_a_bricard_line_dataset(tmp_path):
    from ocon_cli.main import main

    out = tmp_path / "line.npz"
    assert main(["data", "generate", "--mechanism", "bricard-line", "--n-candidates", "60", "--out", str(out)]) == 0
    ds = FD.load(out)
    assert ds.mechanism == "bricard-line" and ds.config.n_candidates == 60 and len(ds) > 0
