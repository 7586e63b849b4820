"""MADAC / MAIDAC: discriminator, absorbing states, SAC wiring, checkpoints and a smoke train.

Expert data is made in-process with an ideal point tracker (never the shipped weights).
"""

from __future__ import annotations

import json
import math

import pytest
import torch
from hydra import compose, initialize_config_dir
from tensordict import TensorDict

import fisher_rl
from fisher_rl.algos.common import (
    ABSORBING_KEY,
    ACTION_KEY,
    OBS_KEY,
    expand_done_to_agents,
)
from fisher_rl.algos.discriminator import (
    BatchedSpectralNorm,
    Discriminator,
    absorbing_transitions,
    discriminator_loss,
    policy_reward,
)
from fisher_rl.algos.learner import AgentSpecs
from fisher_rl.algos.madac import MADAC, MADACConfig, mean_abs_q
from fisher_rl.algos.registry import read_checkpoint
from fisher_rl.config import CONF_DIR, register_configs
from fisher_rl.stages import STAGES
from fisher_rl.train import ExperimentConfig
from fisher_rl.train.replay import buffer_state, load_buffer_state, make_replay_buffer
from fisher_rl.utils.rng import rng_state, set_rng_state
from fisher_rl.utils.torch_files import load_state, save_state

from .helpers import SHORT_SCENARIO, ideal_tracker, one_env, short_expert_file  # noqa: F401

register_configs()
torch.set_num_threads(1)

LOW, HIGH = torch.tensor([0.0, -1.0]), torch.tensor([2.4, 1.0])


def _batch(b=16, n=2, obs=12, shift=0.0):
    return TensorDict(
        {
            OBS_KEY: torch.randn(b, n, obs) + shift,
            ACTION_KEY: LOW + (HIGH - LOW) * torch.rand(b, n, 2),
        },
        [b],
    )


# --------------------------------------------------------------------------- discriminator
@pytest.mark.parametrize("mode", ["centralized", "decentralized"])
def test_spectral_norm_keeps_every_layer_at_unit_largest_singular_value(mode):
    torch.manual_seed(0)
    disc = Discriminator(12, 3, LOW, HIGH, mode=mode, hidden=32).train()
    x = _batch(n=3)
    for _ in range(30):  # power iterations run on training forwards
        disc.logits(x)
    layers = [m for m in disc.net if hasattr(m, "weight")]
    assert len(layers) == 3
    for layer in layers:
        sigma = torch.linalg.matrix_norm(layer.weight.detach(), ord=2)  # per AUV when stacked
        assert torch.allclose(sigma, torch.ones_like(sigma), atol=1e-2), sigma
    if mode == "decentralized":
        assert isinstance(layers[0].parametrizations.weight[0], BatchedSpectralNorm)
        assert layers[0].weight.shape == (3, 32, 12 + 1 + 2)


def test_centralised_score_is_shared_and_decentralised_is_per_auv():
    torch.manual_seed(0)
    x = _batch(b=5, n=3)
    # eval: no power step
    cen = Discriminator(12, 3, LOW, HIGH, mode="centralized", hidden=16).eval()
    dec = Discriminator(12, 3, LOW, HIGH, mode="decentralized", hidden=16).eval()
    lc, ld = cen.logits(x), dec.logits(x)
    assert lc.shape == ld.shape == (5, 3, 1)
    assert torch.equal(lc, lc[:, :1].expand_as(lc))  # one score for every AUV
    assert not torch.allclose(ld[:, 0], ld[:, 1])
    # centralised sees all AUVs: changing AUV 2's action moves everyone's score ...
    y = x.clone()
    y[ACTION_KEY][:, 2] = LOW
    assert not torch.allclose(cen.logits(y)[:, 0], lc[:, 0])
    # ... decentralised: only AUV 2's own score moves (one batched op, no coupling)
    ld2 = dec.logits(y)
    assert torch.equal(ld2[:, :2], ld[:, :2]) and not torch.allclose(ld2[:, 2], ld[:, 2])
    with pytest.raises(ValueError, match="unknown discriminator"):
        Discriminator(12, 3, LOW, HIGH, mode="joint")


def test_policy_reward_is_the_logit_and_numerically_safe():
    logits = torch.tensor([-200.0, -30.0, -1.0, 0.0, 0.5, 30.0, 200.0])
    r = policy_reward(logits)
    assert torch.isfinite(r).all()
    assert torch.allclose(r, logits, atol=1e-5)
    d = torch.sigmoid(torch.tensor([-2.0, 0.3, 1.5]))  # the textbook formula where it is finite
    assert torch.allclose(policy_reward(torch.logit(d)), torch.log(d) - torch.log1p(-d), atol=1e-5)


@pytest.mark.parametrize("mode", ["centralized", "decentralized"])
def test_discriminator_loss_gradient_penalty_and_training(mode):
    torch.manual_seed(0)
    disc = Discriminator(6, 2, LOW, HIGH, mode=mode, hidden=32)
    expert, policy = _batch(64, 2, 6, shift=1.5), _batch(64, 2, 6, shift=-1.5)
    out = discriminator_loss(disc, expert, policy, gp_weight=0.0)
    assert float(out["grad_penalty"]) == 0.0 and torch.allclose(out["loss"], out["bce"])
    out = discriminator_loss(disc, expert, policy, gp_weight=1.0)
    assert float(out["grad_penalty"]) > 0.0
    assert torch.allclose(out["loss"], out["bce"] + out["grad_penalty"], atol=1e-6)
    out["loss"].backward()  # the penalty is differentiable (double backward through spectral norm)
    assert all(p.grad is not None and torch.isfinite(p.grad).all() for p in disc.parameters())
    # a few steps separate two well-separated clouds
    opt = torch.optim.Adam(disc.parameters(), lr=1e-2)
    for _ in range(150):
        out = discriminator_loss(disc, expert, policy, gp_weight=1.0)
        opt.zero_grad()
        out["loss"].backward()
        opt.step()
    assert float(out["accuracy"]) > 0.9
    assert float(out["expert_logit"]) > 0 > float(out["policy_logit"])


def test_gradient_penalty_of_a_linear_discriminator_matches_hand_maths():
    disc = Discriminator(
        2, 2, LOW, HIGH, mode="centralized", hidden=4, depth=0, use_spectral_norm=False
    )
    lin = disc.net[0]
    with torch.no_grad():
        # ||w|| = 5
        lin.weight.copy_(torch.tensor([[3.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 4.0, 0.0, 0.0]]))
    out = discriminator_loss(disc, _batch(8, 2, 2), _batch(8, 2, 2), gp_weight=1.0)
    assert float(out["grad_penalty"]) == pytest.approx((5.0 - 1.0) ** 2, rel=1e-5)


# --------------------------------------------------------------------------- absorbing state
def test_absorbing_state_wrapping_on_a_hand_made_batch():
    t, n = 4, 2
    flags = {"done": [0, 1, 0, 1], "terminated": [0, 1, 0, 0], "truncated": [0, 0, 0, 1]}
    td = TensorDict(
        {
            OBS_KEY: torch.ones(t, n, 3),
            ACTION_KEY: torch.full((t, n, 2), 2.0),
            "next": {
                OBS_KEY: torch.full((t, n, 3), 5.0),
                **{k: torch.tensor(v, dtype=torch.bool).view(t, 1) for k, v in flags.items()},
            },
        },
        [t],
    )
    w = absorbing_transitions(td, torch.tensor([1.2, 0.0]))
    assert w.shape == (t + 1,)  # one absorbing self-transition per terminated step
    nobs = w["next", "agents", "observation"]
    assert torch.equal(nobs[1], torch.zeros(n, 3)) and torch.equal(nobs[3], torch.full((n, 3), 5.0))
    assert w["next", "agents", "absorbing"][:, 0, 0].tolist() == [0, 1, 0, 0, 1]
    assert w["agents", "absorbing"][:, 0, 0].tolist() == [0, 0, 0, 0, 1]
    assert not w["next", "terminated"].any()  # values bootstrap from the absorbing state
    assert w["next", "done"].flatten().tolist() == [False, False, False, True, False]
    assert w["next", "truncated"].flatten().tolist() == [False, False, False, True, False]
    loop = w[4]
    assert torch.equal(loop[OBS_KEY], torch.zeros(n, 3)) and torch.equal(
        loop[ACTION_KEY][0], torch.tensor([1.2, 0.0])
    )
    # root flags expanded per AUV for the loss
    assert w["next", "agents", "done"].shape == (t + 1, n, 1)
    assert torch.equal(w["next", "agents", "done"][:, 1], w["next", "done"])


def test_expand_done_to_agents():
    td = TensorDict(
        {
            OBS_KEY: torch.zeros(3, 4, 2),
            "next": {
                OBS_KEY: torch.zeros(3, 4, 2),
                "done": torch.tensor([[True], [False], [True]]),
                "terminated": torch.zeros(3, 1, dtype=torch.bool),
            },
        },
        [3],
    )
    expand_done_to_agents(td)
    assert td["next", "agents", "done"].shape == (3, 4, 1)
    assert td["next", "agents", "done"][:, :, 0].tolist() == [[True] * 4, [False] * 4, [True] * 4]


# --------------------------------------------------------------------------- SAC + checkpoints
SPECS = AgentSpecs(n_agents=2, obs_dim=12, action_low=LOW, action_high=HIGH)


def _agent(mode="centralized", **kw):
    cfg = MADACConfig(discriminator=mode, hidden=16, disc_hidden=16, **kw)
    return MADAC(cfg, SPECS, ExperimentConfig(batch_size=8))


def _transitions(agent, t=32):
    env = fisher_rl.make_env("1", num_envs=2)
    td = env.rollout(t // 2, break_when_any_done=False)
    return agent.transitions(td)


@pytest.mark.parametrize("mode", ["centralized", "decentralized"])
def test_one_update_of_each_kind_changes_the_networks(mode):
    torch.manual_seed(0)
    agent = _agent(mode)
    batch = _transitions(agent)
    assert batch[OBS_KEY].shape == (32, 2, 12) and batch[ABSORBING_KEY].shape == (32, 2, 1)
    before = {k: v.clone() for k, v in agent.loss.state_dict().items()}
    sub = batch[:8]
    d = agent.update_discriminator(sub, batch[8:16])
    s = agent.update_policy(sub)
    assert set(d) >= {"disc_loss", "disc_accuracy", "disc_grad_penalty"}
    assert all(math.isfinite(v) for v in (*d.values(), *s.values()))
    # SAC saw the discriminator's reward (the logit), not the env's
    assert torch.allclose(sub["next", "agents", "reward"], agent.disc.eval().logits(sub), atol=1e-6)
    after = agent.loss.state_dict()
    assert any(not torch.equal(before[k], after[k]) for k in before)
    assert agent.loss.target_entropy == -2.0  # per AUV


def test_checkpoint_round_trip(tmp_path):
    torch.manual_seed(0)
    agent = _agent()
    batch = _transitions(agent)
    agent.update_discriminator(batch[:8], batch[8:16])
    agent.update_policy(batch[:8])
    rb = make_replay_buffer(20, 8)
    rb.extend(batch)  # 32 rows into 20: wrapped round, the write cursor at 12
    env = fisher_rl.make_env("1", num_envs=1, seed=5)
    env.rand_action(env.reset())  # move the env's generator a bit
    path = save_state(
        tmp_path / "ck.pt",
        {
            "modules": agent.state_dict(),
            "buffer": buffer_state(rb),
            "counters": {"frames": 123, "updates": 4},
            "rng": rng_state(env),
            "extra": {"note": "x"},
        },
    )
    assert path.exists() and not list(tmp_path.glob(".*tmp*"))
    expect_torch = torch.rand(3)
    expect_env = torch.rand(3, generator=env.rng)

    torch.manual_seed(99)
    other = _agent()
    rb2 = make_replay_buffer(20, 8)
    env2 = fisher_rl.make_env("1", num_envs=1, seed=7)
    state = load_state(path, what="checkpoint")
    other.load_state_dict(state["modules"])
    load_buffer_state(rb2, state["buffer"])
    set_rng_state(state["rng"], env2)
    assert state["counters"] == {"frames": 123, "updates": 4} and state["extra"] == {"note": "x"}
    for (k, a), b in zip(
        agent.loss.state_dict().items(), other.loss.state_dict().values(), strict=True
    ):
        assert torch.equal(a, b), k
    for a, b in zip(
        agent.disc.state_dict().values(), other.disc.state_dict().values(), strict=True
    ):
        assert torch.equal(a, b)
    o1, o2 = (
        agent.optimizers["opt_critic"].state_dict(),
        other.optimizers["opt_critic"].state_dict(),
    )
    assert torch.equal(o1["state"][0]["exp_avg"], o2["state"][0]["exp_avg"])
    assert len(rb2) == len(rb) == 20 and torch.equal(
        rb2.storage[:20][OBS_KEY], rb.storage[:20][OBS_KEY]
    )
    more = batch[:3]
    rb.extend(more)
    rb2.extend(more)  # the next write lands where it would have
    assert torch.equal(rb2.storage[:20][OBS_KEY], rb.storage[:20][OBS_KEY])
    assert path.stat().st_size < 200_000  # only the filled rows, not a preallocated capacity
    assert torch.equal(torch.rand(3), expect_torch) and torch.equal(
        torch.rand(3, generator=env2.rng), expect_env
    )
    # the restored networks act the same
    x = batch[:4].clone()
    assert torch.allclose(agent.actor.get_dist(x.clone()).loc, other.actor.get_dist(x.clone()).loc)


# --------------------------------------------------------------------------- behaviour cloning


def _expert_batch(b=64, absorbing=0):
    """Expert pairs whose action is a fixed smooth function of the observation (plus absorbing
    rows); observations of the env's size (the actor scales them by ``obs_scale`` = 0.05)."""
    obs = 20.0 * torch.randn(b, 2, 12)
    act = torch.stack([1.2 + 1.1 * (obs[..., 0] / 20).tanh(), 0.9 * (obs[..., 1] / 20).tanh()], -1)
    td = TensorDict({OBS_KEY: obs, ACTION_KEY: act, ABSORBING_KEY: torch.zeros(b, 2, 1)}, [b])
    if absorbing:
        junk = TensorDict(
            {
                OBS_KEY: torch.zeros(absorbing, 2, 12),
                ACTION_KEY: LOW + 0 * torch.rand(absorbing, 2, 2),
                ABSORBING_KEY: torch.ones(absorbing, 2, 1),
            },
            [absorbing],
        )
        td = torch.cat([td, junk])
    return td


def test_bc_loss_is_the_pre_tanh_gaussian_nll_by_hand_and_skips_absorbing_rows():
    torch.manual_seed(0)
    agent = _agent()
    td = _expert_batch(8)
    with torch.no_grad():
        out = agent.actor[0](td.select(OBS_KEY))
        loc, scale = out["agents", "loc"], out["agents", "scale"]
        # the expert action is the actor's own mode: u = loc, so NLL =
        # sum(log scale + log(2 pi) / 2)
        td[ACTION_KEY] = (LOW + HIGH) / 2 + (HIGH - LOW) / 2 * torch.tanh(loc)
        by_hand = (scale.log() + 0.5 * math.log(2 * math.pi)).sum(-1).mean()
        assert agent.bc_loss(td) == pytest.approx(float(by_hand), abs=1e-4)
        junk = TensorDict(
            {
                OBS_KEY: torch.randn(5, 2, 12),
                ACTION_KEY: LOW.expand(5, 2, 2).clone(),
                ABSORBING_KEY: torch.ones(5, 2, 1),
            },
            [5],
        )
        assert agent.bc_loss(torch.cat([td, junk])) == pytest.approx(float(by_hand), abs=1e-4)
        # an action on the box's edge stays finite (atanh of a clamped value)
        td[ACTION_KEY] = HIGH.expand(8, 2, 2).clone()
        assert math.isfinite(float(agent.bc_loss(td)))


def test_mean_abs_q_is_recovered_from_the_sac_outputs_by_hand():
    # loss_actor = alpha * mean(log pi) - mean(Q) with mean(log pi) =
    # -entropy: Q = -0.1 * 2 - 3 = -3.2
    out = TensorDict(
        {"alpha": torch.tensor(0.1), "entropy": torch.tensor(2.0), "loss_actor": torch.tensor(3.0)},
        [],
    )
    assert float(mean_abs_q(out)) == pytest.approx(3.2)


def test_bc_weight_decays_linearly_to_zero():
    agent = _agent(bc_weight=2.0, bc_decay_updates=100)
    for n, w in ((0, 2.0), (50, 1.0), (100, 0.0), (150, 0.0)):
        agent.n_updates = n
        assert agent.bc_weight_now() == pytest.approx(w)
    constant = _agent(bc_weight=0.5)
    constant.n_updates = 10_000
    assert constant.bc_weight_now() == 0.5


class _Sampler:
    def __init__(self, td, b=32):
        self.td, self.b = td, b

    def sample(self):
        return self.td[torch.randint(0, len(self.td), (self.b,))]


def test_bc_pretraining_moves_only_the_actor_onto_the_expert():
    torch.manual_seed(0)
    agent = _agent(bc_pretrain_updates=300, lr=1e-3)
    expert = _expert_batch(256, absorbing=32)
    real = expert[:256]

    def mode_error():
        with torch.no_grad():
            loc = agent.actor[0](real.select(OBS_KEY))["agents", "loc"]
            mode = (LOW + HIGH) / 2 + (HIGH - LOW) / 2 * torch.tanh(loc)
            return float((mode - real[ACTION_KEY]).abs().mean())

    critic = {k: v.clone() for k, v in agent.loss.qvalue_network_params.flatten_keys().items()}
    before, nll_before = mode_error(), float(agent.bc_loss(real).detach())
    agent.expert = _Sampler(expert)
    out = agent.pretrain()
    assert set(out) == {"bc_pretrain_loss"}
    assert mode_error() < 0.3 * before and float(agent.bc_loss(real).detach()) < nll_before - 1.0
    after = agent.loss.qvalue_network_params.flatten_keys()
    assert all(torch.equal(critic[k], after[k]) for k in critic)
    assert agent.n_updates == 0  # pretraining is not a SAC update: the BC decay starts after it


def test_sac_update_carries_the_bc_term_while_its_weight_is_positive():
    torch.manual_seed(0)
    agent = _agent(bc_weight=1.0, bc_decay_updates=2)
    batch, expert = _transitions(agent), _expert_batch(16)
    agent.expert = _Sampler(expert, 8)
    first = agent.update(batch[:8])
    assert first["bc_weight"] == pytest.approx(1.0) and math.isfinite(first["bc_loss"])
    assert first["bc_q_scale"] >= 1.0
    second = agent.update(batch[:8])
    assert second["bc_weight"] == pytest.approx(0.5)
    third = agent.update(batch[:8])
    assert "bc_loss" not in third  # decayed to 0: plain MADAC


# --------------------------------------------------------------------------- stage smoke run


@pytest.fixture(scope="module")
def expert_file(tmp_path_factory):
    scen, path, _, _ = short_expert_file(tmp_path_factory.mktemp("madac"))
    return scen, path


def _cfg(*overrides):
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base=None):
        return compose(config_name="config", overrides=one_env(overrides))


@pytest.mark.parametrize("mode", ["centralized", "decentralized"])
def test_madac_stage_smoke_train(tmp_path, monkeypatch, expert_file, mode):
    scen, path = expert_file
    monkeypatch.chdir(tmp_path)
    cfg = _cfg(
        "stage=madac",
        f"scenario='{scen}'",
        "n_experts=2",
        f"madac.expert_path='{path}'",
        f"discriminator={mode}",
        "madac.algo.hidden=32",
        "madac.algo.disc_hidden=32",
        "madac.experiment.batch_size=32",
        "madac.experiment.warmup_steps=60",
        "madac.experiment.frames_per_batch=60",
        "madac.experiment.total_frames=180",
        "madac.experiment.utd=0.5",
        "madac.experiment.eval_interval=1",
        "madac.experiment.checkpoint_interval=2",
        "madac.experiment.progress=false",
    )
    assert cfg.madac.algo.gamma == pytest.approx(0.99) and cfg.madac.algo.gp_weight == 1.0
    metrics = STAGES["madac"](cfg)
    # 3 iterations of one 60-step episode
    assert metrics["frames"] == 180 and metrics["episodes"] == 3
    assert metrics["updates"] == 90  # 0.5 per frame from the first (random) batch on
    assert metrics["updates_per_s"] > 0
    assert all(math.isfinite(v) for v in metrics["last"].values())
    rows = metrics["history"]["episodes"]
    assert [r["episode"] for r in rows] == [1, 2, 3]
    assert {"env_return_agent0", "env_return_agent1", "normalised_return", "disc_return"} <= set(
        rows[0]
    )
    assert len(metrics["history"]["evaluations"]) == 3
    saved = json.loads((tmp_path / "metrics.json").read_text())
    assert saved["updates"] == 90
    # every evaluation carries what the discriminator made of its batches since the last one
    diag = {
        "disc_expert_logit",
        "disc_policy_logit",
        "disc_absorbing_logit",
        "disc_batch_absorbing_logit",
        "disc_accuracy",
        "disc_buffer_absorbing_share",
        "disc_batch_absorbing_share",
    }
    evs = saved["history"]["evaluations"]
    assert all(diag <= set(e) for e in evs)
    assert all(isinstance(e["disc_accuracy"], float) and 0 <= e["disc_accuracy"] <= 1 for e in evs)
    # no absorbing row in any batch
    assert all(e["disc_batch_absorbing_logit"] is None for e in evs)
    # 60-step episodes end by time limit
    assert all(e["disc_buffer_absorbing_share"] == 0.0 for e in evs)
    ck = read_checkpoint(tmp_path / "checkpoint.pt")
    assert ck["counters"]["frames"] == 180 and ck["extra"]["config"]["discriminator"] == mode
    csv = tmp_path / "madac" / "scalars"
    assert (csv / "train" / "normalised_return.csv").exists() or list(
        csv.rglob("*normalised_return*")
    )


def test_madac_config_validates():
    with pytest.raises(ValueError, match="unknown discriminator"):
        MADACConfig(discriminator="both")
    with pytest.raises(ValueError, match="batch_size"):
        ExperimentConfig(batch_size=0)
    with pytest.raises(ValueError, match="bc_weight"):
        MADACConfig(bc_weight=-1.0)
    with pytest.raises(ValueError, match="absorbing must be one of"):
        MADACConfig(absorbing="often")
    with pytest.raises(ValueError, match="absorbing_scale"):
        MADACConfig(absorbing_scale=0.0)


def test_madac_stage_resumes_from_its_checkpoint(tmp_path, monkeypatch, expert_file):
    scen, path = expert_file
    monkeypatch.chdir(tmp_path)
    pretrained = []
    plain_pretrain = MADAC.pretrain
    monkeypatch.setattr(
        MADAC, "pretrain", lambda self: pretrained.append(1) or plain_pretrain(self)
    )
    common = [
        f"scenario='{scen}'",
        "n_experts=1",
        f"madac.expert_path='{path}'",
        "stage=madac",
        "madac.algo.hidden=16",
        "madac.algo.disc_hidden=16",
        "madac.experiment.batch_size=16",
        "madac.experiment.warmup_steps=60",
        "madac.experiment.frames_per_batch=60",
        "madac.experiment.utd=0.25",
        "madac.experiment.eval_interval=0",
        "madac.experiment.progress=false",
        "madac.experiment.logger=none",
        "madac.algo.bc_pretrain_updates=5",
        "madac.algo.bc_weight=0.5",
        "madac.algo.bc_decay_updates=40",
    ]
    first = STAGES["madac"](_cfg(*common, "madac.experiment.total_frames=120"))
    assert (first["frames"], first["updates"], first["episodes"]) == (120, 30, 2)
    assert pretrained == [1] and first["last"]["bc_weight"] == pytest.approx(0.5 * (1 - 29 / 40))
    ck = tmp_path / "checkpoint.pt"
    saved = ck.rename(tmp_path / "first.pt")
    second = STAGES["madac"](
        _cfg(*common, "madac.experiment.total_frames=180", f"madac.resume='{saved}'")
    )
    # counters, buffer and networks continue: one more batch, no second
    # warm-up, no second BC pretraining
    assert (second["frames"], second["updates"], second["episodes"]) == (180, 45, 3)
    # the BC weight's decay went on from update 30 (its last positive value: before update 40)
    assert pretrained == [1] and second["last"]["bc_weight"] == pytest.approx(0.5 * (1 - 39 / 40))
    state = read_checkpoint(ck)
    assert len(state["buffer"]["data"]) == 180
