"""Sim2sim expert demonstrations (paper Sec. 3.1): APF plans, reached by the learned policy.

:class:`ExpertPolicy` runs the particle world in lock-step with the real simulator: at each
step the APF particles move one step, and each AUV's point-reaching policy steers towards
its particle.  The (observation, action) pairs the real env records are the demonstrations.
"""

from __future__ import annotations

from typing import Callable

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase

from .apf import APFConfig, ParticlePlanner

__all__ = ["ExpertPolicy"]

#: ``tracker(eta [B, N, 3], nu [B, N, 3], goal_pos [B, N, 2], goal_vel [B, N, 2]) -> action [B, N, 2]``
Tracker = Callable[[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor], torch.Tensor]


class ExpertPolicy(TensorDictModuleBase):
    """A TorchRL policy: APF particle planner + point-reaching tracker for every AUV.

    A new episode is detected per env from ``"time" == 0``, so the policy also works with
    auto-resetting rollouts and collectors.
    """

    in_keys = [("agents", "position"), ("agents", "heading"), ("agents", "velocity"),
               ("target", "position"), ("target", "velocity"), "time"]
    out_keys = [("agents", "action")]

    def __init__(self, obstacles: torch.Tensor, tracker: Tracker, dt: float, cfg: APFConfig | None = None):
        super().__init__()
        self.planner = ParticlePlanner(obstacles, cfg or APFConfig())
        self.tracker, self.dt = tracker, dt
        self.goal_position: torch.Tensor | None = None  # the last APF points, for inspection

    @classmethod
    def for_env(cls, env, tracker: Tracker | None = None, **apf_overrides) -> ExpertPolicy:
        if tracker is None:
            from .waypoint_policy import load_waypoint_tracker

            tracker = load_waypoint_tracker(device=env.device)
        cfg = APFConfig(omega_max=env.cfg.omega_max, **{"v_max": 0.9 * env.cfg.v_max, **apf_overrides})
        return cls(env.scenario.obstacles, tracker, env.dt, cfg)

    @torch.no_grad()
    def forward(self, td: TensorDictBase) -> TensorDictBase:
        pos = td.get(("agents", "position"))
        eta = torch.cat((pos, td.get(("agents", "heading"))), dim=-1)
        fresh = td.get("time").squeeze(-1) <= 0
        self.planner.reset_where(fresh, pos)
        goal, goal_vel = self.planner.advance(td.get(("target", "position")), td.get(("target", "velocity")), self.dt)
        self.goal_position = goal
        td.set(("agents", "action"), self.tracker(eta, td.get(("agents", "velocity")), goal, goal_vel))
        return td
