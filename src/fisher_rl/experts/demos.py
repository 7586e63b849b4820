"""Sim2sim expert demonstrations (paper Sec. 3.1): APF plans, reached by the learned policy.

:class:`ExpertPolicy` runs the particle world in lock-step with the real simulator: at each
step the APF particles move one step, and each AUV's point-reaching policy steers towards
its particle.  The (observation, action) pairs the real env records are the demonstrations.
"""

from __future__ import annotations

from collections.abc import Callable

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase

from .apf import APFConfig, ParticlePlanner
from .waypoint_policy import load_waypoint_policy, waypoint_action

__all__ = ["EXPERT_VERSION", "ExpertPolicy", "load_waypoint_tracker"]

#: the version of the demonstrations this code makes, recorded in every expert file (a file
#: without it is version 1) and part of every pipeline step's key; bumped whenever a change
#: alters them. 2: the APF feed-forward no longer differences the slots' dependence on the
#: particles' own positions (differenced, it made the particles of N = 3 and 4 chatter at
#: v_max as the column left scenario 4's obstacles). 3: the column is led by the middle slots'
#: AUVs, then alternately outwards (``APFConfig.column_order``; in index order N = 3's third AUV
#: crosses behind the second one; N = 2's demonstrations are unchanged). 4: the column keeps the
#: abreast slots' order along the track, and its rear AUVs fall back before closing in
#: (``column_order="along_track"``, ``merge_distance``: no AUV has to fall back past another one
#: on its own side, and two AUVs no longer close in from opposite sides at once; N = 2's
#: demonstrations are unchanged)
EXPERT_VERSION = 4

#: ``tracker(eta [B, N, 3], nu [B, N, 3], goal_pos [B, N, 2], goal_vel [B, N, 2])``
#: ``-> action [B, N, 2]``
Tracker = Callable[[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor], torch.Tensor]


class ExpertPolicy(TensorDictModuleBase):
    """A TorchRL policy: APF particle planner + point-reaching tracker for every AUV.

    A new episode is detected per env from ``"time" == 0``, so the policy also works with
    auto-resetting rollouts and collectors.
    """

    in_keys = [
        ("agents", "position"),
        ("agents", "heading"),
        ("agents", "velocity"),
        ("target", "position"),
        ("target", "velocity"),
        "time",
    ]
    out_keys = [("agents", "action")]

    def __init__(
        self,
        obstacles: torch.Tensor,
        tracker: Tracker,
        dt: float,
        cfg: APFConfig | None = None,
        reanchor_m: float | None = None,
    ):
        super().__init__()
        if reanchor_m is not None and reanchor_m < 0:
            raise ValueError(f"reanchor_m must be >= 0 metres (None: never), got {reanchor_m}")
        self.planner = ParticlePlanner(obstacles, cfg or APFConfig(), dt)
        self.tracker, self.dt = tracker, dt
        # re-plan from where the AUV is once it is this far from its particle (None: never). The
        # particle otherwise moves on its own, so a displaced AUV would be steered straight at it,
        # across the obstacle band the particle itself keeps out of
        self.reanchor_m = reanchor_m
        self.goal_position: torch.Tensor | None = None  # the last APF points, for inspection

    @classmethod
    def for_env(
        cls, env, tracker: Tracker | None = None, reanchor_m: float | None = None, **apf_overrides
    ) -> ExpertPolicy:
        if tracker is None:
            tracker = load_waypoint_tracker(device=env.device)
        cfg = APFConfig(
            omega_max=env.cfg.omega_max, **{"v_max": 0.9 * env.cfg.v_max, **apf_overrides}
        )
        return cls(env.scenario.obstacles, tracker, env.dt, cfg, reanchor_m=reanchor_m)

    @torch.no_grad()
    def forward(self, td: TensorDictBase) -> TensorDictBase:
        pos = td.get(("agents", "position"))
        eta = torch.cat((pos, td.get(("agents", "heading"))), dim=-1)
        fresh = td.get("time").squeeze(-1) <= 0
        tgt, tgt_vel = td.get(("target", "position")), td.get(("target", "velocity"))
        self.planner.reset_where(fresh, pos, tgt, tgt_vel)
        if self.reanchor_m is not None:
            far = (self.planner.pos - pos).norm(dim=-1, keepdim=True) > self.reanchor_m  # [B, N, 1]
            self.planner.pos = torch.where(far, pos, self.planner.pos)
        goal, goal_vel = self.planner.advance(tgt, tgt_vel)
        self.goal_position = goal
        td.set(
            ("agents", "action"), self.tracker(eta, td.get(("agents", "velocity")), goal, goal_vel)
        )
        return td


def load_waypoint_tracker(path=None, device="cpu") -> Tracker:
    """The shipped point-reaching policy (or the one at ``path``) as a :data:`Tracker`,
    with deterministic actions."""
    actor = load_waypoint_policy(path).to(device)

    def tracker(eta, nu, goal_pos, goal_vel):
        return waypoint_action(actor, eta, nu, goal_pos, goal_vel, deterministic=True)

    return tracker
