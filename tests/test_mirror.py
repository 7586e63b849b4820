"""The mirror image of an episode about the x-axis is an episode of the mirrored scenario."""

from __future__ import annotations

import pytest
import torch

from fisher_rl.envs import make_env
from fisher_rl.envs.mirror import mirror_action, mirror_observation


def test_mirror_observation_by_hand():
    # N = 3, N_o = 1: 4 + 8 + 2 = 14 entries per AUV
    obs = torch.arange(3 * 14, dtype=torch.float32).view(3, 14)
    out = mirror_observation(obs)
    src = obs[2]  # image AUV 0 is AUV 2
    sign = torch.tensor([1.0, -1.0] * 7)
    want = torch.cat((src[:4], src[8:12], src[4:8], src[12:])) * sign
    assert torch.equal(out[0], want)
    assert torch.equal(mirror_observation(out), obs)  # an involution
    act = torch.tensor([[1.0, 0.3], [2.0, -0.5]])
    assert torch.equal(mirror_action(act), torch.tensor([[2.0, 0.5], [1.0, -0.3]]))
    assert torch.equal(mirror_action(mirror_action(act)), act)


def test_mirror_rejects_other_layouts():
    with pytest.raises(ValueError, match="observation size 5 does not fit"):
        mirror_observation(torch.zeros(2, 5))
    with pytest.raises(ValueError, match="actions have 3 entries"):
        mirror_action(torch.zeros(2, 3))


def _formation_keeping(td, n_agents):
    """Steer each AUV to a slot beside the target (10 m apart across its path)."""
    pos, psi = td["agents", "position"], td["agents", "heading"].squeeze(-1)
    rel = td["target", "position"].unsqueeze(-2) - pos
    rel[..., 1] += torch.linspace(10.0, -10.0, n_agents)
    bearing = (
        torch.remainder(torch.atan2(rel[..., 1], rel[..., 0]) - psi + torch.pi, 2 * torch.pi)
        - torch.pi
    )
    return torch.stack(((0.15 * rel.norm(dim=-1)).clamp(0.0, 2.4), bearing.clamp(-1.0, 1.0)), -1)


@pytest.mark.parametrize("n_agents", [2, 3])
def test_scenario_2_mirrored_is_scenario_2ccw(n_agents):
    """Drive scenario 2 and drive 2ccw with the mirror images of its actions: observations,
    rewards and ends stay mirror images, past the obstacle's sonar echoes."""
    cw, ccw = make_env("2", n_agents=n_agents, seed=0), make_env("2ccw", n_agents=n_agents, seed=0)
    a, b = cw.reset(), ccw.reset()
    echoes = 0.0
    for _ in range(260):
        assert torch.allclose(
            mirror_observation(a["agents", "observation"]), b["agents", "observation"], atol=1e-3
        )
        act = _formation_keeping(a, n_agents)
        a = cw.step(a.set(("agents", "action"), act))["next"]
        b = ccw.step(b.set(("agents", "action"), mirror_action(act)))["next"]
        assert torch.allclose(a["agents", "reward"].flip(-2), b["agents", "reward"], atol=1e-4)
        assert torch.equal(a["done"], b["done"]) and not bool(a["done"].any())
        echoes += float(a["agents", "observation"][..., -4:].abs().sum())
    assert echoes > 10.0  # the obstacle was in the observations
