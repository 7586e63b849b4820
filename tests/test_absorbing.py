"""DAC's absorbing rows in MADAC's batches: their count, their share, the row itself, and what a
discriminator learns of them when terminations are rare (``discriminator.AbsorbingRows``)."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict

from fisher_rl.algos.common import ABSORBING_KEY, ACTION_KEY, OBS_KEY
from fisher_rl.algos.discriminator import (
    AbsorbingRows,
    Discriminator,
    absorbing_transitions,
    discriminator_loss,
)

LOW, HIGH = -torch.ones(2), torch.ones(2)
MID = (LOW + HIGH) / 2


def _transitions(n, center, terminate_every=0, obs_dim=4, n_agents=2, seed=0):
    g = torch.Generator().manual_seed(seed)
    obs = center + 0.3 * torch.randn(n, n_agents, obs_dim, generator=g)
    act = torch.rand(n, n_agents, 2, generator=g) * 2 - 1
    term = torch.zeros(n, 1, dtype=torch.bool)
    if terminate_every:
        term[terminate_every - 1 :: terminate_every] = True
    return TensorDict(
        {
            OBS_KEY: obs,
            ACTION_KEY: act,
            "next": {
                OBS_KEY: obs.clone(),
                "done": term.clone(),
                "terminated": term.clone(),
                "truncated": torch.zeros_like(term),
            },
        },
        batch_size=[n],
    )


def test_counts_and_the_share_each_weighting_asks_for():
    rows = absorbing_transitions(_transitions(998, 0.0, terminate_every=499), MID)  # 2 terminations
    assert rows.shape[0] == 1000  # one absorbing self-transition appended per termination
    shares = {}
    for mode in ("uniform", "share", "occupancy"):
        ab = AbsorbingRows(mode, 0.1, 0.99, 4, 2, MID)
        ab.count(rows)
        assert (int(ab.buffer_rows), int(ab.buffer_absorbing)) == (1000, 2)
        shares[mode] = ab.batch_share()
    # occupancy: each absorbing row weighs 1 / (1 - 0.99) = 100 live steps: 200 / (200 + 998)
    assert shares == pytest.approx({"uniform": 0.0, "share": 0.1, "occupancy": 200 / 1198})
    empty = AbsorbingRows("occupancy", 0.1, 0.99, 4, 2, MID)
    assert empty.batch_share() == 0.0  # no termination yet: nothing to weigh
    with pytest.raises(ValueError, match="absorbing_share"):
        AbsorbingRows("share", 1.0, 0.99, 4, 2, MID)
    with pytest.raises(ValueError, match="absorbing must be one of"):
        AbsorbingRows("sometimes", 0.1, 0.99, 4, 2, MID)


def test_mix_makes_the_last_rows_the_absorbing_row_and_keeps_the_rest():
    rows = absorbing_transitions(_transitions(256, 1.0), MID)
    before = rows.clone()
    ab = AbsorbingRows("share", 0.1, 0.99, 4, 2, MID)
    out = ab.mix(rows)
    k = round(0.1 * 256)  # 26
    assert out.shape[0] == 256
    assert torch.equal(out[:-k].get(OBS_KEY), before[:-k].get(OBS_KEY))
    tail = out[-k:]
    assert torch.all(tail.get(OBS_KEY) == 0) and torch.all(tail.get(ABSORBING_KEY) == 1)
    assert torch.all(tail.get(ACTION_KEY) == MID)
    assert torch.all(tail.get(("next", *OBS_KEY)) == 0) and torch.all(
        tail.get(("next", *ABSORBING_KEY)) == 1
    )
    for name in ("done", "terminated", "truncated"):
        assert not tail.get(("next", name)).any() and not tail.get(("next", "agents", name)).any()
    assert torch.equal(AbsorbingRows.absorbing_mask(out), torch.arange(256) >= 256 - k)
    uniform = AbsorbingRows("uniform", 0.1, 0.99, 4, 2, MID)
    assert torch.equal(uniform.mix(before.clone()).get(OBS_KEY), before.get(OBS_KEY))


def _train_discriminator(mode, scale, steps=700):
    """D (spectral norm, GP 1) on expert rows against a policy buffer that terminates once in 500
    steps; the absorbing input (zero observation) lies nearer the expert's
    states than the policy's."""
    torch.manual_seed(0)
    disc = Discriminator(4, 2, LOW, HIGH, hidden=32, use_spectral_norm=True, absorbing_scale=scale)
    opt = torch.optim.Adam(disc.parameters(), lr=3e-4)
    ab = AbsorbingRows(mode, 0.1, 0.99, 4, 2, MID)
    expert = absorbing_transitions(_transitions(2000, -0.5, seed=1), MID)
    policy = absorbing_transitions(_transitions(4000, 1.0, terminate_every=500, seed=2), MID)
    ab.count(policy)
    for _ in range(steps):
        batch = ab.mix(policy[torch.randint(0, policy.shape[0], (256,))].clone())
        out = discriminator_loss(
            disc, expert[torch.randint(0, expert.shape[0], (256,))], batch, 1.0
        )
        ab.record(batch, out)
        opt.zero_grad()
        out["loss"].backward()
        opt.step()
    return ab.diagnostics(disc)


@pytest.mark.parametrize("mode", ["uniform", "occupancy"])
def test_rare_terminations_leave_the_absorbing_logit_above_the_policys_with_a_unit_flag(mode):
    d = _train_discriminator(mode, 1.0)
    # 8 terminations in 4,000 steps
    assert d["disc_buffer_absorbing_share"] == pytest.approx(8 / 4008)
    assert d["disc_expert_logit"] > 0 > d["disc_policy_logit"] and d["disc_accuracy"] > 0.9
    # a flag of 1: the absorbing input lies within the Lipschitz reach of the expert's states, and
    # its logit stays above the policy's however often D sees it
    # (terminating earns more than acting)
    assert d["disc_absorbing_logit"] > d["disc_policy_logit"] + 1.0


@pytest.mark.parametrize("mode", ["share", "occupancy"])
def test_weighted_absorbing_rows_end_below_the_policy_rows(mode):
    d = _train_discriminator(mode, 10.0)
    # the mixed-in rows, plus the few the uniform draw of the rest brings (8 in 4,008)
    mixed = {"share": 26, "occupancy": round(256 * 800 / (800 + 4000))}[mode] / 256
    assert mixed < d["disc_batch_absorbing_share"] < mixed + 0.005
    # weighted, and far enough from the data (flag 10) for a Lipschitz D to score it apart
    assert d["disc_absorbing_logit"] < d["disc_policy_logit"] < 0 < d["disc_expert_logit"]


def test_diagnostics_reset_after_each_reading_and_leave_the_discriminator_unchanged():
    disc = Discriminator(4, 2, LOW, HIGH, hidden=8, use_spectral_norm=True).train()
    ab = AbsorbingRows("share", 0.1, 0.99, 4, 2, MID)
    before = {k: v.clone() for k, v in disc.state_dict().items()}
    first = ab.diagnostics(disc)
    # no update yet
    assert first["disc_expert_logit"] is None and first["disc_batch_absorbing_share"] is None
    # no power iteration
    assert all(torch.equal(v, disc.state_dict()[k]) for k, v in before.items())
    assert disc.training
