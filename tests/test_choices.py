"""Choice-valued settings (:mod:`fisher_rl.choices`): a bad value fails at composition listing the
allowed ones, Python-built configs take the plain strings, and everything saved from a config (JSON,
YAML, checkpoints, step keys, file names) holds the plain values, as when they were strings."""

from __future__ import annotations

import dataclasses
import json
from dataclasses import asdict, replace
from enum import Enum

import pytest
from hydra import compose, initialize_config_dir
from hydra.errors import ConfigCompositionException
from omegaconf import OmegaConf

from fisher_rl.algos.cql import CQLConfig
from fisher_rl.algos.gail import GAILConfig
from fisher_rl.algos.madac import MADACConfig
from fisher_rl.algos.maigdt import MAIGDTConfig
from fisher_rl.choices import (
    ActionLabel,
    Choice,
    DiscriminatorMode,
    LoggerBackend,
    ObsNorm,
    RewardSetting,
    Sampling,
    Selection,
)
from fisher_rl.config import CONF_DIR, Config, RewardConfig, register_configs
from fisher_rl.stages.dataset import OfflineDatasetConfig
from fisher_rl.stages.evaluate import EvaluateStageConfig
from fisher_rl.stages.expert import ExpertStageConfig, expert_dataset_path
from fisher_rl.stages.pipeline import world_of
from fisher_rl.train import ExperimentConfig
from fisher_rl.utils.torch_files import load_state, save_state

from .test_pipeline import dry_run

register_configs()


def _cfg(*overrides):
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base=None):
        return compose(config_name="config", overrides=list(overrides))


def _plain(x):
    """``x`` with every Enum member replaced by its value: what the settings were as strings."""
    if isinstance(x, dict):
        return {k: _plain(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_plain(v) for v in x]
    return x.value if isinstance(x, Enum) else x


# --------------------------------------------------------------------------- composition
BAD = [  # (stage, key, the allowed values as Hydra lists them)
    (None, "reward", "cooperative, mixed, split"),
    (None, "env.reward.team_aggregate", "min, max"),
    (None, "discriminator", "centralized, decentralized"),
    ("madac", "madac.algo.discriminator", "centralized, decentralized"),
    ("madac", "madac.experiment.logger", "csv, tensorboard, wandb, mlflow, none"),
    ("madac", "madac.experiment.select", "best, safe, last"),
    ("madac", "madac.dataset.action_label", "executed, clean"),
    # the demonstrations' settings, mounted by madac
    ("madac", "expert.compression", "zstd, lz4, none"),
    ("maigdt", "maigdt.algo.obs_norm", "scale, dataset"),
    ("maigdt", "maigdt.algo.sampling", "episode, step, file"),
    ("maigdt", "maigdt.algo.lr_schedule", "constant, cosine"),
    ("maigdt", "maigdt.experiment.select", "best, safe, last"),
    ("maigdt", "maigdt.experiment.logger", "csv, tensorboard, wandb, mlflow, none"),
    ("gail", "gail.algo.discriminator", "centralized, decentralized"),
    ("gail", "gail.experiment.logger", "csv, tensorboard, wandb, mlflow, none"),
    ("cql", "cql.algo.loss_function", "l1, l2, smooth_l1"),
    ("cql", "cql.experiment.select", "best, safe, last"),
    ("masac", "masac.experiment.logger", "csv, tensorboard, wandb, mlflow, none"),
    ("dataset", "dataset.rollout.action_label", "executed, clean"),
    ("dataset", "dataset.rollout.compression", "zstd, lz4, none"),
    ("expert", "expert.compression", "zstd, lz4, none"),
    ("evaluate", "evaluate.compression", "zstd, lz4, none"),
    ("rollout", "rollout.policy", "pursuit"),
    # the pipeline's steps read their stages' keys, spelled as when those stages run alone
    ("pipeline", "madac.experiment.select", "best, safe, last"),
    ("pipeline", "dataset.rollout.action_label", "executed, clean"),
    ("pipeline", "maigdt.algo.obs_norm", "scale, dataset"),
    ("pipeline", "evaluate.compression", "zstd, lz4, none"),
    ("pipeline", "pipeline.expert_dart.action_label", "executed, clean"),
    ("pipeline", "pipeline.refine_sampling", "episode, step, file"),
]


@pytest.mark.parametrize("stage, key, allowed", BAD, ids=[f"{s}:{k}" for s, k, _ in BAD])
def test_a_bad_choice_fails_at_composition_listing_the_values(stage, key, allowed):
    overrides = [*([f"stage={stage}"] if stage else []), f"{key}=bogus"]
    with pytest.raises(ConfigCompositionException) as err:
        _cfg(*overrides)
    assert f"Invalid value 'bogus', expected one of [{allowed}]" in str(err.value.__cause__)
    # and each allowed value composes, into the member that equals its string
    for value in allowed.split(", "):
        node = OmegaConf.select(_cfg(*overrides[:-1], f"{key}={value}"), key)
        assert (
            isinstance(node, Choice) and node == value and str(node) == value and f"{node}" == value
        )


def test_the_cli_refuses_a_bad_choice_naming_the_allowed_values(tmp_path, run_cli):
    args = ["--cfg", "job", "stage=maigdt", f"hydra.run.dir={tmp_path}"]
    code, _, err = run_cli(*args, "maigdt.algo.obs_norm=bogus")
    assert code == 2
    (line,) = err
    assert (
        "Invalid value 'bogus', expected one of [scale, dataset]" in line
        and "maigdt.algo.obs_norm" in line
    )
    code, out, _ = run_cli(*args, "maigdt.algo.obs_norm=dataset")
    assert code == 0
    assert "obs_norm: dataset" in out  # the YAML Hydra prints and saves holds the plain value


# -------------------------------------------------------------------------- configs built in Python
@pytest.mark.parametrize(
    "build, field, value, member",
    [
        (lambda **kw: MAIGDTConfig(**kw), "obs_norm", "dataset", ObsNorm.dataset),
        (lambda **kw: MAIGDTConfig(**kw), "sampling", "file", Sampling.file),
        (lambda **kw: ExperimentConfig(**kw), "logger", "none", LoggerBackend.none),
        (
            lambda **kw: MADACConfig(**kw),
            "discriminator",
            "decentralized",
            DiscriminatorMode.decentralized,
        ),
        (lambda **kw: ExperimentConfig(**kw), "logger", "tensorboard", LoggerBackend.tensorboard),
        (lambda **kw: CQLConfig(**kw), "loss_function", "l1", "l1"),
        (lambda **kw: ExperimentConfig(**kw), "select", "last", Selection.last),
        (lambda **kw: ExperimentConfig(**kw), "select", "safe", Selection.safe),
        (
            lambda **kw: GAILConfig(**kw),
            "discriminator",
            "decentralized",
            DiscriminatorMode.decentralized,
        ),
        (lambda **kw: OfflineDatasetConfig(**kw), "action_label", "clean", ActionLabel.clean),
        (lambda **kw: OfflineDatasetConfig(**kw), "compression", "lz4", "lz4"),
        (lambda **kw: ExpertStageConfig(**kw), "compression", "none", "none"),
        (lambda **kw: EvaluateStageConfig(**kw), "compression", "lz4", "lz4"),
        (lambda **kw: RewardConfig(**kw), "setting", "split", RewardSetting.split),
        (lambda **kw: RewardConfig(**kw), "team_aggregate", "max", "max"),
        (lambda **kw: Config(**kw), "reward", "cooperative", RewardSetting.cooperative),
        (
            lambda **kw: Config(**kw),
            "discriminator",
            "decentralized",
            DiscriminatorMode.decentralized,
        ),
    ],
)
def test_python_built_configs_take_plain_strings(build, field, value, member):
    got = getattr(build(**{field: value}), field)
    assert isinstance(got, Choice) and got == member == value
    # a member is taken as it is, and a bad string fails with one line listing the values
    assert getattr(build(**{field: got}), field) is got
    with pytest.raises(ValueError, match="bogus") as err:
        build(**{field: "bogus"})
    assert "\n" not in str(err.value) and all(v in str(err.value) for v in type(got).values())


def test_messages_of_bad_python_choices():
    with pytest.raises(
        ValueError, match=r"^obs_norm must be one of \['scale', 'dataset'\], got 'minmax'$"
    ):
        MAIGDTConfig(obs_norm="minmax")
    with pytest.raises(
        ValueError,
        match=r"^unknown discriminator 'both'; expected one of \['centralized', "
        r"'decentralized'\]$",
    ):
        MADACConfig(discriminator="both")
    with pytest.raises(
        ValueError,
        match=r"^unknown reward setting 'greedy'; expected one of cooperative, mixed, split$",
    ):
        RewardConfig(setting="greedy")
    assert Config().discriminator == "centralized"  # the root's default, which the stages read
    assert Config(discriminator="decentralized").discriminator == "decentralized"


def test_pipeline_defaults_built_in_python_hold_members():
    """The pipeline's defaults (built with strings, e.g. ``obs_norm="dataset"``) and ``replace``
    (as the refinement rounds use for ``sampling``) end up as members too."""
    cfg = _cfg()
    maigdt, st = OmegaConf.to_object(cfg.maigdt), OmegaConf.to_object(cfg.pipeline)
    assert (
        maigdt.algo.obs_norm is ObsNorm.dataset and st.expert_dart.action_label is ActionLabel.clean
    )
    assert replace(maigdt.algo, sampling="step").sampling is Sampling.step


# --------------------------------------------------------------------------- what is saved
def test_configs_serialise_to_the_plain_values():
    cfg = MAIGDTConfig(obs_norm="dataset", sampling="file")
    saved = json.loads(json.dumps(asdict(cfg)))
    assert (
        saved["obs_norm"] == "dataset"
        and saved["sampling"] == "file"
        and saved["lr_schedule"] == "cosine"
    )
    assert all(
        type(v) is str for k, v in saved.items() if k in ("obs_norm", "sampling", "lr_schedule")
    )
    assert MAIGDTConfig(**saved) == cfg  # read back from JSON, the same config
    ex = ExperimentConfig(select="last", logger="none")
    saved = json.loads(json.dumps(asdict(ex)))
    assert saved["select"] == "last" and saved["logger"] == "none" and type(saved["select"]) is str
    assert ExperimentConfig(**saved) == ex
    # the composed job config: to YAML (what Hydra saves) and to a container of strings
    job = _cfg("reward=split", "discriminator=decentralized")
    text = OmegaConf.to_yaml(job)
    assert (
        "reward: split" in text and "discriminator: decentralized" in text and "Setting" not in text
    )
    plain = OmegaConf.to_container(job, resolve=True, enum_to_str=True)
    assert plain["reward"] == "split" and type(plain["env"]["reward"]["setting"]) is str
    # f-strings and str() give the value (file names, messages, same_setting's comparison)
    assert f"masac_{job.reward}" == "masac_split" and str(job.env.reward.setting) == "split"
    assert f"{RewardSetting.split:>6}" == " split"


def test_checkpoints_hold_the_plain_values(tmp_path):
    """A checkpoint is read with ``weights_only=True``: an Enum in it would be refused."""
    cfg, ex = MADACConfig(discriminator="decentralized"), ExperimentConfig(select="last")
    path = save_state(
        tmp_path / "ck.pt",
        {"extra": {"config": asdict(cfg), "experiment": asdict(ex), "reward": RewardSetting.split}},
    )
    back = load_state(path)
    assert (
        back["extra"]["config"]["discriminator"] == "decentralized"
        and back["extra"]["reward"] == "split"
    )
    assert (
        type(back["extra"]["experiment"]["select"]) is str and type(back["extra"]["reward"]) is str
    )


# --------------------------------------------------------------------------- step keys
def _keys(cfg, monkeypatch, settings=lambda c: c) -> dict:
    """The key of every step of ``run_pipeline(cfg)``, each from its config as ``settings`` gives
    it: the pipeline itself declares the steps, in its own order, and nothing is made."""
    world = world_of(cfg)
    assert world["reward"] == cfg.reward and type(world["reward"]) is str
    steps = dry_run(cfg, monkeypatch, settings)
    assert list(steps) == [
        "experts",
        "madac",
        "dataset",
        "maigdt",
        "evaluate-experts",
        "evaluate-madac",
        "evaluate-maigdt",
    ]
    return {
        "expert_file": expert_dataset_path(cfg).name,
        **{name: key for name, (_, key) in steps.items()},
    }


def _as_strings(c):
    return _plain(asdict(c)) if dataclasses.is_dataclass(c) else _plain(c)


def test_the_pipeline_step_keys_are_those_of_the_plain_strings(tmp_path, monkeypatch):
    """A choice hashes as its value, so a key never depends on whether a setting holds a member
    or its string (no artefact is orphaned by the Enums), for the defaults and for other choices."""
    monkeypatch.chdir(tmp_path)
    cfg = _cfg()
    defaults = _keys(cfg, monkeypatch)
    assert defaults == _keys(cfg, monkeypatch, _as_strings)
    other = _cfg(
        "reward=split",
        "discriminator=decentralized",
        "maigdt.algo.obs_norm=scale",
        "maigdt.algo.sampling=file",
        "dataset.rollout.action_label=clean",
        "madac.experiment.select=last",
        "env.reward.team_aggregate=max",
        "evaluate.compression=lz4",
    )
    as_strings = _keys(other, monkeypatch, _as_strings)
    assert _keys(other, monkeypatch) == as_strings and as_strings["madac"] != defaults["madac"]
    assert as_strings["evaluate-maigdt"] != defaults["evaluate-maigdt"]
    assert not list(tmp_path.iterdir())  # a dry run: nothing was made
