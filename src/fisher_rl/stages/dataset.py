"""``stage=dataset``: the offline dataset for stage 2, rolled out from a stage-1 checkpoint.

The dataset must mix expert-level and sub-optimal episodes (the paper's Fig. 5 dataset mean sits
well below the expert), so the policy of the checkpoint is rolled out at several action-noise levels
in one batch: each env gets its own level ``sigma`` and acts ``clip(a_det + sigma * h * e_t)`` with
``a_det`` the deterministic action, ``h`` the half-width of the action box and ``e_t`` unit Gaussian
noise, white by default or AR(1) in time (``noise_correlation`` rho:
``e_t = rho e_{t-1} + sqrt(1 - rho^2) eps_t``, the same marginal N(0, 1)).  White noise at 10 Hz is
mostly filtered out by the vehicle's dynamics: it corrupts the action labels while the state
trajectory barely departs from the noise-free one.  Correlated noise makes the sub-optimal episodes
visibly sub-optimal in their states, which is what a future-state conditioned model (MAIGDT's z) can
tell apart.  ``dataset.checkpoints`` may add earlier checkpoints (each rolled out the same way), so
snapshots along training also contribute.  ``dataset.checkpoint=experts`` rolls out the sim2sim
expert (APF planner + point-reaching policy) the same way.

``action_label=clean`` records the noise-free action of the policy at each visited state
instead of the executed, noisy one: DART (Laskey et al. 2017).  The states are those of the
perturbed rollout, the labels say how the policy would have corrected them, which is what
behaviour cloning (MAIGDT) needs against compounding errors.  Such transitions are not
dynamics-consistent (``s'`` follows the noisy action), so they are for imitation only, not for
CQL; the metadata says ``action_label``.

Writes one MCAP dataset (TED layout, as the expert files) with metadata: the source
checkpoints and algorithm, each episode's noise level and expert-normalised return, the
normalisation constants copied from the expert file, and the scenario.  ``stage=madac`` calls
:func:`write_offline_dataset` at its end.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

import torch
from omegaconf import DictConfig, OmegaConf
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torchrl.envs.utils import ExplorationType, set_exploration_type

from ..algos.common import ACTION_KEY, PERTURBED_KEY, episode_start_mask
from ..algos.registry import read_checkpoint
from ..budget import Budget, new_part_id
from ..choices import ActionLabel, Compression
from ..data import dataset_info, write_dataset
from ..eval.rollout import indicators_of_rollout, rollout_episodes, rollout_to_transitions
from ..eval.tables import format_table, summarize
from ..experts.normalisation import ReturnNormaliser
from ..utils.io import json_safe
from ..utils.locks import file_lock
from .common import (
    EXPERTS,
    config_dict,
    env_for_training,
    policy_for,
    scenario_metadata,
    training_stage,
)
from .expert import ensure_expert_dataset
from .registry import register_stage

__all__ = [
    "OfflineDatasetConfig",
    "DatasetStageConfig",
    "NoisyPolicy",
    "write_offline_dataset",
    "offline_dataset_path",
    "training_snapshots",
    "run_dataset",
    "ACTION_LABELS",
    "CLEAN_ACTION_KEY",
    "PERTURBED_KEY",
]

ACTION_LABELS = ActionLabel.values()
#: where :class:`NoisyPolicy` keeps the noise-free action beside the executed one
CLEAN_ACTION_KEY = ("agents", "clean_action")


@dataclass
class OfflineDatasetConfig:
    """How many rollouts at which noise levels; where they go."""

    episodes: int = 40  # in all, split evenly over the policies rolled out; 0: none (stage=madac)
    # earlier policy snapshots (evenly spaced over training) beside the final one
    snapshots: int = 3
    # x half action range
    noise_levels: list[float] = field(default_factory=lambda: [0.0, 0.2, 0.5, 1.0])
    # roll out the policy's own stochastic actions (SAC's squashed Gaussian) rather than its mean;
    # the noise levels add on top. Without it, noise-free rollouts from the scenario's fixed start
    # repeat one episode per policy
    sample_policy: bool = False
    # AR(1) coefficient of the noise from step to step (0: white); e.g. 0.95 ~ 2 s at dt 0.1 s
    noise_correlation: float = 0.0
    # executed: the noisy action the env ran; clean: the policy's noise-free
    # action at that state (DART)
    action_label: ActionLabel = ActionLabel.executed
    # bursts (our addition): noise only in `noise_burst` steps of every `noise_period` (at a random
    # phase per env), recorded per step under "perturbed"; the steps between them show how the
    # policy recovers, with executed = clean actions. 0: noise at every step
    noise_burst: int = 0
    noise_period: int = 0
    # the sim2sim expert re-plans from where an AUV is once it is this far (m) from its APF particle
    # (None: never; ExpertPolicy.reanchor_m): its labels at displaced states
    # then respect the obstacles
    expert_reanchor_m: float | None = None
    compression: Compression = Compression.zstd
    # also write to the scenario's shared <paths.data>/madac_scenario<id>_n<N>.mcap when absent
    publish: bool = True

    def __post_init__(self) -> None:
        self.action_label = ActionLabel.coerce(self.action_label, "action_label")
        self.compression = Compression.coerce(self.compression, "compression")


@dataclass
class DatasetStageConfig:
    checkpoint: str | None = None  # the stage-1 checkpoint.pt to roll out (required)
    checkpoints: list[str] = field(default_factory=list)  # earlier snapshots, rolled out too
    out: str | None = None  # default: <paths.data>/madac_scenario<id>_n<N>.mcap
    overwrite: bool = False
    # a checkpoint whose policy acts in the burst steps instead of the noisy one
    # (rollout.noise_burst > 0), e.g. a trained MAIGDT rolled out with checkpoint=experts: the
    # expert's take-overs from its states
    driver: str | None = None
    rollout: OfflineDatasetConfig = field(default_factory=OfflineDatasetConfig)


def offline_dataset_path(cfg: DictConfig) -> Path:
    """The scenario's shared stage-1 dataset, where stage 2 looks by default."""
    name = Path(str(cfg.scenario)).stem
    return Path(cfg.paths.data) / f"madac_scenario{name}_n{cfg.n_agents}.mcap"


def _check_driver(driver, burst: int) -> None:
    if driver is not None and not burst:
        raise ValueError(
            f"driver {driver}: a driver acts in the burst steps only; set noise_burst "
            "> 0 and noise_period"
        )


def _check_bursts(burst: int, period: int) -> None:
    if burst < 0 or (burst > 0 and not period > burst):
        raise ValueError(
            f"noise_burst ({burst}) must be >= 0 and, when > 0, below noise_period ({period})"
        )


class NoisyPolicy(TensorDictModuleBase):
    """``policy``'s deterministic action plus per-env Gaussian noise ``sigma[b] * half_range``,
    clipped to the action box; ``sigma`` is ``[B]`` (one level per env).  ``correlation`` rho in
    ``[0, 1)`` makes the unit noise AR(1) in time (restarted from N(0, 1) at each env's reset).
    The noise-free action stays in the tensordict under :data:`CLEAN_ACTION_KEY`.  With
    ``burst > 0`` the noise is on only for ``burst`` steps of every ``period`` (each env at its own
    random phase), and :data:`PERTURBED_KEY` says when.  With a ``driver`` (another policy, e.g. a
    trained MAIGDT; bursts required) the driver's action, noisy at ``sigma``, is what runs in the
    burst steps: ``policy`` takes over in between, from the states the driver led to, and its own
    action is still the clean one at every step (DAgger's label).

    It is a TensorDict module on the base of TorchRL's exploration modules rather than
    ``OrnsteinUhlenbeckProcessModule`` itself: that module adds one scalar-sigma process to the
    action, starts it at ``x0`` (not at the stationary N(0, 1)), draws from the global random stream
    and anneals sigma, where a dataset needs one noise level per env, the noise-free label beside
    the executed action, bursts, and its own seeded generator (the dataset's episodes are a function
    of ``seed`` alone). With ``correlation`` rho it is the same process: OU with
    ``theta * dt = 1 - rho`` and ``sigma * sqrt(dt) = sqrt(1 - rho^2)``,
    sampled at the env's steps."""

    def __init__(
        self,
        policy,
        sigma: torch.Tensor,
        low: torch.Tensor,
        high: torch.Tensor,
        seed: int = 0,
        correlation: float = 0.0,
        burst: int = 0,
        period: int = 0,
        driver=None,
        sample: bool = False,
    ):
        super().__init__()
        # the policy's own action: its mean, or a draw of its distribution (sample=True)
        self.exploration = ExplorationType.RANDOM if sample else ExplorationType.DETERMINISTIC
        if not 0.0 <= correlation < 1.0:
            raise ValueError(f"noise_correlation must be in [0, 1), got {correlation}")
        _check_bursts(burst, period)
        _check_driver(driver, burst)
        self.policy = policy
        self.driver = driver
        self.rho = float(correlation)
        self.burst, self.period = int(burst), int(period)
        self.unit_noise: torch.Tensor | None = None  # e_t of every env, AUV and action dim
        self.t: torch.Tensor | None = None  # steps since each env's episode start (bursts)
        self.phase: torch.Tensor | None = None  # each env's offset into the burst period
        self.in_keys = list(
            dict.fromkeys([*policy.in_keys, *(driver.in_keys if driver is not None else [])])
        )
        self.out_keys = [ACTION_KEY, CLEAN_ACTION_KEY, *([PERTURBED_KEY] if burst else [])]
        self.register_buffer("sigma", sigma.view(-1, 1, 1).float())
        self.register_buffer("low", low.float())
        self.register_buffer("high", high.float())
        self.gen = torch.Generator(device=sigma.device).manual_seed(seed)

    @torch.no_grad()
    def forward(self, td: TensorDictBase) -> TensorDictBase:
        with set_exploration_type(ExplorationType.DETERMINISTIC):
            if self.driver is not None:
                # every step, so that a stateful driver (MAIGDT's context) sees them all
                driven = self.driver(td).get(ACTION_KEY).clone()
        with set_exploration_type(self.exploration):
            self.policy(td)
        a = td.get(ACTION_KEY)
        td.set(CLEAN_ACTION_KEY, a.clone())
        noise = torch.randn(a.shape, generator=self.gen, device=a.device, dtype=a.dtype)
        if self.rho > 0:
            prev = self.unit_noise
            if prev is not None and prev.shape == noise.shape:
                start = episode_start_mask(td, a.shape[0]) if a.dim() > 2 else None
                ar = self.rho * prev + (1.0 - self.rho**2) ** 0.5 * noise
                noise = (
                    ar
                    if start is None
                    else torch.where(start.view(-1, *[1] * (a.dim() - 1)), noise, ar)
                )
            self.unit_noise = noise
        scale = self.sigma.to(a.dtype) * (self.high - self.low) / 2.0
        if self.burst:
            b = a.shape[0]
            start = episode_start_mask(td, b)
            if self.t is None or self.t.shape[0] != b:
                self.phase = torch.randint(self.period, (b,), generator=self.gen, device=a.device)
                self.t = torch.zeros(b, dtype=torch.long, device=a.device)
            elif start is not None:
                self.t = self.t.masked_fill(start, 0)
            on = (self.t + self.phase) % self.period < self.burst  # [B]
            self.t = self.t + 1
            on_ = on.view(-1, *[1] * (a.dim() - 1))
            scale = scale * on_.to(a.dtype)
            if self.driver is not None:
                a = torch.where(on_, driven, a)
            td.set(PERTURBED_KEY, on.unsqueeze(-1))
        a = a + scale * noise
        td.set(ACTION_KEY, torch.maximum(torch.minimum(a, self.high), self.low))
        return td


def training_snapshots(run: Path, n: int) -> list[Path]:
    """``n`` policy snapshots of a training run (``<run>/snapshots/episode<k>.pt``), evenly
    spaced over training, the last one (= the final policy) excluded."""
    snaps = sorted((Path(run) / "snapshots").glob("episode*.pt"))[:-1]
    if n <= 0 or not snaps:
        return []
    if len(snaps) <= n:
        return snaps
    idx = torch.linspace(0, len(snaps) - 1, n).round().long().unique().tolist()
    return [snaps[i] for i in idx]


def _levels(episodes: int, levels: list[float]) -> torch.Tensor:
    if episodes < 1:
        raise ValueError(f"dataset episodes must be >= 1, got {episodes}")
    if not levels or any(s < 0 for s in levels):
        raise ValueError(
            f"noise_levels must be a non-empty list of values >= 0, got {list(levels)}"
        )
    lv = torch.tensor(list(levels), dtype=torch.float32)
    return lv[torch.arange(episodes) % len(lv)]  # as even a mix as the count allows


def _check_dataset_config(ds) -> None:
    if not 0.0 <= ds.noise_correlation < 1.0:
        raise ValueError(f"noise_correlation must be in [0, 1), got {ds.noise_correlation}")
    _check_bursts(ds.noise_burst, ds.noise_period)


@torch.no_grad()
def write_offline_dataset(
    cfg: DictConfig,
    checkpoint,
    ds: OfflineDatasetConfig,
    expert_meta: dict | None = None,
    *,
    out: Path,
    extra_checkpoints=(),
    overwrite: bool = False,
    driver: str | None = None,
    step: str = "dataset",
) -> Path:
    """Roll out ``checkpoint`` (and ``extra_checkpoints``), ``ds.episodes`` episodes split evenly
    over them, each at the ``ds.noise_levels`` in turn, and write the episodes to ``out`` (default
    ``<run dir>/offline_dataset.mcap``); with ``ds.publish`` also to the scenario's shared file when
    it does not exist yet.  ``driver`` (a checkpoint) acts in the burst steps instead of the noisy
    policy (:class:`NoisyPolicy`); ``step`` names the dataset's part of the budget."""
    _check_dataset_config(ds)
    _check_driver(driver, ds.noise_burst)
    t_start = time.perf_counter()
    sources = [str(checkpoint), *map(str, extra_checkpoints)]
    per_source = -(-int(ds.episodes) // len(sources)) if ds.episodes > 0 else 0
    sigma = _levels(per_source, ds.noise_levels)
    parts, rows, first = [], [], 0
    env = None
    for k, ck in enumerate(sources):
        env = env_for_training(cfg, num_envs=per_source, seed=cfg.seed + 20_000 + k)
        opts = {"reanchor_m": ds.expert_reanchor_m} if ds.expert_reanchor_m is not None else {}
        policy = NoisyPolicy(
            policy_for(ck, env, **opts),
            sigma,
            env.action_low,
            env.action_high,
            seed=cfg.seed + k,
            correlation=ds.noise_correlation,
            burst=ds.noise_burst,
            period=ds.noise_period,
            driver=None if driver is None else policy_for(driver, env),
            sample=ds.sample_policy,
        )
        # the policy draws its samples from the global stream: seeded per policy, so the episodes
        # are a function of the seed, and inside fork_rng, so that reseeding
        # does not leak to the caller
        with torch.random.fork_rng(devices=[], enabled=bool(ds.sample_policy)):
            if ds.sample_policy:
                torch.manual_seed(cfg.seed + 30_000 + k)
            td = rollout_episodes(env, policy)
        ind = indicators_of_rollout(env, td)
        steps = rollout_to_transitions(td, first_episode=first)
        if ds.action_label == "clean":
            steps.set(ACTION_KEY, steps.get(CLEAN_ACTION_KEY))
        parts.append(steps.exclude(CLEAN_ACTION_KEY))
        lengths = td.get("valid").sum(-1).tolist()
        for b in range(per_source):
            rows.append(
                {
                    "episode": first + b,
                    "checkpoint": ck,
                    "noise": float(sigma[b]),
                    "return": float(ind["return"][b]),
                    "terminated": bool(ind["terminated"][b]),
                    "steps": int(lengths[b]),
                }
            )
        first += per_source
    data = torch.cat(parts, 0)
    norm = ReturnNormaliser.of((expert_meta or {}).get("normalisation"), cfg.reward)
    for r in rows:
        r["normalised_return"] = None if norm is None else float(norm(r["return"]))
    algo = EXPERTS if sources[0] == EXPERTS else read_checkpoint(sources[0])["extra"].get("algo")
    meta = {
        "kind": "offline_dataset",
        "algo": algo,
        "checkpoints": sources,
        "scenario": scenario_metadata(env, cfg),
        "n_agents": env.n_agents,
        "dt": env.dt,
        "seed": cfg.seed,
        "reward": cfg.reward,
        "noise_levels": list(ds.noise_levels),
        "noise_correlation": float(ds.noise_correlation),
        "action_label": ds.action_label,
        **({"sample_policy": True} if ds.sample_policy else {}),
        **(
            {"noise_burst": int(ds.noise_burst), "noise_period": int(ds.noise_period)}
            if ds.noise_burst
            else {}
        ),
        **({"driver": str(driver)} if driver is not None else {}),
        **(
            {"expert_reanchor_m": float(ds.expert_reanchor_m)}
            if ds.expert_reanchor_m is not None
            else {}
        ),
        "episodes": rows,
        "normalisation": (expert_meta or {}).get("normalisation"),
        "budget": _dataset_budget(sources, driver, rows, time.perf_counter() - t_start, step),
        "config": config_dict(cfg),
    }
    out = Path(out)
    write_dataset(out, data, json_safe(meta), compression=ds.compression, overwrite=overwrite)
    _print_summary(rows, out)
    if ds.publish and out != offline_dataset_path(cfg):
        shared = offline_dataset_path(cfg)
        with file_lock(shared):
            if not shared.exists():
                write_dataset(shared, data, json_safe(meta), compression=ds.compression)
                print(f"also published as {shared}")
            else:
                print(
                    f"kept the existing {shared} (stage=dataset dataset.overwrite=true replaces it)"
                )
    return out


def _dataset_budget(
    sources: list[str], driver: str | None, rows: list[dict], wall_s: float, step: str = "dataset"
) -> dict:
    """The dataset's budget: the budgets of the policies it rolled out (and of the driver) and
    its own part. Episodes of the expert run unperturbed are demonstrations; in every other
    expert episode (noise, a driver) the expert labels states it did not reach on its own."""
    upstream = [
        read_checkpoint(s)["extra"].get("budget")
        for s in {*sources, *([driver] if driver else [])}
        if s != EXPERTS
    ]
    expert_rows = [r for r in rows if r["checkpoint"] == EXPERTS]
    queried = [r for r in expert_rows if r["noise"] > 0 or driver is not None]
    demos = [r for r in expert_rows if not (r["noise"] > 0 or driver is not None)]
    b = Budget.merged(upstream)
    b.set_part(
        new_part_id(step),
        step,
        env_frames=sum(r["steps"] for r in rows),
        expert_episodes=len(demos),
        expert_frames=sum(r["steps"] for r in demos),
        expert_labels=sum(r["steps"] for r in queried),
        wall_s=round(wall_s, 1),
        threads=torch.get_num_threads(),
    )
    return b.record()


def _print_summary(rows: list[dict], out: Path) -> None:
    by_level: dict[float, list[dict]] = {}
    by_source: dict[str, list[dict]] = {}
    for r in rows:
        by_level.setdefault(r["noise"], []).append(r)
        by_source.setdefault(Path(r["checkpoint"]).name, []).append(r)
    stats = {}
    for name, rs in by_source.items():
        key = "normalised_return" if rs[0]["normalised_return"] is not None else "return"
        stats[f"{name}: {key}"] = summarize({"x": torch.tensor([r[key] for r in rs])})["x"]
    for lv, rs in sorted(by_level.items()):
        key = "normalised_return" if rs[0]["normalised_return"] is not None else "return"
        stats[f"noise {lv:g}: {key}"] = summarize({"x": torch.tensor([r[key] for r in rs])})["x"]
    print(format_table(stats, f"offline dataset: {len(rows)} episodes -> {out}"))


@register_stage("dataset", DatasetStageConfig)
@training_stage
def run_dataset(cfg: DictConfig, out_dir: Path | None = None) -> Path:
    st = cfg.dataset
    if not st.checkpoint:
        raise ValueError(
            "stage=dataset needs dataset.checkpoint=<a stage-1 checkpoint.pt> or "
            "dataset.checkpoint=experts"
        )
    ds: OfflineDatasetConfig = OmegaConf.to_object(st.rollout)
    _check_dataset_config(ds)
    # a shared file: out_dir does not apply
    out = Path(st.out) if st.out else offline_dataset_path(cfg)
    if out.exists() and not st.overwrite:
        raise FileExistsError(f"{out} exists; pass dataset.overwrite=true to replace it")
    ds.publish = False
    if st.checkpoint == EXPERTS:
        # the sim2sim expert itself (its demonstrations file gives the constants)
        meta = dataset_info(ensure_expert_dataset(cfg, cfg.n_experts)).metadata
        return write_offline_dataset(
            cfg,
            EXPERTS,
            ds,
            meta,
            out=out,
            extra_checkpoints=list(st.checkpoints),
            overwrite=bool(st.overwrite),
            driver=st.driver,
        )
    ck = read_checkpoint(st.checkpoint)
    expert_path = ck["extra"].get("expert_path")
    meta = (
        dataset_info(expert_path).metadata if expert_path and Path(expert_path).exists() else None
    )
    extra = [*st.checkpoints, *training_snapshots(Path(st.checkpoint).parent, ds.snapshots)]
    return write_offline_dataset(
        cfg,
        st.checkpoint,
        ds,
        meta,
        out=out,
        extra_checkpoints=extra,
        overwrite=bool(st.overwrite),
        driver=st.driver,
    )
