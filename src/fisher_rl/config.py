"""Structured configs (dataclasses in Hydra's ConfigStore).

Every YAML file under ``conf/`` is validated against one of these schemas, so a mistyped
key or a wrong type fails at once with OmegaConf's message.  The physics dataclasses
(:class:`~fisher_rl.sim.dynamics.FossenParams`, :class:`~fisher_rl.sim.controller.ControllerGains`,
:class:`~fisher_rl.sim.sonar.SonarParams`) are reused as schemas directly.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from hydra.core.config_store import ConfigStore
from omegaconf import MISSING, DictConfig, OmegaConf
from omegaconf.errors import OmegaConfBaseException

from .choices import DiscriminatorMode, RewardSetting, TeamAggregate, TrainConditions
from .sim.dynamics import FossenParams

__all__ = [
    "SegmentConfig",
    "ObstacleConfig",
    "TargetConfig",
    "StartConfig",
    "ScenarioConfig",
    "RewardConfig",
    "EnvConfig",
    "PathsConfig",
    "Config",
    "CONF_DIR",
    "register_configs",
    "check_root_keys",
    "register_stage_schema",
    "SCENARIO_DIR",
    "available_scenarios",
    "load_scenario_config",
]

#: the one-line errors of a bad reward choice built from Python (Hydra lists the values itself)
_BAD_SETTING = "unknown reward setting {value!r}; expected one of cooperative, mixed, split"
_BAD_AGGREGATE = "unknown reward team_aggregate {value!r}; expected 'min' or 'max'"

#: ``conf/`` at the repository root (the package is installed in editable mode).
CONF_DIR = Path(__file__).resolve().parent / "conf"  # the package data of fisher_rl.conf
#: the shipped scenarios (``scenario=<id>``)
SCENARIO_DIR = CONF_DIR / "scenarios"


# --------------------------------------------------------------------------- scenario
@dataclass
class SegmentConfig:
    """One piece of the target path: ``line`` (``length``) or ``arc``
    (``radius``, ``angle_deg``)."""

    kind: str = MISSING
    length: float | None = None
    radius: float | None = None
    angle_deg: float | None = None  # signed: > 0 anticlockwise (left), < 0 clockwise


@dataclass
class ObstacleConfig:
    center: list[float] = MISSING  # [x, y] in metres
    radius: float = MISSING


@dataclass
class TargetConfig:
    start: list[float] = MISSING  # [x, y]
    heading_deg: float = 0.0
    speed: float = 1.2
    path: list[SegmentConfig] = MISSING


@dataclass
class StartConfig:
    """Where the AUVs start, relative to the target's start pose.

    ``offsets`` (a list of [dx, dy] in the target's frame, one per AUV) wins when its length
    equals n_agents; otherwise AUVs are spread on an arc of ``arc_radius`` behind the target
    with chord ``spacing`` between neighbours (N = 2 gives the paper's (-20, +-8) m).
    """

    heading_deg: float = 0.0
    offsets: list[list[float]] | None = None
    arc_radius: float = 21.540659  # |(-20, 8)|
    spacing: float = 16.0


@dataclass
class ScenarioConfig:
    name: str = MISSING
    description: str = ""
    obstacles: list[ObstacleConfig] = field(default_factory=list)
    target: TargetConfig = MISSING
    start: StartConfig = field(default_factory=StartConfig)
    max_steps: int | None = None  # default: the target path's duration at nominal speed


def available_scenarios() -> list[str]:
    """Ids of the scenarios shipped in ``conf/scenarios`` (file stems)."""
    return sorted(p.stem for p in SCENARIO_DIR.glob("*.yaml"))


def load_scenario_config(scenario) -> ScenarioConfig:
    """A validated :class:`ScenarioConfig` from an id (``1``, ``"2ccw"``), a YAML path, a dict
    or an existing config.  Missing fields, unknown keys and wrong types raise ``ValueError``."""
    if isinstance(scenario, (ScenarioConfig, DictConfig, dict)):
        raw, origin = scenario, "the given scenario config"
    else:
        key = str(scenario)
        path = Path(key)
        if not (path.suffix in (".yaml", ".yml") and path.exists()):
            path = SCENARIO_DIR / f"{key}.yaml"
        if not path.exists():
            raise ValueError(
                f"unknown scenario {key!r}; available: {', '.join(available_scenarios())} "
                f"(or a path to a scenario YAML file)"
            )
        raw, origin = OmegaConf.load(path), str(path)
    try:
        cfg = OmegaConf.merge(OmegaConf.structured(ScenarioConfig), raw)
        OmegaConf.to_container(cfg, throw_on_missing=True)
    except OmegaConfBaseException as err:
        msg = str(err).splitlines()[0]
        key = getattr(err, "full_key", None)
        raise ValueError(f"scenario {origin}: {msg}" + (f" (key: {key})" if key else "")) from None
    return cfg


# --------------------------------------------------------------------------- environment
@dataclass
class RewardConfig:
    """Eq. 12-15 and Table 1.  ``setting`` picks (w1, w2); ``team_aggregate`` defines r_tc.

    The paper writes r_tc = max_i r_ti but describes (and its results fit) the team term as
    satisfied when at least one AUV is close, i.e. min_i r_ti: ``min`` is the default.
    """

    # cooperative (1, 0) | mixed (0.5, 0.5) | split (0, 1)
    setting: RewardSetting = RewardSetting.mixed
    team_aggregate: TeamAggregate = TeamAggregate.min
    a: float = -0.125
    w3: float = -0.2
    w4: float = -0.1
    r_b: float = 3.0
    d_min_target: float = 12.0
    d_safe: float = 8.0
    d_min_swarm: float = 16.0

    def __post_init__(self) -> None:
        self.setting = RewardSetting.coerce(self.setting, "setting", _BAD_SETTING)
        self.team_aggregate = TeamAggregate.coerce(
            self.team_aggregate, "team_aggregate", _BAD_AGGREGATE
        )


@dataclass
class EnvConfig:
    """Everything about the simulated task that is not scenario geometry."""

    dt: float = 0.08  # 12.5 Hz control
    substeps: int = 2  # physics sub-steps per control step
    v_max: float = 2.4
    omega_max: float = 1.0
    n_obstacles_observed: int = 2  # N_o
    collision_distance: float = 1.0  # AUV-AUV distance (m) that counts as a collision
    lost_target_timeout: float = 10.0  # s without any AUV detecting the target -> terminated
    mask_undetected_target: bool = True  # zero the target entries beyond detection range
    sensor_noise: float = 0.0  # std (m, m/s) of Gaussian noise added to relative states
    start_jitter: float = 0.0  # uniform +- (m) on each AUV start coordinate
    heading_jitter_deg: float = 0.0  # uniform +- on each AUV start heading
    speed_jitter: float = 0.0  # relative uniform +- on the target speed, per episode
    # relative uniform +- on the team's start layout (spread about the target)
    layout_scale_jitter: float = 0.0
    # uniform +- rotation of the team's start layout about the target
    layout_rotation_deg: float = 0.0
    k_u: float = 2.0  # surge gain (1/s) of the velocity controller
    k_r: float = 4.0  # yaw-rate gain (1/s)
    max_surge_force: float | None = None
    max_yaw_moment: float | None = None
    source_level: float = 100.0
    target_strength: float = 3.0
    directivity_index: float = 3.0
    detection_threshold: float = 20.0
    noise_level: float = 30.0
    frequency_khz: float = 10.0
    compile: bool = False  # torch.compile the step kernel (first call takes ~30 s)
    reward: RewardConfig = field(default_factory=RewardConfig)


# --------------------------------------------------------------------------- top level
@dataclass
class PathsConfig:
    data: str = "./data"  # shared expert/dataset files (relative to the launch directory)


@dataclass
class Config:
    """The root of every run: ``python -m fisher_rl stage=<name> scenario=<id> ...``."""

    # the job that runs: set by the choice ``stage=<name>`` (conf/stage/<name>.yaml), whose settings
    # live under the root key of the same name (``madac.experiment.episodes``),
    # alone or in the pipeline
    stage: str = MISSING
    scenario: str = "1"  # an id of conf/scenarios/*.yaml or a path to a scenario YAML
    # the scenario file that `scenario` names, as data: `--cfg job --resolve` shows the geometry a
    # run uses (scenarios stay data files: set `scenario`, not this)
    scenario_config: ScenarioConfig = "${load_scenario:${scenario}}"  # type: ignore[assignment]
    dynamics: FossenParams = MISSING
    env: EnvConfig = field(default_factory=EnvConfig)
    paths: PathsConfig = field(default_factory=PathsConfig)
    n_agents: int = 2
    num_envs: int = 1
    reward: RewardSetting = RewardSetting.mixed
    seed: int = 0
    device: str = "cpu"
    n_experts: int = 10
    # the seed of the shared expert demonstrations (their start disturbances), the same for every
    # training seed: a sweep's jobs share one expert file, whichever of them makes it
    expert_seed: int = 0
    # the discriminator of MADAC and GAIL: centralized (MADAC) | decentralized (MAIDAC); their
    # stage fields read it through ${discriminator} (one source of truth)
    discriminator: DiscriminatorMode = DiscriminatorMode.centralized
    # the suite (conf/suites/<name>.yaml, purpose validation) of every evaluation during training
    validation_suite: str = "validation"
    # the episode conditions every learner's training envs (and stage 1's offline rollouts) draw
    # from: nominal (the scenario as written) | suite (the validation suite's perturbation family,
    # redrawn every episode from the training seed's streams)
    train_conditions: TrainConditions = TrainConditions.nominal
    # continue this run from the checkpoint.pt in its own directory (hydra.run.dir=<that run>)
    resume: bool = False
    path: str | None = None  # a file argument of stages such as stage=inspect

    def __post_init__(self) -> None:
        self.reward = RewardSetting.coerce(self.reward, "reward", _BAD_SETTING)
        self.discriminator = DiscriminatorMode.coerce(
            self.discriminator,
            "discriminator",
            "unknown discriminator {value!r}; expected one of {values}",
        )
        self.train_conditions = TrainConditions.coerce(self.train_conditions, "train_conditions")


def _scenario_data(scenario) -> ScenarioConfig:
    return load_scenario_config(str(scenario))


def check_root_keys(cfg, stage_names) -> None:
    """Refuse a root key that is neither a field of :class:`Config` nor a stage's settings (the
    root is open while Hydra composes it, so a mistyped key in a YAML file would pass)."""
    from dataclasses import fields

    known = {f.name for f in fields(Config)} | set(stage_names)
    unknown = sorted(set(cfg.keys()) - known)
    if unknown:
        raise ValueError(
            f"unknown config key(s) {unknown}: neither a root setting nor a stage "
            f"({', '.join(sorted(stage_names))})"
        )


def register_configs() -> None:
    """Put the root schema in Hydra's ConfigStore (idempotent).  Each stage module stores
    its own ``<name>/schema`` with :func:`register_stage_schema`.

    The root is open while Hydra composes it, so that a stage's choice can mount the settings of
    the stages it runs at their own root keys (``madac``, ``maigdt``...); Hydra closes it (struct
    mode) before it applies the command-line overrides, so a mistyped key still fails."""
    if not OmegaConf.has_resolver("load_scenario"):
        OmegaConf.register_new_resolver("load_scenario", _scenario_data)
    node = OmegaConf.structured(Config)
    OmegaConf.set_struct(node, False)
    ConfigStore.instance().store(name="base_config", node=node)


def register_stage_schema(name: str, node, *, as_config: bool = False) -> None:
    """Store a stage's config dataclass as ``<name>/schema``, which ``conf/<name>/default.yaml``
    extends; with ``as_config`` also as ``<name>/default`` itself (a stage without a YAML file)
    and the choice ``stage/<name>``, which mounts it at the root key ``<name>``."""
    cs = ConfigStore.instance()
    cs.store(group=name, name="schema", node=node)
    if as_config:
        cs.store(group=name, name="default", node=node)
        cs.store(
            group="stage",
            name=name,
            package="_global_",
            node={"defaults": [{f"/{name}": "default"}, "_self_"], "stage": name},
        )
