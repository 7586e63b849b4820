"""The TorchRL ``Collector`` of a training run, and the episodes in flight that exact resume needs.

TorchRL 0.14's public ``Collector.state_dict()`` holds the env's transforms and the frame count,
not the last step of every env (the collector's ``carrier``): a collector rebuilt from it restarts
every episode. Resuming a run bit-identically needs that step, so this adapter is the one place
that reads and writes it; :func:`carrier_state` / :func:`restore_carrier` are checked against a
collector that was never stopped (``tests/test_collection.py``).
"""

from __future__ import annotations

from tensordict import TensorDictBase
from torchrl.collectors import Collector

__all__ = ["make_collector", "carrier_state", "restore_carrier"]


def make_collector(env, policy, frames_per_batch: int, init_random_frames: int = 0) -> Collector:
    """An endless collector of ``frames_per_batch`` frames per batch (all envs together), the first
    ``init_random_frames`` from uniformly random actions."""
    return Collector(
        env,
        policy,
        frames_per_batch=frames_per_batch,
        total_frames=-1,
        init_random_frames=init_random_frames or None,
        auto_register_policy_transforms=False,
    )


def _carrier(collector: Collector) -> TensorDictBase:
    carrier = getattr(collector, "_carrier", None)  # where torchrl 0.14 keeps the last step
    if carrier is None:
        raise RuntimeError(
            "this torchrl Collector keeps no '_carrier': exact resume needs torchrl 0.14"
        )
    return carrier


def carrier_state(collector: Collector) -> TensorDictBase:
    """A copy of the collector's last step of every env (the observations of
    the episodes in flight)."""
    return _carrier(collector).clone()


def restore_carrier(collector: Collector, carrier: TensorDictBase) -> None:
    """Make ``collector`` continue from ``carrier`` (what :func:`carrier_state` saved)."""
    current = _carrier(collector)
    if carrier.batch_size != current.batch_size:
        raise ValueError(
            f"the checkpoint's envs are {list(carrier.batch_size)}, this run's "
            f"{list(current.batch_size)}: resume with the same num_envs"
        )
    collector._carrier = carrier.to(current.device)
