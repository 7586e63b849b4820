"""TorchRL environments wrapping :mod:`fisher_rl.sim`, plus reward, observation and metrics."""

from .metrics import algebraic_connectivity, tracking_indicators
from .scenarios import available_scenarios, build_scenario, load_scenario_config
from .tracking import TrackingEnv, make_env

__all__ = [
    "TrackingEnv",
    "make_env",
    "available_scenarios",
    "load_scenario_config",
    "build_scenario",
    "tracking_indicators",
    "algebraic_connectivity",
]
