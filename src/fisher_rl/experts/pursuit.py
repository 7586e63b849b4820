"""A hand-written pursuit policy: the APF field evaluated at the AUVs' true positions.

It needs no training and reads only the world-state keys of the tensordict, so it is the
baseline that ``stage=rollout`` runs and a sanity check for every scenario.
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase

from .apf import APFConfig, apf_velocity, velocity_to_command

__all__ = ["PursuitPolicy"]


class PursuitPolicy(TensorDictModuleBase):
    """Writes ``("agents", "action")`` from ``("agents", "position" | "heading")`` and the
    target's ``position``/``velocity``."""

    in_keys = [("agents", "position"), ("agents", "heading"), ("target", "position"), ("target", "velocity")]
    out_keys = [("agents", "action")]

    def __init__(self, obstacles: torch.Tensor, cfg: APFConfig | None = None):
        super().__init__()
        self.cfg = cfg or APFConfig()
        self.register_buffer("obstacles", obstacles.clone())

    @classmethod
    def for_env(cls, env, **apf_overrides) -> PursuitPolicy:
        cfg = APFConfig(v_max=env.cfg.v_max, omega_max=env.cfg.omega_max, **apf_overrides)
        return cls(env.scenario.obstacles, cfg)

    def forward(self, td: TensorDictBase) -> TensorDictBase:
        pos = td.get(("agents", "position"))
        heading = td.get(("agents", "heading")).squeeze(-1)
        v = apf_velocity(pos, td.get(("target", "position")), td.get(("target", "velocity")),
                         self.obstacles, self.cfg)
        td.set(("agents", "action"), velocity_to_command(v, heading, self.cfg))
        return td
