"""A native Gymnasium vector env: ``num_envs`` copies of ``fisher_rl/Tracking-v0`` stepped by ONE
batched :class:`~fisher_rl.envs.tracking.TrackingEnv`.

Why: ``gymnasium.make_vec("fisher_rl/Tracking-v0", 1024)`` would otherwise fall back to
``SyncVectorEnv``, a Python loop over 1,024 single-env TorchRL steps. This class is the id's
``vector_entry_point``, so ``make_vec`` (``vectorization_mode=None`` or ``"vector_entry_point"``)
builds it; every ``step`` is one call of the batched kernel and one masked reset.

Each sub-env is exactly :class:`~fisher_rl.envs.gym_env.TrackingGymEnv`: the same spaces, the
reward (the mean of the AUVs' rewards), the same ``info`` keys, batched with Gymnasium's
``_<key>`` masks. Autoreset follows Gymnasium 1.x, chosen with ``autoreset_mode`` (a make_vec
keyword) and declared in ``metadata["autoreset_mode"]``:

* ``NEXT_STEP`` (Gymnasium's default): the step after an episode ends resets that env; it returns
  the first observation, reward 0 and no end flags (its action is ignored);
* ``SAME_STEP``: the ending step resets at once; ``info["final_obs"]`` (an object array, ``None``
  where no episode ended) and ``info["final_info"]`` hold what the ending step saw;
* ``DISABLED``: nothing resets by itself; ``reset(options={"reset_mask": mask})`` resets some envs.

Seeding: the envs share one batched random stream (start jitter, target speed, sensor noise), so
``reset(seed=s)`` seeds it with ``s``; with randomisation on, sub-env ``i`` does not draw what a
lone env seeded ``s + i`` would. Without randomisation (the default) every env matches it.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space
from tensordict import TensorDict

from .tracking import TrackingEnv, make_env

__all__ = ["TrackingVectorEnv"]

#: world-state keys of ``info``, as TrackingGymEnv names them
_WORLD = (
    "auv_position",
    "auv_heading",
    "auv_velocity",
    "target_position",
    "target_velocity",
    "time",
)


def _np(x: torch.Tensor) -> np.ndarray:
    """A numpy copy (never a view of env state)."""
    return np.array(x.detach().cpu().numpy(), copy=True)


class TrackingVectorEnv(VectorEnv):
    """``num_envs`` tracking envs as one Gymnasium ``VectorEnv`` (see module docstring).

    Args:
        num_envs: the number of sub-envs (>= 1).
        scenario, n_agents, seed, **kwargs: as :class:`~fisher_rl.envs.gym_env.TrackingGymEnv`
            (passed to :func:`~fisher_rl.envs.tracking.make_env`).
        autoreset_mode: an ``AutoresetMode`` or its value (``"NextStep"``, ``"SameStep"``,
            ``"Disabled"``).
        render_mode: only ``None`` (render one env with ``TrackingGymEnv``).
    """

    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP, "render_modes": []}

    def __init__(
        self,
        num_envs: int = 1,
        scenario: Any = 1,
        n_agents: int = 2,
        seed: int | None = 0,
        autoreset_mode: str | AutoresetMode = AutoresetMode.NEXT_STEP,
        render_mode: str | None = None,
        **kwargs: Any,
    ):
        try:
            mode = AutoresetMode(autoreset_mode)
        except ValueError:
            raise ValueError(
                f"autoreset_mode must be one of {[m.value for m in AutoresetMode]}, "
                f"got {autoreset_mode!r}"
            ) from None
        if render_mode is not None:
            raise ValueError(
                f"TrackingVectorEnv does not render (render_mode {render_mode!r}); "
                "render one env with gymnasium.make('fisher_rl/Tracking-v0', "
                "render_mode='rgb_array')"
            )
        self.autoreset_mode = mode
        self.render_mode = None
        self.torchrl_env: TrackingEnv = make_env(
            scenario, num_envs=num_envs, n_agents=n_agents, seed=seed, **kwargs
        )
        env = self.torchrl_env
        self.num_envs, self.n_agents = env.num_envs, env.n_agents
        self.metadata = {**self.metadata, "autoreset_mode": mode, "render_fps": 1.0 / env.dt}
        self.single_observation_space = spaces.Box(
            -np.inf, np.inf, shape=(self.n_agents, env.obs_dim), dtype=np.float32
        )
        low = np.tile(np.array([0.0, -env.cfg.omega_max], dtype=np.float32), (self.n_agents, 1))
        high = np.tile(
            np.array([env.cfg.v_max, env.cfg.omega_max], dtype=np.float32), (self.n_agents, 1)
        )
        self.single_action_space = spaces.Box(low=low, high=high, dtype=np.float32)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        b, n, dev = self.num_envs, self.n_agents, env.device
        # the input TensorDicts of every step and reset: actions and masks are written in place
        self._action = torch.zeros(b, n, 2, device=dev)
        self._stepping = torch.ones(b, 1, dtype=torch.bool, device=dev)
        self._resetting = torch.zeros(b, 1, dtype=torch.bool, device=dev)
        self._step_in = TensorDict(
            {
                "agents": TensorDict({"action": self._action}, batch_size=(b, n)),
                "_step": self._stepping,
            },
            batch_size=(b,),
            device=dev,
        )
        self._reset_in = TensorDict({"_reset": self._resetting}, batch_size=(b,), device=dev)
        self._ended = np.zeros(b, dtype=np.bool_)  # episodes that ended at the last step
        self._has_reset = False

    # ------------------------------------------------------------------ API
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Reset every env, or those of ``options["reset_mask"]`` (``(num_envs,)`` bool).

        ``seed`` is one int (the batched stream's seed) or None; a list of seeds is refused,
        since the envs share one stream."""
        if seed is not None and not isinstance(seed, (int, np.integer)):
            raise ValueError(
                f"TrackingVectorEnv.reset: seed must be one int (the envs share one "
                f"random stream), got {seed!r}"
            )
        options = dict(options or {})
        mask = options.pop("reset_mask", None)
        if options:
            raise ValueError(f"TrackingVectorEnv.reset: unknown options {sorted(options)}")
        super().reset(seed=None if seed is None else int(seed))
        if seed is not None:
            self.torchrl_env.set_seed(int(seed))
        if mask is None:
            out = self.torchrl_env._reset(None)
            self._ended[:] = False
        else:
            mask = self._check_mask(mask)
            out = self._reset_where(mask)
            self._ended &= ~mask
        self._has_reset = True
        info = self._world_info(out)
        if mask is not None:  # as Gymnasium's vector envs: the info of the envs that reset
            info = {
                k: (
                    mask.copy()
                    if k.startswith("_")
                    else np.where(_rows(mask, v), v, np.zeros_like(v))
                )
                for k, v in info.items()
            }
        return _np(out.get(("agents", "observation"))), info

    def step(
        self, actions
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        """One batched step of every env; ``actions`` is ``(num_envs, n_agents, 2)``."""
        if not self._has_reset:
            raise ValueError("TrackingVectorEnv: call reset() before step()")
        a = np.asarray(actions, dtype=np.float32)
        if a.shape != self.action_space.shape:
            raise ValueError(f"actions must have shape {self.action_space.shape}, got {a.shape}")
        if self.autoreset_mode == AutoresetMode.DISABLED and self._ended.any():
            raise ValueError(
                f"envs {np.flatnonzero(self._ended).tolist()} ended: reset them with "
                "reset(options={'reset_mask': mask}) before stepping (autoreset disabled)"
            )
        self._action.copy_(torch.from_numpy(np.ascontiguousarray(a)))
        restart = self._ended.copy() if self.autoreset_mode == AutoresetMode.NEXT_STEP else None
        if restart is not None and restart.any():
            self._stepping.copy_(torch.from_numpy(~restart).view(-1, 1))
            out = self.torchrl_env._step(self._step_in)  # the restarting envs keep their state
            self._stepping.fill_(True)
        else:
            out = self.torchrl_env._step(self._step_in)
        agent_rewards = _np(out.get(("agents", "reward"))[..., 0])
        terminated = _np(out.get("terminated")[:, 0])
        truncated = _np(out.get("truncated")[:, 0])
        obs = _np(out.get(("agents", "observation")))
        info = self._world_info(out)
        stepped = np.ones(self.num_envs, dtype=np.bool_)  # envs whose info is this step's
        if restart is not None and restart.any():
            reset_out = self._reset_where(restart)
            obs[restart] = _np(reset_out.get(("agents", "observation")))[restart]
            info = self._merge(info, self._world_info(reset_out), restart)
            agent_rewards[restart] = 0.0
            terminated[restart] = truncated[restart] = False
            stepped = ~restart
        ended = terminated | truncated
        if self.autoreset_mode == AutoresetMode.SAME_STEP and ended.any():
            final_info = {**{k: info[k] for k in _WORLD}, "agent_rewards": agent_rewards.copy()}
            final_info = {
                **{
                    k: np.where(_rows(ended, v), v, np.zeros_like(v)) for k, v in final_info.items()
                },
                **{f"_{k}": ended.copy() for k in final_info},
            }
            final_obs = np.full(self.num_envs, None, dtype=object)
            final_obs[ended] = _object_rows(obs[ended])
            reset_out = self._reset_where(ended)
            obs[ended] = _np(reset_out.get(("agents", "observation")))[ended]
            info = self._merge(info, self._world_info(reset_out), ended)
            stepped = ~ended
            info.update(
                final_obs=final_obs,
                _final_obs=ended.copy(),
                final_info=final_info,
                _final_info=ended.copy(),
            )
        if stepped.any():  # the envs that reset report their reset's info, which has no rewards
            info["agent_rewards"] = np.where(stepped[:, None], agent_rewards, np.float32(0.0))
            info["_agent_rewards"] = stepped
        self._ended = ended
        rewards = agent_rewards.mean(axis=-1, dtype=np.float64)  # 0 where NEXT_STEP restarted
        return obs, rewards, terminated, truncated, info

    def close_extras(self, **kwargs: Any) -> None:
        """Nothing to release (the envs are tensors)."""

    # ------------------------------------------------------------------ helpers
    def _check_mask(self, mask) -> np.ndarray:
        if (
            not isinstance(mask, np.ndarray)
            or mask.dtype != np.bool_
            or mask.shape != (self.num_envs,)
        ):
            raise ValueError(
                f"options['reset_mask'] must be a numpy bool array of shape ({self.num_envs},), "
                f"got {type(mask).__name__} {getattr(mask, 'dtype', '')} "
                f"{getattr(mask, 'shape', '')}"
            )
        if not mask.any():
            raise ValueError("options['reset_mask'] selects no env")
        return mask

    def _reset_where(self, mask: np.ndarray):
        """The batched env after resetting the envs of ``mask`` (one masked reset)."""
        self._resetting.copy_(torch.from_numpy(mask).view(-1, 1))
        return self.torchrl_env._reset(self._reset_in)

    def _world_info(self, out: TensorDict) -> dict[str, np.ndarray]:
        """The world state of every env, with all-true ``_<key>`` masks."""
        agents, target = out.get("agents"), out.get("target")
        info = {
            "auv_position": _np(agents.get("position")),
            "auv_heading": _np(agents.get("heading")[..., 0]),
            "auv_velocity": _np(agents.get("velocity")),
            "target_position": _np(target.get("position")),
            "target_velocity": _np(target.get("velocity")),
            "time": _np(out.get("time")[:, 0]).astype(np.float64),
        }
        ones = np.ones(self.num_envs, dtype=np.bool_)
        return {**info, **{f"_{k}": ones.copy() for k in _WORLD}}

    @staticmethod
    def _merge(info: dict, fresh: dict, rows: np.ndarray) -> dict:
        """``info`` with the world state of ``rows`` taken from ``fresh``."""
        return {
            k: np.where(_rows(rows, v), fresh[k], v) if not k.startswith("_") else v
            for k, v in info.items()
        }


def _object_rows(x: np.ndarray) -> np.ndarray:
    """``x`` ``(k, ...)`` as a ``(k,)`` object array of its rows: Gymnasium's layout of
    ``final_obs`` (a trailing ``None`` keeps numpy from stacking the rows back)."""
    return np.array([*x, None], dtype=object)[:-1]


def _rows(mask: np.ndarray, like: np.ndarray) -> np.ndarray:
    """``mask`` ``(B,)`` shaped to broadcast over ``like`` ``(B, ...)``."""
    return mask.reshape(mask.shape + (1,) * (like.ndim - 1))
