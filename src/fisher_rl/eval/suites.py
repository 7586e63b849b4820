"""Evaluation suites: the named sets of episode conditions that policies are measured on.

A suite (``conf/suites/<name>.yaml``, schema :class:`SuiteConfig`) fixes how many episodes are run,
the seed that draws their conditions, and the perturbations drawn per episode: start-position,
start-heading and target-speed jitter, sensor noise, and the team's start layout (scale and
rotation about the target). Its episodes run as one batch of ``episodes`` envs seeded with the
suite's seed for the scenario's family, so a suite names the same episodes on every machine.

Two purposes keep selection and reporting apart:

* ``validation`` suites are what training may look at: evaluations during training, checkpoint
  selection, early stopping and every recipe choice.
* ``test`` suites are read only by ``stage=evaluate`` and the report. Inside
  :func:`training_guard` (every training stage runs in one) loading a test suite raises
  :class:`SuiteAccessError`.

Seeds are disjoint by construction: every suite seed is at least :data:`SUITE_SEED_MIN`, suites lie
at least :data:`SEED_STRIDE` apart (a family adds less than that), and a training run refuses a
seed of :data:`TRAINING_SEED_LIMIT` or more (:func:`check_training_seed`), whatever offsets its
stages add (all below 100,000).
"""

from __future__ import annotations

import contextlib
import re
import zlib
from collections.abc import Iterator
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path

from omegaconf import MISSING, OmegaConf
from omegaconf.errors import OmegaConfBaseException

from ..choices import SuitePurpose
from ..config import CONF_DIR

__all__ = [
    "Perturbation",
    "SuiteConfig",
    "Suite",
    "SuiteAccessError",
    "SUITE_DIR",
    "SUITE_SEED_MIN",
    "SEED_STRIDE",
    "TRAINING_SEED_LIMIT",
    "PURPOSES",
    "available_suites",
    "load_suite",
    "scenario_family",
    "training_guard",
    "in_training",
    "check_suite_seeds",
    "check_training_seed",
]

SUITE_DIR = CONF_DIR / "suites"
PURPOSES = SuitePurpose.values()
#: the smallest seed a suite may use
SUITE_SEED_MIN = 1_000_000_000
#: a family's seed is the suite's seed plus an offset below this; suites must lie this far apart
SEED_STRIDE = 10_000
#: training seeds (``seed``, ``expert_seed``) must be below this
TRAINING_SEED_LIMIT = 1_000_000


class SuiteAccessError(ValueError):
    """A training stage asked for a test suite."""


@dataclass
class Perturbation:
    """What a suite draws per episode (the :class:`~fisher_rl.config.EnvConfig`
    fields of the same names)."""

    start_jitter: float = 0.0  # m, uniform +- on each AUV start coordinate
    heading_jitter_deg: float = 0.0  # uniform +- on each AUV start heading
    speed_jitter: float = 0.0  # relative uniform +- on the target speed
    sensor_noise: float = 0.0  # std (m, m/s) of Gaussian noise on the relative states
    layout_scale_jitter: float = 0.0  # relative uniform +- on the team's spread about the target
    layout_rotation_deg: float = 0.0  # uniform +- rotation of the team's layout about the target


@dataclass
class SuiteConfig:
    """Schema of ``conf/suites/<name>.yaml``."""

    name: str = "?"
    purpose: SuitePurpose = MISSING
    description: str = ""
    episodes: int = 20
    seed: int = 0
    perturbation: Perturbation = field(default_factory=Perturbation)
    # per scenario family (the scenario name's leading digits: "2ccw" ->
    # "2"), fields of perturbation
    families: dict[str, dict[str, float]] = field(default_factory=dict)


@dataclass(frozen=True)
class Suite:
    """A suite resolved for one scenario family: what an evaluation env is built from."""

    name: str
    purpose: str
    family: str
    episodes: int
    seed: int  # the env seed of this family's episodes
    perturbation: Perturbation

    def env_options(self) -> dict[str, float]:
        """The env options that realise the perturbation (``env_from_config`` overrides)."""
        return asdict(self.perturbation)

    def record(self) -> dict:
        """What an evaluation records about the suite."""
        return {
            "name": self.name,
            "purpose": self.purpose,
            "family": self.family,
            "episodes": self.episodes,
            "seed": self.seed,
            "perturbation": asdict(self.perturbation),
        }


_GUARD = [0]


@contextlib.contextmanager
def training_guard() -> Iterator[None]:
    """Inside this block (a training stage) test suites cannot be loaded."""
    _GUARD[0] += 1
    try:
        yield
    finally:
        _GUARD[0] -= 1


def in_training() -> bool:
    return _GUARD[0] > 0


def scenario_family(scenario_name: str) -> str:
    """The family of a scenario: its name's leading digits (``"2ccw"`` ->
    ``"2"``), else the name."""
    m = re.match(r"\d+", str(scenario_name))
    return m.group(0) if m else str(scenario_name)


def _family_offset(family: str) -> int:
    return zlib.crc32(family.encode()) % SEED_STRIDE


def available_suites() -> list[str]:
    return sorted(p.stem for p in SUITE_DIR.glob("*.yaml"))


def _suite_path(name: str) -> Path:
    path = Path(name)
    if path.suffix in (".yaml", ".yml") and path.is_file():
        return path
    path = SUITE_DIR / f"{name}.yaml"
    if not path.is_file():
        raise ValueError(
            f"unknown evaluation suite {name!r}; available: {', '.join(available_suites())}"
        )
    return path


def _read(path: Path) -> SuiteConfig:
    try:
        cfg = OmegaConf.merge(OmegaConf.structured(SuiteConfig), OmegaConf.load(path))
        obj: SuiteConfig = OmegaConf.to_object(cfg)
    except OmegaConfBaseException as err:
        raise ValueError(f"suite {path}: {str(err).splitlines()[0]}") from None
    if obj.episodes < 1:
        raise ValueError(f"suite {path}: episodes must be >= 1, got {obj.episodes}")
    if obj.seed < SUITE_SEED_MIN:
        raise ValueError(
            f"suite {path}: seed {obj.seed} is below {SUITE_SEED_MIN:,} (the range kept for "
            "suites, so that no training seed can meet it)"
        )
    known = {f.name for f in fields(Perturbation)}
    for fam, over in obj.families.items():
        bad = sorted(set(over) - known)
        if bad:
            raise ValueError(f"suite {path}: families.{fam} has unknown perturbation key(s) {bad}")
    for name, v in (
        *asdict(obj.perturbation).items(),
        *((k, v) for over in obj.families.values() for k, v in over.items()),
    ):
        if v < 0:
            raise ValueError(f"suite {path}: perturbation {name} must be >= 0, got {v}")
    return obj


def check_suite_seeds(configs: dict[str, SuiteConfig]) -> None:
    """Refuse two suites whose seed ranges (seed .. seed + SEED_STRIDE) overlap."""
    items = sorted(configs.items(), key=lambda kv: kv[1].seed)
    for (a, ca), (b, cb) in zip(items, items[1:], strict=False):
        if cb.seed - ca.seed < SEED_STRIDE:
            raise ValueError(
                f"suites {a!r} (seed {ca.seed}) and {b!r} (seed {cb.seed}) overlap: suite seeds "
                f"must lie at least {SEED_STRIDE} apart (conf/suites/)"
            )


def _all_configs(extra: tuple[str, SuiteConfig] | None = None) -> dict[str, SuiteConfig]:
    configs = {p.stem: _read(p) for p in sorted(SUITE_DIR.glob("*.yaml"))}
    if extra is not None:
        configs[extra[0]] = extra[1]
    return configs


def load_suite(name: str, scenario_name: str, *, purpose: str | None = None) -> Suite:
    """The suite ``name`` (a ``conf/suites`` stem or a YAML path) for a scenario.

    ``purpose`` (``"validation"`` or ``"test"``) refuses a suite of the other kind. Test suites are
    refused inside :func:`training_guard`. Every suite's seeds are checked against the shipped ones.
    """
    path = _suite_path(str(name))
    cfg = _read(path)
    if cfg.name != path.stem and path.parent == SUITE_DIR:
        raise ValueError(
            f"suite {path}: name {cfg.name!r} differs from its file name {path.stem!r}"
        )
    if cfg.purpose == "test" and in_training():
        raise SuiteAccessError(
            f"suite {cfg.name!r} is a test suite: a training stage may only evaluate on "
            "validation suites"
        )
    if purpose is not None and cfg.purpose != purpose:
        raise ValueError(
            f"suite {cfg.name!r} is a {cfg.purpose} suite, but a {purpose} suite is needed here"
        )
    check_suite_seeds(_all_configs((f"{path}", cfg) if path.parent != SUITE_DIR else None))
    family = scenario_family(scenario_name)
    pert = asdict(cfg.perturbation)
    pert.update(cfg.families.get(family, {}))
    return Suite(
        name=cfg.name,
        purpose=cfg.purpose,
        family=family,
        episodes=int(cfg.episodes),
        seed=int(cfg.seed) + _family_offset(family),
        perturbation=Perturbation(**pert),
    )


def check_training_seed(name: str, seed: int) -> None:
    """Refuse a training seed that could reach the range kept for suites."""
    if not 0 <= int(seed) < TRAINING_SEED_LIMIT:
        raise ValueError(
            f"{name}={seed}: training seeds must lie in [0, {TRAINING_SEED_LIMIT:,}) "
            f"(seeds from {SUITE_SEED_MIN:,} on belong to the evaluation suites)"
        )
