"""stage=pipeline end to end on a tiny budget: every artefact, the report, reuse by config hash,
continuing an interrupted step, and re-running only what a changed setting touches."""

from __future__ import annotations

import json
import math
from dataclasses import replace
from pathlib import Path
from types import SimpleNamespace

import pytest
import torch
from hydra import compose, initialize_config_dir
from hydra.errors import ConfigCompositionException
from omegaconf import OmegaConf

from fisher_rl.algos.registry import read_checkpoint
from fisher_rl.config import CONF_DIR, register_configs
from fisher_rl.data import dataset_info, read_dataset
from fisher_rl.eval.evaluations import find_evaluations
from fisher_rl.eval.results import file_sha256
from fisher_rl.stages import STAGES, pipeline
from fisher_rl.stages.expert import expert_dataset_path
from fisher_rl.stages.pipeline import Artefact, Step, StepRunner, step_key, world_of

from .helpers import one_env
from .test_madac import SHORT_SCENARIO

register_configs()
torch.set_num_threads(1)

TINY = [
    "n_experts=2",
    "madac.experiment.episodes=2",
    "madac.experiment.warmup_steps=60",
    "madac.experiment.frames_per_batch=60",
    "madac.algo.hidden=16",
    "madac.algo.disc_hidden=16",
    "madac.experiment.batch_size=16",
    "madac.experiment.eval_interval=1",
    "madac.experiment.eval_episodes=1",
    "madac.experiment.progress=false",
    "madac.experiment.checkpoint_interval=1",
    "dataset.rollout.episodes=3",
    "maigdt.experiment.updates=3",
    "maigdt.algo.embed=16",
    "maigdt.algo.phi_embed=8",
    "maigdt.experiment.batch_size=4",
    "maigdt.experiment.eval_interval=0",
    "maigdt.experiment.eval_episodes=1",
    "maigdt.experiment.progress=false",
    "evaluate.episodes=2",
    "evaluate.plot=false",
]


def _cfg(*overrides):
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base=None):
        return compose(config_name="config", overrides=one_env(overrides))


@pytest.fixture
def world(tmp_path, monkeypatch):
    scen = tmp_path / "short.yaml"
    OmegaConf.save(OmegaConf.create(SHORT_SCENARIO), scen)
    monkeypatch.chdir(tmp_path)
    return scen, tmp_path


def _dirs(work, step):
    return sorted(p.name for p in work.glob(f"{step}-*"))


def test_pipeline_is_the_default_stage():
    assert _cfg().stage == "pipeline"
    with pytest.raises(ValueError, match=r"pipeline.methods: unknown method\(s\) \['gail'\]"):
        STAGES["pipeline"](_cfg("pipeline.methods=[experts,gail]"))
    with pytest.raises(ValueError, match="pipeline.expert_dart.episodes must be >= 0"):
        STAGES["pipeline"](_cfg("pipeline.expert_dart.episodes=-1"))
    with pytest.raises(
        ConfigCompositionException, match="pipeline.refine_sampling=trajectory"
    ) as bad:
        _cfg("pipeline.refine_sampling=trajectory")
    assert "expected one of [episode, step, file]" in str(bad.value.__cause__)


class _Declared(Exception):
    """Ends a dry run of the pipeline at its report, once every step is declared."""


def dry_run(cfg, monkeypatch, settings=lambda c: c) -> dict[str, tuple[Step, str]]:
    """The steps ``run_pipeline(cfg)`` declares, by name in its order, each with its key (from its
    config as ``settings`` gives it); nothing is made: each artefact is a stand-in path."""
    steps: dict[str, tuple[Step, str]] = {}

    def run(self, step):
        key = self.key(replace(step, config=settings(step.config)))
        assert step.name not in steps, step.name
        steps[step.name] = (step, key)
        return Artefact(step.name, key, Path(step.name) / step.artefact)

    def report(*_args, **_kw):
        raise _Declared

    monkeypatch.setattr(StepRunner, "run", run)
    monkeypatch.setattr(pipeline, "dataset_info", lambda path: SimpleNamespace(metadata={}))
    monkeypatch.setattr(pipeline, "build_report", report)
    with pytest.raises(_Declared):
        STAGES["pipeline"](cfg)
    return steps


def _overrides(prefix: str, node) -> list[str]:
    """``node`` (a mapping) as the command-line overrides that set each of its
    leaves under ``prefix``."""
    out = []
    for k, v in node.items():
        if isinstance(v, dict):
            out += _overrides(f"{prefix}.{k}", v)
        else:
            out.append(f"{prefix}.{k}={json.dumps(v)}")
    return out


def test_a_stage_has_one_spelling_alone_and_in_the_pipeline(tmp_path, monkeypatch):
    """``madac.experiment.episodes=3`` sets MADAC's episodes whether MADAC runs alone (stage=madac)
    or as the pipeline's step: the same overrides compose to the same MADAC settings, and the
    pipeline's MADAC step is built from ``cfg.madac`` (its dataset rollouts off: they
    are a step of their own)."""
    monkeypatch.chdir(tmp_path)
    ours = ["madac.experiment.episodes=3", "madac.algo.hidden=24", "discriminator=decentralized"]
    # stage=pipeline brings make run's budgets (conf/stage/pipeline.yaml): the
    # same, spelled as overrides
    budgets = OmegaConf.to_container(OmegaConf.load(CONF_DIR / "stage" / "pipeline.yaml")["madac"])
    assert budgets["algo"] and "episodes" in budgets["experiment"]
    alone = _cfg("stage=madac", *_overrides("madac", budgets), *ours)
    piped = _cfg("stage=pipeline", *ours)
    assert (alone.stage, piped.stage) == ("madac", "pipeline")
    assert alone.madac.experiment.episodes == piped.madac.experiment.episodes == 3
    assert piped.madac.algo.discriminator == "decentralized"  # ${discriminator}, resolved in both
    assert OmegaConf.to_container(alone.madac, resolve=True) == OmegaConf.to_container(
        piped.madac, resolve=True
    )
    # the demonstrations' too
    assert OmegaConf.to_container(alone.expert) == OmegaConf.to_container(piped.expert)
    # the old spelling is gone: the pipeline has no stage.madac, and `stage` is the stage's name
    with pytest.raises(ConfigCompositionException):
        _cfg("stage=pipeline", "stage.madac.experiment.episodes=3")

    steps = dry_run(piped, monkeypatch)
    assert list(steps)[:4] == ["experts", "madac", "dataset", "maigdt"]
    madac = OmegaConf.to_object(piped.madac)
    step = steps["madac"][0]
    assert (
        step.config == replace(madac, dataset=replace(madac.dataset, episodes=0))
        and step.config.experiment.episodes == 3
    )
    assert step.inputs["experts"].path == Path("experts") / steps["experts"][0].artefact
    # what the MADAC stage then reads: the job's config with the step's settings at `madac`
    ran = []
    monkeypatch.setattr(pipeline, "train_madac", lambda cfg, out: ran.append((cfg, out)))
    step.make(tmp_path / "madac", None)
    ((job, out),) = ran
    assert (
        out == tmp_path / "madac" and job.stage == "pipeline" and job.madac.experiment.episodes == 3
    )
    assert job.madac.expert_path == str(step.inputs["experts"].path) and job.madac.resume is None
    assert OmegaConf.to_object(job.madac) == replace(
        step.config, expert_path=str(step.inputs["experts"].path)
    )
    # the other steps' alone
    assert OmegaConf.to_container(job.maigdt) == OmegaConf.to_container(piped.maigdt)
    # and the other steps' configs are their stages' keys: dataset.rollout, maigdt, evaluate
    assert steps["dataset"][0].config == OmegaConf.to_object(piped.dataset.rollout)
    assert steps["maigdt"][0].config == OmegaConf.to_object(piped.maigdt)
    ev = OmegaConf.to_object(piped.evaluate)
    assert steps["evaluate-maigdt"][0].config == replace(
        ev, label="fisher", registry=None, policy=""
    )
    assert steps["evaluate-experts"][0].config == replace(
        ev, label="experts", registry=None, policy="experts"
    )
    assert not (tmp_path / "data").exists()  # a dry run: nothing was made


def test_step_keys_depend_on_settings_upstream_andworld_of():
    w = {"scenario": "1"}
    k = step_key("madac", {"lr": 1}, world=w)
    assert k == step_key("madac", {"lr": 1}, world=dict(w)) and len(k) == 12
    assert k != step_key("madac", {"lr": 2}, world=w)
    assert k != step_key("madac", {"lr": 1}, {"experts": "up"}, world=w)
    assert step_key("madac", {"lr": 1}, {"experts": "up"}, world=w) != step_key(
        "madac",
        {"lr": 1},
        {"data": "up"},
        # inputs count
        # by name
        world=w,
    )
    assert k != step_key("madac", {"lr": 1}, world={"scenario": "4"})


def test_the_world_holds_the_scenario_geometry_not_only_its_name(world):
    """Editing a scenario file under the same name (as scenario 4's radius was) must not
    reuse the artefacts trained in the old geometry."""

    scen, _ = world
    before = world_of(_cfg(f"scenario={scen}"))
    assert before == world_of(_cfg(f"scenario={scen}"))
    OmegaConf.save(
        OmegaConf.create(
            {**SHORT_SCENARIO, "obstacles": [{"center": [30.0, 14.0], "radius": 5.0}]}
        ),
        scen,
    )
    after = world_of(_cfg(f"scenario={scen}"))
    assert after["scenario"] == before["scenario"] and after != before
    assert step_key("madac", {}, world=after) != step_key("madac", {}, world=before)
    # and the experts by the version of the code that makes them (EXPERT_VERSION)
    from fisher_rl.experts.demos import EXPERT_VERSION

    assert before["expert_version"] == EXPERT_VERSION
    # and by the expert file's seed, which is not the training seed
    assert (
        before["expert_seed"] == 0
        and world_of(_cfg(f"scenario={scen}", "seed=3"))["expert_seed"] == 0
    )
    assert world_of(_cfg(f"scenario={scen}", "expert_seed=1"))["expert_seed"] == 1


def test_the_shared_expert_file_is_keyed_by_the_world_it_was_recorded_in(world):
    """Other dynamics or env settings give another expert file (and other step keys); the training
    seed does not: every seed of a sweep reads the same demonstrations."""
    scen, root = world
    base = expert_dataset_path(_cfg(f"scenario='{scen}'"))
    assert base.resolve().parent == root / "data" and base.name.startswith(
        "experts_scenarioshort_n2-"
    )
    assert expert_dataset_path(_cfg(f"scenario='{scen}'", "seed=3")) == base
    # the file holds every setting
    assert expert_dataset_path(_cfg(f"scenario='{scen}'", "reward=split")) == base
    for other in ("dynamics.m11=40.0", "env.dt=0.1", "expert_seed=1", "n_agents=3"):
        assert expert_dataset_path(_cfg(f"scenario='{scen}'", other)) != base, other
        assert world_of(_cfg(f"scenario='{scen}'", other)) != world_of(
            _cfg(f"scenario='{scen}'")
        ), other


def test_the_number_of_training_envs_is_part_of_every_step_key(world):
    scen, _ = world
    one = world_of(_cfg(f"scenario='{scen}'"))
    assert one["num_envs"] == 1
    assert world_of(_cfg(f"scenario='{scen}'", "num_envs=8"))["num_envs"] == 8
    assert step_key("madac", {"lr": 1}, world=one) != step_key(
        "madac", {"lr": 1}, world=world_of(_cfg(f"scenario='{scen}'", "num_envs=8"))
    )


def test_pipeline_end_to_end_reuse_and_partial_rerun(world, capsys):
    scen, root = world
    base = [f"scenario='{scen}'", *TINY]
    cfg = _cfg(*base)
    assert cfg.maigdt.experiment.num_threads == 2 and torch.get_num_threads() == 1
    report = STAGES["pipeline"](cfg)
    assert torch.get_num_threads() == 1  # MAIGDT's 2 threads were its own step's
    work = root / "data" / "pipeline"
    assert report.parent != work / "report"
    text = report.read_text()
    # the work dir's copy of the report: the same files
    made = {f.name: f.read_bytes() for f in report.parent.iterdir()}
    assert {
        f.name: f.read_bytes() for f in (work / "report").iterdir()
    } == made and "report.md" in made
    # FISHER's final policy (MAIGDT) first, its stage 1, the experts as the reference
    assert "| indicator | fisher | madac | experts |" in text and "Danger time" in text
    assert (
        "### IQM [95 % CI] over all runs" in text
        and "### P(fisher better than …) [95 % CI]" in text
    )
    for step in (
        "madac",
        "dataset",
        "maigdt",
        "evaluate-experts",
        "evaluate-madac",
        "evaluate-maigdt",
    ):
        (d,) = work.glob(f"{step}-*")
        assert (d / "done.json").is_file(), step
    (ds,) = work.glob("dataset-*")
    assert (ds / "offline_dataset.mcap").is_file()
    (ev,) = work.glob("evaluate-maigdt-*")
    rows = json.loads((ev / "evaluation.json").read_text())
    assert (
        rows["method"] == "fisher"
        and rows["suite"]["name"] == "test"
        and rows["suite"]["purpose"] == "test"
    )
    assert rows["checkpoint"].endswith("policy.pt")
    # the budget of the final policy: MADAC's part, the dataset's and MAIGDT's own, summed
    steps_of = sorted(p["step"] for p in rows["budget"]["parts"].values())
    assert steps_of == ["dataset", "madac", "maigdt"] and not rows["online_expert_queries"]
    tot = rows["budget"]["total"]
    parts = rows["budget"]["parts"].values()
    assert tot["env_frames"] == sum(p["env_frames"] for p in parts) > 0
    assert tot["updates"] == sum(p["updates"] for p in parts) and tot["expert_labels"] == 0
    (mad,) = [p for p in parts if p["step"] == "madac"]
    assert mad["expert_episodes"] == 2 and mad["env_frames"] == 120
    experts = expert_dataset_path(_cfg(*base))
    assert experts.is_file() and rows["budget"]["parts"]
    capsys.readouterr()

    # the same config again: every step reused
    STAGES["pipeline"](_cfg(*base))
    out = capsys.readouterr().out
    assert out.count("reused (complete)") == 6

    # an interrupted MAIGDT step (checkpoint, no done.json) continues from its checkpoint
    (mg,) = work.glob("maigdt-*")
    (mg / "done.json").unlink()
    STAGES["pipeline"](_cfg(*base))
    out = capsys.readouterr().out
    assert f"continuing from {mg / 'checkpoint.pt'}" in out and out.count("reused (complete)") == 5
    assert json.loads((mg / "metrics.json").read_text())["resumed_from"] == str(
        mg / "checkpoint.pt"
    )

    # a changed stage-2 setting re-runs MAIGDT and its evaluation only
    before = {
        s: _dirs(work, s)
        for s in ("madac", "dataset", "maigdt", "evaluate-madac", "evaluate-maigdt")
    }
    STAGES["pipeline"](_cfg(*base, "maigdt.experiment.updates=4"))
    after = {s: _dirs(work, s) for s in before}
    for s in ("madac", "dataset", "evaluate-madac"):
        assert after[s] == before[s], s
    for s in ("maigdt", "evaluate-maigdt"):
        assert len(after[s]) == 2, s
    # publishing to a registry: a run made again is refused there unless evaluate.replace_policy
    reg = root / "registry"
    STAGES["pipeline"](_cfg(*base, f"pipeline.registry={reg}"))
    assert sorted(p.name for p in reg.iterdir()) == ["experts", "fisher_seed0", "madac_seed0"]
    old_sha = file_sha256(reg / "fisher_seed0" / "policy.pt")
    with pytest.raises(FileExistsError, match="evaluate.replace_policy=true"):
        STAGES["pipeline"](_cfg(*base, "maigdt.experiment.updates=4", f"pipeline.registry={reg}"))
    assert file_sha256(reg / "fisher_seed0" / "policy.pt") == old_sha  # nothing overwritten
    capsys.readouterr()
    STAGES["pipeline"](
        _cfg(
            *base,
            "maigdt.experiment.updates=4",
            f"pipeline.registry={reg}",
            "evaluate.replace_policy=true",
        )
    )
    # publishing is not part of a step's key
    assert capsys.readouterr().out.count("reused (complete)") == 6
    (mg4,) = set(after["maigdt"]) - set(before["maigdt"])
    assert (
        file_sha256(reg / "fisher_seed0" / "policy.pt")
        == file_sha256(work / mg4 / "policy.pt")
        != old_sha
    )
    # walking the work dir finds only the latest run's evaluations (its pipeline.json lists them)
    latest = json.loads((work / "pipeline.json").read_text())["steps"]["evaluate"]
    assert [str(p.parent) for p in find_evaluations(work)] == sorted(latest)

    # ranking the dataset episodes by the pipeline's own discriminator, and the experts added
    STAGES["pipeline"](
        _cfg(
            *base,
            "maigdt.experiment.updates=4",
            "maigdt.rank_keep=0.5",
            "pipeline.maigdt_with_experts=true",
        )
    )
    (new,) = set(_dirs(work, "maigdt")) - set(after["maigdt"])
    (madac,) = work.glob("madac-*")
    metrics = json.loads((work / new / "metrics.json").read_text())
    sel = metrics["episode_selection"]
    assert sel["by"] == str(madac / "checkpoint.pt")

    def episodes(f):
        return len(read_dataset(f, keys=["episode"])["episode"].reshape(-1).unique_consecutive())

    n = episodes(ds / "offline_dataset.mcap") + episodes(experts)
    assert sel["episodes"] == n and sel["kept"] == math.ceil(n / 2)

    # DART rollouts of the expert: their own step, read by a new MAIGDT; nothing upstream re-runs
    before = {s: _dirs(work, s) for s in ("madac", "dataset", "maigdt")}
    STAGES["pipeline"](
        _cfg(*base, "maigdt.experiment.updates=4", "pipeline.expert_dart.episodes=2")
    )
    assert _dirs(work, "madac") == before["madac"] and _dirs(work, "dataset") == before["dataset"]
    (dart,) = work.glob("expert_dart-*")
    info = dataset_info(dart / "expert_dart.mcap")
    assert (
        info.n_episodes == 2
        and info.metadata["action_label"] == "clean"
        and info.metadata["algo"] == "experts"
    )
    assert [e["noise"] for e in info.metadata["episodes"]] == pytest.approx([0.3, 0.5])
    assert len(_dirs(work, "maigdt")) == len(before["maigdt"]) + 1
    steps = json.loads((work / "pipeline.json").read_text())["steps"]
    assert steps["expert_dart"] == str(dart / "expert_dart.mcap")

    # DAgger-style refinement: the trained MAIGDT drives the expert in bursts, then MAIGDT continues
    # from its checkpoint on its data and the take-overs; round 1 is reused,
    # the refined one evaluated
    before = {s: _dirs(work, s) for s in ("madac", "dataset", "expert_dart", "maigdt")}
    STAGES["pipeline"](
        _cfg(
            *base,
            "maigdt.experiment.updates=4",
            "pipeline.expert_dart.episodes=2",
            "pipeline.takeover.episodes=2",
            "pipeline.takeover.noise_burst=5",
            "pipeline.takeover.noise_period=10",
            "pipeline.refine_updates=2",
        )
    )
    assert {s: _dirs(work, s) for s in before} == before
    (to,) = work.glob("takeover-*")
    info = dataset_info(to / "takeover.mcap")
    assert info.n_episodes == 2 and info.metadata["driver"] == steps["maigdt"].replace(
        "checkpoint.pt", "policy.pt"
    )
    assert info.metadata["noise_burst"] == 5 and info.metadata["algo"] == "experts"
    hit = read_dataset(to / "takeover.mcap", keys=["perturbed"])["perturbed"]
    assert 0 < int(hit.sum()) < hit.numel()
    (rf,) = work.glob("maigdt_refine-*")
    assert json.loads((rf / "done.json").read_text())["updates"] == 6  # 4 + 2, continued
    assert json.loads((rf / "metrics.json").read_text())["resumed_from"] == steps["maigdt"]
    steps = json.loads((work / "pipeline.json").read_text())["steps"]
    assert steps["maigdt_refine"] == [str(rf / "checkpoint.pt")] and steps["takeover"] == [
        str(to / "takeover.mcap")
    ]
    ev = max(work.glob("evaluate-maigdt-*"), key=lambda d: (d / "done.json").stat().st_mtime)
    refined = json.loads((ev / "evaluation.json").read_text())
    assert refined["checkpoint"] == str(rf / "policy.pt")
    # the take-overs and DART rollouts are online expert labels: the column is marked, not offline
    assert refined["online_expert_queries"] and refined["budget"]["total"]["expert_labels"] > 0
    assert {"takeover", "dataset"} <= {p["step"] for p in refined["budget"]["parts"].values()}
    # a second round: driven by the first round's MAIGDT, trained on both
    # rounds' take-overs, continued
    STAGES["pipeline"](
        _cfg(
            *base,
            "maigdt.experiment.updates=4",
            "pipeline.expert_dart.episodes=2",
            "pipeline.takeover.episodes=2",
            "pipeline.takeover.noise_burst=5",
            "pipeline.takeover.noise_period=10",
            "pipeline.refine_updates=2",
            "pipeline.refine_rounds=2",
        )
    )
    assert {s: _dirs(work, s) for s in before} == before
    (to2,) = set(work.glob("takeover-*")) - {to}
    (rf2,) = set(work.glob("maigdt_refine-*")) - {rf}
    assert dataset_info(to2 / "takeover.mcap").metadata["driver"] == str(rf / "policy.pt")
    assert json.loads((rf2 / "done.json").read_text())["updates"] == 8
    assert json.loads((rf2 / "metrics.json").read_text())["resumed_from"] == str(
        rf / "checkpoint.pt"
    )
    steps = json.loads((work / "pipeline.json").read_text())["steps"]
    assert steps["maigdt_refine"] == [str(rf / "checkpoint.pt"), str(rf2 / "checkpoint.pt")]
    assert steps["takeover"] == [str(to / "takeover.mcap"), str(to2 / "takeover.mcap")]
    prov = read_checkpoint(rf2 / "checkpoint.pt")["extra"]["datasets"]
    assert prov[-2:] == [str(to / "takeover.mcap"), str(to2 / "takeover.mcap")]
    with pytest.raises(ValueError, match="pipeline.takeover.episodes must be >= 0"):
        STAGES["pipeline"](_cfg(*base, "pipeline.refine_updates=0", "pipeline.takeover.episodes=2"))

    # another training seed over the same work dir (a seed sweep): its report is built from its
    # own evaluations, not from those the previous run's pipeline.json lists
    again = STAGES["pipeline"](_cfg(*base, "seed=1")).read_text()
    assert "| indicator | fisher | madac | experts |" in again


def test_stage2_from_a_finished_stage1_run(world, capsys):
    """``pipeline.stage1_from``: stage 2 rolls out a finished stage=madac run's kept policy and
    snapshots (no MADAC trained here), its budget carries that run's part, and a run from another
    seed or a directory without a kept policy is refused by name."""
    scen, root = world
    base = [f"scenario='{scen}'", *TINY]
    run = root / "stage1"
    stage1 = [o for o in base if o.startswith(("scenario", "n_experts", "madac."))]
    STAGES["madac"](_cfg("stage=madac", *stage1), run)
    policy = run / "policy.pt"
    assert policy.is_file() and sorted((run / "snapshots").glob("episode*.pt"))
    STAGES["pipeline"](
        _cfg(
            *base,
            f"pipeline.stage1_from={run}",
            "pipeline.methods=[maigdt]",
            "pipeline.label=fisher_x",
        )
    )
    work = root / "data" / "pipeline"
    assert not list(work.glob("madac-*")) and not list(work.glob("evaluate-madac-*"))
    (ds,) = work.glob("dataset-*")
    sources = dataset_info(ds / "offline_dataset.mcap").metadata["checkpoints"]
    snaps = sorted((run / "snapshots").glob("episode*.pt"))[:-1]
    assert sources[0] == str(policy) and set(sources[1:]) <= {str(p) for p in snaps}
    (ev,) = work.glob("evaluate-maigdt-*")
    rows = json.loads((ev / "evaluation.json").read_text())
    assert rows["method"] == "fisher_x"
    part = read_checkpoint(policy)["extra"]["part_id"]
    parts = rows["budget"]["parts"]
    assert parts[part]["step"] == "madac" and parts[part]["env_frames"] > 0
    assert sorted(p["step"] for p in parts.values()) == ["dataset", "madac", "maigdt"]
    # the stage-1 run is part of every downstream key: the same run again reuses every step
    capsys.readouterr()
    STAGES["pipeline"](
        _cfg(
            *base,
            f"pipeline.stage1_from={run}",
            "pipeline.methods=[maigdt]",
            "pipeline.label=fisher_x",
        )
    )
    assert capsys.readouterr().out.count("reused (complete)") == 3  # dataset, maigdt, evaluation
    with pytest.raises(ValueError, match=r"stage1_from: .* seed=0 \(this job: 1\)"):
        STAGES["pipeline"](_cfg(*base, f"pipeline.stage1_from={run}", "seed=1"))
    with pytest.raises(FileNotFoundError, match="holds no policy.pt"):
        STAGES["pipeline"](_cfg(*base, f"pipeline.stage1_from={root}"))
