"""A Gymnasium view of :class:`~fisher_rl.envs.tracking.TrackingEnv`: the joint problem of all
AUVs in ONE environment.

``TrackingGymEnv`` wraps ``make_env(scenario, num_envs=1, n_agents=..., seed=..., **kwargs)``:

* ``observation_space``: ``Box(-inf, inf, (n_agents, obs_dim), float32)``, row ``i`` is AUV
  ``i``'s eq. 10 observation (see :mod:`~fisher_rl.envs.observation`);
* ``action_space``: ``Box(low=[0, -omega_max], high=[v_max, omega_max])`` per AUV, shape
  ``(n_agents, 2)``, float32; row ``i`` is AUV ``i``'s ``[v, omega]`` command.  Actions outside
  the box are **clipped** by the environment (as the TorchRL env does); a NaN (or infinite)
  entry raises ``ValueError``; an action of any other shape raises ``ValueError``;
* ``reward``: the mean of the AUVs' rewards (a Python float); the per-AUV rewards are in
  ``info["agent_rewards"]`` (``(n_agents,)`` float32);
* ``terminated``: a collision (obstacle or AUV-AUV) or the target lost for too long;
  ``truncated``: the end of the target's path (or the scenario's ``max_steps``).

``info`` (from ``reset`` and ``step``) holds copies of the world state as numpy:
``auv_position`` ``(N, 2)``, ``auv_heading`` ``(N,)``, ``auv_velocity`` ``(N, 3)`` (body
``[u, v, r]``), ``target_position`` ``(2,)``, ``target_velocity`` ``(2,)`` and ``time`` (s);
``step`` adds ``agent_rewards``.

Seeding follows Gymnasium: ``reset(seed=s)`` seeds :attr:`np_random` and reseeds the TorchRL
env's generator with ``env.set_seed(s)`` (start/heading/speed jitter and sensor noise), so a
seeded reset is repeatable; ``reset()`` continues the current random stream.  The constructor's
``seed`` (default ``0``, as in :func:`~fisher_rl.envs.tracking.make_env`) seeds that generator
before the first seeded reset; ``seed=None`` draws a fresh one.

Stepping calls the TorchRL env's ``_step``/``_reset`` directly with a preallocated action
TensorDict; for this env that is exactly what ``env.step``/``env.reset`` compute (their extra
work is shape/done-key bookkeeping that ``TrackingEnv`` already satisfies), without the
``"next"`` nesting and ``step_mdp`` per step.

Register the id ``"fisher_rl/Tracking-v0"`` with :func:`register_gymnasium`, then
``gymnasium.make("fisher_rl/Tracking-v0", scenario=4, n_agents=3, start_jitter=1.0)``;
``gymnasium.make_vec("fisher_rl/Tracking-v0", 64)`` gives the batched
:class:`~fisher_rl.envs.gym_vector_env.TrackingVectorEnv`.
"""

from __future__ import annotations

import math
from typing import Any

import gymnasium
import numpy as np
import torch
from gymnasium import spaces
from gymnasium.error import ResetNeeded
from tensordict import TensorDict

from .tracking import TrackingEnv, make_env

__all__ = ["ENV_ID", "TrackingGymEnv", "register_gymnasium"]

#: The Gymnasium id registered by :func:`register_gymnasium`.
ENV_ID = "fisher_rl/Tracking-v0"
_ENTRY_POINT = "fisher_rl.envs.gym_env:TrackingGymEnv"
#: ``gymnasium.make_vec`` builds this batched env instead of a ``SyncVectorEnv`` of single envs
_VECTOR_ENTRY_POINT = "fisher_rl.envs.gym_vector_env:TrackingVectorEnv"


def _np(x: torch.Tensor) -> np.ndarray:
    """A numpy copy (never a view of env state)."""
    return np.array(x.detach().cpu().numpy(), copy=True)


class TrackingGymEnv(gymnasium.Env):
    """All AUVs of one :class:`TrackingEnv` as a single Gymnasium env (see module docstring).

    Args:
        scenario: anything :func:`make_env` accepts (``1``-``4``, ``"2ccw"``, a YAML path, a
            dict or a :class:`~fisher_rl.config.ScenarioConfig`).
        n_agents: number of AUVs (>= 2).
        seed: the initial seed of the TorchRL env's generator (``None``: random).
        render_mode: ``None`` or ``"rgb_array"`` (an ``[H, W, 3]`` uint8 frame from
            :meth:`TrackingEnv.render`, with the AUVs' trails since the last reset).
        **kwargs: passed to :func:`make_env` (``device``, ``reward``, ``dynamics`` and any
            :class:`~fisher_rl.config.EnvConfig` / :class:`~fisher_rl.config.RewardConfig`
            field, e.g. ``start_jitter=2.0``).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 12.5}

    def __init__(
        self,
        scenario: Any = 1,
        n_agents: int = 2,
        seed: int | None = 0,
        render_mode: str | None = None,
        **kwargs: Any,
    ):
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"unsupported render_mode {render_mode!r}; expected None or one of "
                f"{self.metadata['render_modes']}"
            )
        if "num_envs" in kwargs:
            raise ValueError(
                "TrackingGymEnv is a single environment; num_envs cannot be set "
                "(use gymnasium.vector or the TorchRL env for batches)"
            )
        self.render_mode = render_mode
        self.torchrl_env: TrackingEnv = make_env(
            scenario, num_envs=1, n_agents=n_agents, seed=seed, **kwargs
        )
        env = self.torchrl_env
        self.n_agents = env.n_agents
        self.obs_dim = env.obs_dim
        if not math.isclose(1.0 / env.dt, self.metadata["render_fps"]):
            self.metadata = {**self.metadata, "render_fps": 1.0 / env.dt}
        self.observation_space = spaces.Box(
            -np.inf, np.inf, shape=(self.n_agents, self.obs_dim), dtype=np.float32
        )
        low = np.tile(np.array([0.0, -env.cfg.omega_max], dtype=np.float32), (self.n_agents, 1))
        high = np.tile(
            np.array([env.cfg.v_max, env.cfg.omega_max], dtype=np.float32), (self.n_agents, 1)
        )
        self.action_space = spaces.Box(low=low, high=high, dtype=np.float32)
        # the one input TensorDict of every step: we write the action into its buffer
        self._action = torch.zeros(1, self.n_agents, 2, device=env.device)
        self._step_in = TensorDict(
            {"agents": TensorDict({"action": self._action}, batch_size=(1, self.n_agents))},
            batch_size=(1,),
            device=env.device,
        )
        self._has_reset = False
        self._trail: list[np.ndarray] = []

    # ------------------------------------------------------------------ API
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Start an episode.  ``options`` is accepted for API compatibility; no option is
        defined, so a non-empty dict raises ``ValueError``."""
        super().reset(seed=seed)
        if options:
            raise ValueError(f"TrackingGymEnv.reset: unknown options {sorted(options)}")
        if seed is not None:
            self.torchrl_env.set_seed(int(seed))
        out = self.torchrl_env._reset(None)
        self._has_reset = True
        obs = self._obs(out)
        info = self._info(out)
        if self.render_mode == "rgb_array":
            self._trail = [info["auv_position"]]
        return obs, info

    def step(self, action) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """Apply ``action`` (``(n_agents, 2)`` ``[v, omega]``; clipped to the action box)."""
        if not self._has_reset:
            raise ResetNeeded("call reset() before step()")
        a = np.asarray(action, dtype=np.float32)
        if a.shape != (self.n_agents, 2):
            raise ValueError(f"action must have shape {(self.n_agents, 2)}, got {a.shape}")
        self._action[0].copy_(torch.from_numpy(np.ascontiguousarray(a)))
        # TrackingEnv._check_action raises ValueError on NaN/inf and clips to the bounds
        out = self.torchrl_env._step(self._step_in)
        obs = self._obs(out)
        info = self._info(out)
        agent_rewards = _np(out.get(("agents", "reward"))[0, :, 0])
        info["agent_rewards"] = agent_rewards
        reward = float(agent_rewards.mean(dtype=np.float64))
        terminated = bool(out.get("terminated")[0, 0])
        truncated = bool(out.get("truncated")[0, 0])
        if self.render_mode == "rgb_array":
            self._trail.append(info["auv_position"])
        return obs, reward, terminated, truncated, info

    def render(self):
        """The current frame (``render_mode="rgb_array"``): ``[H, W, 3]`` uint8; ``None`` when
        no render mode was set."""
        if self.render_mode is None:
            gymnasium.logger.warn(
                "TrackingGymEnv.render() called without a render_mode; pass "
                "render_mode='rgb_array' when creating the env."
            )
            return None
        if not self._has_reset:
            raise ResetNeeded("call reset() before render()")
        trail = np.stack(self._trail) if len(self._trail) > 1 else None
        return self.torchrl_env.render(0, trail)

    def close(self) -> None:
        """Drop the render trail (nothing else holds resources; safe to call twice)."""
        self._trail = []
        super().close()

    # ------------------------------------------------------------------ helpers
    @staticmethod
    def _obs(out: TensorDict) -> np.ndarray:
        obs = out.get(("agents", "observation"))[0].detach().cpu().numpy()
        # a fresh tensor at every call (never env state); float32 already
        return obs.astype(np.float32, copy=False)

    def _info(self, out: TensorDict) -> dict[str, Any]:
        agents = out.get("agents")
        target = out.get("target")
        return {
            "auv_position": _np(agents.get("position")[0]),
            "auv_heading": _np(agents.get("heading")[0, :, 0]),
            "auv_velocity": _np(agents.get("velocity")[0]),
            "target_position": _np(target.get("position")[0]),
            "target_velocity": _np(target.get("velocity")[0]),
            "time": float(out.get("time")[0, 0]),
        }


def register_gymnasium() -> None:
    """Register ``"fisher_rl/Tracking-v0"`` with its single-env ``entry_point`` and its batched
    ``vector_entry_point`` (idempotent: does nothing if already registered)."""
    if ENV_ID in gymnasium.registry:
        return
    gymnasium.register(id=ENV_ID, entry_point=_ENTRY_POINT, vector_entry_point=_VECTOR_ENTRY_POINT)
