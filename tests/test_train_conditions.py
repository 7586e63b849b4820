"""``train_conditions`` and ``expert.conditions``: training envs and demonstrations drawn from the
validation suite's perturbation family, with the training (or expert) seed, never the suite's."""

from __future__ import annotations

import pytest
import torch
from hydra import compose, initialize_config_dir
from hydra.errors import HydraException
from omegaconf.errors import OmegaConfBaseException

import fisher_rl.stages  # noqa: F401  (registers the stages' schemas)
from fisher_rl.algos.registry import read_checkpoint
from fisher_rl.config import CONF_DIR, register_configs
from fisher_rl.eval.suites import load_suite
from fisher_rl.stages import STAGES
from fisher_rl.stages.common import conditions_record, env_for_training, suite_env
from fisher_rl.stages.expert import demo_conditions, expert_world
from fisher_rl.stages.pipeline import world_of

from .helpers import one_env, short_expert_file

register_configs()

PERTURBATION = (
    "start_jitter",
    "heading_jitter_deg",
    "speed_jitter",
    "sensor_noise",
    "layout_scale_jitter",
    "layout_rotation_deg",
)


def _cfg(*overrides):
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base=None):
        return compose(config_name="config", overrides=["stage=madac", *overrides])


def test_suite_conditions_take_the_suites_perturbations_and_the_training_seed():
    suite = load_suite("validation", "4")
    nominal = env_for_training(_cfg("scenario=4", "num_envs=4"))
    assert all(getattr(nominal.cfg, k) == 0 for k in PERTURBATION)
    cfg = _cfg("scenario=4", "num_envs=4", "train_conditions=suite", "seed=3")
    env = env_for_training(cfg)
    assert {k: getattr(env.cfg, k) for k in PERTURBATION} == pytest.approx(suite.env_options())
    # conf/suites/validation.yaml
    assert env.cfg.start_jitter == 2.0 and env.cfg.layout_rotation_deg == 10.0
    # the episodes are drawn from the training seed: not the validation suite's own episodes
    val = suite_env(cfg, suite, episodes=4)
    starts, val_starts = (
        env.reset().get(("agents", "position")),
        val.reset().get(("agents", "position")),
    )
    assert not torch.allclose(starts, val_starts)
    again = env_for_training(cfg).reset().get(("agents", "position"))
    assert torch.equal(starts, again)  # one seed, one draw
    # and redrawn at every reset: episodes differ
    assert not torch.equal(starts, env.reset().get(("agents", "position")))
    assert (
        conditions_record(cfg) == {"train_conditions": "suite"} and conditions_record(_cfg()) == {}
    )


def test_a_bad_conditions_value_is_refused_with_the_allowed_ones():
    for key, allowed in (
        ("train_conditions", "nominal, suite"),
        ("expert.conditions", "own, suite"),
    ):
        with pytest.raises((HydraException, OmegaConfBaseException)) as err:
            _cfg(f"{key}=sometimes")
        assert allowed in f"{err.value} {err.value.__cause__}"


def test_suite_demonstrations_have_their_own_world_and_the_nominal_keys_are_unchanged():
    own, suite = _cfg("scenario=4"), _cfg("scenario=4", "expert.conditions=suite")
    assert demo_conditions(own) == {
        "start_jitter": 1.0,
        "heading_jitter_deg": 5.0,
        "speed_jitter": 0.05,
        "sensor_noise": 0.05,
    }
    assert demo_conditions(suite) == pytest.approx(load_suite("validation", "4").env_options())
    # the files made before keep their names
    assert "conditions" not in expert_world(own)["disturbances"]
    assert expert_world(suite)["disturbances"]["conditions"] == "suite"
    assert expert_world(own) != expert_world(suite)
    assert "train_conditions" not in world_of(own)
    assert world_of(_cfg("scenario=4", "train_conditions=suite"))["train_conditions"] == "suite"


def test_masac_under_suite_conditions_records_them(tmp_path, monkeypatch):
    scen, path, _, _ = short_expert_file(tmp_path)
    monkeypatch.chdir(tmp_path)
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base=None):
        cfg = compose(
            config_name="config",
            overrides=one_env(
                [
                    "stage=masac",
                    f"scenario='{scen}'",
                    f"masac.expert_path='{path}'",
                    "train_conditions=suite",
                    "masac.algo.hidden=16",
                    "masac.experiment.batch_size=16",
                    "masac.experiment.warmup_steps=60",
                    "masac.experiment.frames_per_batch=60",
                    "masac.experiment.total_frames=120",
                    "masac.experiment.eval_interval=0",
                    "masac.experiment.progress=false",
                ]
            ),
        )
    STAGES["masac"](cfg)
    extra = read_checkpoint(tmp_path / "checkpoint.pt")["extra"]
    assert extra["train_conditions"] == "suite"
