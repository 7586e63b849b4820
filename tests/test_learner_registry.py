"""The stage registry: every stage and learner is registered by its own module, and a new learner
(``tests/example_learner.py``) needs one module and no loop of its own."""

from __future__ import annotations

import json

import pytest
import torch
from hydra import compose, initialize_config_dir
from hydra.errors import ConfigCompositionException
from tensordict.nn import set_interaction_type
from torchrl.envs.utils import ExplorationType

from fisher_rl.algos.learner import AgentSpecs
from fisher_rl.algos.registry import POLICY_LOADERS, import_learners, load_policy, read_checkpoint
from fisher_rl.config import CONF_DIR, register_configs
from fisher_rl.stages import LEARNERS, STAGES
from fisher_rl.stages.common import env_from_config
from fisher_rl.stages.registry import register_stage
from fisher_rl.stages.training import LEARNER_STAGES

from . import example_learner

register_configs()


def _cfg(*overrides):
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base=None):
        return compose(config_name="config", overrides=list(overrides))


def test_every_shipped_stage_and_learner_is_registered():
    assert {
        "pipeline",
        "rollout",
        "waypoint",
        "expert",
        "inspect",
        "madac",
        "gail",
        "masac",
        "bc",
        "dataset",
        "evaluate",
        "report",
        "cql",
        "maigdt",
    } <= set(STAGES)
    assert LEARNERS["madac"] == ("madac", "maidac") and LEARNERS["masac"] == ("masac",)
    assert all(getattr(STAGES[s], "trains", False) for s in LEARNERS)
    # every learner runs on the one training stage
    assert {s: LEARNER_STAGES[s].name for s in LEARNERS} == {s: s for s in LEARNERS}
    # every checkpoint algorithm has its policy loader, registered by its learner's module alone
    import_learners()
    assert {a for algos in LEARNERS.values() for a in algos} <= set(POLICY_LOADERS)


def test_a_second_module_cannot_take_a_registered_stage_name():
    def run_madac(cfg):  # same name, another module
        return None

    run_madac.__module__ = "someone_else"
    with pytest.raises(ValueError, match="stage 'madac' is registered twice"):
        register_stage("madac")(run_madac)
    assert STAGES["madac"].__module__ == "fisher_rl.stages.learners"


def test_the_example_learner_trains_on_the_one_trainer_and_its_policy_loads(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert LEARNERS["reinforce"] == ("reinforce",) and "reinforce" in POLICY_LOADERS
    # its schema is its config: no YAML file, and Hydra still checks the keys' types; its settings
    # live at the root key named after it, as every stage's
    cfg = _cfg("stage=reinforce", "num_envs=2", "reinforce.experiment.total_frames=120")
    assert cfg.stage == "reinforce" and cfg.reinforce.experiment.frames_per_batch == 40
    assert cfg.reinforce.experiment.total_frames == 120 and cfg.reinforce.algo.lr == 1e-3
    assert (
        not (CONF_DIR / "stage" / "reinforce.yaml").exists()
        and not (CONF_DIR / "reinforce").exists()
    )
    with pytest.raises(ConfigCompositionException, match="reinforce.experiment.frames_per_batch"):
        _cfg("stage=reinforce", "reinforce.experiment.frames_per_batch=many")
    metrics = STAGES["reinforce"](cfg)
    # 120 frames in batches of 40 from 2 batched envs: 3 collector iterations, one update each
    assert metrics["frames"] == 120 and metrics["iterations"] == 3 and metrics["updates"] == 3
    assert metrics["algo"] == "reinforce" and torch.isfinite(torch.tensor(metrics["last"]["loss"]))
    saved = json.loads((tmp_path / "metrics.json").read_text())
    assert (
        saved["budget"]["total"]["env_frames"] == 120 and saved["budget"]["total"]["updates"] == 3
    )
    # the trainer wrote the checkpoint and the policy file; the registry reads the policy back
    ck = read_checkpoint(tmp_path / "checkpoint.pt")
    assert ck["extra"]["algo"] == "reinforce" and set(ck["modules"]) == {"actor", "optim"}
    env = env_from_config(cfg, num_envs=3)
    policy = load_policy(tmp_path / "policy.pt", env)
    with torch.no_grad(), set_interaction_type(ExplorationType.DETERMINISTIC):
        action = policy(env.reset())["agents", "action"]
    assert action.shape == (3, 2, 2)
    assert bool((action >= env.action_low).all() and (action <= env.action_high).all())
    # the trained weights are the learner's, not a fresh init
    trained = example_learner.Reinforce(
        example_learner.ReinforceConfig(), AgentSpecs.of_env(env)
    ).actor
    trained.load_state_dict(ck["modules"]["actor"])
    for a, b in zip(policy.parameters(), trained.parameters(), strict=True):
        assert torch.equal(a, b)


def test_an_unknown_stage_lists_the_registered_ones(tmp_path):
    import subprocess
    import sys

    # `stage` is a plain string at the root: a config file may name a stage
    # that no module registered
    (tmp_path / "nosuch.yaml").write_text("defaults:\n  - config\n  - _self_\n\nstage: nosuch\n")
    out = subprocess.run(
        [
            sys.executable,
            "-m",
            "fisher_rl",
            "-cd",
            str(tmp_path),
            "-cn",
            "nosuch",
            f"hydra.run.dir={tmp_path / 'run'}",
        ],
        cwd=tmp_path,
        capture_output=True,
        text=True,
    )
    assert out.returncode != 0 and "unknown stage 'nosuch'" in out.stderr + out.stdout
    assert "madac" in out.stderr + out.stdout
