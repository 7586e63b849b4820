"""``stage=pipeline`` (the default job): FISHER end to end for one scenario and N.

experts -> MADAC -> offline dataset -> MAIGDT -> evaluation (experts, MADAC, MAIGDT) -> report.
Optionally (``pipeline.expert_dart.episodes > 0``, our addition) a step between the dataset and
MAIGDT rolls out the sim2sim expert under AR(1) action noise and records its noise-free actions
(DART, :mod:`~fisher_rl.stages.dataset`) or its recoveries between noise bursts; MAIGDT then also
trains on those corrections.  With ``pipeline.takeover.episodes > 0`` (our addition, DAgger-style)
the trained MAIGDT then drives the expert's rollouts in bursts, the expert takes over in between,
and MAIGDT continues training on those take-overs for ``pipeline.refine_updates`` updates.

Each step reads the settings of its own stage, at the root key where that stage reads them when it
runs alone: ``expert``, ``madac``, ``dataset.rollout``, ``maigdt`` and ``evaluate``; the pipeline's
own are ``pipeline`` (:class:`PipelineConfig`). A method file (``experiments/method/``) is written
once and serves both.

The run is a list of declared :class:`Step` s: each has a typed config (its stage's dataclass),
named inputs (the :class:`Artefact` s of the steps it reads) and a ``make(out_dir, resume)``
that writes its artefact into the directory it is given. One :class:`StepRunner` runs them
all, the expert demonstrations included: it keys each step by a hash of its config, its
inputs' keys and the world (:func:`world_of`: scenario geometry, N, env, dynamics, seeds), gives
it ``<work_dir>/<step>-<key>/``, reuses a complete one (its ``done.json``), continues a killed
training step from its ``checkpoint.pt`` and shows the progress. A re-run with the same config
reuses complete steps; changing one setting re-runs only the steps at and after it. The report
goes to the job's own directory and into the work directory.
"""

from __future__ import annotations

import hashlib
import json
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, is_dataclass, replace
from pathlib import Path
from typing import Any

from omegaconf import DictConfig, OmegaConf

from ..algos.registry import read_checkpoint
from ..choices import Sampling
from ..data import dataset_info
from ..envs.scenarios import build_scenario
from ..eval.report import build_report
from ..eval.results import file_sha256, publish
from ..eval.validation import POLICY_FILE, SAFE_POLICY
from ..utils.io import atomic_copy, atomic_write_text, json_safe
from .common import EXPERTS, run_dir, scenario_of
from .dataset import OfflineDatasetConfig, training_snapshots, write_offline_dataset
from .evaluate import EvaluateStageConfig, run_evaluate
from .expert import ensure_expert_dataset, expert_dataset_path, expert_world
from .learners import MADACStageConfig, train_madac
from .maigdt import MAIGDTStageConfig, train_maigdt
from .registry import register_stage

__all__ = [
    "PipelineConfig",
    "run_pipeline",
    "step_key",
    "world_of",
    "Step",
    "Artefact",
    "StepRunner",
]

PIPELINE_VERSION = 3  # bump when a step's outputs change meaning: old artefacts are not reused


@dataclass
class PipelineConfig:
    """``pipeline.*``: where artefacts are kept, what is evaluated and published, and the optional
    steps (our additions). The steps' own settings are their stages': ``madac``, ``maigdt``..."""

    work_dir: str | None = None  # default: <paths.data>/pipeline
    # evaluated: experts, madac, maigdt, and madac_safe / maigdt_safe (the safe rule's policies)
    methods: list[str] = field(default_factory=lambda: ["experts", "madac", "maigdt"])
    label: str = "fisher"  # the final (MAIGDT) policy's method name in evaluations and the registry
    stage1_label: str = "madac"  # the stage-1 (MADAC) policy's method name there
    # a finished stage-1 run (a stage=madac job's directory): stage 2 rolls out its kept policy
    # and its training snapshots instead of training MADAC here, so that FISHER can be built on a
    # stage-1 recipe chosen on validation without training it twice (madac.* is then not read)
    stage1_from: str | None = None
    # results/<experiment>: publish the evaluations there (eval/results.py)
    registry: str | None = None
    # train MAIGDT on the expert demonstrations as well as on the stage-1 dataset (our addition:
    # the paper's stage 2 reads the stage-1 rollouts only)
    maigdt_with_experts: bool = False
    # DART rollouts of the expert for MAIGDT (our addition; episodes 0: off): the expert's
    # clean actions in the states of its noisy rollouts, i.e. how it recovers from the deviations
    # that compound in closed loop (scenario 4's gap leaves 2 m between the centre line and d_safe)
    expert_dart: OfflineDatasetConfig = field(
        default_factory=lambda: OfflineDatasetConfig(
            episodes=0,
            snapshots=0,
            noise_levels=[0.3, 0.5, 0.7],
            noise_correlation=0.95,
            action_label="clean",
            publish=False,
        )
    )
    # DAgger-style refinement (our addition; episodes 0: off): the trained MAIGDT drives the
    # expert's rollouts in bursts (noise_burst of every noise_period steps) and the expert takes
    # over in between; MAIGDT then trains refine_updates more updates on its data plus these
    # take-overs: the expert's corrections from the states MAIGDT's own closed loop reaches,
    # which no demonstration shows
    takeover: OfflineDatasetConfig = field(
        default_factory=lambda: OfflineDatasetConfig(
            episodes=0,
            snapshots=0,
            noise_levels=[0.0],
            noise_burst=50,
            noise_period=100,
            publish=False,
        )
    )
    refine_updates: int = 1000
    # DAgger's iterations: each round's take-overs are driven by the previous round's MAIGDT
    refine_rounds: int = 1
    # MAIGDTConfig.sampling in the refinement rounds (None: as the first round): with the default
    # (episodes drawn uniformly) 30 long take-over episodes are a few % of the draws beside the
    # ~20 runs that every burst episode splits into
    refine_sampling: Sampling | None = None


#: what the pipeline can evaluate: the experts, MADAC's and MAIGDT's kept policies, and the two
#: learners' policies kept by the safe selection rule (``safe_policy.pt``), published as
#: ``<label>_safe`` beside them
_METHODS = ("experts", "madac", "maigdt", "madac_safe", "maigdt_safe")


def world_of(cfg: DictConfig) -> dict:
    """What every step's artefact depends on besides its own config: the world the expert
    demonstrations are recorded in (:func:`~fisher_rl.stages.expert.expert_world`: scenario
    geometry, N, env, dynamics, reward, expert seed) and the training run's
    seed, envs and conditions."""
    world = {
        "version": PIPELINE_VERSION,
        **expert_world(cfg),
        "reward": str(cfg.reward),
        "seed": int(cfg.seed),
        "num_envs": int(cfg.num_envs),
    }
    if str(cfg.get("train_conditions", "nominal")) != "nominal":
        # recorded when set: older keys stay valid
        world["train_conditions"] = str(cfg.train_conditions)
    return world


def step_key(name: str, settings, inputs: dict[str, str] | None = None, *, world: dict) -> str:
    """12 hex digits of the SHA-256 of a step's name, settings, inputs' keys (by name) and world."""
    blob = json.dumps(
        json_safe({"step": name, "settings": settings, "inputs": inputs or {}, "world": world}),
        sort_keys=True,
        default=str,
    )
    return hashlib.sha256(blob.encode()).hexdigest()[:12]


def with_step(cfg: DictConfig, name: str, settings) -> DictConfig:
    """The job config in which a step's stage runs: ``cfg`` with ``settings`` (the step's typed
    config, its inputs bound) at the stage's key ``name``. The one place where a step's config
    meets the job's."""
    c = cfg.copy()
    OmegaConf.set_struct(c, False)
    c[name] = OmegaConf.structured(settings)
    return c


@dataclass(frozen=True)
class Artefact:
    """What a step made: its name, its key, and the file downstream steps read."""

    step: str
    key: str
    path: Path


@dataclass
class Step:
    """One declared step of the pipeline.

    ``config``: its typed settings (what its key hashes; input paths left out: their keys count
    instead); ``inputs``: the upstream artefacts it reads, by name; ``make(out_dir, resume)``
    writes ``artefact`` into ``out_dir`` (``resume``: the checkpoint a killed attempt left, for a
    training step); ``shared``: the artefact lives in a directory shared by other runs (the expert
    file in ``paths.data``, named by its world key), instead of the work dir."""

    name: str
    config: Any
    make: Callable[[Path, str | None], Any]
    artefact: str
    inputs: dict[str, Artefact] = field(default_factory=dict)
    trains: bool = False
    what: str = ""
    shared: Path | None = None

    def settings(self) -> Any:
        c = self.config
        return (
            asdict(c)
            if is_dataclass(c)
            else OmegaConf.to_container(c, resolve=True)
            if isinstance(c, DictConfig)
            else c
        )


class StepRunner:
    """Runs declared steps: keying, reuse, resume and progress for every one of them."""

    def __init__(self, work: Path, world: dict, n_steps: int):
        self.work, self.world, self.n, self.i, self.t0 = (
            work,
            world,
            n_steps,
            0,
            time.perf_counter(),
        )

    def key(self, step: Step) -> str:
        return step_key(
            step.name, step.settings(), {k: a.key for k, a in step.inputs.items()}, world=self.world
        )

    def run(self, step: Step) -> Artefact:
        key = self.key(step)
        out = step.shared if step.shared is not None else self.work / f"{step.name}-{key}"
        artefact = out / step.artefact
        self.i += 1
        print(
            f"\n[pipeline {self.i}/{self.n} | {time.perf_counter() - self.t0:6.0f} s] {step.name}: "
            f"{step.what} -> {artefact}",
            flush=True,
        )
        if step.shared is not None:
            # a shared file is complete once it exists (written under a temp name)
            step.make(artefact, None)
            return Artefact(step.name, key, artefact)
        if (out / "done.json").is_file():
            print("  reused (complete)")
            return Artefact(step.name, key, artefact)
        resume = (
            out / "checkpoint.pt" if step.trains and (out / "checkpoint.pt").is_file() else None
        )
        if resume is not None:
            print(f"  continuing from {resume}")
        out.mkdir(parents=True, exist_ok=True)
        made = step.make(out, None if resume is None else str(resume))
        info = {
            "key": key,
            "step": step.name,
            "inputs": {k: str(a.path) for k, a in step.inputs.items()},
        }
        if isinstance(made, dict):
            info.update(
                {k: made[k] for k in ("episodes", "frames", "updates", "wall_s") if k in made}
            )
        atomic_write_text(out / "done.json", json.dumps(json_safe(info), indent=2))
        return Artefact(step.name, key, artefact)


def _check(st) -> None:
    unknown = sorted(set(st.methods) - set(_METHODS))
    if unknown:
        raise ValueError(
            f"pipeline.methods: unknown method(s) {unknown}; expected some of {list(_METHODS)}"
        )
    if st.expert_dart.episodes < 0:
        raise ValueError(
            "pipeline.expert_dart.episodes must be >= 0 (0: no DART step), got "
            f"{st.expert_dart.episodes}"
        )
    if st.takeover.episodes < 0 or st.refine_updates < 1 or st.refine_rounds < 1:
        raise ValueError(
            "pipeline.takeover.episodes must be >= 0 (0: no refinement), pipeline.refine_updates "
            f"and pipeline.refine_rounds >= 1; got {st.takeover.episodes}, {st.refine_updates} "
            f"and {st.refine_rounds}"
        )


def stage1_run(cfg: DictConfig, run: Path) -> Artefact:
    """The stage-1 artefact of a finished ``stage=madac`` run (``pipeline.stage1_from``): its kept
    ``policy.pt``, keyed by the file's SHA-256, after checking that it was trained in this job's
    world (scenario, N, reward, seed)."""
    run = Path(run).expanduser().resolve()
    policy = run / POLICY_FILE
    if not policy.is_file():
        raise FileNotFoundError(
            f"pipeline.stage1_from: {run} holds no {POLICY_FILE} (not a finished stage=madac run)"
        )
    extra = dict(read_checkpoint(policy, mmap=True)["extra"])
    if extra.get("algo") != "madac":
        raise ValueError(
            f"pipeline.stage1_from: {policy} is a {extra.get('algo')!r} policy, not a MADAC one"
        )
    want = {
        "scenario": build_scenario(scenario_of(cfg), cfg.n_agents, float(cfg.env.dt)).name,
        "n_agents": int(cfg.n_agents),
        "reward": str(cfg.reward),
        "seed": int(cfg.seed),
    }
    have = {k: extra.get(k) for k in want}
    wrong = [f"{k}={have[k]!r} (this job: {v!r})" for k, v in want.items() if have[k] != v]
    if wrong:
        raise ValueError(f"pipeline.stage1_from: {policy} was trained with " + ", ".join(wrong))
    return Artefact("madac", f"run-{file_sha256(policy)[:12]}", policy)


def _rollouts(
    cfg: DictConfig,
    ds: OfflineDatasetConfig,
    source,
    expert_meta: dict,
    *,
    extra=(),
    driver=None,
    step: str = "dataset",
) -> Callable[[Path, str | None], Path]:
    """``make`` of a dataset step: rollouts of ``source`` (a policy file or the experts)."""
    ds = replace(ds, publish=False)

    def make(out: Path, _resume) -> Path:
        name = "offline_dataset.mcap" if step == "dataset" else f"{step}.mcap"
        return write_offline_dataset(
            cfg,
            source,
            ds,
            expert_meta,
            out=out / name,
            overwrite=True,
            extra_checkpoints=list(extra() if callable(extra) else extra),
            driver=driver,
            step=step,
        )

    return make


@register_stage("pipeline", PipelineConfig)
def run_pipeline(cfg: DictConfig, out_dir: Path | None = None) -> Path:
    st: PipelineConfig = OmegaConf.to_object(cfg.pipeline)
    _check(st)
    madac_cfg: MADACStageConfig = OmegaConf.to_object(cfg.madac)
    # the dataset is its own step
    madac_cfg = replace(madac_cfg, dataset=replace(madac_cfg.dataset, episodes=0))
    ds_cfg: OfflineDatasetConfig = OmegaConf.to_object(cfg.dataset.rollout)
    mg_cfg: MAIGDTStageConfig = OmegaConf.to_object(cfg.maigdt)
    ev_base: EvaluateStageConfig = OmegaConf.to_object(cfg.evaluate)
    job_dir = run_dir(out_dir)
    work = (Path(st.work_dir) if st.work_dir else Path(cfg.paths.data) / "pipeline").resolve()
    dart = st.expert_dart.episodes > 0
    rounds = st.refine_rounds if st.takeover.episodes > 0 else 0
    n_steps = 4 + dart + 2 * rounds + len(st.methods) + 1
    runner = StepRunner(work, world_of(cfg), n_steps)
    summary: dict = {"steps": {}}

    # 1. the sim2sim expert demonstrations: one file per world, shared by every run in paths.data
    expert_file = expert_dataset_path(cfg)
    experts = runner.run(
        Step(
            "experts",
            {"n_experts": int(cfg.n_experts)},
            lambda path, _: ensure_expert_dataset(cfg, cfg.n_experts),
            artefact=expert_file.name,
            what=f"{cfg.n_experts} sim2sim demonstrations",
            shared=expert_file.parent,
        )
    )
    expert_meta = dataset_info(experts.path).metadata
    summary["steps"]["experts"] = str(experts.path)

    # 2. MADAC on the demonstrations
    def make_madac(out: Path, resume):
        bound = replace(madac_cfg, expert_path=str(experts.path), resume=resume)
        return train_madac(with_step(cfg, "madac", bound), out)

    madac_patience = madac_cfg.experiment.patience
    if st.stage1_from:
        madac = stage1_run(cfg, Path(st.stage1_from))
        runner.i += 1
        print(f"\n[pipeline {runner.i}/{n_steps}] madac: the finished run {madac.path}", flush=True)
    else:
        madac = runner.run(
            Step(
                "madac",
                madac_cfg,
                make_madac,
                POLICY_FILE,
                {"experts": experts},
                trains=True,
                what=f"until {madac_cfg.experiment.episodes} episodes / "
                f"{madac_cfg.experiment.total_frames} frames"
                f"{f' or patience {madac_patience}' if madac_patience else ''}",
            )
        )
    summary["steps"]["madac"] = str(madac.path)

    # 3. the offline dataset: rollouts of MADAC's kept policy and of its training snapshots
    dataset = runner.run(
        Step(
            "dataset",
            ds_cfg,
            _rollouts(
                cfg,
                ds_cfg,
                madac.path,
                expert_meta,
                extra=lambda: training_snapshots(madac.path.parent, ds_cfg.snapshots),
            ),
            "offline_dataset.mcap",
            {"policy": madac},
            what=f"{ds_cfg.episodes} rollouts at noise {list(ds_cfg.noise_levels)}",
        )
    )
    summary["steps"]["dataset"] = str(dataset.path)
    mg_data = {"dataset": dataset, **({"expert_data": experts} if st.maigdt_with_experts else {})}

    # 3b. DART rollouts of the expert (our addition; optional)
    if dart:
        e = st.expert_dart
        bursts = (
            f" in bursts of {e.noise_burst} of every {e.noise_period} steps"
            if e.noise_burst
            else ""
        )
        mg_data["expert_dart"] = runner.run(
            Step(
                "expert_dart",
                e,
                _rollouts(cfg, e, EXPERTS, expert_meta, step="expert_dart"),
                "expert_dart.mcap",
                {"experts": experts},
                what=f"{e.episodes} expert rollouts at noise {list(e.noise_levels)}{bursts}, "
                f"{e.action_label} labels",
            )
        )
        summary["steps"]["expert_dart"] = str(mg_data["expert_dart"].path)

    # 4. MAIGDT on the dataset (and, as our additions, the experts' data)
    if mg_cfg.rank_keep < 1:  # rank the episodes with this pipeline's own discriminator
        mg_data["rank_by"] = Artefact("madac", madac.key, madac.path.parent / "checkpoint.pt")

    def make_maigdt(cfg_: MAIGDTStageConfig, data: dict[str, Artefact], updates: int | None = None):
        def make(out: Path, resume):
            ex = cfg_.experiment if updates is None else replace(cfg_.experiment, updates=updates)
            bound = replace(
                cfg_,
                experiment=ex,
                tasks=None,
                resume=resume,
                dataset_paths=[str(a.path) for k, a in data.items() if k != "rank_by"],
                expert_paths=[str(experts.path)],
                rank_by=str(data["rank_by"].path) if "rank_by" in data else None,
            )
            return train_maigdt(with_step(cfg, "maigdt", bound), out)

        return make

    maigdt = runner.run(
        Step(
            "maigdt",
            mg_cfg,
            make_maigdt(mg_cfg, mg_data),
            "checkpoint.pt",
            {**mg_data, "experts": experts},
            trains=True,
            what=f"until {mg_cfg.experiment.updates} updates"
            f"{f' or patience {mg_cfg.experiment.patience}' if mg_cfg.experiment.patience else ''} "
            f"on {len([k for k in mg_data if k != 'rank_by'])} file(s)",
        )
    )
    summary["steps"]["maigdt"] = str(maigdt.path)

    # 4b. DAgger-style refinement rounds (our addition): the expert's take-overs from the states the
    # latest MAIGDT drives it to, then that MAIGDT continued on its data
    # and every round's take-overs
    takeovers: dict[str, Artefact] = {}
    for r in range(rounds):
        t = st.takeover
        takeovers[f"takeover{r}"] = runner.run(
            Step(
                "takeover",
                t,
                _rollouts(
                    cfg,
                    t,
                    EXPERTS,
                    expert_meta,
                    driver=str(maigdt.path.parent / POLICY_FILE),
                    step="takeover",
                ),
                "takeover.mcap",
                {"experts": experts, "driver": maigdt},
                what=f"{t.episodes} expert rollouts, MAIGDT driving {t.noise_burst} of every "
                f"{t.noise_period} steps (noise {list(t.noise_levels)}), "
                f"{t.action_label} labels",
            )
        )
        rf_cfg = (
            mg_cfg
            if st.refine_sampling is None
            else replace(mg_cfg, algo=replace(mg_cfg.algo, sampling=st.refine_sampling))
        )
        updates = int(mg_cfg.experiment.updates) + (r + 1) * int(st.refine_updates)
        data = {**mg_data, **takeovers}
        previous = maigdt

        def make_refine(
            out: Path, resume, _make=make_maigdt(rf_cfg, data, updates), _from=previous
        ):
            # continued from the previous round's checkpoint
            return _make(out, resume or str(_from.path))

        maigdt = runner.run(
            Step(
                "maigdt_refine",
                {"maigdt": asdict(rf_cfg), "updates": updates},
                make_refine,
                "checkpoint.pt",
                {**data, "from": previous},
                trains=True,
                what=f"round {r + 1}: {st.refine_updates} more updates with {len(takeovers)} "
                f"take-over file(s)",
            )
        )
        summary["steps"].setdefault("takeover", []).append(str(takeovers[f"takeover{r}"].path))
        summary["steps"].setdefault("maigdt_refine", []).append(str(maigdt.path))

    # 5. evaluations (on the test suite: no step above read it)
    policies = {
        "experts": None,
        "madac": madac,
        "maigdt": Artefact(maigdt.step, maigdt.key, maigdt.path.parent / POLICY_FILE),
        "madac_safe": Artefact(madac.step, madac.key, madac.path.parent / SAFE_POLICY),
        "maigdt_safe": Artefact(maigdt.step, maigdt.key, maigdt.path.parent / SAFE_POLICY),
    }
    labels = {
        "experts": "experts",
        "madac": st.stage1_label,
        "maigdt": st.label,
        "madac_safe": f"{st.stage1_label}_safe",
        "maigdt_safe": f"{st.label}_safe",
    }
    eval_files = []
    for method in st.methods:
        # registry and replace_policy are about publishing, not the evaluation: not in its key
        ev_cfg = replace(
            ev_base,
            label=ev_base.label or labels[method],
            registry=None,
            replace_policy=False,
            policy="experts" if policies[method] is None else "",
        )
        pol = policies[method]

        def make_eval(out: Path, _resume, _cfg=ev_cfg, _pol=pol):
            bound = _cfg if _pol is None else replace(_cfg, policy=str(_pol.path))
            return run_evaluate(with_step(cfg, "evaluate", bound), out)

        ev = runner.run(
            Step(
                f"evaluate-{method}",
                ev_cfg,
                make_eval,
                "evaluation.json",
                {"policy": pol or experts},
                what=f"{ev_cfg.episodes or 'the suite'}'s episodes of {ev_cfg.suite}",
            )
        )
        if st.registry:  # published from the step's evaluation (also when the step was reused)
            report = json.loads(ev.path.read_text())
            entry = publish(
                st.registry,
                {k: v for k, v in report.items() if k not in ("dataset", "config")},
                None if pol is None else pol.path,
                replace_policy=ev_base.replace_policy,
            )
            print(f"  registry entry: {entry}")
        eval_files.append(ev.path)
    summary["steps"]["evaluate"] = [str(f.parent) for f in eval_files]

    # 6. report, from this run's own evaluation files
    runner.i += 1
    print(
        f"\n[pipeline {runner.i}/{n_steps} | {time.perf_counter() - runner.t0:6.0f} s] report: "
        "Table 2 layout, trajectories, training curves",
        flush=True,
    )
    report = build_report(eval_files, job_dir / "report")
    for made in sorted(report.parent.iterdir()):  # the same files, built once
        if made.is_file():
            atomic_copy(made, work / "report" / made.name)
    summary["report"] = str(report)
    text = json.dumps(json_safe(summary), indent=2)
    atomic_write_text(job_dir / "pipeline.json", text)
    # the latest run over this work dir (stage=report reads it)
    atomic_write_text(work / "pipeline.json", text)
    print(
        f"\nreport: {report}  (also {work / 'report' / 'report.md'})  in "
        f"{time.perf_counter() - runner.t0:.0f} s"
    )
    return report
