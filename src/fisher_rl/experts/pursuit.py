"""A hand-written pursuit policy: the APF field evaluated at the AUVs' true positions.

It needs no training and reads only the world-state keys of the tensordict, so it is the
baseline that ``stage=rollout`` runs and a sanity check for every scenario.
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase

from .apf import APFConfig, FormationField, velocity_to_command

__all__ = ["PursuitPolicy"]


class PursuitPolicy(TensorDictModuleBase):
    """Writes ``("agents", "action")`` from ``("agents", "position" | "heading")`` and the
    target's ``position``/``velocity``."""

    in_keys = [
        ("agents", "position"),
        ("agents", "heading"),
        ("target", "position"),
        ("target", "velocity"),
        "time",
    ]
    out_keys = [("agents", "action")]

    def __init__(self, obstacles: torch.Tensor, dt: float, cfg: APFConfig | None = None):
        super().__init__()
        self.cfg = cfg or APFConfig()
        self.field = FormationField(obstacles.clone(), self.cfg, dt)

    @classmethod
    def for_env(cls, env, **apf_overrides) -> PursuitPolicy:
        cfg = APFConfig(v_max=env.cfg.v_max, omega_max=env.cfg.omega_max, **apf_overrides)
        return cls(env.scenario.obstacles, env.dt, cfg)

    @torch.no_grad()
    def forward(self, td: TensorDictBase) -> TensorDictBase:
        pos = td.get(("agents", "position"))
        heading = td.get(("agents", "heading")).squeeze(-1)
        tgt, tgt_vel = td.get(("target", "position")), td.get(("target", "velocity"))
        self.field.reset_where(td.get("time").squeeze(-1) <= 0, tgt, tgt_vel)
        v = self.field.velocity(pos, tgt, tgt_vel)
        td.set(("agents", "action"), velocity_to_command(v, heading, self.cfg))
        return td
