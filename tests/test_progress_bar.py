"""The training progress bar's total: the most frames the budget can take (Trainer._open_bar)."""

from __future__ import annotations

from types import SimpleNamespace

import pytest
import torch

from fisher_rl.train.trainer import Trainer


def _bar_total(
    *, episodes, num_envs, steps=862, batch=1000, total_frames=None, unit="episodes", updates=0
):
    env = SimpleNamespace(batch_size=torch.Size([num_envs]))
    trainer = SimpleNamespace(
        experiment=SimpleNamespace(
            progress=True, episodes=episodes, total_frames=total_frames, updates=updates
        ),
        unit=unit,
        counters={"frames": 0, "updates": 0},
        source=SimpleNamespace(env=env, episode_steps=steps, frames_per_batch=batch),
    )
    Trainer._open_bar(trainer)
    trainer.bar.close()
    return trainer.bar.total


@pytest.mark.parametrize(
    "episodes, num_envs, expected",
    [
        # 8 envs x 862 steps = 6,896 frames until the first episode surely ends; batches: 1,000
        (1, 8, 7000),
        (40, 8, 35000),  # 5 rounds of 8 episodes: 34,480 frames
        (3, 1, 3000),  # one env: 3 x 862 = 2,586
        (9, 8, 14000),  # 9 episodes need a second round of the 8 envs: 13,792
    ],
)
def test_the_total_counts_every_env(episodes, num_envs, expected):
    assert _bar_total(episodes=episodes, num_envs=num_envs) == expected


def test_a_frame_budget_caps_the_total_in_whole_batches():
    assert _bar_total(episodes=40, num_envs=8, total_frames=5_500) == 6000
    assert _bar_total(episodes=40, num_envs=8, total_frames=5_000) == 5000


def test_an_offline_bar_counts_updates():
    assert _bar_total(episodes=0, num_envs=1, unit="updates", updates=800) == 800
