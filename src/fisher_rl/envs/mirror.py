"""The mirror image of a recorded episode about the world's x-axis: CW data become CCW data.

Reflecting the world about the x-axis (y, ψ, v, r -> -y, -ψ, -v, -r) maps every trajectory of
the simulator onto another valid one:

* the 3-DOF Fossen model has diagonal inertia and damping, so ``C(ν)ν`` and ``D(ν)ν`` flip
  sign in sway and yaw only (port/starboard symmetry);
* the sonar's echo margins depend on range alone;
* every entry pair of the observation (:mod:`~fisher_rl.envs.observation`) is an (x, y) vector
  in the AUV's heading frame, so the mirror image negates the odd entries;
* the action is (surge speed, yaw rate): the yaw rate changes sign.

Scenario ``2ccw`` is scenario ``2`` mirrored, and the mirror reverses the order of the AUVs in
their start formation (the AUV on the left becomes the one on the right), so the images also
reverse the agent index: a scenario-2 episode, mirrored, is exactly the scenario-2ccw episode
driven by the mirrored actions (``tests/test_mirror.py``).  MAIGDT uses this to train each task
on the other task's episodes as well (``mirror_augment``).
"""

from __future__ import annotations

import torch

__all__ = ["mirror_observation", "mirror_action"]


def mirror_observation(obs: torch.Tensor) -> torch.Tensor:
    """``[..., N, obs]`` observations of the mirrored world, AUVs in reversed order.

    For AUV ``j`` of the image: AUV ``N - 1 - j``'s observation with its y entries negated and
    its other-AUV blocks (4 entries each, after the first 4) in reversed order, so that they
    stay listed by increasing (new) index."""
    n, d = obs.shape[-2], obs.shape[-1]
    n_others = n - 1
    if d < 4 + 4 * n_others or (d - 4 - 4 * n_others) % 2:
        raise ValueError(
            f"observation size {d} does not fit the layout 4 + 4 (N - 1) + 2 N_o for N = {n}"
        )
    sign = torch.ones(d, dtype=obs.dtype, device=obs.device)
    sign[1::2] = -1.0
    out = obs.flip(-2) * sign
    if n_others > 1:
        others = out[..., 4 : 4 + 4 * n_others].unflatten(-1, (n_others, 4)).flip(-2).flatten(-2)
        out = torch.cat((out[..., :4], others, out[..., 4 + 4 * n_others :]), dim=-1)
    return out


def mirror_action(action: torch.Tensor) -> torch.Tensor:
    """``[..., N, 2]`` (surge speed, yaw rate) actions of the mirrored world, AUVs reversed."""
    if action.shape[-1] != 2:
        raise ValueError(
            f"actions have {action.shape[-1]} entries, expected 2 (surge speed, yaw rate)"
        )
    return action.flip(-2) * action.new_tensor([1.0, -1.0])
