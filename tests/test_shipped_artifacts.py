"""Every artefact shipped in the repository loads and runs, named one by one.

The methods turn a load failure into ``MethodUnavailable`` (right for a user without an artefact), and
``methods(available=True)`` drops such a method silently: so here every shipped file is loaded
explicitly, through the package's loader and through the method that uses it, and a file that no longer
loads fails the suite instead of turning tests into skips. Skips elsewhere are only for optional extras
that are genuinely absent (plotly, mujoco, ray, rational-linkages, playwright and Chromium).
"""

from __future__ import annotations

import json

import gymnasium as gym
import numpy as np
import pytest

import agents
import ocon_env  # noqa: F401  (registers Bennett-v0 and BennettPath-v0)
import ocon_net
from agents import path_prior as agents_path_prior
from agents import sb3_agents, sb3_path
from ocon_env import path_data as PD
from ocon_net import path_prior as PP
from ocon_net.checkpoint import file_sha256
from ocon_net.pretrained import PRETRAINED_DIR

PAPER_CHECKPOINTS = ("mlp-reference", "oconnet-compact", "oconnet-paper")
"""ocon_net/pretrained/<name>.pt + .json: the paper task's models (``ocon_net.load_pretrained``)."""
FAMILY_CHECKPOINTS = (
    ("oconnet-goldberg5r", "goldberg5r"),
    ("mlp-reference-goldberg5r", "goldberg5r"),
    ("oconnet-bricard-line", "bricard-line"),
    ("mlp-reference-bricard-line", "bricard-line"),
    ("oconnet-bricard-plane", "bricard-plane"),
    ("mlp-reference-bricard-plane", "bricard-plane"),
)
"""ocon_net/pretrained/<name>.pt + .json: models of another family (``ocon_net.pretrained.load``), with the family."""
PATH_PRIORS = ("path-prior",)
"""ocon_net/pretrained/<name>.pt + .json: path priors (``ocon_net.path_prior.load``)."""
MOTION_PRIORS = ("motion-prior",)
"""ocon_net/pretrained/<name>.pt + .json: the motion prior (``ocon_net.motion_prior``)."""
REPORTS = (
    "evaluate_oconnet-compact.txt",
    "fig3_oconnet-compact.png",
    "evaluate_oconnet-paper.txt",
    "evaluate_oconnet-paper.json",
    "fig3_oconnet-paper.png",
    "table1_e10_s2.json",
    "table1_e10_s2.md",
)
"""ocon_net/pretrained/: what the shipped models measured (text, a figure, a table)."""
BENNETT_POLICIES = (("ppo", "one-shot"), ("ppo", "refine"), ("sac", "one-shot"))
"""agents/policies/<algo>-<mode>.zip + .json: SB3 policies for Bennett-v0 (``agents.sb3_agents``)."""
FAMILY_POLICIES = (("ppo", "goldberg5r"), ("sac", "goldberg5r"))
"""agents/policies/<algo>-<mechanism>-one-shot.zip + .json: one-shot SB3 policies for another family's Goldberg-v0."""
PATH_POLICIES = ("sac-path",)
"""agents/policies/<name>.zip + .json: the SB3 policy for BennettPath-v0 (``agents.sb3_path``)."""


def test_the_shipped_folders_hold_exactly_these_artefacts():
    """A new artefact is added to the lists above (so that it is loaded here); a lost one fails."""
    checkpoints = PAPER_CHECKPOINTS + tuple(n for n, _ in FAMILY_CHECKPOINTS) + PATH_PRIORS + MOTION_PRIORS
    pretrained = {f"{n}{ext}" for n in checkpoints for ext in (".pt", ".json")} | set(REPORTS)
    assert {p.name for p in PRETRAINED_DIR.iterdir() if p.is_file()} == pretrained
    names = [f"{a}-{m}" for a, m in BENNETT_POLICIES] + list(PATH_POLICIES)
    names += [f"{a}-{fam}-one-shot" for a, fam in FAMILY_POLICIES]
    policies = {f"{n}{ext}" for n in names for ext in (".zip", ".json")}
    assert {p.name for p in sb3_agents.POLICY_DIR.iterdir() if p.is_file()} == policies


def test_every_registered_method_is_available():
    """Every trained artefact a method needs ships, so no method may be unavailable in this checkout."""
    assert agents.methods(available=True, task=None) == agents.methods(task=None)
    for family in ("goldberg5r", "bricard-line", "bricard-plane"):
        assert agents.methods(available=True, mechanism=family) == agents.methods(mechanism=family)


@pytest.mark.parametrize("name", PAPER_CHECKPOINTS)
def test_every_paper_checkpoint_loads_and_predicts(name):
    model = ocon_net.load_pretrained(name)  # strict load after a sha256 check against its card
    assert model.card["name"] == name
    res = model.predict(np.zeros((2, 3, 7)))
    for key in ("a12n", "alpha12"):
        assert res[key].shape == (2,)
        assert np.all(np.isfinite(res[key])), key


@pytest.mark.parametrize(("name", "mechanism"), FAMILY_CHECKPOINTS)
def test_every_family_checkpoint_loads_and_predicts_its_shape(name, mechanism):
    from ocon_env.mechanisms import get
    from ocon_net import pretrained

    model = pretrained.load(name)  # strict load after a sha256 check against its card
    assert model.card["name"] == name and model.cfg.mechanism == mechanism
    k = get(mechanism).shape_space.size
    res = model.predict(np.zeros((2, 3, 7)))
    assert res["shape"].shape == (2, k)
    assert np.all(np.isfinite(res["shape"]))
    assert "test" in model.card["metrics"]  # measured by benchmarks/family_transfer.py


def test_the_paper_configuration_is_the_prior_oconnet_lm_uses_when_named():
    """oconnet-paper ships as the paper's configuration (4.87 M parameters, raw inputs) and is the prior of
    oconnet / oconnet+lm when named: its one-shot guesses are its own (not the compact model's), and the
    refinement from them never ends worse than it starts. How often it solves is measured, not asserted:
    at its 3-epoch budget it is a weak prior (benchmarks/prior_checkpoints.py, README)."""
    from ocon_env import dataset

    model = ocon_net.load_pretrained("oconnet-paper")
    assert model.card["model_name"] == "oconnet-paper"
    assert 4.8e6 < model.num_params() < 4.9e6 and model.cfg.standardize is False
    feats = dataset.default().split("test").features[:20]
    guess = agents.synthesize(feats, "oconnet", checkpoint="oconnet-paper")
    compact = agents.synthesize(feats, "oconnet")
    assert not np.allclose(guess.alpha12, compact.alpha12)
    refined = agents.synthesize(feats, "oconnet+lm", checkpoint="oconnet-paper")
    assert np.all(np.isfinite(refined.fit)) and np.all(refined.fit <= guess.fit)


@pytest.mark.parametrize("name", PATH_PRIORS)
def test_every_path_prior_loads_and_proposes(name):
    card = json.loads((PRETRAINED_DIR / f"{name}.json").read_text())
    # PP.load checks no hash (a flipped weight byte loads), so the file's stored bytes against its card here
    assert file_sha256(PRETRAINED_DIR / f"{name}.pt") == card["sha256"]
    model = PP.load(name)
    assert model.cfg.to_dict() == PP.PathPriorConfig.from_dict(card["config"]).to_dict()
    assert agents_path_prior.prior_model(name) is not None  # the methods' loader: no MethodUnavailable
    w = PD.shipped(PD.SHIPPED["prior-study-n6"]).waypoints[:2]
    x = PP.hypotheses(model, w)
    assert x.shape == (2, model.cfg.hypotheses, 12)
    assert np.all(np.isfinite(x))


@pytest.mark.parametrize(("algo", "mode"), BENNETT_POLICIES)
def test_every_bennett_policy_loads_and_acts(algo, mode):
    assert sb3_agents.available(algo, mode)
    model = sb3_agents.load_policy(algo, mode)
    env = gym.make("Bennett-v0", split="val", **sb3_agents.policy_env_kwargs(algo, mode))
    obs, _ = env.reset(seed=0)
    action, _ = model.predict(obs, deterministic=True)  # SB3 checks the observation space
    assert action.shape == env.action_space.shape
    assert np.all(np.isfinite(action))


@pytest.mark.parametrize(("algo", "mechanism"), FAMILY_POLICIES)
def test_every_family_policy_loads_and_acts(algo, mechanism):
    assert sb3_agents.available(algo, "one-shot", mechanism)
    record = sb3_agents.policy_meta(algo, "one-shot", mechanism)
    assert record["mechanism"] == mechanism and record["env_id"] == "Goldberg-v0"
    model = sb3_agents.load_policy(algo, "one-shot", mechanism)
    env = gym.make("Goldberg-v0", split="val", **record["env_kwargs"])
    obs, _ = env.reset(seed=0)
    action, _ = model.predict(obs, deterministic=True)  # SB3 checks the observation space
    assert action.shape == env.action_space.shape
    assert np.all(np.isfinite(action))


@pytest.mark.parametrize("name", PATH_POLICIES)
def test_every_path_policy_loads_and_acts(name):
    record = json.loads((sb3_agents.POLICY_DIR / f"{name}.json").read_text())
    model = sb3_path.load_policy(str(sb3_agents.POLICY_DIR / f"{name}.zip"))
    env = gym.make("BennettPath-v0", **record["env_kwargs"])
    obs, _ = env.reset(seed=0)
    action, _ = model.predict(obs, deterministic=True)
    assert action.shape == env.action_space.shape
    assert np.all(np.isfinite(action))


def test_the_reports_read():
    for name in REPORTS:
        data = (PRETRAINED_DIR / name).read_bytes()
        if name.endswith(".png"):
            assert data.startswith(b"\x89PNG\r\n\x1a\n"), name
        elif name.endswith(".json"):
            assert json.loads(data), name
        else:
            assert data.decode().strip(), name
