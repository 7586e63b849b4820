"""The Hydra entry point: composition, typed configs, the rollout stage, clear errors."""

from __future__ import annotations

import json

import pytest
from hydra import compose, initialize_config_dir
from hydra.errors import ConfigCompositionException
from omegaconf import OmegaConf

from fisher_rl.config import CONF_DIR, register_configs
from fisher_rl.stages import STAGES

register_configs()


def _cfg(*overrides):
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base=None):
        return compose(config_name="config", overrides=list(overrides))


def test_default_config_is_the_pipeline_on_scenario_1():
    cfg = _cfg()
    assert cfg.stage == "pipeline" and cfg.scenario == "1" and cfg.n_agents == 2
    assert cfg.env.dt == pytest.approx(0.08) and cfg.dynamics.m11 == pytest.approx(31.43)


def test_typos_and_wrong_types_fail_at_composition():
    with pytest.raises(ConfigCompositionException):
        _cfg("n_agent=3")
    with pytest.raises(ConfigCompositionException):
        _cfg("n_agents=two")
    with pytest.raises(ConfigCompositionException):
        _cfg("stage=rollout", "rollout.episode=3")
    with pytest.raises(ConfigCompositionException):
        # the old spelling: `stage` is the stage's name now
        _cfg("stage=rollout", "stage.episodes=3")


def test_rollout_stage_writes_indicators_and_plot(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    cfg = _cfg("stage=rollout", "scenario=2", "n_agents=3", "rollout.episodes=2")
    summary = STAGES["rollout"](cfg)
    assert summary["danger_time"] == (0.0, 0.0)
    saved = json.loads((tmp_path / "indicators.json").read_text())
    assert saved["min_distance_mean"][0] == pytest.approx(summary["min_distance_mean"][0])
    png = (tmp_path / "trajectory.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and not list(tmp_path.glob(".*tmp*"))


@pytest.mark.parametrize(
    "override, message",
    [
        ("scenario=9", "unknown scenario '9'; available: 1, 2, 2ccw, 3, 4, 4r8"),
        ("n_agents=1", "n_agents must be an integer >= 2"),
        ("rollout.episodes=0", "rollout.episodes must be >= 1"),
    ],
)
def test_bad_values_raise_naming_the_culprit(tmp_path, monkeypatch, override, message):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(ValueError, match=message.replace("(", r"\(").replace(")", r"\)")):
        STAGES["rollout"](_cfg("stage=rollout", override, "rollout.plot=false"))


def test_cfg_job_resolve_shows_the_scenario_geometry(run_cli):
    """``--cfg job --resolve`` shows the scenario a run uses under ``scenario_config`` (the
    scenario file's data): scenario 4's two obstacles of radius 7.2 at (0, +-18)."""
    code, out, err = run_cli("scenario=4", "--cfg", "job", "--resolve")
    assert code == 0, err
    job = OmegaConf.create(out)
    assert job.scenario == "4" and job.stage == "pipeline"
    scen = job.scenario_config
    assert scen.name == "4"
    assert [(list(o.center), o.radius) for o in scen.obstacles] == [
        ([0.0, 18.0], 7.2),
        ([0.0, -18.0], 7.2),
    ]
    assert list(scen.target.start) == [-41.0, 36.0] and scen.target.path[1].angle_deg == -270.0
    # composed in Python, the same interpolation resolves to the same data
    assert OmegaConf.to_container(_cfg("scenario=4").scenario_config, resolve=True)[
        "obstacles"
    ] == [{"center": [0.0, 18.0], "radius": 7.2}, {"center": [0.0, -18.0], "radius": 7.2}]


def test_multirun_flag_may_follow_overrides(tmp_path, run_cli, scenario_dict):
    """The design card's form, ``stage=... scenario=1 -m key=a,b`` (the flag after overrides),
    through the command line's own entry point; a 60-step scenario keeps the two jobs short."""
    scen = tmp_path / "short.yaml"
    OmegaConf.save(
        OmegaConf.create(
            scenario_dict(name="short", max_steps=60, offsets=[[-12.0, 0.0], [0.0, -12.0]])
        ),
        scen,
    )
    code, _, err = run_cli(
        "stage=rollout",
        "rollout.plot=false",
        f"scenario={scen}",
        "-m",
        "rollout.slot_distance=10,14",
        f"hydra.sweep.dir={tmp_path / 'sweep'}",
        "hydra.sweep.subdir=${hydra.job.num}",
        "hydra/job_logging=disabled",
        "hydra/hydra_logging=disabled",
    )
    assert code == 0, err
    for job, slot in (("0", 10.0), ("1", 14.0)):
        saved = json.loads((tmp_path / "sweep" / job / "indicators.json").read_text())
        overrides = OmegaConf.load(tmp_path / "sweep" / job / ".hydra" / "overrides.yaml")
        assert f"rollout.slot_distance={slot:g}" in overrides and saved["danger_time"][0] == 0.0


def test_each_setting_has_one_source_and_its_aliases_read_it():
    # the root keys are the source; the env's and the stages' fields read them by interpolation
    cfg = _cfg("stage=madac", "reward=split", "discriminator=decentralized")
    assert cfg.env.reward.setting == "split" and cfg.madac.algo.discriminator == "decentralized"
    pipe = _cfg("discriminator=decentralized")
    assert pipe.madac.algo.discriminator == "decentralized"
    assert (
        _cfg("stage=gail", "discriminator=decentralized").gail.algo.discriminator == "decentralized"
    )


@pytest.mark.parametrize(
    "stage, alias, value, root",
    [
        ("rollout", "env.reward.setting", "split", "reward"),
        ("madac", "madac.algo.discriminator", "decentralized", "discriminator"),
        ("gail", "gail.algo.discriminator", "decentralized", "discriminator"),
    ],
)
def test_an_alias_set_on_its_own_is_refused_naming_the_source(
    tmp_path, monkeypatch, stage, alias, value, root
):
    monkeypatch.chdir(tmp_path)
    cfg = _cfg(
        f"stage={stage}",
        f"{alias}={value}",
        "rollout.plot=false" if stage == "rollout" else "n_experts=1",
    )
    with pytest.raises(ValueError, match=f"{alias}={value} disagrees with {root}=.*: set `{root}`"):
        STAGES[stage](cfg)
