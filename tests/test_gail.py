"""GAIL + PPO: GAE wiring, reward scaling, PPO/discriminator updates, the stage, resume, refusals.

Expert data is made in-process with an ideal point tracker (never the shipped weights).
"""

from __future__ import annotations

import json
import math

import pytest
import torch
from hydra import compose, initialize_config_dir
from tensordict import TensorDict
from torchrl.envs.utils import ExplorationType, set_exploration_type

import fisher_rl
from fisher_rl.algos.common import ACTION_KEY, OBS_KEY, expand_done_to_agents
from fisher_rl.algos.gail import (
    ADVANTAGE_KEY,
    GAIL,
    LOG_PROB_KEY,
    STATE_VALUE_KEY,
    VALUE_TARGET_KEY,
    GAILConfig,
    ReturnScaler,
)
from fisher_rl.algos.learner import AgentSpecs
from fisher_rl.algos.registry import checkpoint_provenance, load_policy, read_checkpoint
from fisher_rl.config import CONF_DIR, register_configs
from fisher_rl.data import read_dataset
from fisher_rl.stages import STAGES
from fisher_rl.stages.learners import GAILStageConfig
from fisher_rl.train import ExperimentConfig
from fisher_rl.utils.torch_files import save_state

from .helpers import SHORT_SCENARIO, ideal_tracker, one_env, short_expert_file, train  # noqa: F401

register_configs()
torch.set_num_threads(1)

LOW, HIGH = torch.tensor([0.0, -1.0]), torch.tensor([2.4, 1.0])


def _agent(**kw):
    cfg = GAILConfig(**{"hidden": 16, "disc_hidden": 16, **kw})
    return GAIL(cfg, AgentSpecs(2, 12, LOW, HIGH))


def _constant_critic(agent: GAIL, value: float) -> None:
    """All critic weights 0 and the output bias ``value``: V(s) = value everywhere."""
    params = list(agent.critic.parameters())
    with torch.no_grad():
        for p in params:
            p.zero_()
        params[-1].fill_(value)  # the last layer's bias


# --------------------------------------------------------------------------- GAE and scaling
def test_gae_on_a_hand_made_trajectory_matches_hand_maths():
    agent = _agent(gamma=0.5, gae_lambda=0.5, normalize_advantage=False)
    _constant_critic(agent, 1.0)
    # one env, 4 steps, 2 AUVs; episode 1 = steps 0-1 ends *terminated*, episode 2 = steps 2-3 is
    # *truncated* at step 3 (time limit: its value bootstraps from V(s') = 1)
    r = torch.tensor([1.0, 2.0, 3.0, 4.0])
    rew = torch.stack((r, 10 * r), -1).view(1, 4, 2, 1)  # AUV 1 gets 10x AUV 0's reward
    flags = {"done": [0, 1, 0, 1], "terminated": [0, 1, 0, 0], "truncated": [0, 0, 0, 1]}
    td = TensorDict(
        {
            OBS_KEY: torch.randn(1, 4, 2, 12),
            ACTION_KEY: torch.zeros(1, 4, 2, 2),
            "next": {
                OBS_KEY: torch.randn(1, 4, 2, 12),
                ("agents", "reward"): rew,
                **{k: torch.tensor(v, dtype=torch.bool).view(1, 4, 1) for k, v in flags.items()},
            },
        },
        [1, 4],
    )
    expand_done_to_agents(td)
    agent.advantages(td)
    g, gl = 0.5, 0.25
    # deltas r + g V' (1 - terminated) - V:  0.5, 1 (no bootstrap), 2.5, 3.5
    a1 = 1.0
    a0 = 0.5 + gl * a1  # the trace runs inside episode 1 ...
    a3 = 3.5
    a2 = 2.5 + gl * a3  # ... and is cut at its end (step 1 is done)
    expect0 = torch.tensor([a0, a1, a2, a3])
    adv = td.get(ADVANTAGE_KEY)
    assert adv.shape == (1, 4, 2, 1)
    assert torch.allclose(adv[0, :, 0, 0], expect0, atol=1e-6)
    # AUV 1: deltas 10 r + g (1 - term) - 1
    d = 10 * r + g * torch.tensor([1.0, 0.0, 1.0, 1.0]) - 1
    expect1 = torch.tensor([d[0] + gl * d[1], d[1], d[2] + gl * d[3], d[3]])
    assert torch.allclose(adv[0, :, 1, 0], expect1, atol=1e-5)
    assert torch.allclose(td.get(VALUE_TARGET_KEY), adv + 1.0, atol=1e-6)
    assert torch.allclose(td.get(STATE_VALUE_KEY), torch.ones(1, 4, 2, 1))
    # standardised per AUV over the rollout when asked
    agent.cfg.normalize_advantage = True
    agent.advantages(td)
    adv = td.get(ADVANTAGE_KEY)[0, :, :, 0]
    assert torch.allclose(adv.mean(0), torch.zeros(2), atol=1e-5)
    assert torch.allclose(adv.std(0), torch.ones(2), atol=1e-3)


def test_reward_is_divided_by_the_running_std_of_the_discounted_return():
    sc = ReturnScaler(gamma=0.5)
    rew = torch.tensor([1.0, 1.0, 1.0]).view(1, 3, 1, 1)
    done = torch.tensor([False, True, False]).view(1, 3, 1)
    out = sc(rew, done)
    returns = torch.tensor([1.0, 1.5, 1.0], dtype=torch.float64)  # G resets after the done step
    # RunningMeanStd: prior (count 1e-4, mean 0, var 1) merged with the batch
    c0, n = 1e-4, 3
    delta = returns.mean()
    var = (1.0 * c0 + returns.var(unbiased=False) * n + delta**2 * c0 * n / (c0 + n)) / (c0 + n)
    assert float(sc.var) == pytest.approx(float(var), rel=1e-9)
    assert float(sc.mean) == pytest.approx(float(delta * n / (c0 + n)), rel=1e-9)
    assert torch.allclose(out, rew / math.sqrt(float(var) + 1e-8))  # divided, not centred
    # the return of the episode in flight carries into the next rollout: G = 0.5 * 1 + 2
    sc(torch.tensor([2.0]).view(1, 1, 1, 1), torch.tensor([False]).view(1, 1, 1))
    assert float(sc.ret) == pytest.approx(2.5)
    assert float(sc.count) == pytest.approx(c0 + 4)
    # the episodes in flight are saved, so a resumed run continues them
    other = type(sc)(0.5)
    other.load_state_dict(sc.state_dict())
    assert torch.equal(other.ret, sc.ret) and float(other.count) == float(sc.count)


# --------------------------------------------------------------------------- updates
def _rollout(agent, frames=64):
    env = fisher_rl.make_env("1", num_envs=2)
    td = env.rollout(frames // 2, agent.actor, break_when_any_done=False)
    return td.select(
        OBS_KEY,
        ACTION_KEY,
        LOG_PROB_KEY,
        ("next", *OBS_KEY),
        ("next", "agents", "reward"),
        ("next", "done"),
        ("next", "terminated"),
        ("next", "truncated"),
    )


def test_discriminator_then_relabel_then_ppo_update():
    torch.manual_seed(0)
    agent = _agent(ppo_epochs=2, num_minibatches=4, disc_batch_size=16)
    with torch.no_grad():
        data = _rollout(agent)
    assert data[LOG_PROB_KEY].shape == (2, 32, 2)
    expert = data.reshape(-1)[:16].clone()
    expert[ACTION_KEY] = LOW + (HIGH - LOW) * torch.rand(16, 2, 2)
    d = agent.update_discriminator(data.reshape(-1), expert, epochs=2)
    assert agent.n_disc_updates == 2 * 4 and 0.0 <= d["disc_accuracy"] <= 1.0
    assert d["disc_grad_penalty"] >= 0 and math.isfinite(d["disc_loss"])
    raw = agent.relabel(data)
    # the PPO reward is the discriminator logit over the running return std
    logits = agent.disc.logits(data.reshape(-1)).view(2, 32, 2, 1)
    assert torch.allclose(raw, logits, atol=1e-6)
    assert torch.allclose(
        data["next", "agents", "reward"], logits / agent.reward_scaler.std.float(), atol=1e-6
    )
    assert data["next", "agents", "done"].shape == (2, 32, 2, 1)
    before = [p.detach().clone() for p in agent.actor.parameters()]
    cbefore = [p.detach().clone() for p in agent.critic.parameters()]
    out = agent.update_policy(data)
    assert agent.n_updates == 2 * 4
    assert all(math.isfinite(v) for v in out.values()) and {"loss_objective", "loss_critic"} <= set(
        out
    )
    assert any(not torch.equal(a, b) for a, b in zip(before, agent.actor.parameters(), strict=True))
    assert any(
        not torch.equal(a, b) for a, b in zip(cbefore, agent.critic.parameters(), strict=True)
    )


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_ppo_moves_the_log_prob_of_the_collected_actions_with_the_advantage_sign(sign):
    torch.manual_seed(0)
    agent = _agent(ppo_epochs=3, num_minibatches=2, critic_coeff=0.0, max_grad_norm=0.0, lr=3e-3)
    with torch.no_grad():
        data = _rollout(agent)
    expand_done_to_agents(data)
    flat = data.reshape(-1)
    # a hand-set advantage instead of GAE: every action was good (+1) or bad (-1)
    agent.advantages = lambda td: td.set(ADVANTAGE_KEY, torch.full((*td.shape, 2, 1), sign))
    agent.update_policy(data)
    with torch.no_grad():
        new_lp = agent.actor.get_dist(flat.clone()).log_prob(flat[ACTION_KEY])
    assert sign * float((new_lp - flat[LOG_PROB_KEY]).mean()) > 0


def test_gail_config_validates():
    with pytest.raises(ValueError, match="unknown discriminator"):
        GAILConfig(discriminator="joint")
    with pytest.raises(ValueError, match="num_minibatches"):
        # more minibatches than a PPO iteration's frames
        GAIL(
            GAILConfig(num_minibatches=32),
            AgentSpecs(2, 12, LOW, HIGH),
            ExperimentConfig(frames_per_batch=16),
        )
    with pytest.raises(ValueError, match="clip_epsilon"):
        GAILConfig(clip_epsilon=1.5)


# --------------------------------------------------------------------------- stage


@pytest.fixture(scope="module")
def expert_file(tmp_path_factory):
    scen, path, _, _ = short_expert_file(tmp_path_factory.mktemp("gail"))
    return scen, path


def _cfg(*overrides):
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base=None):
        return compose(config_name="config", overrides=one_env(overrides))


SMALL = [
    "stage=gail",
    "gail.algo.hidden=16",
    "gail.algo.disc_hidden=16",
    "gail.experiment.frames_per_batch=60",
    "gail.algo.num_minibatches=4",
    "gail.algo.ppo_epochs=2",
    "gail.algo.disc_epochs=1",
    "gail.algo.disc_batch_size=30",
    "gail.algo.disc_warmup_iterations=1",
    "gail.algo.disc_warmup_epochs=2",
    "gail.experiment.progress=false",
]


def test_gail_stage_trains_via_hydra(tmp_path, monkeypatch, expert_file):
    scen, path = expert_file
    monkeypatch.chdir(tmp_path)
    cfg = _cfg(
        *SMALL,
        f"scenario='{scen}'",
        "n_experts=2",
        f"gail.expert_path='{path}'",
        "gail.experiment.total_frames=180",
        "gail.experiment.eval_interval=1",
        "gail.experiment.checkpoint_interval=2",
    )
    a = cfg.gail.algo
    assert (a.gamma, a.gae_lambda, a.clip_epsilon, a.gp_weight, a.lr) == pytest.approx(
        (0.99, 0.95, 0.2, 10.0, 3e-4)
    )
    assert GAILConfig().disc_hidden == 100 and GAILStageConfig().experiment.frames_per_batch == 2048
    metrics = STAGES["gail"](cfg)
    # one 60-step episode each
    assert (metrics["frames"], metrics["iterations"], metrics["episodes"]) == (180, 3, 3)
    assert metrics["updates"] == 3 * 2 * 4  # iterations x epochs x minibatches
    # warm-up iteration: 2 epochs of 2 chunks, then 1
    assert metrics["disc_updates"] == 2 * 2 + 2 * 1 * 2
    assert metrics["updates_per_s"] > 0 and metrics["frames_per_s"] > 0
    assert all(math.isfinite(v) for v in metrics["last"].values())
    rows = metrics["history"]["episodes"]
    assert [r["episode"] for r in rows] == [1, 2, 3]
    assert {"env_return_agent0", "env_return_agent1", "normalised_return", "disc_return"} <= set(
        rows[0]
    )
    assert len(metrics["history"]["evaluations"]) == 3
    assert json.loads((tmp_path / "metrics.json").read_text())["updates"] == 24
    ck = read_checkpoint(tmp_path / "checkpoint.pt")
    assert ck["extra"]["algo"] == "gail" and ck["extra"]["config"]["gp_weight"] == 10.0
    assert ck["extra"]["scenario"] == "short" and ck["counters"]["iterations"] == 3
    scalars = tmp_path / "gail" / "scalars"
    assert list(scalars.rglob("*normalised_return*")) and list(scalars.rglob("*disc_accuracy*"))
    # the registered loader gives the deterministic per-AUV actor with the trained weights
    env = fisher_rl.make_env(str(scen), num_envs=1)
    policy = load_policy(tmp_path / "checkpoint.pt", env)
    td = env.reset()
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        a1 = policy(td.clone())[ACTION_KEY]
        a2 = policy(td.clone())[ACTION_KEY]
    assert a1.shape == (1, 2, 2) and torch.equal(a1, a2)
    assert ((a1 >= env.action_low) & (a1 <= env.action_high)).all()


def test_gail_resumes_from_its_checkpoint(tmp_path, monkeypatch, expert_file):
    scen, path = expert_file
    monkeypatch.chdir(tmp_path)
    common = [
        *SMALL,
        f"scenario='{scen}'",
        "n_experts=1",
        f"gail.expert_path='{path}'",
        "gail.experiment.eval_interval=0",
        "gail.experiment.logger=none",
    ]
    first = STAGES["gail"](_cfg(*common, "gail.experiment.total_frames=120"))
    assert (first["frames"], first["iterations"], first["updates"]) == (120, 2, 16)
    saved = (tmp_path / "checkpoint.pt").rename(tmp_path / "first.pt")
    ck1 = read_checkpoint(saved)
    second = STAGES["gail"](
        _cfg(*common, "gail.experiment.total_frames=180", f"gail.resume='{saved}'")
    )
    # counters, history and networks continue: one more iteration, no second D warm-up
    assert (second["frames"], second["iterations"], second["updates"], second["episodes"]) == (
        180,
        3,
        24,
        3,
    )
    assert second["disc_updates"] == first["disc_updates"] + 2
    assert [r["episode"] for r in second["history"]["episodes"]] == [1, 2, 3]
    ck2 = read_checkpoint(tmp_path / "checkpoint.pt")
    assert float(ck2["modules"]["reward_scaler"]["count"]) > float(
        ck1["modules"]["reward_scaler"]["count"]
    )
    assert ck2["counters"]["updates"] == 24


def test_resume_refuses_a_madac_checkpoint_and_another_scenario(tmp_path, expert_file):
    scen, path = expert_file
    env = fisher_rl.make_env(str(scen), num_envs=1)
    expert_td = read_dataset(path)
    settings = dict(
        hidden=8,
        disc_hidden=8,
        frames_per_batch=60,
        num_minibatches=2,
        progress=False,
        logger="none",
    )

    def checkpoint(name, algo, of_env):
        return save_state(
            tmp_path / name, {"modules": {}, "extra": checkpoint_provenance(algo, {}, of_env, 0)}
        )

    madac = checkpoint("madac.pt", "madac", env)
    with pytest.raises(ValueError, match="algorithm 'madac', expected gail"):
        train(GAILConfig, env, expert_td, resume=madac, **settings)
    ck = checkpoint("other.pt", "gail", fisher_rl.make_env("1", num_envs=1))
    with pytest.raises(ValueError, match="scenario"):
        train(GAILConfig, env, expert_td, resume=ck, **settings)
