"""stage=evaluate on the suites (experts and a tiny MADAC checkpoint, bad checkpoints), the results
registry, and stage=report (Table 2 cells across seeds, IQM intervals, probability of improvement,
budgets, refusal of mixed sweeps, grouping, figures, a report from the registry alone)."""

from __future__ import annotations

import csv
import json
import math
import sys

import pytest
import torch
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

import fisher_rl
import fisher_rl.experts.demos as demos
from fisher_rl.algos.registry import read_checkpoint
from fisher_rl.budget import Budget
from fisher_rl.config import CONF_DIR, register_configs
from fisher_rl.data import read_dataset, write_dataset
from fisher_rl.eval.evaluations import find_evaluations
from fisher_rl.eval.report import build_report
from fisher_rl.eval.report_tables import format_cell, method_cells
from fisher_rl.eval.results import file_sha256
from fisher_rl.eval.suites import SUITE_SEED_MIN, load_suite
from fisher_rl.experts.demos import ExpertPolicy
from fisher_rl.experts.generate import expert_demonstrations, random_transitions
from fisher_rl.experts.normalisation import normalisation_constants
from fisher_rl.stages import STAGES
from fisher_rl.stages.evaluate import EVALUATION_COLUMNS, method_name

from .helpers import one_env
from .test_experts import ideal_tracker

register_configs()
torch.set_num_threads(1)

SHORT = {
    "name": "short",
    "obstacles": [{"center": [30.0, 14.0], "radius": 4.0}],
    "target": {
        "start": [0.0, 0.0],
        "heading_deg": 0.0,
        "speed": 1.2,
        "path": [{"kind": "line", "length": 100.0}],
    },
    "max_steps": 60,
}


@pytest.fixture(autouse=True)
def _ideal_tracker(monkeypatch):
    """The experts without the shipped point-reaching policy (tested in test_waypoint)."""
    monkeypatch.setattr(
        demos, "load_waypoint_tracker", lambda path=None, device="cpu": ideal_tracker
    )


def _cfg(*overrides):
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base=None):
        return compose(config_name="config", overrides=one_env(overrides))


def _read_csv(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


# --------------------------------------------------------------------------- evaluate: experts
@pytest.fixture(scope="module")
def expert_eval(tmp_path_factory):
    d = tmp_path_factory.mktemp("eval_experts")
    mp = pytest.MonkeyPatch()
    mp.setattr(demos, "load_waypoint_tracker", lambda path=None, device="cpu": ideal_tracker)
    mp.chdir(d)
    try:
        report = STAGES["evaluate"](
            _cfg(
                "stage=evaluate",
                "scenario=1",
                "evaluate.episodes=3",
                "evaluate.plot=true",
                f"paths.data={d}",
                "seed=3",
            )
        )
    finally:
        mp.undo()
    return d, report


def test_evaluate_experts_writes_csv_json_and_mcap(expert_eval, capsys):
    d, report = expert_eval
    rows = _read_csv(d / "evaluation.csv")
    assert len(rows) == 3 and [r["episode"] for r in rows] == ["0", "1", "2"]
    assert set(EVALUATION_COLUMNS) <= set(rows[0])
    ev = json.loads((d / "evaluation.json").read_text())
    assert ev == json.loads(json.dumps(report))  # what the stage returned is what it wrote
    # the experts are a reference: no training seed, no budget
    assert (ev["method"], ev["algo"], ev["checkpoint"], ev["seed"]) == (
        "experts",
        "experts",
        None,
        None,
    )
    assert (ev["scenario"], ev["n_agents"], ev["n_episodes"]) == ("1", 2, 3)
    assert len(ev["rows"]) == 3
    # the test suite by default: its seed for scenario 1's family, its perturbations
    suite = load_suite("test", "1")
    assert (
        ev["suite"] == {**suite.record(), "episodes": 3} and ev["suite"]["seed"] >= SUITE_SEED_MIN
    )
    assert ev["budget"]["total"]["env_frames"] == 0 and ev["online_expert_queries"] is False
    assert len(ev["git_commit"]) == 40 and ev["evaluated_utc"].endswith("Z")
    # the suite's perturbations make the episodes differ
    assert len({round(float(r["return"]), 6) for r in rows}) == 3
    assert len({round(float(r["min_distance_mean"]), 6) for r in rows}) == 3
    assert len(ev["trajectory"]["auvs"][0]) == 2 and ev["trajectory"]["stride"] == 5
    for key in EVALUATION_COLUMNS:
        vals = [float(r[key]) for r in rows]
        if all(math.isinf(v) for v in vals):  # no obstacle in scenario 1: inf in CSV, null in JSON
            assert key == "min_obstacle_distance" and ev["summary"][key]["mean"] is None
            continue
        mean = sum(vals) / len(vals)
        std = math.sqrt(sum((v - mean) ** 2 for v in vals) / len(vals))
        assert ev["summary"][key]["mean"] == pytest.approx(mean, rel=1e-9, abs=1e-9), key
        assert ev["summary"][key]["std"] == pytest.approx(std, abs=1e-6), key
    assert ev["summary"]["danger_time"]["mean"] == 0.0
    assert abs(ev["summary"]["min_distance_mean"]["mean"] - 12.0) < 2.0
    td, meta = read_dataset(d / ev["dataset"], with_metadata=True)
    assert torch.unique_consecutive(td["episode"]).tolist() == [0, 1, 2]
    assert (
        meta["kind"] == "evaluation"
        and meta["scenario"]["obstacles"] == []
        and meta["n_agents"] == 2
    )
    assert len(meta["target_path"]) == 200
    # the recorded states give back the same indicators
    lengths = torch.unique_consecutive(td["episode"], return_counts=True)[1]
    assert lengths.tolist() == [round(float(r["episode_length"]) / 0.08) for r in rows]
    assert (d / "trajectory.png").stat().st_size > 10_000
    assert not list(d.glob(".*tmp*"))


def test_method_names_from_checkpoint_provenance():
    assert method_name({"algo": "madac", "config": {"discriminator": "centralized"}}) == "madac"
    assert method_name({"algo": "madac", "config": {"discriminator": "decentralized"}}) == "maidac"
    assert method_name({"algo": "masac", "reward": "split", "config": {}}) == "masac_split"
    assert method_name({"algo": "maigdt", "config": {}}) == "maigdt"


# --------------------------------------------------------------------------- evaluate: a checkpoint
@pytest.fixture(scope="module")
def madac_run(tmp_path_factory):
    """A tiny MADAC training run (one 60-step episode after warm-up) on a short scenario."""
    d = tmp_path_factory.mktemp("madac_run")
    scen = d / "short.yaml"
    OmegaConf.save(OmegaConf.create(SHORT), scen)
    env = fisher_rl.make_env(str(scen), num_envs=2, start_jitter=0.5)
    td, _ = expert_demonstrations(env, ExpertPolicy.for_env(env, tracker=ideal_tracker))
    rnd = random_transitions(fisher_rl.make_env(str(scen), num_envs=2, seed=3))
    consts = normalisation_constants(td, rnd, env.scenario.obstacles, env.reward_cfg)
    experts = write_dataset(
        d / "experts.mcap", td, {"kind": "expert_demonstrations", "normalisation": consts}
    )
    train = d / "train"
    train.mkdir()
    mp = pytest.MonkeyPatch()
    mp.chdir(train)
    try:
        STAGES["madac"](
            _cfg(
                "stage=madac",
                f"scenario='{scen}'",
                "n_experts=2",
                f"madac.expert_path='{experts}'",
                "madac.algo.hidden=16",
                "madac.algo.disc_hidden=16",
                "madac.experiment.batch_size=16",
                "madac.experiment.warmup_steps=60",
                "madac.experiment.frames_per_batch=60",
                "madac.experiment.total_frames=120",
                "madac.experiment.utd=0.1",
                "madac.experiment.eval_interval=0",
                "madac.experiment.progress=false",
                "madac.experiment.logger=none",
                "seed=7",
            )
        )
    finally:
        mp.undo()
    return scen, train / "checkpoint.pt"


def test_evaluate_a_madac_checkpoint(tmp_path, monkeypatch, madac_run):
    scen, ck = madac_run
    monkeypatch.chdir(tmp_path)
    ev = STAGES["evaluate"](
        _cfg(
            "stage=evaluate",
            f"scenario='{scen}'",
            f"evaluate.policy='{ck}'",
            "evaluate.episodes=2",
            "evaluate.plot=false",
            "evaluate.foxglove_every=0",
            f"paths.data={tmp_path}",
        )
    )
    assert (ev["method"], ev["algo"], ev["seed"], ev["scenario"]) == ("madac", "madac", 7, "short")
    assert ev["checkpoint"] == str(ck.resolve())
    assert len(_read_csv(tmp_path / "evaluation.csv")) == 2
    assert math.isfinite(ev["summary"]["min_obstacle_distance"]["mean"])
    td = read_dataset(tmp_path / "evaluation.mcap")
    assert td["agents", "action"].shape[1:] == (2, 2)
    # a deterministic policy on the suite's perturbed episodes: they differ
    r0, r1 = ev["rows"]
    assert r0["return"] != pytest.approx(r1["return"])
    # the training run's budget and provenance come along
    assert (
        ev["budget"]["total"]["env_frames"] == 120 and ev["budget"]["total"]["expert_episodes"] == 2
    )
    assert (
        ev["config_hash"] == read_checkpoint(ck)["extra"]["config_hash"]
        and len(ev["config_hash"]) == 12
    )
    assert ev["policy_sha256"] == file_sha256(ck)
    # evaluate.label overrides the method name
    monkeypatch.chdir(tmp_path.parent)
    (tmp_path.parent / "labelled").mkdir()
    monkeypatch.chdir(tmp_path.parent / "labelled")
    ev2 = STAGES["evaluate"](
        _cfg(
            "stage=evaluate",
            f"scenario='{scen}'",
            f"evaluate.policy='{ck}'",
            "evaluate.episodes=1",
            "evaluate.plot=false",
            "evaluate.foxglove_every=0",
            "evaluate.label=fisher_s1",
        )
    )
    assert ev2["method"] == "fisher_s1" and ev2["algo"] == "madac"


def test_evaluate_refuses_mismatched_or_foreign_checkpoints(tmp_path, monkeypatch, madac_run):
    scen, ck = madac_run
    monkeypatch.chdir(tmp_path)
    common = ["stage=evaluate", f"scenario='{scen}'", "evaluate.episodes=1", "evaluate.plot=false"]
    with pytest.raises(ValueError, match=r"checkpoint n_agents is 2 but the env's is 3"):
        STAGES["evaluate"](_cfg(*common, "n_agents=3", f"evaluate.policy='{ck}'"))
    junk = tmp_path / "junk.pt"
    junk.write_text("not a checkpoint")
    with pytest.raises(ValueError, match="not a readable checkpoint"):
        STAGES["evaluate"](_cfg(*common, f"evaluate.policy='{junk}'"))
    with pytest.raises(FileNotFoundError, match="no such checkpoint"):
        STAGES["evaluate"](_cfg(*common, f"evaluate.policy='{tmp_path / 'missing.pt'}'"))
    with pytest.raises(ValueError, match="evaluate.episodes must be >= 1"):
        STAGES["evaluate"](_cfg(*common, "evaluate.episodes=0"))
    with pytest.raises(
        ValueError, match=r"unknown evaluation suite 'tset'; available: .*test.*validation"
    ):
        STAGES["evaluate"](_cfg(*common, f"evaluate.policy='{ck}'", "evaluate.suite=tset"))
    assert not (tmp_path / "evaluation.json").exists()


def test_cli_prints_one_line_error(tmp_path, monkeypatch, capsys):
    from fisher_rl.__main__ import main

    junk = tmp_path / "junk.pt"
    junk.write_text("not a checkpoint")
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(
        sys,
        "argv",
        [
            "fisher_rl",
            "stage=evaluate",
            f"evaluate.policy={junk}",
            "evaluate.episodes=1",
            "hydra.run.dir=.",
            "hydra.output_subdir=null",
            "hydra/job_logging=disabled",
            "hydra/hydra_logging=disabled",
        ],
    )
    with pytest.raises(SystemExit) as exc:
        main()
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: ") and "not a readable checkpoint" in err[0]


# --------------------------------------------------------------------------- report
SUITE = {
    "name": "test",
    "purpose": "test",
    "family": "4",
    "episodes": 2,
    "seed": 1_200_000_004,
    "perturbation": {},
}


def _fake_eval(
    d, method, seed, scenario="4", n_agents=2, suite=SUITE, budget=None, online=False, **values
):
    """A hand-made evaluation.json: ``values[k]`` is a list of per-episode values (or one value for
    every episode); the summary holds their means, as stage=evaluate writes it."""
    d.mkdir(parents=True)
    values = {k: v if isinstance(v, list) else [v, v] for k, v in values.items()}
    n = max((len(v) for v in values.values()), default=2)
    rows = [{"episode": e, **{k: v[e] for k, v in values.items()}} for e in range(n)]
    summary = {
        k: {"mean": None if any(x is None for x in v) else sum(v) / len(v), "std": 0.1}
        for k, v in values.items()
    }
    ev = {
        "kind": "fisher_rl.evaluation",
        "version": 2,
        "method": method,
        "algo": method,
        "seed": seed,
        "scenario": scenario,
        "n_agents": n_agents,
        "reward": "mixed",
        "n_episodes": n,
        "checkpoint": None,
        "suite": suite,
        "budget": budget,
        "online_expert_queries": online,
        "summary": summary,
        "rows": rows,
    }
    (d / "evaluation.json").write_text(json.dumps(ev))
    return d / "evaluation.json"


def _budget(**counts):
    return Budget().set_part("p1", "madac", **counts).record()


def test_report_table_cells_are_mean_std_across_seeds(tmp_path, capsys):
    sweep = tmp_path / "sweep"
    _fake_eval(
        sweep / "0_seed=0",
        "madac",
        0,
        min_distance_mean=12.0,
        danger_time=0.0,
        min_obstacle_distance=None,
        algebraic_connectivity=97.0,
    )
    _fake_eval(
        sweep / "1_seed=1",
        "madac",
        1,
        min_distance_mean=13.0,
        danger_time=2.0,
        min_obstacle_distance=None,
        algebraic_connectivity=99.0,
    )
    _fake_eval(sweep / "2_experts", "experts", None, min_distance_mean=11.5, danger_time=0.0)
    report = STAGES["report"](_cfg("stage=report", f"path={sweep}"))
    assert report == sweep / "report" / "report.md"
    text = report.read_text()
    lines = text.splitlines()
    assert "| indicator | madac | experts |" in lines
    # by hand: mean(12, 13) = 12.5, population std = 0.5; danger time mean 1, std 1
    assert "| E(min-distance) | 12.50 ± 0.50 m | 11.50 ± 0.00 m |" in lines
    assert "| Danger time | 1.00 ± 1.00 s | 0.00 ± 0.00 s |" in lines
    assert "| Min(obstacle distance) | ∞ (no obstacle) | ∞ (no obstacle) |" in lines
    assert "| λ (algebraic connectivity) | 98.00 ± 1.00 | — |" in lines
    assert sum(ln.startswith("| E(consistency)") for ln in lines) == 2  # Table 2 and the IQM table
    assert "12.50 ± 0.50 m" in capsys.readouterr().out
    data = json.loads((sweep / "report" / "report.json").read_text())
    assert data["groups"][0]["methods"]["madac"]["min_distance_mean"] == {
        "mean": 12.5,
        "std": 0.5,
        "n_seeds": 2,
    }
    # IQM over the 4 runs (12, 12, 13, 13) is 12.5; its interval lies within the runs' range
    iqm = data["groups"][0]["iqm"]["madac"]["min_distance_mean"]
    assert iqm["iqm"] == pytest.approx(12.5) and 12.0 <= iqm["low"] <= 12.5 <= iqm["high"] <= 13.0
    assert {p.name for p in (sweep / "report").glob("*.png")} == {"intervals_scenario4_n2_test.png"}
    # a repeated evaluation of one seed counts once (averaged)
    _fake_eval(sweep / "3_seed=1_again", "madac", 1, min_distance_mean=14.0)
    cells = method_cells(
        [json.loads(p.read_text()) | {"_path": p} for p in sorted(sweep.rglob("evaluation.json"))]
    )
    # seed 1: mean(13, 14) = 13.5; across seeds mean(12, 13.5) = 12.75, std 0.75
    assert cells["madac"]["min_distance_mean"] == pytest.approx((12.75, 0.75, 2))
    assert format_cell(cells["madac"]["min_distance_mean"], "min_distance_mean") == "12.75 ± 0.75 m"


def test_report_probability_of_improvement_and_budgets_by_hand(tmp_path):
    sweep = tmp_path / "sweep"
    # FISHER beats MASAC on every pair of runs in return, and ties it in danger time
    _fake_eval(
        sweep / "f0",
        "fisher",
        0,
        normalised_return=[0.9, 1.0],
        danger_time=0.0,
        budget=_budget(env_frames=1000, updates=50, expert_episodes=10, wall_s=120.0),
    )
    _fake_eval(
        sweep / "f1",
        "fisher",
        1,
        normalised_return=[0.8, 0.95],
        danger_time=0.0,
        budget=_budget(env_frames=3000, updates=150, expert_episodes=10, wall_s=360.0),
    )
    _fake_eval(sweep / "m0", "masac_mixed", 0, normalised_return=[0.1, 0.3], danger_time=[0.0, 4.0])
    # a variant that queried the expert online is marked
    _fake_eval(
        sweep / "d0",
        "fisher_dagger",
        0,
        normalised_return=[1.0, 1.0],
        danger_time=0.0,
        online=True,
        budget=_budget(env_frames=10, expert_labels=500),
    )
    text = build_report(sweep, tmp_path / "r").read_text()
    data = json.loads((tmp_path / "r" / "report.json").read_text())["groups"][0]
    assert data["reference"] == "fisher"
    poi = data["probability_of_improvement"]
    assert poi["masac_mixed"]["normalised_return"]["p"] == pytest.approx(1.0)
    # danger time, lower is better: (0 vs 0) ties half, (0 vs 4) wins -> 3 of 4
    # pairs count 1, ... = 0.75
    assert poi["masac_mixed"]["danger_time"]["p"] == pytest.approx(0.75)
    # fisher's 1.0 ties both of the variant's 1.0s (half each), every other pair loses: 1 / 8
    assert poi["fisher_dagger"]["normalised_return"]["p"] == pytest.approx(0.125)
    assert "| indicator | fisher | fisher_dagger † | masac_mixed |" in text
    budget_rows = [ln for ln in text.splitlines() if ln.startswith("| fisher |") and "min" in ln]
    # means over the two seeds: 2,000 frames, 10 demos, 100 updates, 4.0 min
    assert budget_rows == ["| fisher | 2,000 | 10 | 0 | 0 | 0 | 100 | 4.0 min | 0 |"]
    assert "| fisher_dagger † | 10 | 0 | 0 | 500 |" in text


def test_report_selection_table_gives_each_seeds_kept_point_and_trained_budget(tmp_path):
    sweep = tmp_path / "sweep"
    val = {"name": "validation", "purpose": "validation"}
    curve0 = [
        {"frames": 4000, "updates": 100, "score": 0.2, "danger_time": 0.0},
        {"frames": 96000, "updates": 2400, "score": 0.6, "danger_time": 6.5},
        {"frames": 150000, "updates": 3800, "score": 0.3, "danger_time": 0.0},
    ]
    curve1 = [
        {"frames": 82400, "updates": 2000, "score": 0.4, "danger_time": 76.5},
        {"frames": 130000, "updates": 3200, "score": 0.1},
    ]
    for d, seed, curve, best in (("m0", 0, curve0, 1), ("m1", 1, curve1, 0)):
        path = _fake_eval(sweep / d, "madac", seed, normalised_return=0.5)
        ev = json.loads(path.read_text())
        kept = curve[best]
        ev["selection"] = {
            "rule": "best",
            "score": kept["score"],
            "suite": val,
            "at": {"frames": kept["frames"], "updates": kept["updates"]},
        }
        ev["validation_curve"] = curve
        path.write_text(json.dumps(ev))
    # an offline stage: no env frames, its points lie at updates
    path = _fake_eval(sweep / "f0", "fisher", 0, normalised_return=0.3)
    ev = json.loads(path.read_text())
    ev["selection"] = {"score": 0.35, "suite": val, "at": {"frames": 0, "updates": 4500}}
    ev["validation_curve"] = [
        {"frames": 0, "updates": 4500, "score": 0.35},
        {"frames": 0, "updates": 6000, "score": 0.3},
    ]
    path.write_text(json.dumps(ev))
    # a reference: no selection, no row
    _fake_eval(sweep / "x", "experts", None, normalised_return=1.0)
    text = build_report(sweep, tmp_path / "r").read_text()
    assert (
        "Each training run keeps the checkpoint with the best score on suite `validation`" in text
    )
    rows = [
        ln
        for ln in text.split("### Selection on validation")[1].split("###")[0].splitlines()
        if ln.startswith("| ") and not ln.startswith("| method") and not ln.startswith("| ---")
    ]
    # by hand: the madac seeds kept 0.6 and 0.4 (mean 0.50) at 96 k and 82.4 k frames, ended at 150
    # k and 130 k; seed 0's danger-free evaluations scored 0.2 (4 k) and 0.3 (150 k), seed 1 has
    # none (76.5 s, then unrecorded)
    assert rows == [
        "| fisher | 0 | 0.35 (0.35) | 4,500 updates | — | — | 6,000 updates |",
        "| madac | 0, 1 | 0.60 / 0.40 (0.50) | 96 k frames / 82.4 k frames | 6.5 s / 76.5 s "
        "| 0.30 at 150 k frames / — | 150 k frames / 130 k frames |",
    ]
    sel = json.loads((tmp_path / "r" / "report.json").read_text())["groups"][0]["selection"]
    assert set(sel) == {"fisher", "madac"} and sel["madac"][1]["at"] == ["frames", 82400.0]
    assert (
        sel["madac"][0]["safe"] == {"score": 0.3, "at": ["frames", 150000.0]}
        and sel["madac"][1]["safe"] is None
    )


def test_report_columns_put_each_variant_after_its_method():
    from fisher_rl.eval.report_tables import method_key

    names = [
        "pursuit",
        "madac_nosn",
        "zeta",
        "masac_mixed",
        "experts",
        "fisher_nosn",
        "madac",
        "fisher",
        "masac_mixed_long",
    ]
    assert sorted(names, key=method_key) == [
        "fisher",
        "fisher_nosn",
        "madac",
        "madac_nosn",
        "masac_mixed",
        "masac_mixed_long",
        "experts",
        "pursuit",
        "zeta",
    ]


def test_walking_a_sweep_skips_evaluations_of_earlier_pipeline_configs(tmp_path, capsys):
    """A job re-run with another recipe keeps its old step dirs; only those of the latest
    pipeline.json (in the run dir above the work dir, or in the work dir) count."""
    job = tmp_path / "sweep" / "0_fisher_seed0"
    work = job / "pipeline"
    old = _fake_eval(work / "evaluate-maigdt-aaaa", "maigdt", 0, min_distance_mean=30.0)
    new = _fake_eval(work / "evaluate-maigdt-bbbb", "maigdt", 0, min_distance_mean=12.0)
    other = _fake_eval(
        tmp_path / "sweep" / "1_masac" / "evaluation", "masac", 0, min_distance_mean=9.0
    )
    # no pipeline.json: all of them
    assert find_evaluations(tmp_path / "sweep") == [old, new, other]
    (job / "pipeline.json").write_text(json.dumps({"steps": {"evaluate": [str(new.parent)]}}))
    capsys.readouterr()
    assert find_evaluations(tmp_path / "sweep") == [new, other]
    assert "skipped 1 evaluation(s) of earlier pipeline configs" in capsys.readouterr().out
    assert find_evaluations([old]) == [old]  # a file named directly is kept
    (job / "pipeline.json").unlink()  # the work dir's own copy (make run's layout) works alike
    (work / "pipeline.json").write_text(json.dumps({"steps": {"evaluate": [str(old.parent)]}}))
    assert find_evaluations(tmp_path / "sweep") == [old, other]


def test_report_refuses_mixed_scenarios_and_suites_unless_grouped(tmp_path):
    sweep = tmp_path / "sweep"
    _fake_eval(sweep / "a", "madac", 0, min_distance_mean=12.0)
    _fake_eval(sweep / "b", "madac", 0, scenario="1", min_distance_mean=14.0)
    _fake_eval(sweep / "c", "madac", 0, n_agents=3, min_distance_mean=15.0)
    _fake_eval(
        sweep / "d", "madac", 0, suite={**SUITE, "name": "test_hard"}, min_distance_mean=16.0
    )
    with pytest.raises(
        ValueError, match=r"different scenarios, agent counts or suites: .*report.group=true"
    ):
        STAGES["report"](_cfg("stage=report", f"path={sweep}"))
    out = tmp_path / "elsewhere"
    report = STAGES["report"](
        _cfg("stage=report", f"path={sweep}", "report.group=true", f"report.out={out}")
    )
    text = report.read_text()
    assert report.parent == out
    assert [ln for ln in text.splitlines() if ln.startswith("## ")] == [
        "## Scenario 1, N = 2, suite test",
        "## Scenario 4, N = 2, suite test",
        "## Scenario 4, N = 2, suite test_hard",
        "## Scenario 4, N = 3, suite test",
    ]
    assert (
        "| E(min-distance) | 14.00 ± 0.00 m |" in text
        and "| E(min-distance) | 15.00 ± 0.00 m |" in text
    )
    with pytest.raises(ValueError, match="no evaluation.json"):
        build_report(tmp_path / "elsewhere", tmp_path / "r2")
    bad = tmp_path / "bad" / "evaluation.json"
    bad.parent.mkdir()
    bad.write_text("{not json")
    with pytest.raises(ValueError, match="not a readable evaluation.json"):
        build_report(bad.parent, tmp_path / "r3")
    # an evaluation of the deterministic env, before suites: refused, with what to do
    old = tmp_path / "old" / "evaluation.json"
    old.parent.mkdir()
    old.write_text(
        json.dumps(
            {
                "kind": "fisher_rl.evaluation",
                "version": 1,
                "method": "madac",
                "scenario": "4",
                "n_agents": 2,
                "summary": {},
            }
        )
    )
    with pytest.raises(
        ValueError, match=r"old/evaluation.json: an evaluation made before evaluation suites"
    ):
        build_report(old.parent, tmp_path / "r4")


def test_report_over_real_evaluations_draws_trajectories_and_curves(
    tmp_path, expert_eval, madac_run, monkeypatch
):
    d, _ = expert_eval
    scen, ck = madac_run
    ev_dir = tmp_path / "madac_eval"
    ev_dir.mkdir()
    monkeypatch.chdir(ev_dir)
    STAGES["evaluate"](
        _cfg(
            "stage=evaluate",
            f"scenario='{scen}'",
            f"evaluate.policy='{ck}'",
            "evaluate.episodes=1",
            "evaluate.plot=false",
            "evaluate.foxglove_every=0",
        )
    )
    report = build_report([d / "evaluation.json", ev_dir], tmp_path / "report", group=True)
    text = report.read_text()
    pngs = {p.name for p in (tmp_path / "report").glob("*.png")}
    assert {"trajectories_scenario1_n2_test.png", "trajectories_scenarioshort_n2_test.png"} <= pngs
    # stage 1 curve from the run's metrics.json (its training episodes: it ran no validation)
    assert (
        "curves_scenarioshort_n2_test_episodes.png" in pngs and "Stage 1 (online imitation)" in text
    )
    assert "![trajectories, scenario 1, N = 2]" in text
    assert all((tmp_path / "report" / p).stat().st_size > 5_000 for p in pngs)


def test_curves_average_seeds_on_a_common_grid(tmp_path):
    import numpy as np

    from fisher_rl.eval.plots import plot_curves

    runs = [
        (np.array([0.0, 10.0, 20.0, 30.0]), np.array([0.0, 0.5, 1.0, 1.0])),
        # other x values, shorter range
        (np.array([0.0, 5.0, 25.0]), np.array([0.0, 0.25, 1.25])),
    ]
    png = plot_curves({"madac": runs, "maidac": runs[:1]}, tmp_path / "c.png", xlabel="episodes")
    assert png.stat().st_size > 5_000
