"""MAIGDT's data: the offline datasets it trains on and the expert episode it conditions on.

Both are MCAP datasets read with :func:`fisher_rl.data.read_dataset`; this module checks them
against the env (number of AUVs, observation layout, scenario) and the slice length a training
sequence needs, with one-line errors naming the file.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Mapping

import torch
from tensordict import TensorDictBase

from ..data import dataset_info, read_dataset, slice_starts
from ..envs.metrics import closest_obstacle_edge
from ..envs.mirror import mirror_action, mirror_observation
from .common import ACTION_KEY, OBS_KEY, OWN_VELOCITY_KEY, PERTURBED_KEY

__all__ = [
    "DATA_KEYS",
    "DROP_KEY",
    "SOURCE_KEY",
    "slice_start_weights",
    "episode_returns",
    "read_offline_datasets",
    "with_mirror_images",
    "episode_scores",
    "keep_best_episodes",
    "unsafe_steps",
    "drop_flagged_steps",
    "conditioning_trajectory",
]

DATA_KEYS = [OBS_KEY, ACTION_KEY, "episode", ("next", "agents", "reward")]
POSITION_KEY = ("next", "agents", "position")
#: per-step index of the file a step of :func:`read_offline_datasets` came from (in ``paths`` order)
SOURCE_KEY = "source"
#: per-step flag of :func:`read_offline_datasets`: a step not to imitate (unsafe with
#: ``unsafe_lead_s``, or perturbed in a burst-noise file), consumed by :func:`drop_flagged_steps`
DROP_KEY = "drop"


def _episode_bounds(ep: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Ids and lengths of the contiguous episode runs of a flat ``"episode"`` column."""
    ep = ep.reshape(-1)
    change = torch.nonzero(ep[1:] != ep[:-1]).flatten() + 1
    starts = torch.cat([torch.zeros(1, dtype=torch.long), change])
    ends = torch.cat([change, torch.tensor([len(ep)])])
    return ep[starts], ends - starts


def episode_returns(td: TensorDictBase) -> torch.Tensor:
    """``[n_episodes, N]`` env return of every AUV per episode of a flat TED dataset."""
    ep = td.get("episode").reshape(-1)
    _, inverse = torch.unique_consecutive(ep, return_inverse=True)
    rew = td.get(("next", "agents", "reward")).squeeze(-1)  # [T, N]
    out = torch.zeros(int(inverse.max()) + 1, rew.shape[-1], dtype=rew.dtype)
    return out.index_add_(0, inverse, rew)


def unsafe_steps(
    episode: torch.Tensor, clearance: torch.Tensor, d_safe: float, lead: int
) -> torch.Tensor:
    """``[T]`` bool: the steps of a flat dataset (``episode`` ids ``[T]``, ``clearance`` ``[T]``:
    the AUVs' distance to the nearest obstacle edge after the step) at which the team is inside
    ``d_safe`` or will be within the next ``lead`` steps of the same episode."""
    t = torch.arange(len(episode))
    inside = clearance < d_safe
    # the index of the next step inside d_safe at or after t (len(episode) when there is none)
    nxt = torch.where(inside, t, torch.full_like(t, len(episode))).flip(0).cummin(0).values.flip(0)
    same = episode[nxt.clamp(max=len(episode) - 1)] == episode
    return (nxt - t <= lead) & (nxt < len(episode)) & same


def drop_flagged_steps(td: TensorDictBase) -> tuple[TensorDictBase, dict]:
    """``td`` without its :data:`DROP_KEY` steps, each remaining run of consecutive steps of an
    episode under a new episode id (so that no training slice spans a removed stretch), and a
    summary (steps and episodes before and after)."""
    drop = td.get(DROP_KEY).reshape(-1)
    ep = td.get("episode").reshape(-1)
    keep = ~drop
    first = torch.ones_like(keep)
    # a run starts at an episode start or after a dropped step
    first[1:] = (ep[1:] != ep[:-1]) | drop[:-1]
    run = torch.cumsum(first & keep, 0) - 1
    out = td[keep].exclude(DROP_KEY)
    out.set("episode", run[keep].reshape(out.get("episode").shape).to(td.get("episode").dtype))
    summary = {
        "steps": len(ep),
        "steps_kept": int(keep.sum()),
        "episodes": int(torch.unique(ep).numel()),
        "episodes_touched": int(torch.unique(ep[drop]).numel()),
        "runs": int(torch.unique(run[keep]).numel()),
    }
    return out, summary


def read_offline_datasets(
    paths, cfg, n_agents: int, obs_dim: int, unsafe_lead_s: float | None = None, d_safe: float = 8.0
) -> tuple[TensorDictBase, list]:
    """The union of the datasets at ``paths`` (observations, actions, episode ids renumbered so
    that no two files share an id, rewards for the logs only) and one ``(path, meta, returns)``
    per file.  Refuses a file whose episodes are all shorter than the ``2K - 1`` steps a training
    slice needs, or whose per-step shapes are not ``[N, obs]``; warns about short episodes.

    Every step carries :data:`DROP_KEY` (for :func:`drop_flagged_steps`) when any file has steps
    not to imitate: with ``unsafe_lead_s``, the unsafe ones (:func:`unsafe_steps` with the file's
    own obstacles and ``dt``, ``lead = unsafe_lead_s / dt``), in files of executed actions only,
    as a DART file (``action_label: clean``) labels even its unsafe states with the expert's
    corrections, which are what it is there to teach; and in burst-noise files (metadata
    ``noise_burst > 0``) of executed actions the perturbed steps, whose actions are the noise's
    or a driver's (with clean labels they are the expert's, and kept)."""
    if unsafe_lead_s is not None and unsafe_lead_s < 0:
        raise ValueError(
            f"unsafe_lead_s must be >= 0 seconds (None: keep every step), got {unsafe_lead_s}"
        )
    parts, infos, offset = [], [], 0
    need = cfg.slice_len
    own_velocity = bool(getattr(cfg, "own_velocity", False))
    keys = (
        DATA_KEYS
        + ([POSITION_KEY] if unsafe_lead_s is not None else [])
        + ([OWN_VELOCITY_KEY] if own_velocity else [])
    )
    for path in paths:
        info = dataset_info(path).metadata
        bursts = (
            int(info.get("noise_burst", 0) or 0) > 0
            and info.get("action_label", "executed") != "clean"
        )
        td, meta = read_dataset(
            path, keys=keys + ([PERTURBED_KEY] if bursts else []), with_metadata=True
        )
        obs = td.get(OBS_KEY)
        if tuple(obs.shape[1:]) != (n_agents, obs_dim):
            raise ValueError(
                f"{path}: observations are {list(obs.shape[1:])} per step, the env's are "
                f"{[n_agents, obs_dim]} (another number of AUVs or observation layout)"
            )
        if own_velocity:
            # the networks' state: the observation and the body velocity (MAIGDTConfig.own_velocity)
            td.set(OBS_KEY, torch.cat((obs, td.get(OWN_VELOCITY_KEY)), dim=-1))
            td = td.exclude(OWN_VELOCITY_KEY)
        ids, lengths = _episode_bounds(td.get("episode"))
        short = lengths < need
        if bool(short.all()):
            listed = ", ".join(
                f"{int(i)} ({int(n)} steps)" for i, n in zip(ids[:5], lengths[:5], strict=True)
            )
            raise ValueError(
                f"{path}: every episode is shorter than the {need} steps (2K-1+phi_offset, "
                f"K={cfg.context}) a MAIGDT training slice needs: episodes "
                f"{listed}{' ...' if len(ids) > 5 else ''}"
            )
        if bool(short.any()):
            listed = ", ".join(str(int(i)) for i in ids[short][:10])
            warnings.warn(
                f"{path}: {int(short.sum())} episode(s) shorter than {need} steps "
                f"(2K-1+phi_offset) are never sampled: {listed}",
                stacklevel=2,
            )
        ep = td.get("episode").reshape(-1)
        _, inverse = torch.unique_consecutive(ep, return_inverse=True)
        td.set("episode", inverse + offset)
        offset += int(inverse.max()) + 1
        drop = (
            td.get(PERTURBED_KEY).reshape(-1)
            if bursts
            else torch.zeros(td.shape[0], dtype=torch.bool)
        )
        td = td.exclude(PERTURBED_KEY)
        if unsafe_lead_s is not None:
            if meta.get("action_label", "executed") != "clean":
                scen = meta.get("scenario")
                obstacles = torch.tensor(
                    scen.get("obstacles", []) if isinstance(scen, Mapping) else [],
                    dtype=torch.float32,
                ).reshape(-1, 3)
                clearance = closest_obstacle_edge(td.get(POSITION_KEY).float(), obstacles)
                lead = round(unsafe_lead_s / float(meta.get("dt", 0.08)))
                drop = drop | unsafe_steps(inverse, clearance, d_safe, lead)
            td = td.exclude(POSITION_KEY)
        td.set(DROP_KEY, drop)
        td.set(SOURCE_KEY, torch.full((td.shape[0],), len(infos), dtype=torch.long))
        infos.append((str(path), meta, episode_returns(td)))
        parts.append(td)
    out = torch.cat(parts, 0) if len(parts) > 1 else parts[0]
    if not bool(out.get(DROP_KEY).any()) and unsafe_lead_s is None:
        out = out.exclude(DROP_KEY)  # nothing to drop: the union as it was
    return out, infos


def slice_start_weights(td: TensorDictBase, sampling: str, slice_len: int) -> torch.Tensor | None:
    """Per-step start weights for :func:`~fisher_rl.data.load_sequences`
    (``MAIGDTConfig.sampling``): None for ``episode`` (SliceSampler's uniform episodes); 1 at every
    possible start for ``step``; for ``file``, 1 / (the possible starts of the step's file,
    :data:`SOURCE_KEY`), so that each file is drawn equally often whatever its
    episodes' number and length."""
    if sampling == "episode":
        return None
    ok = slice_starts(td.get("episode"), slice_len).double()
    if sampling == "step":
        return ok
    if sampling != "file":
        raise ValueError(f"sampling must be one of episode, step, file; got {sampling!r}")
    src = td.get(SOURCE_KEY).reshape(-1)
    per_file = torch.zeros(int(src.max()) + 1, dtype=torch.float64).index_add_(0, src, ok)
    return ok / per_file[src].clamp_min(1.0)


def episode_scores(td: TensorDictBase, score_fn, chunk: int = 65536) -> torch.Tensor:
    """``[n_episodes]`` mean of ``score_fn(steps) -> [steps, ...]`` over each episode's steps
    (and whatever other dims it returns), in episode order; ``score_fn`` runs on chunks."""
    ep = td.get("episode").reshape(-1)
    _, inverse = torch.unique_consecutive(ep, return_inverse=True)
    with torch.no_grad():
        per_step = torch.cat(
            [
                score_fn(td[i : i + chunk]).reshape(min(chunk, len(ep) - i), -1).mean(-1)
                for i in range(0, len(ep), chunk)
            ]
        )
    n = int(inverse.max()) + 1
    total = torch.zeros(n, dtype=per_step.dtype).index_add_(0, inverse, per_step)
    return total / torch.bincount(inverse, minlength=n).to(per_step.dtype)


def keep_best_episodes(
    td: TensorDictBase, scores: torch.Tensor, fraction: float
) -> tuple[TensorDictBase, torch.Tensor]:
    """The steps of the ``ceil(fraction x n)`` episodes of ``td`` with the highest ``scores``
    (``[n_episodes]``, episode order), and the boolean ``[n_episodes]`` mask of those kept."""
    if not 0 < fraction <= 1:
        raise ValueError(f"fraction of episodes to keep must be in (0, 1], got {fraction}")
    ep = td.get("episode").reshape(-1)
    _, inverse = torch.unique_consecutive(ep, return_inverse=True)
    n = int(inverse.max()) + 1
    if scores.shape != (n,):
        raise ValueError(f"{list(scores.shape)} episode scores for {n} episodes")
    kept = torch.zeros(n, dtype=torch.bool)
    kept[scores.argsort(descending=True)[: math.ceil(fraction * n)]] = True
    return td[kept[inverse]], kept


def with_mirror_images(td: TensorDictBase) -> TensorDictBase:
    """``td`` (flat, :data:`DATA_KEYS`) followed by the mirror image of every episode about the
    x-axis (:mod:`fisher_rl.envs.mirror`: observations and actions mirrored, AUVs reversed), under
    new episode ids: twice the episodes, each one valid in the mirrored world."""
    image = td.clone()
    image.set(OBS_KEY, mirror_observation(td.get(OBS_KEY)))
    image.set(ACTION_KEY, mirror_action(td.get(ACTION_KEY)))
    reward = td.get(("next", "agents", "reward"), None)
    if reward is not None:
        image.set(("next", "agents", "reward"), reward.flip(-2))
    ep = td.get("episode")
    image.set("episode", ep + int(ep.max()) + 1)
    return torch.cat([td, image], 0)


def conditioning_trajectory(
    path, env, episode: int | None = None, own_velocity: bool = False
) -> tuple[torch.Tensor, dict]:
    """The observations ``[T, N, obs]`` of one episode of the expert file ``path`` for ``env``
    (``episode``: its index in file order; None: the episode with the highest mean return),
    followed by the body velocities ``[u, v, r]`` with ``own_velocity`` (``[T, N, obs + 3]``).

    Refuses, with one line naming the file, an expert file recorded in another scenario (its
    ``metadata["scenario"]["name"]``) or with another number of AUVs / observation layout."""
    td, meta = read_dataset(
        path, keys=DATA_KEYS + ([OWN_VELOCITY_KEY] if own_velocity else []), with_metadata=True
    )
    scen = meta.get("scenario")
    name = scen.get("name") if isinstance(scen, Mapping) else scen
    if name is not None and str(name) != env.scenario.name:
        raise ValueError(
            f"{path}: expert trajectory of scenario {name!r}, but the env's scenario is "
            f"{env.scenario.name!r}"
        )
    n = meta.get("n_agents")
    obs = td.get(OBS_KEY)
    if (n is not None and int(n) != env.n_agents) or tuple(obs.shape[1:]) != (
        env.n_agents,
        env.obs_dim,
    ):
        raise ValueError(
            f"{path}: expert trajectory of {n if n is not None else obs.shape[1]} AUVs with "
            f"observations {list(obs.shape[1:])}, the env has {env.n_agents} AUVs with "
            f"{[env.n_agents, env.obs_dim]}"
        )
    ep = td.get("episode").reshape(-1)
    ids, _ = _episode_bounds(ep)
    if episode is None:
        episode = int(episode_returns(td).mean(-1).argmax())
    if not 0 <= episode < len(ids):
        raise ValueError(
            f"{path}: condition_episode={episode} but the file holds {len(ids)} episodes"
        )
    _, inverse = torch.unique_consecutive(ep, return_inverse=True)
    if own_velocity:
        obs = torch.cat((obs, td.get(OWN_VELOCITY_KEY)), dim=-1)
    return obs[inverse == episode].clone(), meta
