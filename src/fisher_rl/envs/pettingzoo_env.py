"""A PettingZoo ``ParallelEnv`` of the tracking task: each AUV is an agent with its own
observation, action and reward.

Why: multi-agent RL libraries built on PettingZoo (and its wrappers, e.g. SuperSuit, or TorchRL's
``PettingZooWrapper``) take this interface. It is a thin adapter over
:class:`~fisher_rl.envs.gym_env.TrackingGymEnv` (one env, all AUVs), so seeding, clipping and
error checks are the same:

* agents ``"auv_0"`` ... ``"auv_{N-1}"`` (AUV index order, the order of the joint arrays);
* ``observation_space(agent)``: ``Box(-inf, inf, (obs_dim,), float32)``, the AUV's eq. 10
  observation; ``action_space(agent)``: ``Box([0, -omega_max], [v_max, omega_max])``, its
  ``[v, omega]`` command (clipped by the env);
* rewards: each AUV's own eq. 15 reward in the chosen setting (``reward=``);
* the team's episode ends together: a collision or a lost target terminates every agent, the
  end of the target's path truncates every agent, and ``agents`` is then empty;
* ``infos[agent]``: the world state of :class:`TrackingGymEnv`'s ``info`` (shared by all agents);
* ``state()``: the global state for centralised critics, ``[x, y, psi, u, v, r]`` of every AUV
  then the target's ``[x, y, vx, vy]`` (``state_space``).

``reset(options=...)`` defines no option; PettingZoo's API test passes some, so they are ignored.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from .gym_env import TrackingGymEnv

__all__ = ["TrackingParallelEnv", "pettingzoo_env"]


class TrackingParallelEnv(ParallelEnv):
    """The AUVs of one tracking env as PettingZoo agents (see module docstring).

    Args: as :class:`~fisher_rl.envs.gym_env.TrackingGymEnv` (``scenario``, ``n_agents``,
    ``seed``, ``render_mode``, and any :func:`~fisher_rl.envs.tracking.make_env` option).
    """

    metadata = {
        "name": "fisher_rl_tracking_v0",
        "render_modes": ["rgb_array"],
        "is_parallelizable": True,
    }

    def __init__(
        self,
        scenario: Any = 1,
        n_agents: int = 2,
        seed: int | None = 0,
        render_mode: str | None = None,
        **kwargs: Any,
    ):
        self.env = TrackingGymEnv(
            scenario, n_agents=n_agents, seed=seed, render_mode=render_mode, **kwargs
        )
        self.render_mode = render_mode
        self.metadata = {**self.metadata, "render_fps": self.env.metadata["render_fps"]}
        self.possible_agents = [f"auv_{i}" for i in range(self.env.n_agents)]
        self.agents: list[str] = []
        joint_obs, joint_act = self.env.observation_space, self.env.action_space
        self._obs_space = spaces.Box(-np.inf, np.inf, shape=joint_obs.shape[1:], dtype=np.float32)
        self._act_spaces = {
            a: spaces.Box(joint_act.low[i], joint_act.high[i], dtype=np.float32)
            for i, a in enumerate(self.possible_agents)
        }
        n_state = 6 * self.env.n_agents + 4
        self.state_space = spaces.Box(-np.inf, np.inf, shape=(n_state,), dtype=np.float32)
        self._info: dict[str, Any] = {}

    def observation_space(self, agent: str) -> spaces.Box:
        """The same object at every call (PettingZoo's API test checks it)."""
        self._check_agent(agent)
        return self._obs_space

    def action_space(self, agent: str) -> spaces.Box:
        """The agent's own object at every call, so seeding it makes its samples repeatable."""
        self._check_agent(agent)
        return self._act_spaces[agent]

    def reset(self, seed: int | None = None, options: dict[str, Any] | None = None):
        """Start an episode; every agent is live again."""
        obs, info = self.env.reset(seed=seed)
        if seed is not None:  # the per-agent action spaces sample repeatably too
            for i, space in enumerate(self._act_spaces.values()):
                space.seed(seed + i)
        self.agents = list(self.possible_agents)
        self._info = info
        return self._split(obs), {a: dict(info) for a in self.agents}

    def step(self, actions: dict[str, Any]):
        """Apply every live agent's action (``[v, omega]``); a missing or unknown agent is a
        ``ValueError`` naming it."""
        if not self.agents:
            raise ValueError(
                "TrackingParallelEnv.step: the episode has ended (no live agents); call reset()"
            )
        missing = [a for a in self.agents if a not in actions]
        unknown = [a for a in actions if a not in self.agents]
        if missing or unknown:
            raise ValueError(
                f"TrackingParallelEnv.step: actions must name every live agent {self.agents}; "
                f"missing {missing}, unknown {unknown}"
            )
        joint = np.stack(
            [np.asarray(actions[a], dtype=np.float32).reshape(-1) for a in self.agents]
        )
        obs, _, terminated, truncated, info = self.env.step(joint)
        self._info = info
        rewards = {a: float(r) for a, r in zip(self.agents, info["agent_rewards"], strict=True)}
        agent_info = {k: v for k, v in info.items() if k != "agent_rewards"}
        out = (
            self._split(obs),
            rewards,
            dict.fromkeys(self.agents, bool(terminated)),
            dict.fromkeys(self.agents, bool(truncated)),
            {a: dict(agent_info) for a in self.agents},
        )
        if terminated or truncated:
            self.agents = []
        return out

    def state(self) -> np.ndarray:
        """The global state (see module docstring), float32."""
        if not self._info:
            raise ValueError("TrackingParallelEnv.state: call reset() first")
        i = self._info
        auvs = np.concatenate(
            [i["auv_position"], i["auv_heading"][:, None], i["auv_velocity"]], axis=1
        )
        return np.concatenate(
            [auvs.reshape(-1), i["target_position"], i["target_velocity"]]
        ).astype(np.float32)

    def render(self):
        """An ``[H, W, 3]`` uint8 frame of the scene (``render_mode="rgb_array"``), else None."""
        return self.env.render()

    def close(self) -> None:
        self.env.close()

    def _split(self, joint_obs: np.ndarray) -> dict[str, np.ndarray]:
        return {a: joint_obs[i] for i, a in enumerate(self.possible_agents) if a in self.agents}

    def _check_agent(self, agent: str) -> None:
        if agent not in self.possible_agents:
            raise ValueError(f"unknown agent {agent!r}; agents are {self.possible_agents}")


def pettingzoo_env(
    scenario: Any = 1,
    n_agents: int = 2,
    seed: int | None = 0,
    render_mode: str | None = None,
    **kwargs: Any,
) -> TrackingParallelEnv:
    """``fisher_rl.pettingzoo_env(scenario=4, n_agents=3)``: the tracking task as a PettingZoo
    ``ParallelEnv`` (:class:`TrackingParallelEnv`)."""
    return TrackingParallelEnv(
        scenario, n_agents=n_agents, seed=seed, render_mode=render_mode, **kwargs
    )
