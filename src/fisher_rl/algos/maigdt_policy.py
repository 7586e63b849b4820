"""MAIGDT in execution: the rolling context of every env and AUV in a batched ``TrackingEnv``.

:class:`MAIGDTPolicy` executes the model in a batched ``TrackingEnv``: per env it keeps the last
``K`` (z, s, a) of each AUV (a left-aligned window, so early steps see a prefix exactly as in a
training window), restarts it where the env was reset, and recomputes the context's ``z`` from
the expert observations of the slice the context sits in (``t - p .. t - p + 2K - 2`` at context
position ``p``, indices clamped at the trajectory's end), just as in training.
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase

from .common import ACTION_KEY, OBS_KEY, OWN_VELOCITY_KEY, episode_start_mask

__all__ = ["MAIGDTPolicy"]


class MAIGDTPolicy(TensorDictModuleBase):
    """The env policy: ``("agents", "observation")`` -> ``("agents", "action")``, conditioned on
    ``expert_obs`` ``[T, N, obs]`` (one expert episode's observations).

    Per env it keeps the last ``K`` steps of (s, a) for every AUV.  A step is a reset when
    ``"is_init"`` is set (TorchRL's ``InitTracker``), else when ``"step_count"`` or the
    ``TrackingEnv``'s ``"time"`` is 0 (its value right after a reset); a batch of another size
    also restarts every env.  At env step ``t`` (counted since the env's reset) with the current
    step at context position ``p``, Φ reads the expert observations ``t - p .. t - p + 2K - 2``
    (clamped at ``T - 1``; shifted by ``phi_offset``): the training slice the context would have
    come from.  Always deterministic (the model
    runs in eval mode); call :meth:`reset` to forget all contexts.
    """

    def __init__(
        self, model: torch.nn.Module, expert_obs: torch.Tensor, *, name: str = "expert trajectory"
    ):
        super().__init__()
        self.in_keys = [OBS_KEY]
        self.out_keys = [ACTION_KEY]
        self.model = model
        expert_obs = torch.as_tensor(expert_obs, dtype=torch.float32)
        want = (model.n_agents, model.obs_dim)
        if expert_obs.dim() != 3 or tuple(expert_obs.shape[1:]) != want or expert_obs.shape[0] < 1:
            raise ValueError(
                f"{name}: conditioning trajectory has shape {list(expert_obs.shape)}, expected "
                f"[T, {want[0]}, {want[1]}] (T >= 1 steps of {want[0]} AUVs): "
                "another number of AUVs or observation layout"
            )
        self.register_buffer("expert_obs", expert_obs.clone())
        self.state: dict[str, torch.Tensor] | None = None

    def reset(self) -> None:
        self.state = None

    def _alloc(self, e: int, device) -> dict:
        m, k = self.model, self.model.context
        n = m.n_agents
        return {
            "s": torch.zeros(e, n, k, m.obs_dim, device=device),
            "a": torch.zeros(e, n, k, m.act_dim, device=device),
            "len": torch.zeros(e, dtype=torch.long, device=device),
            "t": torch.zeros(e, dtype=torch.long, device=device),
        }

    @torch.no_grad()
    def forward(self, td: TensorDictBase) -> TensorDictBase:
        m, k = self.model, self.model.context
        obs = td.get(OBS_KEY)
        lead = obs.shape[:-2]
        obs = obs.reshape(-1, m.n_agents, m.env_obs_dim)
        if m.cfg.own_velocity:
            obs = torch.cat(
                (obs, td.get(OWN_VELOCITY_KEY).reshape(-1, m.n_agents, m.obs_dim - m.env_obs_dim)),
                dim=-1,
            )
        e, dev = obs.shape[0], obs.device
        reset = episode_start_mask(td, e)
        st = self.state
        if st is None or st["s"].shape[0] != e or st["s"].device != dev:
            st = self.state = self._alloc(e, dev)
            reset = torch.ones(e, dtype=torch.bool, device=dev)
        elif reset is None:
            reset = torch.zeros(e, dtype=torch.bool, device=dev)
        if m.training:
            m.eval()
        r4 = reset.view(e, 1, 1, 1)
        length = st["len"].masked_fill(reset, 0)
        t = st["t"].masked_fill(reset, 0)
        full = (length >= k).view(e, 1, 1, 1)
        ctx = {}
        for name in ("s", "a"):  # drop the contexts of reset envs, slide full ones left by one
            x = st[name].masked_fill(r4, 0.0)
            ctx[name] = torch.where(full, x.roll(-1, dims=2), x)
        pos = length.clamp(max=k - 1)
        rows = torch.arange(e, device=dev)
        start = t - pos + m.cfg.phi_offset
        idx = (start.unsqueeze(1) + torch.arange(2 * k - 1, device=dev)).clamp(
            max=self.expert_obs.shape[0] - 1
        )
        z = m.z(self.expert_obs.to(dev)[idx].transpose(1, 2))  # [E, 2K-1, N, obs] -> [E, N, K, z]
        ctx["s"][rows, :, pos] = obs
        ctx["a"][rows, :, pos] = 0.0  # not yet known; the causal mask hides it from the prediction
        pred = m.predict(z, ctx["s"], ctx["a"])  # [E, N, K, 2]
        action = pred[rows, :, pos]
        ctx["a"][rows, :, pos] = action
        st.update(ctx)
        st["len"] = (length + 1).clamp(max=k)
        st["t"] = t + 1
        td.set(ACTION_KEY, action.reshape(*lead, m.n_agents, m.act_dim))
        return td
