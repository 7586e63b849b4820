"""experiments/: every sweep config composes (as `python -m fisher_rl -cd experiments -cn <name>`)
and names its stage and sweep axes; the training-curve script's grouping and band maths."""

from __future__ import annotations

import importlib.util
import json
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml
from hydra import compose, initialize_config_dir
from hydra.core.override_parser.overrides_parser import OverridesParser
from omegaconf import OmegaConf

from fisher_rl.config import CONF_DIR, check_root_keys, register_configs
from fisher_rl.stages import STAGES  # (importing it stores the stage schemas)

register_configs()

EXP_DIR = Path(__file__).resolve().parents[1] / "experiments"
SWEEPS = sorted(p.stem for p in EXP_DIR.glob("*.yaml"))


def _compose(name: str, *overrides: str):
    """What `python -m fisher_rl -cd experiments -cn <name>` composes: experiments/ is the primary
    config dir and conf/ (the entry point's config_path) stays on the search path."""
    with initialize_config_dir(config_dir=str(EXP_DIR), version_base=None):
        return compose(
            config_name=name,
            return_hydra_config=True,
            overrides=[f"hydra.searchpath=[file://{CONF_DIR}]", *overrides],
        )


def _job(cfg):
    """The job's config, as the entry point gets it: without the ``hydra`` node."""
    return OmegaConf.masked_copy(cfg, [k for k in cfg if k != "hydra"])


def _axes(cfg) -> dict[str, list[str]]:
    """The sweep axes of a config: {key: [values]} as the basic sweeper expands them."""
    parser = OverridesParser.create()
    params = cfg.hydra.sweeper.params or {}
    out = {}
    for ov in parser.parse_overrides([f"{k}={v}" for k, v in params.items()]):
        out[ov.key_or_group] = (
            [str(v) for v in ov.sweep_string_iterator()]
            if ov.is_sweep_override()
            else [str(ov.value())]
        )
    return out


# (stage of each method, the axes the issue asks for, root keys that must hold)
EXPECTED = {
    "fig3": (
        {"madac": "madac", "maidac": "madac", "gail": "gail"},
        {"method": ["madac", "maidac", "gail"], "scenario": ["1", "2"], "seed": ["0"]},
        {"n_experts": 10},
    ),
    "fig3_seeds": (
        {"madac": "madac", "gail": "gail"},
        {"method": ["madac", "gail"], "scenario": ["1"], "seed": ["1", "2"]},
        {"n_experts": 10},
    ),
    "fig3_bc": (
        {"madac_bc": "madac"},
        {"method": ["madac_bc"], "scenario": ["1"], "seed": ["0", "1", "2"]},
        {"n_experts": 10},
    ),
    "fig4": ({}, {"n_experts": ["1", "5", "10"], "seed": ["0"]}, {"scenario": "1"}),
    "fig5": (
        {"maigdt": "maigdt", "cql": "cql"},
        {"method": ["maigdt", "cql"], "seed": ["0", "1", "2"]},
        {"scenario": "1"},
    ),
    "fig6_data": ({}, {"seed": ["0"]}, {"scenario": "2ccw", "n_experts": 10}),
    "fig6": (
        {"maigdt": "maigdt", "cql": "cql"},
        {"method": ["maigdt", "cql"], "seed": ["0"]},
        {"scenario": "2"},
    ),
    "table2": (
        {
            "fisher": "pipeline",
            "masac_cooperative": "masac",
            "masac_mixed": "masac",
            "masac_split": "masac",
            "fisher_nosn": "pipeline",
            "fisher_augmented": "pipeline",
            "fisher_dagger": "pipeline",
            "fisher_dac": "pipeline",
            "fisher_dac_kept": "pipeline",
        },
        {
            "method": ["fisher", "masac_cooperative", "masac_mixed", "masac_split"],
            "seed": ["0", "1", "2"],
        },
        {"scenario": "4", "n_agents": 2},
    ),
    "stage1_recipe": (
        {
            m: "madac"
            for m in (
                "stage1_paper",
                "stage1_absorbing",
                "stage1_dac",
                "stage1_bc",
                "stage1_suite",
                "stage1_bc_absorbing",
            )
        },
        {
            "method": [
                "stage1_paper",
                "stage1_absorbing",
                "stage1_dac",
                "stage1_bc",
                "stage1_suite",
                "stage1_bc_absorbing",
            ],
            "seed": ["0", "1"],
        },
        {"scenario": "4", "n_agents": 2},
    ),
    "table2_extension": (
        {"fisher": "pipeline", "fisher_dagger6": "pipeline"},
        {"method": ["fisher"], "n_agents": ["3", "4"], "seed": ["0", "1", "2"]},
        {"scenario": "4"},
    ),
}


def test_every_sweep_file_is_checked():
    assert set(SWEEPS) == set(EXPECTED)


@pytest.mark.parametrize("name", SWEEPS)
def test_sweep_composes_with_its_stage_axes_and_own_sweep_dir(name):
    methods, axes, root = EXPECTED[name]
    cfg = _compose(name)
    assert _axes(cfg) == axes
    for k, v in root.items():
        assert cfg[k] == v, k
    sweep_dir = cfg.hydra.sweep.dir
    assert sweep_dir.startswith(f"multirun/{name.split('_seeds')[0]}/20")  # multirun/<name>/<time>
    subdir = OmegaConf.to_container(cfg.hydra.sweep)["subdir"]  # unresolved: it is resolved per job
    # unique, readable
    assert subdir.startswith("${hydra.job.num}_${hydra.runtime.choices.method}_")
    for key in axes:
        # every axis in the name, short (no override_dirname: budget overrides are long)
        assert (
            "${hydra.runtime.choices.method}" if key == "method" else f"${{{key}}}"
        ) in subdir, key
    for method, stage in methods.items():  # every value of the method axis composes with its stage
        c = _compose(name, f"method={method}")
        # its settings at the stage's own key
        assert c.stage == stage and stage in c, (name, method)
        check_root_keys(_job(c), STAGES)  # each root key a setting or a stage's (a typo composes)
    check_root_keys(_job(cfg), STAGES)
    if not methods:
        assert cfg.stage == "madac" and cfg.discriminator == "centralized"


@pytest.mark.parametrize("name", SWEEPS)
def test_sweep_runs_two_jobs_here_and_takes_the_cluster_launcher_whole(name):
    # every sweep: joblib, two one-thread jobs on the two cores
    launcher = _compose(name).hydra.launcher
    assert launcher._target_.endswith("JoblibLauncher") and launcher.n_jobs == 2
    slurm = _compose(
        name, "hydra/launcher=submitit_slurm", "hydra.launcher.cpus_per_task=2"
    ).hydra.launcher
    assert (
        slurm._target_.endswith("SlurmLauncher")
        and slurm.cpus_per_task == 2
        and "n_jobs" not in slurm
    )


def test_each_stage1_candidate_changes_one_thing_of_the_papers_recipe():
    def settings(method):
        c = _compose("stage1_recipe", f"method={method}")
        return {
            **OmegaConf.to_container(c.madac.algo),
            **OmegaConf.to_container(c.madac.experiment),
            "train_conditions": c.train_conditions,
            "expert_conditions": c.expert.conditions,
        }

    paper = settings("stage1_paper")
    table2 = _compose("table2", "method=fisher").madac  # the paper's recipe as Table 2 runs it
    fisher = {**OmegaConf.to_container(table2.algo), **OmegaConf.to_container(table2.experiment)}
    keys = (
        "use_spectral_norm",
        "gp_weight",
        "bc_weight",
        "utd",
        "alpha_init",
        "eval_interval",
        "patience",
    )
    assert {k: paper[k] for k in keys} == {k: fisher[k] for k in keys}
    masac = _compose("table2", "method=masac").masac.experiment
    assert paper["patience_after_frames"] == masac.patience_after_frames
    changes = {
        m: {k for k in paper if settings(m)[k] != paper[k]}
        for m in (
            "stage1_absorbing",
            "stage1_dac",
            "stage1_bc",
            "stage1_suite",
            "stage1_bc_absorbing",
        )
    }
    assert changes == {
        "stage1_absorbing": {"absorbing", "absorbing_scale"},
        "stage1_dac": {"use_spectral_norm", "gp_weight", "lr_discriminator"},
        "stage1_bc": {"bc_pretrain_updates", "bc_weight"},
        "stage1_suite": {"train_conditions", "expert_conditions"},
        # the one combination: BC anchoring with the absorbing fix
        "stage1_bc_absorbing": {"bc_pretrain_updates", "bc_weight", "absorbing", "absorbing_scale"},
    }


def test_methods_set_what_they_name():
    assert _compose("fig3", "method=maidac").discriminator == "decentralized"
    assert _compose("fig3", "method=madac").discriminator == "centralized"
    gail = _compose("fig3", "method=gail")
    assert gail.discriminator == gail.gail.algo.discriminator == "centralized"
    assert gail.gail.experiment.episodes == _compose("fig3").madac.experiment.episodes
    for r in ("cooperative", "mixed", "split"):
        assert _compose("table2", f"method=masac_{r}").reward == r
    dagger, dagger6 = (
        _compose("table2", "method=fisher_dagger").pipeline,
        _compose("table2_extension", "method=fisher_dagger6").pipeline,
    )
    # fisher_dagger6: 6 DAgger rounds
    assert (dagger.refine_rounds, dagger6.refine_rounds) == (2, 6)
    assert OmegaConf.to_container(dagger6.takeover) == OmegaConf.to_container(dagger.takeover)
    paper, bc = _compose("fig3").madac.algo, _compose("fig3_bc").madac.algo
    assert paper.bc_pretrain_updates == 0 and paper.bc_weight == 0  # the paper's MADAC: no BC
    # ours: method=madac_bc's stage 1
    augmented = _compose("table2", "method=fisher_augmented").madac.algo
    assert (
        (bc.bc_pretrain_updates, bc.bc_weight)
        == (augmented.bc_pretrain_updates, augmented.bc_weight)
        == (2000, 0.4)
    )
    paper_ex, bc_ex = _compose("fig3").madac.experiment, _compose("fig3_bc").madac.experiment
    assert bc_ex.episodes == paper_ex.episodes and bc_ex.utd == paper_ex.utd
    for m in ("maigdt", "maigdt_noact", "cql"):
        c = _compose("fig6", f"method={m}")
        assert list(c[c.stage].tasks) == ["2", "2ccw"], m  # the key of the stage the job runs
    noact, default = (
        _compose("fig6", "method=maigdt_noact").maigdt.algo,
        _compose("fig6").maigdt.algo,
    )
    assert (noact.action_dropout, noact.obs_norm) == (1.0, "dataset")
    assert _compose("fig6", "method=maigdt_noact").maigdt.experiment.updates == 3000
    assert (default.action_dropout, default.obs_norm) == (0.0, "scale")  # the stage default is kept
    # the sweep's FISHER is the paper's: spectral norm, no BC, stage 2 on the stage-1 dataset alone,
    # (z, s, a) tokens, one GDT per AUV; MADAC and MAIGDT trained until validation stops improving
    fisher = _compose("table2")
    st = fisher.pipeline
    assert fisher.stage == "pipeline"
    # inside the job
    assert OmegaConf.to_container(st)["work_dir"] == "${hydra:runtime.output_dir}/pipeline"
    m, g = fisher.madac.algo, fisher.maigdt.algo  # the steps' settings: their stages' own keys
    mx, gx = fisher.madac.experiment, fisher.maigdt.experiment
    assert m.use_spectral_norm and (m.bc_pretrain_updates, m.bc_weight) == (0, 0.0)
    assert mx.patience > 0 and gx.patience > 0 and mx.eval_interval > 0 and gx.eval_interval > 0
    assert not st.maigdt_with_experts and st.expert_dart.episodes == 0 and st.takeover.episodes == 0
    assert (
        list(fisher.dataset.rollout.noise_levels) == [0.0] and fisher.dataset.rollout.snapshots == 3
    )
    assert g.action_dropout == 0.0 and g.share_params is False and g.obs_norm == "dataset"
    assert (st.label, st.stage1_label, st.registry) == ("fisher", "madac", "results/table2")
    nosn = _compose("table2", "method=fisher_nosn")
    assert not nosn.madac.algo.use_spectral_norm
    assert (nosn.pipeline.label, nosn.pipeline.stage1_label) == ("fisher_nosn", "madac_nosn")
    assert OmegaConf.to_container(nosn.maigdt) == OmegaConf.to_container(fisher.maigdt)
    # fisher_dac: stage1_dac's MADAC (what the recipe sweep trains), fisher's stage 2 exactly
    dac_f, dac_1 = (
        _compose("table2", "method=fisher_dac"),
        _compose("stage1_recipe", "method=stage1_dac"),
    )
    for part in ("algo", "experiment"):
        assert OmegaConf.to_container(dac_f.madac[part]) == OmegaConf.to_container(
            dac_1.madac[part]
        ), part
    for key in ("dataset", "maigdt", "expert"):
        assert OmegaConf.to_container(dac_f[key]) == OmegaConf.to_container(fisher[key]), key
    assert (dac_f.pipeline.label, dac_f.pipeline.stage1_label) == ("fisher_dac", "stage1_dac")
    assert dac_f.pipeline.stage1_from is None and "madac" in dac_f.pipeline.methods
    # fisher_dac_kept: the same, its dataset drawn from the kept policy alone
    kept = _compose("table2", "method=fisher_dac_kept")
    assert kept.pipeline.label == "fisher_dac_kept" and kept.dataset.rollout.snapshots == 0
    diff = {
        k
        for k, v in OmegaConf.to_container(kept.dataset.rollout).items()
        if v != OmegaConf.to_container(dac_f.dataset.rollout)[k]
    }
    assert diff == {"snapshots"} and kept.dataset.rollout.episodes == 40
    for key in ("madac", "maigdt"):
        assert OmegaConf.to_container(kept[key]) == OmegaConf.to_container(dac_f[key]), key
    # fisher_noact: the same stage 1 and dataset (so a fisher job's steps are reused), MAIGDT on
    # (z, s) without action tokens, and only its own policy published
    noact_f = _compose("table2", "method=fisher_noact")
    for key in ("madac", "dataset", "expert"):
        assert OmegaConf.to_container(noact_f[key]) == OmegaConf.to_container(fisher[key]), key
    diff = {
        k
        for k, v in OmegaConf.to_container(noact_f.maigdt.algo).items()
        if v != OmegaConf.to_container(fisher.maigdt.algo)[k]
    }
    assert diff == {"action_dropout"} and noact_f.maigdt.algo.action_dropout == 1.0
    assert (noact_f.pipeline.label, list(noact_f.pipeline.methods)) == ("fisher_noact", ["maigdt"])
    # MASAC trains as FISHER's stage 1 does, on at least its frame cap
    masac = _compose("table2", "method=masac").masac.experiment
    assert (masac.utd, masac.eval_interval, masac.patience, masac.min_delta) == (
        mx.utd,
        mx.eval_interval,
        mx.patience,
        mx.min_delta,
    )
    assert masac.total_frames >= mx.total_frames
    assert _compose("table2_extension", "n_agents=3").pipeline.registry == "results/table2_n3"
    aug, dagger = (
        _compose("table2", "method=fisher_augmented"),
        _compose("table2", "method=fisher_dagger"),
    )
    assert aug.pipeline.takeover.episodes == 0  # method=fisher_augmented: no take-over refinement
    to = dagger.pipeline.takeover
    assert (to.episodes, to.noise_burst, to.noise_period) == (30, 150, 200)
    assert (to.action_label, dagger.pipeline.refine_updates, dagger.pipeline.refine_rounds) == (
        "clean",
        1000,
        2,
    )
    # augmented's, then refined
    assert OmegaConf.to_container(dagger.maigdt) == OmegaConf.to_container(aug.maigdt)


def test_budgets_are_cpu_sized_and_overridable():
    madac = _compose("fig4").madac
    assert madac.experiment.episodes == 100 and madac.experiment.utd == 0.25
    assert madac.dataset.episodes == 0 and madac.dataset.publish is False
    assert _compose("fig5").maigdt.experiment.updates == 5000  # the stage default
    cql = _compose("fig5", "method=cql").cql
    assert (
        cql.algo.hidden,
        cql.experiment.batch_size,
        cql.algo.num_random,
        cql.experiment.updates,
    ) == (128, 128, 4, 3000)
    assert _compose("fig4", "madac.experiment.episodes=3").madac.experiment.episodes == 3
    # the pipeline's steps take the same spelling: a sweep over FISHER overrides its MADAC as fig4's
    fisher = _compose(
        "table2",
        "madac.experiment.episodes=3",
        "maigdt.experiment.updates=7",
        "dataset.rollout.episodes=5",
        "evaluate.episodes=2",
    )
    assert (fisher.madac.experiment.episodes, fisher.maigdt.experiment.updates) == (3, 7)
    assert (fisher.dataset.rollout.episodes, fisher.evaluate.episodes) == (5, 2)
    assert _compose("fig3", "hydra.launcher.n_jobs=1").hydra.launcher.n_jobs == 1


# --------------------------------------------------------------------------- plot_training.py
def _load_script(name):
    spec = importlib.util.spec_from_file_location(name, EXP_DIR / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules[name] = mod
    spec.loader.exec_module(mod)
    return mod


def _fake_job(root: Path, name: str, config: dict, overrides: list[str], metrics: dict) -> Path:
    d = root / name
    (d / ".hydra").mkdir(parents=True)
    (d / ".hydra" / "config.yaml").write_text(yaml.safe_dump(config))
    (d / ".hydra" / "overrides.yaml").write_text(yaml.safe_dump(overrides))
    (d / "metrics.json").write_text(json.dumps(metrics))
    return d


def _stage1(seed, xs, ys, wall, legacy=False):
    """A MADAC job: its config as Hydra saves it (``stage`` names the stage, its settings under that
    name), or with ``legacy`` as jobs made before saved it (``stage`` holds the
    settings and ``name``)."""
    settings = {"algo": {"discriminator": "centralized"}}
    stage = (
        {"stage": {"name": "madac", **settings}}
        if legacy
        else {"stage": "madac", "madac": settings}
    )
    cfg = {
        **stage,
        "scenario": "1",
        "seed": seed,
        "n_agents": 2,
        "n_experts": 10,
        "reward": "mixed",
        "discriminator": None,
    }
    rows = [
        {"episodes": x, "frames": 100 * x, "normalised_return": y}
        for x, y in zip(xs, ys, strict=True)
    ]
    return (
        cfg,
        [f"seed={seed}", "method=madac"],
        {"wall_s": wall, "history": {"evaluations": rows, "episodes": []}},
    )


def test_plot_groups_seeds_and_computes_bands(tmp_path):
    pt = _load_script("plot_training")
    _fake_job(tmp_path, "0_method=madac,seed=0", *_stage1(0, [10, 20, 30], [0.2, 0.4, 0.6], 120.0))
    _fake_job(
        tmp_path,
        "1_method=madac,seed=1",
        *_stage1(1, [10, 20, 30], [0.4, 0.8, 1.0], 60.0, legacy=True),
    )
    jobs = pt.find_jobs([tmp_path])
    assert len(jobs) == 2
    pt.label_jobs(jobs)
    # only the seed differs (not the config's layout): one group
    assert {j.label for j in jobs} == {"madac"}
    series, dataset = pt.collect(jobs, 1, "episodes", "normalised_return", per_agent=False)
    assert list(series) == [("1", None)] and dataset == {}
    runs = series[("1", None)]["madac"]
    grid, mean, std = pt.band(runs)
    np.testing.assert_allclose(grid, [10, 20, 30])
    np.testing.assert_allclose(mean, [0.3, 0.6, 0.8])  # (0.2+0.4)/2, (0.4+0.8)/2, (0.6+1.0)/2
    np.testing.assert_allclose(std, [0.1, 0.2, 0.2])  # population std of two values: |a-b|/2
    m, s, n = pt.final_values(runs)
    assert (m, n) == (pytest.approx(0.8), 2) and s == pytest.approx(0.2)
    assert sorted(j.wall_s for j in jobs) == [60.0, 120.0]
    out = pt.plot(series, dataset, tmp_path / "fig.png", 1, "episodes", "normalised_return")
    assert out.stat().st_size > 0
    table = "\n".join(pt.final_table(series, dataset, 1))
    assert "0.800 ± 0.200" in table


def test_band_uses_the_common_range_and_interpolates():
    pt = _load_script("plot_training")
    runs = [
        (np.array([0.0, 10.0, 20.0]), np.array([0.0, 1.0, 2.0])),
        (np.array([5.0, 15.0]), np.array([1.0, 3.0])),
    ]
    grid, mean, std = pt.band(runs)
    np.testing.assert_allclose(grid, [10.0])  # the first run's points inside [5, 15]
    np.testing.assert_allclose(mean, [(1.0 + 2.0) / 2])  # run 2 interpolated at 10: 2.0
    np.testing.assert_allclose(std, [0.5])


def test_stage2_panels_per_auv_with_dataset_line_and_labels(tmp_path):
    pt = _load_script("plot_training")
    base = {"scenario": "1", "n_agents": 2, "n_experts": 10, "reward": "mixed"}
    ev = {
        "normalised_return": 0.5,
        "normalised_return_agent0": 0.4,
        "normalised_return_agent1": 0.6,
    }
    mg = {
        "wall_s": 10.0,
        "dataset": {
            "1": {
                "normalised_return": 0.3,
                "normalised_return_agent0": 0.2,
                "normalised_return_agent1": 0.4,
            }
        },
        "history": {"evaluations": [{"updates": 250, "1": ev}, {"updates": 500, "1": ev}]},
    }
    cq = {
        "wall_s": 5.0,
        "dataset": {"1": {"normalised_return": 0.3}},
        "history": {
            "evaluations": [
                {"updates": 250, "task": "1", **ev},
                {"updates": 500, "task": "1", **ev},
            ]
        },
    }
    _fake_job(
        tmp_path,
        "0",
        {**base, "seed": 0, "stage": "maigdt", "maigdt": {"tasks": None}},
        ["method=maigdt"],
        mg,
    )
    _fake_job(
        tmp_path,
        "1",
        {**base, "seed": 0, "stage": {"name": "cql", "tasks": None}},
        ["method=cql"],
        cq,
    )
    jobs = pt.find_jobs([tmp_path])
    pt.label_jobs(jobs)
    assert sorted(j.label for j in jobs) == ["cql", "maigdt"]
    series, dataset = pt.collect(jobs, 2, "updates", "normalised_return", per_agent=True)
    assert sorted(series) == [("1", 0), ("1", 1)]
    # per AUV, not CQL's mean
    assert dataset == {("1", 0): pytest.approx(0.2), ("1", 1): pytest.approx(0.4)}
    assert set(series[("1", 1)]) == {"maigdt", "cql"}
    np.testing.assert_allclose(series[("1", 1)]["cql"][0][1], [0.6, 0.6])


def test_labels_name_the_settings_that_differ(tmp_path):
    pt = _load_script("plot_training")
    for n in (1, 5):
        cfg, _, m = _stage1(0, [1, 2], [0.0, 1.0], 1.0)
        _fake_job(
            tmp_path,
            f"job{n}",
            {**cfg, "n_experts": n},
            [f"n_experts={n}", "seed=0", "madac.experiment.episodes=2"],
            m,
        )
    jobs = pt.find_jobs([tmp_path])
    pt.label_jobs(jobs)
    assert sorted(j.label for j in jobs) == ["madac n_experts=1", "madac n_experts=5"]


def test_unfinished_job_reads_its_csv_rows_and_the_discriminator_table(tmp_path):
    pt = _load_script("plot_training")
    cfg, _, _ = _stage1(0, [1], [0.0], 1.0)
    logits = {"stage1_paper": (-0.2, 0.4), "stage1_absorbing": (-0.2, -3.0)}  # (policy, absorbing)
    for name, (policy, absorbing) in logits.items():
        d = tmp_path / name
        (d / ".hydra").mkdir(parents=True)
        (d / ".hydra" / "config.yaml").write_text(yaml.safe_dump(cfg))
        (d / ".hydra" / "overrides.yaml").write_text(yaml.safe_dump([f"method={name}", "seed=0"]))
        scalars = d / "madac" / "scalars" / "eval"  # no metrics.json: the CSV logger's rows
        scalars.mkdir(parents=True)
        (scalars / "episodes.csv").write_text("800,8.0\n1600,16.0\n")
        (scalars / "disc_policy_logit.csv").write_text(f"800,-0.5\n1600,{policy}\n")
        (scalars / "disc_absorbing_logit.csv").write_text(f"800,0.0\n1600,{absorbing}\n")
    jobs = pt.find_jobs([tmp_path])
    pt.label_jobs(jobs)
    assert sorted(j.label for j in jobs) == ["madac (stage1_absorbing)", "madac (stage1_paper)"]
    series, _ = pt.collect(jobs, 1, "frames", "disc_policy_logit", per_agent=False)
    np.testing.assert_allclose(series[("1", None)]["madac (stage1_paper)"][0][0], [800, 1600])
    path, found = pt.plot_discriminator(jobs, "episodes", tmp_path / "d.png")
    assert path.stat().st_size > 0 and set(found) == {"disc_policy_logit", "disc_absorbing_logit"}
    table = "\n".join(pt.discriminator_table(found))
    paper = next(line for line in table.splitlines() if "stage1_paper" in line)
    fixed = next(line for line in table.splitlines() if "stage1_absorbing" in line)
    assert paper.endswith("1/1") and fixed.endswith("0/1")  # 0.4 > -0.2; -3.0 < -0.2


def test_selection_table_gives_each_rule_its_evaluation(tmp_path):
    pt = _load_script("plot_training")
    cfg, ov, metrics = _stage1(0, [10, 20, 30], [0.5, 0.9, 0.7], 1.0)
    rows = metrics["history"]["evaluations"]
    for r, danger in zip(rows, [0.0, 2.5, 0.0], strict=True):
        r["score"], r["danger_time"] = r["normalised_return"], danger
    metrics["stopped_by"] = "patience"
    _fake_job(tmp_path, "0_madac_seed0", cfg, ov, metrics)
    jobs = pt.find_jobs([tmp_path])
    pt.label_jobs(jobs)
    line = pt.selection_table(jobs, 1)[1].split()
    # best: 0.9 at 2,000 frames with 2.5 s of danger; safe: the best of the danger-free 0.5 and 0.7
    assert line[:3] == ["madac", "0", "3"]
    assert line[3:11] == ["0.900", "(2.5)", "2.0k", "fr", "0.700", "3.0k", "fr", "0.700"]
    assert line[-1] == "patience"


def test_evaluate_sweep_command_reads_the_job_config(tmp_path):
    es = _load_script("evaluate_sweep")
    job = tmp_path / "0_method=masac_split,seed=2"
    (job / ".hydra").mkdir(parents=True)
    (job / "checkpoint.pt").write_bytes(b"")
    (job / ".hydra" / "config.yaml").write_text(
        yaml.safe_dump(
            {
                "scenario": "4",
                "n_agents": 3,
                "seed": 2,
                "reward": "split",
                "paths": {"data": "./data"},
            }
        )
    )
    (job / ".hydra" / "overrides.yaml").write_text(
        yaml.safe_dump(["method=masac_split", "seed=2", "env.sensor_noise=0.1"])
    )
    (job / ".hydra" / "hydra.yaml").write_text(
        yaml.safe_dump({"hydra": {"runtime": {"cwd": str(tmp_path)}}})
    )
    # an evaluation run is not a job to evaluate
    (job / "evaluation" / ".hydra").mkdir(parents=True)
    (job / "evaluation" / ".hydra" / "config.yaml").write_text("{}")
    assert es.find_jobs(tmp_path) == [job]
    argv, cwd = es.evaluate_command(job, 10)
    assert cwd == tmp_path
    assert argv[1:4] == ["-m", "fisher_rl", "stage=evaluate"]
    # quoted: the name holds , and =
    assert f"evaluate.policy='{(job / 'checkpoint.pt').resolve()}'" in argv
    assert "evaluate.suite=test" in argv
    (job / "policy.pt").write_bytes(b"")  # the policy the run kept, when it has one
    argv2, _ = es.evaluate_command(
        job, None, suite="validation", registry=tmp_path / "results" / "x"
    )
    assert (
        f"evaluate.policy='{(job / 'policy.pt').resolve()}'" in argv2
        and "evaluate.suite=validation" in argv2
    )
    assert f"evaluate.registry='{(tmp_path / 'results' / 'x').resolve()}'" in argv2
    assert not any(a.startswith("evaluate.episodes") for a in argv2)
    # the settings' key is the stage's name
    assert not any(a.startswith("stage.") for a in argv + argv2)
    for o in (
        "scenario='4'",
        "n_agents=3",
        "seed=2",
        "reward=split",
        "env.sensor_noise=0.1",
        "evaluate.episodes=10",
        f"hydra.run.dir='{(job / 'evaluation').resolve()}'",
    ):
        assert o in argv
    parsed = OverridesParser.create().parse_overrides([a for a in argv[3:]])
    assert not any(o.is_sweep_override() for o in parsed)
    # the safe rule's policy, in its own directory
    safe, _ = es.evaluate_command(job, None, rule="safe")
    assert f"evaluate.policy='{(job / 'safe_policy.pt').resolve()}'" in safe
    assert f"hydra.run.dir='{(job / 'evaluation_safe').resolve()}'" in safe
    # a recipe of ours trained by the paper's stage: its own name, and the safe rule's after it
    assert not any(a.startswith("evaluate.label") for a in argv + safe)
    named, _ = es.evaluate_command(job, None, label="stage1_dac")
    named_safe, _ = es.evaluate_command(job, None, rule="safe", label="stage1_dac")
    assert "evaluate.label=stage1_dac" in named and "evaluate.label=stage1_dac_safe" in named_safe


# --------------------------------------------------------------------------- diagnose_maigdt.py
def test_diagnose_maigdt_rows_and_their_invariants(tmp_path):
    import torch

    from fisher_rl.algos.maigdt import MAIGDTConfig, MAIGDTModel

    from .helpers import short_expert_file

    _, path, _, _ = short_expert_file(tmp_path)
    mod = _load_script("diagnose_maigdt")
    low, high = torch.tensor([0.0, -1.0]), torch.tensor([2.4, 1.0])
    tiny = {"context": 4, "embed": 16, "n_layers": 1, "phi_embed": 16, "z_dim": 4, "dropout": 0.0}

    def rows(**kw):
        torch.manual_seed(0)
        model = MAIGDTModel(MAIGDTConfig(**tiny, **kw), 12, 2, low, high).eval()
        torch.manual_seed(1)  # the same slices for every model
        lines = mod.diagnose(model, str(path), 2, 12, 16)
        return {ln[:36].strip(): [float(x) for x in ln[36:].split()] for ln in lines[2:]}

    plain, blind = rows(), rows(action_dropout=1.0)
    assert list(plain) == [
        "as recorded",
        "z from another slice",
        "actions from another slice",
        "copy previous action",
        "mean action",
    ]
    for r in plain.values():  # all = the mean of surge and yaw (equal counts)
        assert r[0] == pytest.approx((r[1] + r[2]) / 2, abs=2e-4)
    # a model that never sees action tokens is blind to whose actions they are ...
    assert blind["actions from another slice"] == blind["as recorded"]
    # ... the references do not depend on the model
    assert blind["copy previous action"] == plain["copy previous action"]
    assert blind["mean action"] == plain["mean action"]


def test_diagnose_maigdt_sampling_floor_per_source(tmp_path):
    """Recorded actions against tanh(loc) of the policy that drew them: 0.1 off in every
    normalised unit for one source, exact for the other, so 0.01, 0 and their step-weighted mean."""
    import torch

    from fisher_rl.algos.maigdt import MAIGDTConfig, MAIGDTModel
    from fisher_rl.data import write_dataset

    from .helpers import short_expert_file

    _, path, td, meta = short_expert_file(tmp_path)
    mod = _load_script("diagnose_maigdt")
    low, high = torch.tensor([0.0, -1.0]), torch.tensor([2.4, 1.0])
    model = MAIGDTModel(
        MAIGDTConfig(context=4, embed=16, n_layers=1, phi_embed=16, z_dim=4), 12, 2, low, high
    )
    assert mod._sampling_floor(str(path), model) == []  # an expert file records no loc
    episode = td.get("episode")
    first = episode == episode[0]
    unit = 2 * (td.get(("agents", "action")) - low) / (high - low) - 1
    shifted = (unit - 0.1 * first[:, None, None]).clamp(-0.999, 0.999)
    td.set(("agents", "loc"), torch.atanh(shifted))
    ids = [int(e) for e in torch.unique_consecutive(episode)]
    eps = [{"episode": e, "checkpoint": f"/x/{'a' if e == ids[0] else 'b'}.pt"} for e in ids]
    sampled = write_dataset(tmp_path / "sampled.mcap", td, {**meta, "episodes": eps})
    rows = {
        ln[:36].strip(): [float(x) for x in ln[36:].split()]
        for ln in mod._sampling_floor(str(sampled), model)
    }
    n_a, n = int(first.sum()), len(episode)
    assert rows[f"of a.pt ({n_a} st.)"] == pytest.approx([0.01] * 3, abs=2e-4)
    assert rows[f"of b.pt ({n - n_a} st.)"] == pytest.approx([0.0] * 3, abs=2e-4)
    assert rows["the policy's own mean"] == pytest.approx([0.01 * n_a / n] * 3, abs=2e-4)
