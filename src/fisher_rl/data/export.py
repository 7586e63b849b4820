"""A dataset's episodes for offline-RL tools outside TorchRL: a Minari dataset and a D4RL-style
``.npz``.

Why: Minari (``minari.load_dataset``) and D4RL-style loaders are how most offline-RL code reads
data. Both hold the joint problem of :class:`~fisher_rl.envs.gym_env.TrackingGymEnv` (the Gymnasium
env ``fisher_rl/Tracking-v0``): per step, all AUVs' observations ``[N, obs]`` and actions
``[N, 2]``, the reward as the mean of the AUVs' rewards, and the episode's end flags.

* :func:`episode_arrays`: the numpy arrays of a TED-layout TensorDict (what
  :func:`~fisher_rl.data.read_dataset` returns), checked to be whole trajectories: inside an
  episode, each step's observation is the previous step's next observation.
* :func:`write_d4rl_npz`: ``observations``, ``actions``, ``rewards``, ``terminals``,
  ``timeouts`` (D4RL's names), plus ``next_observations``, ``agent_rewards`` ``[T, N]`` and
  ``episode``; observations and actions flattened per step (``[T, N * obs]``, ``[T, N * 2]``,
  AUV-major, so ``reshape(T, N, -1)`` restores them). Written to a temporary name, then renamed.
* :func:`write_minari`: one Minari episode per dataset episode, ``T + 1`` observations (the last
  is the final next observation), with the Gymnasium env spec that
  ``MinariDataset.recover_environment()`` makes. The dataset is built under a temporary Minari
  root beside the target and moved into place when complete.
"""

from __future__ import annotations

import os
import shutil
import warnings
from pathlib import Path

import numpy as np
import torch
from tensordict import TensorDictBase

from ..utils.io import atomic_path
from .mcap_layout import DatasetError

__all__ = ["episode_arrays", "write_d4rl_npz", "write_minari"]

_KEYS = {
    "observations": ("agents", "observation"),
    "next_observations": ("next", "agents", "observation"),
    "actions": ("agents", "action"),
    "agent_rewards": ("next", "agents", "reward"),
    "terminals": ("next", "terminated"),
    "timeouts": ("next", "truncated"),
}


def episode_arrays(td: TensorDictBase, source: str = "dataset") -> dict[str, np.ndarray]:
    """The step arrays of ``td`` (TED layout, ``batch_size [T]``) and its episodes' ``starts`` and
    ``lengths``; a missing key or a broken trajectory is a :class:`DatasetError` naming
    ``source``."""
    keys = set(td.keys(include_nested=True, leaves_only=True))
    missing = [k for k in ("episode", *_KEYS.values()) if k not in keys]
    if missing:
        raise DatasetError(f"{source}: cannot export without {missing}")
    out = {name: td.get(key).detach().cpu() for name, key in _KEYS.items()}
    episode = td.get("episode").reshape(-1)
    ids, lengths = torch.unique_consecutive(episode, return_counts=True)
    starts = torch.cumsum(lengths, 0) - lengths
    inside = episode[1:] == episode[:-1]
    chained = (out["observations"][1:] == out["next_observations"][:-1]).flatten(1).all(-1)
    broken = torch.nonzero(inside & ~chained)
    if len(broken):
        t = int(broken[0]) + 1
        raise DatasetError(
            f"{source}: episode {int(episode[t])} is not one trajectory: the observation at "
            f"row {t} is not the previous row's next observation"
        )
    arrays = {name: v.numpy() for name, v in out.items()}
    arrays["agent_rewards"] = arrays["agent_rewards"][..., 0]
    arrays["terminals"] = arrays["terminals"].reshape(-1).astype(np.bool_)
    arrays["timeouts"] = arrays["timeouts"].reshape(-1).astype(np.bool_)
    # the Gymnasium env's reward: the AUVs' mean, summed in float64 as TrackingGymEnv does
    arrays["rewards"] = arrays["agent_rewards"].mean(axis=-1, dtype=np.float64)
    arrays["episode"] = episode.numpy()
    arrays["starts"], arrays["lengths"], arrays["ids"] = (
        starts.numpy(),
        lengths.numpy(),
        ids.numpy(),
    )
    return arrays


def write_d4rl_npz(path, arrays: dict[str, np.ndarray], *, overwrite: bool = False) -> Path:
    """``arrays`` (from :func:`episode_arrays`) as a D4RL-style ``.npz`` at ``path``."""
    path = Path(path)
    if path.exists() and not overwrite:
        raise FileExistsError(f"{path} exists; pass export.overwrite=true to replace it")
    t = len(arrays["rewards"])
    flat = {
        "observations": arrays["observations"].reshape(t, -1),
        "next_observations": arrays["next_observations"].reshape(t, -1),
        "actions": arrays["actions"].reshape(t, -1),
        "rewards": arrays["rewards"].astype(np.float32),
        "terminals": arrays["terminals"],
        "timeouts": arrays["timeouts"],
        "agent_rewards": arrays["agent_rewards"],
        "episode": arrays["episode"],
    }
    with atomic_path(path) as tmp, open(tmp, "wb") as f:
        np.savez(f, **flat)
    return path


def write_minari(
    dataset_id: str,
    arrays: dict[str, np.ndarray],
    env_spec,
    root,
    *,
    algorithm_name: str,
    description: str,
    requirements: list[str],
    ref_scores: tuple[float, float] | None = None,
    overwrite: bool = False,
) -> Path:
    """Write ``arrays`` (from :func:`episode_arrays`) as the Minari dataset ``dataset_id`` under the
    local Minari root ``root``, with ``env_spec`` (a Gymnasium ``EnvSpec``) as its env and its
    evaluation env; ``ref_scores`` is ``(random, expert)`` mean returns, for
    ``minari.get_normalized_score``. Returns the dataset's directory."""
    import minari
    from minari.data_collector import EpisodeBuffer
    from minari.dataset.minari_dataset import parse_dataset_id
    from minari.namespace import create_namespace, list_local_namespaces

    try:
        namespace, _, _ = parse_dataset_id(dataset_id)
    except ValueError as err:
        raise ValueError(f"export.dataset_id: {err}") from None
    root = Path(root).resolve()  # Minari joins relative roots onto themselves
    final = root / dataset_id
    if final.exists() and not overwrite:
        raise FileExistsError(
            f"{final}: Minari dataset {dataset_id} exists; pass export.overwrite=true to replace it"
        )
    episodes = []
    for i, (start, n) in enumerate(
        zip(arrays["starts"].tolist(), arrays["lengths"].tolist(), strict=True)
    ):
        steps = slice(start, start + n)
        observations = np.concatenate(
            [arrays["observations"][steps], arrays["next_observations"][start + n - 1][None]]
        )
        episodes.append(
            EpisodeBuffer(
                id=i,
                observations=observations,
                actions=arrays["actions"][steps],
                rewards=arrays["rewards"][steps],
                terminations=arrays["terminals"][steps],
                truncations=arrays["timeouts"][steps],
            )
        )
    staging = root / f".{final.name}.tmp-{os.getpid()}"
    shutil.rmtree(staging, ignore_errors=True)
    saved = os.environ.get("MINARI_DATASETS_PATH")
    os.environ["MINARI_DATASETS_PATH"] = str(staging)  # Minari writes under the root it is given
    try:
        with warnings.catch_warnings():
            warnings.filterwarnings(
                "ignore", message=r".*(code_permalink|author|author_email)` is set to None"
            )
            minari.create_dataset_from_buffers(
                dataset_id,
                episodes,
                env=env_spec,
                eval_env=env_spec,
                algorithm_name=algorithm_name,
                author="fisher_rl",
                description=description,
                requirements=requirements,
                ref_min_score=None if ref_scores is None else ref_scores[0],
                ref_max_score=None if ref_scores is None else ref_scores[1],
            )
        os.environ["MINARI_DATASETS_PATH"] = str(root)
        if namespace is not None and namespace not in list_local_namespaces():
            create_namespace(namespace)
        final.parent.mkdir(parents=True, exist_ok=True)
        if final.exists():
            shutil.rmtree(final)
        os.replace(staging / dataset_id, final)
    finally:
        shutil.rmtree(staging, ignore_errors=True)
        if saved is None:
            os.environ.pop("MINARI_DATASETS_PATH", None)
        else:
            os.environ["MINARI_DATASETS_PATH"] = saved
    return final
