"""The evaluation protocol: suites and their seeds, the wall between training and the test suite,
the team's start layout, checkpoint selection on validation, budgets, the results registry (a report
from committed files alone) and safe loading of files others publish."""

from __future__ import annotations

import json
import math
import os
import shutil
import sys
from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_dir

import fisher_rl
import fisher_rl.experts.demos as demos
from fisher_rl.algos.madac import MADACConfig
from fisher_rl.algos.registry import load_policy, read_checkpoint
from fisher_rl.budget import Budget, uses_expert_queries
from fisher_rl.config import CONF_DIR, register_configs
from fisher_rl.data import read_dataset
from fisher_rl.envs.tracking import TrackingEnv
from fisher_rl.eval import suites as suites_mod
from fisher_rl.eval.report import build_report
from fisher_rl.eval.results import MAX_REGISTRY_BYTES, registry_size
from fisher_rl.eval.suites import (
    SUITE_SEED_MIN,
    SuiteAccessError,
    load_suite,
    training_guard,
)
from fisher_rl.eval.validation import Validation
from fisher_rl.stages import STAGES
from fisher_rl.stages.expert import expert_dataset_path
from fisher_rl.utils.torch_files import (
    UnsafeFileError,
    from_plain,
    load_state,
    save_state,
    to_plain,
)

from .helpers import ideal_tracker, one_env, short_expert_file, train

register_configs()
torch.set_num_threads(1)

REPO = Path(__file__).resolve().parents[1]


def _cfg(*overrides):
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base=None):
        return compose(config_name="config", overrides=one_env(overrides))


@pytest.fixture(autouse=True)
def _ideal_tracker(monkeypatch):
    monkeypatch.setattr(
        demos, "load_waypoint_tracker", lambda path=None, device="cpu": ideal_tracker
    )


@pytest.fixture(scope="module")
def short(tmp_path_factory):
    d = tmp_path_factory.mktemp("protocol")
    scen, path, _, _ = short_expert_file(
        d, meta={"scenario": {"name": "short"}, "n_agents": 2}, foxglove_every=0
    )
    return scen, path


def _test_seeds() -> set[int]:
    """Every env seed a test suite gives, for every scenario family the tests use."""
    return {
        load_suite(name, fam).seed
        for name in suites_mod.available_suites()
        if load_suite(name, "1").purpose == "test"
        for fam in ("1", "2", "3", "4", "short")
    }


# --------------------------------------------------------------------------- suites
def test_shipped_suites_are_disjoint_and_well_formed():
    names = suites_mod.available_suites()
    assert {"validation", "test"} <= set(names)
    val, test = load_suite("validation", "4"), load_suite("test", "4")
    assert (val.purpose, test.purpose) == (
        "validation",
        "test",
    ) and val.episodes == test.episodes == 20
    assert val.perturbation == test.perturbation  # the same conditions, other draws
    assert min(val.seed, test.seed) >= SUITE_SEED_MIN and val.seed != test.seed
    # a family's seed: the suite's plus an offset below the stride; "2ccw" is family "2"
    assert load_suite("test", "2ccw").seed == load_suite("test", "2").seed
    assert load_suite("test", "4r8").family == "4"
    assert 0 <= test.seed - 1_200_000_000 < suites_mod.SEED_STRIDE


def test_bad_suites_fail_with_one_line_naming_them(tmp_path):
    with pytest.raises(ValueError, match=r"unknown evaluation suite 'nope'; available: .*test"):
        load_suite("nope", "4")
    overlap = tmp_path / "mine.yaml"
    overlap.write_text("name: mine\npurpose: test\nseed: 1200000005\n")
    with pytest.raises(ValueError, match=r"suites .*mine.yaml.* overlap"):
        load_suite(str(overlap), "4")
    low = tmp_path / "low.yaml"
    low.write_text("name: low\npurpose: validation\nseed: 7\n")
    with pytest.raises(ValueError, match=r"low.yaml: seed 7 is below 1,000,000,000"):
        load_suite(str(low), "4")
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: bad\npurpose: tuning\nseed: 1900000000\n")
    with pytest.raises(
        ValueError, match=r"bad.yaml: Invalid value 'tuning', expected one of \[validation, test\]"
    ):
        load_suite(str(bad), "4")
    typo = tmp_path / "typo.yaml"
    typo.write_text(
        "name: typo\npurpose: test\nseed: 1900000000\nperturbation: {start_jiter: 1.0}\n"
    )
    with pytest.raises(ValueError, match="typo.yaml"):
        load_suite(str(typo), "4")
    with pytest.raises(ValueError, match="is a test suite, but a validation suite is needed"):
        load_suite("test", "4", purpose="validation")


def test_training_seeds_may_not_reach_the_suite_range(short):
    scen, path = short
    with pytest.raises(
        ValueError, match=r"seed=1200000000: training seeds must lie in \[0, 1,000,000\)"
    ):
        STAGES["madac"](_cfg("stage=madac", f"scenario='{scen}'", "seed=1200000000"))
    with pytest.raises(ValueError, match=r"expert_seed=-1: training seeds"):
        STAGES["masac"](_cfg("stage=masac", f"scenario='{scen}'", "expert_seed=-1"))
    with pytest.raises(
        ValueError,
        match="validation_suite.*test suite, but a validation suite is needed|is a test suite",
    ):
        STAGES["madac"](
            _cfg(
                "stage=madac",
                f"scenario='{scen}'",
                f"madac.expert_path='{path}'",
                "n_experts=2",
                "validation_suite=test",
                "madac.experiment.progress=false",
            )
        )


def test_inside_a_training_stage_the_test_suite_cannot_be_read():
    assert load_suite("test", "4").purpose == "test"  # outside: fine (stage=evaluate, the report)
    with training_guard():
        assert load_suite("validation", "4").purpose == "validation"
        with pytest.raises(
            SuiteAccessError, match="'test' is a test suite: a training stage may only"
        ):
            load_suite("test", "4")
    assert all(
        getattr(STAGES[s], "trains", False)
        for s in ("madac", "masac", "gail", "cql", "maigdt", "dataset", "expert", "waypoint")
    )
    assert not any(
        getattr(STAGES[s], "trains", False) for s in ("evaluate", "report", "inspect", "rollout")
    )


def _small_sac(stage):
    return [
        f"{stage}.algo.hidden=16",
        *(
            f"{stage}.experiment.{k}"
            for k in (
                "batch_size=16",
                "warmup_steps=60",
                "frames_per_batch=60",
                "total_frames=120",
                "utd=0.1",
                "eval_interval=1",
                "eval_episodes=2",
                "progress=false",
                "logger=none",
            )
        ),
    ]


def _stage_runs(scen, path, data):
    common = [f"scenario='{scen}'", "n_experts=2", f"paths.data='{data}'"]
    return {
        "madac": [
            *common,
            "stage=madac",
            f"madac.expert_path='{path}'",
            "madac.algo.disc_hidden=16",
            *_small_sac("madac"),
        ],
        "masac": [*common, "stage=masac", f"masac.expert_path='{path}'", *_small_sac("masac")],
        "gail": [
            *common,
            "stage=gail",
            "gail.algo.hidden=16",
            "gail.algo.disc_hidden=16",
            "gail.experiment.frames_per_batch=60",
            "gail.algo.num_minibatches=4",
            "gail.algo.ppo_epochs=1",
            "gail.algo.disc_batch_size=30",
            "gail.experiment.total_frames=120",
            "gail.experiment.eval_interval=1",
            "gail.experiment.eval_episodes=2",
            "gail.experiment.progress=false",
            "gail.experiment.logger=none",
        ],
        "dataset": [
            *common,
            "stage=dataset",
            "dataset.checkpoint=experts",
            "dataset.rollout.episodes=2",
            f"dataset.out='{data}/ds.mcap'",
        ],
        "cql": [
            *common,
            "stage=cql",
            f"cql.dataset_paths=['{data}/ds.mcap']",
            "cql.algo.hidden=16",
            "cql.algo.depth=1",
            "cql.experiment.batch_size=16",
            "cql.algo.num_random=2",
            "cql.experiment.updates=4",
            "cql.experiment.eval_interval=2",
            "cql.experiment.eval_episodes=2",
            "cql.experiment.progress=false",
            "cql.experiment.logger=none",
        ],
        "maigdt": [
            *common,
            "stage=maigdt",
            f"maigdt.dataset_paths=['{data}/ds.mcap']",
            f"maigdt.expert_paths=['{path}']",
            "maigdt.algo.context=4",
            "maigdt.algo.embed=16",
            "maigdt.algo.phi_embed=16",
            "maigdt.algo.z_dim=4",
            "maigdt.experiment.batch_size=4",
            "maigdt.experiment.updates=4",
            "maigdt.experiment.eval_interval=2",
            "maigdt.experiment.eval_episodes=2",
            "maigdt.experiment.progress=false",
            "maigdt.experiment.logger=none",
        ],
    }


def test_test_seeds_never_reach_a_training_stage(tmp_path, monkeypatch, short):
    """Every env any training stage builds or reseeds, recorded: none carries a test-suite seed, and
    the stages that evaluate do so on the validation suite."""
    scen, path = short
    data = tmp_path / "data"
    data.mkdir()
    shutil.copy(path, expert_dataset_path(_cfg(f"scenario='{scen}'", f"paths.data={data}")))
    seeds: list = []
    set_seed = TrackingEnv._set_seed

    def spy_seed(self, seed):  # every env built (its __init__ seeds it) or reseeded
        seeds.append(seed)
        return set_seed(self, seed)

    monkeypatch.setattr(TrackingEnv, "_set_seed", spy_seed)
    tests, val = _test_seeds(), load_suite("validation", "short").seed
    for name, overrides in _stage_runs(scen, path, data).items():
        run = tmp_path / name
        run.mkdir()
        monkeypatch.chdir(run)
        seeds.clear()
        STAGES[name](_cfg(*overrides))
        assert seeds and not (set(seeds) & tests), name
        if name != "dataset":
            assert val in seeds, name  # it evaluated on the validation suite
            assert (run / "policy.pt").is_file(), name


# --------------------------------------------------------------------------- the start layout
def test_the_team_layout_turns_and_scales_as_one_and_leaves_the_other_draws_alone():
    plain = fisher_rl.make_env("4", num_envs=64, seed=5, heading_jitter_deg=10.0, speed_jitter=0.1)
    moved = fisher_rl.make_env(
        "4",
        num_envs=64,
        seed=5,
        heading_jitter_deg=10.0,
        speed_jitter=0.1,
        layout_scale_jitter=0.1,
        layout_rotation_deg=10.0,
    )
    a, b = plain.reset(), moved.reset()
    # headings and target speeds: the same draws with the layout on (it has a stream of its own)
    assert torch.equal(a["agents", "heading"], b["agents", "heading"])
    assert torch.equal(plain._speed, moved._speed)
    centre = moved.scenario.target_start
    d0 = a["agents", "position"] - centre  # [B, N, 2], the nominal layout (no start jitter)
    d1 = b["agents", "position"] - centre
    scale = d1.norm(dim=-1) / d0.norm(dim=-1)  # [B, N]: one factor per team
    assert torch.allclose(scale, scale[:, :1].expand_as(scale), atol=1e-5)
    assert (scale >= 0.9 - 1e-5).all() and (scale <= 1.1 + 1e-5).all() and scale.std() > 0.02
    ang = torch.atan2(d1[..., 1], d1[..., 0]) - torch.atan2(d0[..., 1], d0[..., 0])
    ang = torch.remainder(ang + math.pi, 2 * math.pi) - math.pi
    assert torch.allclose(ang, ang[:, :1].expand_as(ang), atol=1e-4)
    assert ang.abs().max() <= math.radians(10.0) + 1e-5 and ang.std() > 0.02
    # the distance between the two AUVs scales by the same factor (a similarity of the layout)
    gap0 = (a["agents", "position"][:, 0] - a["agents", "position"][:, 1]).norm(dim=-1)
    gap1 = (b["agents", "position"][:, 0] - b["agents", "position"][:, 1]).norm(dim=-1)
    assert torch.allclose(gap1, gap0 * scale[:, 0], atol=1e-4)
    with pytest.raises(ValueError, match="env.layout_scale_jitter must be < 1"):
        fisher_rl.make_env("4", layout_scale_jitter=1.0)


def test_the_experts_keep_out_of_the_danger_zone_on_the_test_suite_of_scenario_4(monkeypatch):
    monkeypatch.undo()  # the shipped point-reaching policy, as the suites were measured with
    from fisher_rl.eval.rollout import indicators_of_rollout, rollout_episodes
    from fisher_rl.experts.demos import ExpertPolicy

    s = load_suite("test", "4")
    env = fisher_rl.make_env("4", num_envs=4, seed=s.seed, **s.env_options())
    with torch.no_grad():
        td = rollout_episodes(env, ExpertPolicy.for_env(env))
    ind = indicators_of_rollout(env, td)
    assert float(ind["danger_time"].max()) == 0.0 and not ind["terminated"].any()
    assert float(ind["min_obstacle_distance"].min()) > 10.0
    assert ind["return"].std() > 10.0  # the episodes differ


# --------------------------------------------------------------------------- selection
def _scripted(scores):
    it = iter(scores)

    def evaluate(self, policies):
        v = next(it)
        return {t: {"normalised_return": v, "return": v} for t in self.envs}

    return evaluate


@pytest.mark.parametrize("select", ["best", "last"])
def test_a_run_keeps_its_best_policy_on_validation_or_its_last(
    tmp_path, monkeypatch, short, select
):
    scen, path = short
    monkeypatch.setattr(Validation, "evaluate", _scripted([0.2, 0.9, 0.5, 0.4]))
    cfg = dict(
        hidden=16,
        disc_hidden=16,
        batch_size=16,
        warmup_steps=60,
        frames_per_batch=60,
        utd=0.25,
        progress=False,
        logger="none",
        episodes=4,
        eval_interval=1,
        checkpoint_interval=1,
        select=select,
    )
    env = fisher_rl.make_env(str(scen))
    agent, m = train(
        MADACConfig,
        env,
        read_dataset(path),
        **cfg,
        seed=1,
        out_dir=tmp_path,
        n_experts=2,
        eval_env=fisher_rl.make_env(str(scen), num_envs=2, seed=9),
    )
    evs = m["history"]["evaluations"]
    assert [e["score"] for e in evs] == [0.2, 0.9, 0.5, 0.4] and [e["best"] for e in evs] == [
        True,
        True,
        False,
        False,
    ]
    kept = read_checkpoint(tmp_path / "policy.pt")
    sel = kept["extra"]["selection"]
    assert sel == m["selection"] and sel["rule"] == select
    # the policy's budget is the whole run's (its choice needed every evaluation)
    assert kept["extra"]["budget"]["total"]["env_frames"] == m["frames"] == 240
    snap = read_checkpoint(tmp_path / "snapshots" / "episode00002.pt")  # the policy after episode 2
    final = {k: v for k, v in agent.actor.state_dict().items()}
    if select == "best":
        assert sel["score"] == 0.9 and sel["at"]["episodes"] == 2
        assert all(
            torch.equal(kept["modules"]["actor"][k], snap["modules"]["actor"][k]) for k in final
        )
    else:
        assert sel["at"]["episodes"] == 4
        assert all(torch.equal(kept["modules"]["actor"][k], final[k]) for k in final)
    assert not any(
        torch.equal(snap["modules"]["actor"][k], final[k]) for k in final if "weight" in k
    )
    # the kept file is policy-only and small: no optimiser, buffer or RNG state
    assert kept["buffer"] is None and kept["rng"] is None and set(kept["modules"]) == {"actor"}
    assert (tmp_path / "policy.pt").stat().st_size < (tmp_path / "checkpoint.pt").stat().st_size / 5
    load_policy(tmp_path / "policy.pt", env)  # loadable like a checkpoint


def _scripted_with_danger(rows):
    it = iter(rows)

    def evaluate(self, policies):
        v, danger = next(it)
        return {t: {"normalised_return": v, "return": v, "danger_time": danger} for t in self.envs}

    return evaluate


@pytest.mark.parametrize("select", ["best", "safe"])
def test_the_safe_rule_keeps_the_best_danger_free_evaluation_beside_the_best(
    tmp_path, monkeypatch, short, select
):
    scen, path = short
    # (score, validation danger time): the best score (0.9) has danger; of the
    # danger-free ones 0.6 is best
    monkeypatch.setattr(
        Validation,
        "evaluate",
        _scripted_with_danger([(0.2, 0.0), (0.9, 3.5), (0.6, 0.0), (0.4, 0.0)]),
    )
    cfg = dict(
        hidden=16,
        disc_hidden=16,
        batch_size=16,
        warmup_steps=60,
        frames_per_batch=60,
        utd=0.25,
        progress=False,
        logger="none",
        episodes=4,
        eval_interval=1,
        checkpoint_interval=1,
        select=select,
    )
    env = fisher_rl.make_env(str(scen))
    _, m = train(
        MADACConfig,
        env,
        read_dataset(path),
        **cfg,
        seed=1,
        out_dir=tmp_path,
        n_experts=2,
        eval_env=fisher_rl.make_env(str(scen), num_envs=2, seed=9),
    )
    best, safe = (read_checkpoint(tmp_path / f) for f in ("best_policy.pt", "safe_policy.pt"))
    snap = {
        k: read_checkpoint(tmp_path / "snapshots" / f"episode0000{k}.pt")["modules"]["actor"]
        for k in (2, 3)
    }
    assert all(torch.equal(best["modules"]["actor"][k], v) for k, v in snap[2].items())
    assert all(torch.equal(safe["modules"]["actor"][k], v) for k, v in snap[3].items())
    rec = safe["extra"]["selection"]
    assert (rec["rule"], rec["score"], rec["at"]["episodes"], rec["danger_time"]) == (
        "safe",
        0.6,
        3,
        0.0,
    )
    # the final provenance: the whole run
    assert safe["extra"]["budget"]["total"]["env_frames"] == 240
    kept = read_checkpoint(tmp_path / "policy.pt")
    assert kept["extra"]["selection"]["rule"] == select == m["selection"]["rule"]
    assert m["selection"]["score"] == {"best": 0.9, "safe": 0.6}[select]


def test_a_safe_rule_policy_is_its_methods_safe_column():
    from fisher_rl.stages.evaluate import method_name

    masac = {"algo": "masac", "reward": "cooperative"}
    assert method_name(masac) == "masac_cooperative"
    assert method_name({**masac, "selection": {"rule": "safe"}}) == "masac_cooperative_safe"
    assert method_name({"algo": "madac", "selection": {"rule": "best"}}) == "madac"


def test_the_safe_rule_takes_the_least_danger_when_no_evaluation_is_danger_free(
    tmp_path, monkeypatch, short
):
    scen, path = short
    monkeypatch.setattr(
        Validation, "evaluate", _scripted_with_danger([(0.8, 4.0), (0.3, 1.0), (0.5, 1.0)])
    )
    cfg = dict(
        hidden=16,
        disc_hidden=16,
        batch_size=16,
        warmup_steps=60,
        frames_per_batch=60,
        utd=0.25,
        progress=False,
        logger="none",
        episodes=3,
        eval_interval=1,
        checkpoint_interval=1,
        select="safe",
    )
    _, m = train(
        MADACConfig,
        fisher_rl.make_env(str(scen)),
        read_dataset(path),
        **cfg,
        seed=1,
        out_dir=tmp_path,
        n_experts=2,
        eval_env=fisher_rl.make_env(str(scen), num_envs=2, seed=9),
    )
    assert (
        m["selection"]["score"],
        m["selection"]["danger_time"],
        m["selection"]["at"]["episodes"],
    ) == (0.5, 1.0, 3)


def test_a_resumed_run_keeps_choosing_among_all_its_evaluations(tmp_path, monkeypatch, short):
    scen, path = short
    monkeypatch.setattr(Validation, "evaluate", _scripted([0.2, 0.9, 0.5, 0.4]))
    cfg = dict(
        hidden=16,
        disc_hidden=16,
        batch_size=16,
        warmup_steps=60,
        frames_per_batch=60,
        utd=0.25,
        progress=False,
        logger="none",
        episodes=2,
        eval_interval=1,
        checkpoint_interval=1,
    )
    kw = dict(
        seed=1,
        out_dir=tmp_path,
        n_experts=2,
        eval_env=fisher_rl.make_env(str(scen), num_envs=2, seed=9),
    )
    train(MADACConfig, fisher_rl.make_env(str(scen)), read_dataset(path), **cfg, **kw)
    cfg["episodes"] = 4
    _, m = train(
        MADACConfig,
        fisher_rl.make_env(str(scen)),
        read_dataset(path),
        **cfg,
        resume=tmp_path / "checkpoint.pt",
        **kw,
    )
    assert [e["score"] for e in m["history"]["evaluations"]] == [0.2, 0.9, 0.5, 0.4]
    assert m["selection"]["score"] == 0.9 and m["selection"]["at"]["episodes"] == 2


# --------------------------------------------------------------------------- budgets
def test_budgets_merge_parts_once_at_their_latest_state():
    a = (
        Budget()
        .set_part("madac-1", "madac", env_frames=100, updates=10, wall_s=5.0, threads=1)
        .record()
    )
    a_later = (
        Budget()
        .set_part("madac-1", "madac", env_frames=300, updates=30, wall_s=9.0, threads=1)
        .record()
    )
    ds = Budget.merged([a_later, a]).set_part(
        "dataset-2", "dataset", env_frames=50, expert_labels=0, threads=2
    )
    tot = ds.total
    assert (tot["env_frames"], tot["updates"], tot["wall_s"], tot["threads"]) == (350, 30, 9.0, 2)
    assert not uses_expert_queries(ds.record())
    dart = Budget().set_part("dart-3", "expert_dart", env_frames=20, expert_labels=20).record()
    assert uses_expert_queries(Budget.merged([ds.record(), dart]).record())
    with pytest.raises(ValueError, match=r"unknown budget count\(s\) \['frames'\]"):
        Budget().set_part("x", "madac", frames=1)


# --------------------------------------------------------------------------- registry
def test_registry_entries_rebuild_the_report_alone_and_refuse_a_changed_policy(
    tmp_path, monkeypatch, short
):
    scen, path = short
    monkeypatch.chdir(tmp_path)
    run = tmp_path / "train"
    run.mkdir()
    cfg = dict(
        hidden=16,
        disc_hidden=16,
        batch_size=16,
        warmup_steps=60,
        frames_per_batch=60,
        utd=0.1,
        progress=False,
        logger="none",
        episodes=2,
        eval_interval=1,
    )
    train(
        MADACConfig,
        fisher_rl.make_env(str(scen)),
        read_dataset(path),
        **cfg,
        seed=4,
        out_dir=run,
        n_experts=2,
        eval_env=fisher_rl.make_env(str(scen), num_envs=2, seed=9),
    )
    reg = tmp_path / "results" / "tiny"
    common = [
        "stage=evaluate",
        f"scenario='{scen}'",
        "evaluate.episodes=3",
        "evaluate.plot=false",
        "evaluate.foxglove_every=0",
        f"paths.data={tmp_path}",
        f"evaluate.registry={reg}",
    ]
    shutil.copy(path, expert_dataset_path(_cfg(*common)))
    STAGES["evaluate"](_cfg(*common, f"evaluate.policy='{run / 'policy.pt'}'"))
    STAGES["evaluate"](_cfg(*common, "evaluate.policy=experts"))
    STAGES["evaluate"](_cfg(*common, "evaluate.policy=experts", "evaluate.suite=validation"))
    entry = reg / "madac_seed4" / "evaluation_test.json"
    assert entry.is_file() and (reg / "madac_seed4" / "policy.pt").is_file()
    assert (reg / "experts" / "evaluation_test.json").is_file() and not (
        reg / "experts" / "policy.pt"
    ).exists()
    e = json.loads(entry.read_text())
    assert (
        e["experiment"] == "tiny"
        and e["run"] == "madac_seed4"
        and "config" not in e
        and "dataset" not in e
    )
    assert len(e["rows"]) == 3 and e["suite"]["name"] == "test" and e["validation_curve"]
    # the experts measured again with the same result: their entry is left as it
    # is; a stale one is rewritten
    ex = reg / "experts" / "evaluation_test.json"
    ex.write_text(json.dumps(json.loads(ex.read_text()) | {"evaluated_utc": "kept"}))
    STAGES["evaluate"](_cfg(*common, "evaluate.policy=experts"))
    assert json.loads(ex.read_text())["evaluated_utc"] == "kept"
    stale = json.loads(ex.read_text())
    measured = json.loads(json.dumps(stale["rows"]))
    stale["rows"][0]["danger_time"] += 1.0
    ex.write_text(json.dumps(stale))
    STAGES["evaluate"](_cfg(*common, "evaluate.policy=experts"))
    fresh = json.loads(ex.read_text())
    assert fresh["evaluated_utc"] != "kept" and fresh["rows"] == measured
    # re-evaluating the committed policy on another suite, into the same registry
    STAGES["evaluate"](
        _cfg(
            *common,
            f"evaluate.policy='{reg / 'madac_seed4' / 'policy.pt'}'",
            "evaluate.suite=validation",
        )
    )
    assert (reg / "madac_seed4" / "evaluation_validation.json").is_file()
    # a fresh place holding the registry alone (no data/, no training run): the report rebuilds
    clone = tmp_path / "clone"
    shutil.copytree(reg, clone / "results" / "tiny")
    shutil.rmtree(run)
    monkeypatch.chdir(clone)
    with pytest.raises(ValueError, match="different scenarios, agent counts or suites"):
        STAGES["report"](_cfg("stage=report", "path=results/tiny"))
    report = STAGES["report"](_cfg("stage=report", "path=results/tiny", "report.group=true"))
    text = report.read_text()
    assert (
        "## Scenario short, N = 2, suite test" in text
        and "### Budget" in text
        and "P(madac better" not in text
    )
    pngs = {p.name for p in report.parent.glob("*.png")}
    assert {
        "intervals_scenarioshort_n2_test.png",
        "trajectories_scenarioshort_n2_test.png",
        "curves_scenarioshort_n2_test_episodes.png",
    } <= pngs
    assert registry_size(clone / "results")[0] < MAX_REGISTRY_BYTES
    # an entry whose policy file changed is refused, naming the file
    pol = clone / "results" / "tiny" / "madac_seed4" / "policy.pt"
    state = load_state(pol)
    state["modules"]["actor"] = {k: v + 1 for k, v in state["modules"]["actor"].items()}
    save_state(pol, state)
    with pytest.raises(
        ValueError, match=r"madac_seed4/evaluation_test.json: measured a policy with sha256"
    ):
        build_report(clone / "results" / "tiny", tmp_path / "r", group=True)
    # and one whose config hash does not match its policy's
    shutil.copy(reg / "madac_seed4" / "policy.pt", pol)
    bad = json.loads(entry.read_text()) | {"config_hash": "0" * 12}
    (clone / "results" / "tiny" / "madac_seed4" / "evaluation_test.json").write_text(
        json.dumps(bad)
    )
    with pytest.raises(
        ValueError, match=r"evaluation_test.json: config_hash is '000000000000' but its policy file"
    ):
        build_report(clone / "results" / "tiny", tmp_path / "r", group=True)
    # a registry policy is replaced only when asked (its run was made again)
    other = tmp_path / "other.pt"
    save_state(other, state)
    monkeypatch.chdir(tmp_path)
    with pytest.raises(FileExistsError, match=r"madac_seed4/policy.pt holds another policy"):
        STAGES["evaluate"](_cfg(*common, f"evaluate.policy='{other}'", "evaluate.run=madac_seed4"))


# --------------------------------------------------------------------------- safe loading
class _Payload:
    def __init__(self, marker):
        self.marker = marker

    def __reduce__(self):
        return (os.system, (f"touch {self.marker}",))


def test_a_file_with_a_pickled_payload_is_refused_and_never_runs(tmp_path, monkeypatch, capsys):
    marker = tmp_path / "ran"
    evil = tmp_path / "policy.pt"
    torch.save({"modules": {}, "extra": {"algo": "madac", "x": _Payload(marker)}}, evil)
    with pytest.raises(
        UnsafeFileError, match=r"policy.pt: refused: this checkpoint holds Python objects"
    ):
        read_checkpoint(evil)
    assert not marker.exists()
    # through the CLI: one line, exit status 2, nothing ran
    from fisher_rl.__main__ import main

    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(
        sys,
        "argv",
        [
            "fisher_rl",
            "stage=evaluate",
            f"evaluate.policy={evil}",
            "hydra.run.dir=.",
            "hydra.output_subdir=null",
            "hydra/job_logging=disabled",
            "hydra/hydra_logging=disabled",
        ],
    )
    with pytest.raises(SystemExit) as exc:
        main()
    assert exc.value.code == 2 and not marker.exists()
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "refused" in err[0] and "posix.system" in err[0]


def test_plain_state_round_trips_tensordicts_arrays_and_tuples(tmp_path):
    import numpy as np
    from tensordict import TensorDict

    td = TensorDict(
        {"a": torch.arange(6.0).view(3, 2), "n": {"b": torch.ones(3, 1, dtype=torch.bool)}},
        batch_size=[3],
    )
    obj = {
        "td": td,
        "rng": ("MT19937", np.arange(5, dtype=np.uint32), 3, 0, 0.0),
        "x": [np.float64(1.5), None],
    }
    save_state(tmp_path / "s.pt", obj)
    back = load_state(tmp_path / "s.pt")
    assert (back["td"] == td).all() and back["td"].batch_size == td.batch_size
    assert (
        back["rng"][0] == "MT19937"
        and back["rng"][1].dtype == np.uint32
        and back["rng"][1].tolist() == [0, 1, 2, 3, 4]
    )
    assert back["x"] == [1.5, None] and from_plain(to_plain(obj))["rng"][2:] == (3, 0, 0.0)


# --------------------------------------------------------------------------- the committed registry
def test_the_committed_results_registry_stays_small_and_consistent():
    root = REPO / "results"
    if not root.is_dir():
        pytest.skip("no results/ in this checkout")
    total, big = registry_size(root)
    assert total < MAX_REGISTRY_BYTES, f"results/ holds {total / 1e6:.1f} MB"
    assert not big, f"files over the per-file limit: {big}"
    from fisher_rl.eval.evaluations import find_evaluations, load_evaluation

    for f in find_evaluations(root):
        load_evaluation(f)  # its policy file, config hash and commit agree (check_entry)
    assert not list(root.rglob("checkpoint.pt")) and not list(root.rglob("*.mcap"))
    for f in root.rglob("*.pt"):
        assert read_checkpoint(f)["buffer"] is None and read_checkpoint(f)["rng"] is None, f
