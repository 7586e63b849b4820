"""MAIGDT: masks, shapes, learning, the execution policy's rolling context, the stage, bad inputs.

Expert data is made in-process with an ideal point tracker (as tests/test_madac.py); it serves as
both the offline dataset and the conditioning trajectory.
"""

from __future__ import annotations

import json
import math

import pytest
import torch
from hydra import compose, initialize_config_dir
from tensordict import TensorDict

import fisher_rl
from fisher_rl.algos.common import ACTION_KEY, OBS_KEY
from fisher_rl.algos.learner import AgentSpecs
from fisher_rl.algos.maigdt import (
    MAIGDT,
    MAIGDTConfig,
    MAIGDTModel,
    MAIGDTPolicy,
    banded_causal_mask,
    check_arch,
    lr_factor,
    observation_stats,
    sequence_batch,
)
from fisher_rl.algos.maigdt_data import (
    DROP_KEY,
    conditioning_trajectory,
    drop_flagged_steps,
    episode_scores,
    keep_best_episodes,
    read_offline_datasets,
    unsafe_steps,
    with_mirror_images,
)
from fisher_rl.algos.registry import load_policy, read_checkpoint
from fisher_rl.config import CONF_DIR, register_configs
from fisher_rl.data import load_sequences, write_dataset
from fisher_rl.envs.mirror import mirror_action, mirror_observation
from fisher_rl.eval.evaluate import evaluate_policy
from fisher_rl.stages import STAGES
from fisher_rl.train import ExperimentConfig
from fisher_rl.utils.torch_files import save_state

from .helpers import SHORT_SCENARIO, ideal_tracker, short_expert_file, stage_overrides  # noqa: F401

register_configs()
torch.set_num_threads(1)

LOW, HIGH = torch.tensor([0.0, -1.0]), torch.tensor([2.4, 1.0])
SPECS = AgentSpecs(n_agents=2, obs_dim=12, action_low=LOW, action_high=HIGH)
TINY = {
    "context": 4,
    "embed": 16,
    "n_layers": 2,
    "phi_embed": 16,
    "phi_layers": 2,
    "z_dim": 4,
    "dropout": 0.0,
}


def _model(share=True, **kw):
    torch.manual_seed(0)
    cfg = MAIGDTConfig(**{**TINY, "share_params": share, **kw})
    return MAIGDTModel(cfg, 12, 2, LOW, HIGH).eval()


# --------------------------------------------------------------------------- masks and shapes
@pytest.mark.parametrize("share", [True, False])
def test_decision_transformer_is_causal_and_shapes(share):
    m = _model(share)
    k, b = m.context, 3
    z, s, a = (
        torch.randn(b, 2, k, 4),
        torch.randn(b, 2, k, 12),
        LOW + (HIGH - LOW) * torch.rand(b, 2, k, 2),
    )
    pred = m.predict(z, s, a)
    assert pred.shape == (b, 2, k, 2)
    assert bool((pred >= LOW).all() and (pred <= HIGH).all())
    for t in range(k):
        for name in ("z", "s", "a"):  # changing step t's token moves no prediction before t ...
            zz, ss, aa = z.clone(), s.clone(), a.clone()
            {"z": zz, "s": ss, "a": aa}[name][:, :, t] += 5.0
            p2 = m.predict(zz, ss, aa)
            assert torch.allclose(p2[:, :, :t], pred[:, :, :t], atol=1e-5), (name, t)
            moved = not torch.allclose(p2[:, :, t], pred[:, :, t], atol=1e-6)
            # ... and the prediction at t sees z_t and s_t, never its own action a_t
            assert moved == (name != "a"), (name, t)
    if not share:  # per-AUV weights
        same = m.predict(
            z[:, :1].expand(-1, 2, -1, -1),
            s[:, :1].expand(-1, 2, -1, -1),
            a[:, :1].expand(-1, 2, -1, -1),
        )
        assert not torch.allclose(same[:, 0], same[:, 1])


@pytest.mark.parametrize("share", [True, False])
def test_action_dropout_blanks_action_tokens_in_training_only(share):
    k, b = 4, 64
    z, s, a = (
        torch.randn(b, 2, k, 4),
        torch.randn(b, 2, k, 12),
        LOW + (HIGH - LOW) * torch.rand(b, 2, k, 2),
    )
    a2 = LOW + (HIGH - LOW) * torch.rand(b, 2, k, 2)
    plain, half, none = (
        _model(share),
        _model(share, action_dropout=0.5),
        _model(share, action_dropout=1.0),
    )
    # same weights (same seed); in execution p < 1 blanks nothing: the p = 0 model's predictions
    assert torch.allclose(half.predict(z, s, a), plain.predict(z, s, a))
    # p = 1: no action token reaches any prediction, in training or execution
    for mode in (none.eval, none.train):
        mode()
        assert torch.allclose(none.predict(z, s, a), none.predict(z, s, a2))
    half.train()
    torch.manual_seed(1)
    p1 = half.predict(z, s, a)
    torch.manual_seed(1)
    p2 = half.predict(z, s, a2)
    # in training, a blanked step's action does not matter: steps whose tokens before t are all
    # blanked give the same prediction for a and a2; with p = 0.5 and 64 x 2 sequences some are
    same = torch.isclose(p1, p2, atol=1e-6).all(-1)  # [B, N, K]
    assert bool(same[..., 0].all())  # step 0 sees no action at all
    frac = same[..., 1].float().mean()  # step 1 sees a_0 only: blanked with probability 0.5
    assert 0.3 < float(frac) < 0.7, float(frac)


def test_banded_causal_mask_by_hand():
    m = banded_causal_mask(4, 2)
    allowed = [[1, 0, 0, 0], [1, 1, 0, 0], [0, 1, 1, 0], [0, 0, 1, 1]]
    assert ((m == 0).int().tolist()) == allowed and bool(torch.isinf(m[m != 0]).all())


@pytest.mark.parametrize("layers", [1, 2])
def test_phi_reads_the_future_window_only(layers):
    m = _model(phi_layers=layers)
    k = m.context
    seq = torch.randn(5, 2, 2 * k - 1, 12)  # [B, N, 2K-1, obs], time order
    zt = m.z(seq)
    assert zt.shape == (5, 2, k, 4)
    # one layer: exactly s_t .. s_{t+K-1}; deeper: further ahead
    reach = k if layers == 1 else 2 * k - 1
    for t in range(k):
        y = seq.clone()
        y[:, :, :t] += 3.0  # the past of t never reaches z_t
        y[:, :, t + reach :] += 3.0
        assert torch.allclose(m.z(y)[:, :, t], zt[:, :, t], atol=1e-5), t
        for j in (t, min(t + k - 1, 2 * k - 2)):  # its own state and the window's last one do
            y = seq.clone()
            y[:, :, j] += 3.0
            assert not torch.allclose(m.z(y)[:, :, t], zt[:, :, t]), (t, j)
    obs = seq.transpose(1, 2)  # training layout [B, 2K-1, N, obs]
    assert m(obs, torch.rand(5, k, 2, 2)).shape == (5, k, 2, 2)
    shifted = _model(phi_layers=layers, phi_offset=1)  # phi_offset=1: z_t from s_{t+1} .. on
    longer, act = torch.randn(5, 2 * k, 2, 12), LOW + (HIGH - LOW) * torch.rand(5, k, 2, 2)
    by_hand = shifted.predict(
        shifted.z(longer[:, 1:].transpose(1, 2)), longer[:, :k].transpose(1, 2), act.transpose(1, 2)
    ).transpose(1, 2)
    assert torch.allclose(shifted(longer, act), by_hand, atol=1e-6)
    with pytest.raises(ValueError, match=r"expected 8 steps"):
        shifted(obs, act)
    with pytest.raises(ValueError, match=r"slices of 7 steps \(2K-1, K=4\)"):
        m.z(seq[:, :, :k])


# --------------------------------------------------------------------------- learning
def test_loss_decreases_on_a_tiny_dataset():
    torch.manual_seed(0)
    cfg = MAIGDTConfig(**{**TINY, "warmup_steps": 5, "lr": 3e-3, "grad_clip": 1.0})
    # the learning rate's schedule runs over 5000 updates
    ex = ExperimentConfig(batch_size=8, updates=5000)
    agent = MAIGDT(cfg, SPECS, ex)
    t, k = 40, cfg.context
    obs = 20.0 * torch.randn(3 * t, 2, 12)  # metres, as the env's (obs_scale 0.05)
    u = obs / 20.0
    # a = f(s)
    act = torch.stack((1.2 + torch.tanh(u[..., 0]), torch.tanh(u[..., 1] - u[..., 2])), -1)
    ep = torch.arange(3).repeat_interleave(t)
    td = TensorDict(
        {"agents": TensorDict({"observation": obs, "action": act}, [3 * t, 2]), "episode": ep},
        [3 * t],
    )
    rb = load_sequences(td, cfg.slice_len, batch_size=ex.batch_size * cfg.slice_len)
    batch = sequence_batch(rb.sample(), cfg.slice_len, k)
    assert batch[OBS_KEY].shape == (8, 2 * k - 1, 2, 12) and batch[ACTION_KEY].shape == (8, k, 2, 2)
    first = agent.loss(batch)["loss"].item()
    losses = [
        agent.update(sequence_batch(rb.sample(), cfg.slice_len, k))["loss"] for _ in range(60)
    ]
    assert all(math.isfinite(v) for v in losses)
    assert sum(losses[-5:]) / 5 < 0.4 * first


def test_lr_factor_by_hand():
    cfg = MAIGDTConfig(**TINY, warmup_steps=2, lr_min_ratio=0.1)
    f = lr_factor(cfg, 11)
    assert [f(0), f(1), f(2)] == [0.5, 1.0, 1.0]  # warm-up, then the cosine's top
    assert (
        f(6) == pytest.approx(0.55) and f(10) == pytest.approx(0.1) and f(50) == pytest.approx(0.1)
    )
    assert lr_factor(MAIGDTConfig(**TINY, warmup_steps=2, lr_schedule="constant"), 11)(10) == 1.0
    with pytest.raises(ValueError, match=r"action_dropout must be in \[0, 1\], got 1.5"):
        MAIGDTConfig(action_dropout=1.5)
    with pytest.raises(ValueError, match="lr_schedule"):
        MAIGDTConfig(lr_schedule="linear")


def test_ema_weights_by_hand_run_the_policy_and_fill_the_checkpoint(tmp_path):
    from fisher_rl.algos.maigdt import model_from_state

    torch.manual_seed(0)
    cfg = MAIGDTConfig(**{**TINY, "ema_decay": 0.5, "lr": 1e-2, "warmup_steps": 0})
    agent = MAIGDT(cfg, SPECS)
    k = cfg.context
    batch = TensorDict(
        {
            "agents": TensorDict(
                {
                    "observation": torch.randn(4, 2 * k - 1, 2, 12),
                    "action": LOW + (HIGH - LOW) * torch.rand(4, k, 2, 2),
                },
                [4],
            )
        },
        [4],
    )
    first = next(agent.model.parameters())
    agent.update(batch)
    p1 = first.detach().clone()
    agent.update(batch)
    d = min(0.5, 2 / 11)  # the ramped decay at the second average
    ema = next(agent.policy_model.parameters())
    assert torch.allclose(ema, d * p1 + (1 - d) * first.detach(), atol=1e-6)
    assert not torch.allclose(ema, first)
    pol = MAIGDTPolicy(agent.policy_model, torch.randn(9, 2, 12))
    assert pol.model is agent.ema.module
    path = save_state(
        tmp_path / "c.pt",
        {"modules": agent.state_dict(), "extra": {"arch": cfg.arch(2, 12), "config": {}}},
    )
    loaded = model_from_state(read_checkpoint(path), LOW, HIGH, path)
    assert torch.equal(next(loaded.parameters()), ema)  # the loader takes the averaged weights


def test_nan_guard_stops_before_the_step():
    cfg = MAIGDTConfig(**TINY)
    agent = MAIGDT(cfg, SPECS)
    k = cfg.context
    obs = torch.full((2, 2 * k - 1, 2, 12), float("nan"))
    batch = TensorDict(
        {"agents": TensorDict({"observation": obs, "action": torch.zeros(2, k, 2, 2)}, [2])}, [2]
    )
    before = [p.clone() for p in agent.model.parameters()]
    agent.n_updates = 7
    with pytest.raises(FloatingPointError, match="update 7: loss_action"):
        agent.update(batch)
    assert all(torch.equal(a, b) for a, b in zip(before, agent.model.parameters(), strict=True))


# --------------------------------------------------------------------------- execution
@pytest.mark.parametrize("offset", [0, 1])
def test_policy_rolling_context_matches_hand_built_windows_and_resets_per_env(offset):
    m = _model(phi_offset=offset)
    k = m.context
    expert = torch.randn(9, 2, 12)
    pol = MAIGDTPolicy(m, expert)
    e, steps = 2, 7
    obs = torch.randn(steps, e, 2, 12)
    reset = torch.zeros(steps, e, dtype=torch.bool)
    reset[0] = True
    reset[4, 1] = True  # env 1 restarts at step 4
    acts = []
    for i in range(steps):
        td = TensorDict({OBS_KEY: obs[i], "is_init": reset[i].unsqueeze(-1)}, [e])
        acts.append(pol(td)[ACTION_KEY])
    acts = torch.stack(acts)  # [steps, E, N, 2]

    def by_hand(env, i, start):
        """Action of env at step i from its own history since its reset at `start`."""
        hist = range(max(start, i - k + 1), i + 1)
        t_of = {j: j - start for j in hist}
        # the context sits in the slice that starts at its first step
        first = t_of[hist[0]] + offset
        z = m.z(expert[(torch.arange(2 * k - 1) + first).clamp(max=8)].transpose(0, 1))[
            :, : len(hist)
        ]
        s = obs[list(hist), env].transpose(0, 1)
        a = torch.stack([acts[j, env] if j < i else torch.zeros(2, 2) for j in hist], 1)
        return m.predict(z, s, a)[:, -1]

    for i in range(steps):
        for env in range(e):
            start = 4 if (env == 1 and i >= 4) else 0
            assert torch.allclose(acts[i, env], by_hand(env, i, start), atol=1e-5), (i, env)
    assert pol.state["t"].tolist() == [7, 3] and pol.state["len"].tolist() == [4, 3]


def test_policy_runs_in_the_batched_env_and_reads_tracking_env_resets():
    m = _model()
    env = fisher_rl.make_env("1", num_envs=3)
    pol = MAIGDTPolicy(m, torch.randn(30, 2, 12))
    td = env.rollout(6, pol, break_when_any_done=False)
    assert td[ACTION_KEY].shape == (3, 6, 2, 2)
    assert pol.state["t"].tolist() == [6, 6, 6]
    env.rollout(2, pol, break_when_any_done=False)  # a new rollout resets: "time" is 0 again
    assert pol.state["t"].tolist() == [2, 2, 2]
    with pytest.raises(ValueError, match="another number of AUVs"):
        MAIGDTPolicy(m, torch.randn(30, 3, 12), name="x.mcap")


# --------------------------------------------------------------------------- stage


@pytest.fixture(scope="module")
def expert_file(tmp_path_factory):
    d = tmp_path_factory.mktemp("maigdt")
    scen, path, td, meta = short_expert_file(
        d, max_steps=30, meta={"scenario": {"name": "short"}, "n_agents": 2}, foxglove_every=0
    )
    other = write_dataset(
        d / "other.mcap", td, {**meta, "scenario": {"name": "elsewhere"}}, foxglove_every=0
    )
    return scen, path, other, td


def _cfg(*overrides):
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base=None):
        return compose(config_name="config", overrides=list(overrides))


def _stage_args(scen, path, *more):
    return [
        "stage=maigdt",
        f"scenario='{scen}'",
        f"maigdt.dataset_paths=['{path}']",
        f"maigdt.expert_paths=['{path}']",
        *stage_overrides("maigdt", MAIGDTConfig, TINY),
        "maigdt.experiment.batch_size=4",
        "maigdt.experiment.updates=6",
        "maigdt.experiment.eval_interval=3",
        "maigdt.experiment.eval_episodes=2",
        "maigdt.experiment.checkpoint_interval=4",
        "maigdt.experiment.log_interval=2",
        "maigdt.experiment.progress=false",
        *more,
    ]


def test_maigdt_stage_smoke_train_checkpoint_and_loader(tmp_path, monkeypatch, expert_file):
    scen, path, _, _ = expert_file
    monkeypatch.chdir(tmp_path)
    cfg = _cfg(*_stage_args(scen, path))
    assert cfg.maigdt.algo.lr == pytest.approx(1e-4) and cfg.maigdt.algo.grad_clip == pytest.approx(
        0.25
    )
    metrics = STAGES["maigdt"](cfg)
    assert metrics["updates"] == 6 and metrics["samples_per_s"] > 0
    evals = metrics["history"]["evaluations"]
    assert [r["updates"] for r in evals] == [3, 6]
    task = str(scen)
    row = evals[-1][task]
    assert {
        "normalised_return",
        "normalised_return_agent0",
        "normalised_return_agent1",
        "return",
        "dataset_normalised_return",
    } <= set(row)
    assert (
        len([k for k in row if not k.startswith(("return", "normalised", "dataset", "terminated"))])
        >= 6
    )
    # experts score 1
    assert metrics["dataset"][task]["normalised_return"] == pytest.approx(1.0, abs=0.05)
    saved = json.loads((tmp_path / "metrics.json").read_text())
    assert saved["updates"] == 6
    assert list((tmp_path / "maigdt").rglob("*normalised_return*.csv"))
    env = fisher_rl.make_env(str(scen), num_envs=2, seed=1)
    pol = load_policy(tmp_path / "checkpoint.pt", env)
    assert isinstance(pol, MAIGDTPolicy)
    ev = evaluate_policy(pol, env)
    assert math.isfinite(ev["return"])
    ck = read_checkpoint(tmp_path / "checkpoint.pt")
    assert ck["counters"]["updates"] == 6 and ck["extra"]["algo"] == "maigdt"
    assert ck["extra"]["arch"]["context"] == 4 and "short" in ck["extra"]["condition"]
    # resume with other sizes: one line naming the checkpoint and the size
    bad = _cfg(
        *_stage_args(
            scen,
            path,
            "maigdt.algo.embed=32",
            "maigdt.experiment.updates=8",
            f"maigdt.resume='{tmp_path / 'checkpoint.pt'}'",
        )
    )
    with pytest.raises(
        ValueError, match=r"checkpoint.pt: checkpoint of another MAIGDT architecture: embed=16"
    ):
        STAGES["maigdt"](bad)


def test_observation_stats_by_hand_and_dataset_normalisation(tmp_path, monkeypatch, expert_file):
    obs = torch.tensor([[[1.0, 5.0], [3.0, 5.0]], [[5.0, 5.0], [7.0, 5.0]]])  # [T=2, N=2, 2]
    mean, std = observation_stats(obs)
    assert mean.tolist() == [4.0, 5.0]
    assert std[0].item() == pytest.approx(math.sqrt(20 / 3)) and std[1].item() == pytest.approx(
        1e-3
    )  # floor
    cfg = MAIGDTConfig(**TINY, obs_norm="dataset")
    with pytest.raises(ValueError, match="obs_norm=dataset needs the training observations"):
        MAIGDT(cfg, AgentSpecs(2, 2, LOW, HIGH))
    with pytest.raises(ValueError, match="obs_norm must be one of"):
        MAIGDTConfig(obs_norm="minmax")
    agent = MAIGDT(cfg, AgentSpecs(2, 2, LOW, HIGH), obs_stats=(mean, std))
    for model in (agent.model, agent.policy_model):  # the EMA copy has the same normalisation
        x = model.obs(obs)
        assert torch.allclose(x[..., 0].flatten(), (obs[..., 0].flatten() - 4.0) / std[0])
    # through the stage: the stats of the training file reach the checkpoint and the loaded policy
    scen, path, _, td = expert_file
    monkeypatch.chdir(tmp_path)
    STAGES["maigdt"](_cfg(*_stage_args(scen, path, "maigdt.algo.obs_norm=dataset")))
    env = fisher_rl.make_env(str(scen), num_envs=1)
    pol = load_policy(tmp_path / "checkpoint.pt", env)
    mean, std = observation_stats(td.get(OBS_KEY))
    assert torch.allclose(pol.model.obs.scale, 1.0 / std) and torch.allclose(
        pol.model.obs.shift, -mean / std
    )


def test_mirror_images_double_the_episodes_and_reach_training(tmp_path, monkeypatch, expert_file):
    scen, path, _, td = expert_file
    flat = td.select(*[k for k in (OBS_KEY, ACTION_KEY, "episode", ("next", "agents", "reward"))])
    both = with_mirror_images(flat)
    n = flat.shape[0]
    assert both.shape[0] == 2 * n and torch.equal(both[:n].get(OBS_KEY), flat.get(OBS_KEY))
    assert torch.equal(both[n:].get(OBS_KEY), mirror_observation(flat.get(OBS_KEY)))
    assert torch.equal(both[n:].get(ACTION_KEY), mirror_action(flat.get(ACTION_KEY)))
    ep, ep_image = flat.get("episode").unique(), both[n:].get("episode").unique()
    assert len(ep_image) == len(ep) and int(ep_image.min()) > int(ep.max())  # new ids, none shared
    # through the stage: the standardisation comes from the file and its mirror image together
    monkeypatch.chdir(tmp_path)
    STAGES["maigdt"](
        _cfg(
            *_stage_args(
                scen, path, "maigdt.algo.obs_norm=dataset", "maigdt.algo.mirror_augment=true"
            )
        )
    )
    pol = load_policy(tmp_path / "checkpoint.pt", fisher_rl.make_env(str(scen), num_envs=1))
    mean, std = observation_stats(both.get(OBS_KEY))
    assert torch.allclose(pol.model.obs.shift, -mean / std, atol=1e-5)
    # y entries average out
    assert torch.allclose(mean[1::2], torch.zeros_like(mean[1::2]), atol=1e-4)


def test_episode_scores_and_keep_best_episodes_by_hand():
    ep = torch.tensor([4, 4, 7, 7, 7, 9])  # 3 episodes of 2, 3 and 1 steps
    x = torch.tensor([1.0, 3.0, 5.0, 6.0, 7.0, 0.0])
    td = TensorDict({"episode": ep, "x": x}, [6])
    # chunks cross episodes
    scores = episode_scores(td, lambda t: t["x"].unsqueeze(-1).expand(-1, 2), chunk=4)
    assert scores.tolist() == [2.0, 6.0, 0.0]
    kept_td, kept = keep_best_episodes(td, scores, 0.5)  # ceil(1.5) = 2 episodes: 7, then 4
    assert kept.tolist() == [True, True, False] and kept_td["episode"].tolist() == [4, 4, 7, 7, 7]
    assert keep_best_episodes(td, scores, 1.0)[0].shape[0] == 6
    with pytest.raises(
        ValueError, match=r"fraction of episodes to keep must be in \(0, 1\], got 0"
    ):
        keep_best_episodes(td, scores, 0)
    with pytest.raises(ValueError, match=r"\[2\] episode scores for 3 episodes"):
        keep_best_episodes(td, scores[:2], 0.5)


def _madac_checkpoint(path, env):
    """A MADAC checkpoint for ``env`` holding a (freshly initialised) discriminator."""
    from fisher_rl.algos.discriminator import Discriminator
    from fisher_rl.algos.madac import MADACConfig
    from fisher_rl.algos.registry import checkpoint_provenance

    cfg = MADACConfig(disc_hidden=8)
    torch.manual_seed(1)
    disc = Discriminator(
        env.obs_dim,
        env.n_agents,
        env.action_low,
        env.action_high,
        hidden=8,
        obs_scale=cfg.obs_scale,
        use_spectral_norm=False,
    )
    save_state(
        path,
        {
            "modules": {"discriminator": disc.state_dict()},
            "extra": checkpoint_provenance("madac", vars(cfg), env, 0),
        },
    )
    return disc.eval()


def test_rank_by_a_discriminator_keeps_the_best_episodes(tmp_path, monkeypatch, expert_file):
    scen, path, _, td = expert_file
    monkeypatch.chdir(tmp_path)
    env = fisher_rl.make_env(str(scen), num_envs=1)
    disc = _madac_checkpoint(tmp_path / "madac.pt", env)
    m = STAGES["maigdt"](
        _cfg(
            *_stage_args(
                scen, path, f"maigdt.rank_by='{tmp_path / 'madac.pt'}'", "maigdt.rank_keep=0.5"
            )
        )
    )
    scores = episode_scores(td, disc.reward)  # the file's 2 episodes, scored by hand
    sel = m["episode_selection"]
    assert (sel["kept"], sel["episodes"]) == (1, 2)
    assert sel["score_kept"] == pytest.approx(float(scores.max()), abs=1e-5)
    assert sel["score_all"] == pytest.approx(float(scores.mean()), abs=1e-5)
    assert json.loads((tmp_path / "metrics.json").read_text())["episode_selection"]["kept"] == 1
    with pytest.raises(ValueError, match=r"maigdt.rank_keep=0.5 needs maigdt.rank_by"):
        STAGES["maigdt"](_cfg(*_stage_args(scen, path, "maigdt.rank_keep=0.5")))
    (tmp_path / "fresh").mkdir()
    monkeypatch.chdir(tmp_path / "fresh")  # a run of its own: this directory holds the one above
    with pytest.raises(
        ValueError,
        match=r"checkpoint.pt: checkpoint of algorithm 'maigdt', expected madac or maidac",
    ):
        STAGES["maigdt"](
            _cfg(
                *_stage_args(
                    scen,
                    path,
                    f"maigdt.rank_by='{tmp_path / 'checkpoint.pt'}'",
                    "maigdt.rank_keep=0.5",
                )
            )
        )


def test_multi_task_config_and_missing_default_dataset(tmp_path):
    cfg = _cfg("stage=maigdt", "scenario=2", "maigdt.tasks=[2,2ccw]", f"paths.data={tmp_path}")
    assert list(cfg.maigdt.tasks) == ["2", "2ccw"]
    with pytest.raises(
        FileNotFoundError,
        match=r"madac_scenario2_n2.mcap.*stage=dataset dataset.checkpoint=<checkpoint.pt> "
        r"scenario=2",
    ):
        STAGES["maigdt"](cfg)


def test_bad_inputs(tmp_path, expert_file):
    scen, path, other, td = expert_file
    env = fisher_rl.make_env(str(scen), num_envs=1)
    obs, _ = conditioning_trajectory(path, env)
    assert obs.shape[1:] == (2, 12) and obs.shape[0] >= 20
    with pytest.raises(ValueError, match=r"other.mcap: expert trajectory of scenario 'elsewhere'"):
        conditioning_trajectory(other, env)
    env3 = fisher_rl.make_env(str(scen), num_envs=1, n_agents=3)
    with pytest.raises(ValueError, match=r"experts.mcap: expert trajectory of 2 AUVs"):
        conditioning_trajectory(path, env3)
    with pytest.raises(
        ValueError,
        match=r"experts.mcap: every episode is shorter than the 79 steps.*K=40.*episodes 0",
    ):
        read_offline_datasets([path], MAIGDTConfig(context=40), 2, 12)
    with pytest.raises(ValueError, match=r"experts.mcap: observations are \[2, 12\] per step"):
        read_offline_datasets([path], MAIGDTConfig(context=4), 3, 15)
    short = td[td["episode"] == td["episode"][0]][:5].clone()
    mixed = torch.cat([td, short.set("episode", torch.full((5,), 99))])
    p2 = write_dataset(tmp_path / "mixed.mcap", mixed, foxglove_every=0)
    with pytest.warns(UserWarning, match=r"mixed.mcap: 1 episode\(s\) shorter than 7 steps.*: 99"):
        both, infos = read_offline_datasets([p2, path], MAIGDTConfig(context=4), 2, 12)
    assert len(infos) == 2 and both["episode"].unique().numel() == 3 + 2  # renumbered, never merged


# --------------------------------------------------------------------------- safety curation
def test_unsafe_steps_hand_computed():
    ep = torch.tensor([0, 0, 0, 0, 0, 1, 1, 1])
    clearance = torch.tensor([10.0, 10.0, 10.0, 7.0, 10.0, 10.0, 10.0, 7.0])
    # lead 1: the step inside d_safe and the one before it, never across an episode boundary
    # (step 4's next entry, step 7, belongs to episode 1)
    assert unsafe_steps(ep, clearance, 8.0, 1).tolist() == [
        False,
        False,
        True,
        True,
        False,
        False,
        True,
        True,
    ]
    assert unsafe_steps(ep, clearance, 8.0, 0).tolist() == [
        False,
        False,
        False,
        True,
        False,
        False,
        False,
        True,
    ]
    assert not unsafe_steps(ep, torch.full((8,), 9.0), 8.0, 100).any()
    # d_safe itself is safe (as danger_time)
    assert unsafe_steps(ep, torch.full((8,), 8.0), 8.0, 0).sum() == 0


def test_drop_flagged_steps_splits_runs():
    td = TensorDict(
        {
            "episode": torch.tensor([0, 0, 0, 0, 0, 1, 1, 1]),
            "x": torch.arange(8.0),
            DROP_KEY: torch.tensor([False, False, True, True, False, False, True, True]),
        },
        [8],
    )
    out, summary = drop_flagged_steps(td)
    assert out["x"].tolist() == [0.0, 1.0, 4.0, 5.0] and DROP_KEY not in out.keys()
    # a run after a dropped stretch is its own episode
    assert out["episode"].tolist() == [0, 0, 1, 2]
    assert summary == {"steps": 8, "steps_kept": 4, "episodes": 2, "episodes_touched": 2, "runs": 3}


def _curation_file(tmp_path, name, label=None):
    """4 + 6 steps of 2 AUVs; AUV 1 of episode 0 passes 2 m from the obstacle edge at step 3."""
    t = 10
    pos = torch.zeros(t, 2, 2)
    pos[:, :, 0] = 50.0  # far from the obstacle at (0, 0), radius 5
    pos[3, 1] = torch.tensor([7.0, 0.0])
    td = TensorDict(
        {
            "episode": torch.tensor([0] * 4 + [1] * 6),
            OBS_KEY: torch.randn(t, 2, 12),
            ACTION_KEY: torch.rand(t, 2, 2),
            "next": {"agents": {"reward": torch.zeros(t, 2, 1), "position": pos}},
        },
        [t],
    )
    meta = {
        "scenario": {"name": "s", "obstacles": [[0.0, 0.0, 5.0]]},
        "dt": 0.5,
        **({"action_label": label} if label else {}),
    }
    return write_dataset(tmp_path / name, td, meta, foxglove_every=0)


def test_read_offline_datasets_flags_unsafe_steps_of_executed_actions_only(tmp_path):
    cfg = MAIGDTConfig(context=2)
    executed, dart = (
        _curation_file(tmp_path, "a.mcap"),
        _curation_file(tmp_path, "dart.mcap", "clean"),
    )
    # lead = 1.0 / 0.5 = 2 steps
    td, _ = read_offline_datasets([executed, dart], cfg, 2, 12, unsafe_lead_s=1.0)
    assert td[DROP_KEY].tolist() == [False, True, True, True] + [False] * 6 + [False] * 10
    assert ("next", "agents", "position") not in td.keys(True)
    assert DROP_KEY not in read_offline_datasets([executed], cfg, 2, 12)[0].keys()
    with pytest.raises(ValueError, match=r"unsafe_lead_s must be >= 0 seconds"):
        read_offline_datasets([executed], cfg, 2, 12, unsafe_lead_s=-1.0)


def test_maigdt_stage_records_its_safety_curation(tmp_path, monkeypatch, expert_file):
    scen, path, _, td = expert_file
    monkeypatch.chdir(tmp_path)
    near = write_dataset(
        tmp_path / "near.mcap",
        td,
        {"scenario": {"name": "short", "obstacles": [[-10.0, 18.0, 4.0]]}, "dt": 0.08},
        foxglove_every=0,
    )
    metrics = STAGES["maigdt"](
        _cfg(
            *_stage_args(scen, near, "maigdt.unsafe_lead_s=0.4", f"maigdt.expert_paths=['{path}']")
        )
    )
    clearance = (td["next", "agents", "position"] - torch.tensor([-10.0, 18.0])).norm(dim=-1).amin(
        -1
    ) - 4.0
    _, ep = torch.unique_consecutive(td["episode"], return_inverse=True)
    dropped = int(unsafe_steps(ep, clearance, 8.0, 5).sum())  # lead 0.4 s / 0.08 s = 5 steps
    assert 0 < dropped < len(td)  # the AUVs pass inside d_safe of the obstacle
    saved = json.loads((tmp_path / "metrics.json").read_text())["dropped_steps"]
    assert saved == metrics["dropped_steps"]
    assert (saved["steps"], saved["steps_kept"], saved["unsafe_lead_s"]) == (
        len(td),
        len(td) - dropped,
        0.4,
    )


# --------------------------------------------------------------------------- own velocity
def test_own_velocity_state_in_data_condition_and_policy(tmp_path, monkeypatch, expert_file):
    scen, path, _, td = expert_file
    with pytest.raises(ValueError, match=r"mirror_augment .* cannot be combined with own_velocity"):
        MAIGDTConfig(own_velocity=True, mirror_augment=True)
    cfg = MAIGDTConfig(**TINY, own_velocity=True)
    assert cfg.input_dim(12) == 15 and MAIGDTConfig().input_dim(12) == 12
    data, _ = read_offline_datasets([path], cfg, 2, 12)
    assert data[OBS_KEY].shape[1:] == (2, 15)  # eq. 10's 12 values, then [u, v, r]
    assert torch.equal(data[OBS_KEY][..., :12], td[OBS_KEY]) and torch.equal(
        data[OBS_KEY][..., 12:], td["agents", "velocity"]
    )
    env = fisher_rl.make_env(str(scen), num_envs=2, seed=1)
    cond, _ = conditioning_trajectory(path, env, own_velocity=True)
    assert cond.shape[1:] == (2, 15)
    # an older checkpoint's arch without the key was made at the default (False)
    check_arch("old.pt", {"context": 4}, {"context": 4, "own_velocity": False})
    with pytest.raises(ValueError, match=r"old.pt: .*own_velocity=False \(wanted True\)"):
        check_arch("old.pt", {"context": 4}, {"context": 4, "own_velocity": True})
    monkeypatch.chdir(tmp_path)
    STAGES["maigdt"](_cfg(*_stage_args(scen, path, "maigdt.algo.own_velocity=true")))
    ck = read_checkpoint(tmp_path / "checkpoint.pt")
    assert ck["extra"]["arch"]["own_velocity"] is True and ck["extra"]["arch"]["obs_dim"] == 12
    assert ck["extra"]["condition"]["short"].shape[-1] == 15
    pol = load_policy(tmp_path / "checkpoint.pt", env)
    assert pol.model.obs_dim == 15 and math.isfinite(evaluate_policy(pol, env)["return"])
    # the policy reads the velocity beside the observation: another velocity, another action
    obs = env.reset()
    pol.reset()
    a = pol(obs.clone())[ACTION_KEY]
    pol.reset()
    moved = obs.clone()
    moved["agents", "velocity"] = moved["agents", "velocity"] + 1.0
    assert not torch.allclose(pol(moved)[ACTION_KEY], a)


def test_slice_start_weights_by_hand():
    from fisher_rl.algos.maigdt_data import SOURCE_KEY, slice_start_weights

    # file 0: episodes of 5 and 3 steps (3 + 1 starts of 3 steps); file 1:
    # one of 10 steps (8 starts)
    td = TensorDict(
        {
            "episode": torch.tensor([0] * 5 + [1] * 3 + [2] * 10),
            SOURCE_KEY: torch.tensor([0] * 8 + [1] * 10),
        },
        [18],
    )
    assert slice_start_weights(td, "episode", 3) is None
    step = slice_start_weights(td, "step", 3)
    assert step.tolist() == [1, 1, 1, 0, 0, 1, 0, 0] + [1] * 8 + [0, 0]
    file = slice_start_weights(td, "file", 3)
    assert torch.allclose(file, step * torch.tensor([0.25] * 8 + [0.125] * 10, dtype=torch.float64))
    # each file alike
    assert file[:8].sum() == pytest.approx(1.0) and file[8:].sum() == pytest.approx(1.0)
    with pytest.raises(ValueError, match="sampling must be one of"):
        MAIGDTConfig(sampling="trajectory")


def test_read_offline_datasets_records_each_steps_file(tmp_path):
    from fisher_rl.algos.maigdt_data import SOURCE_KEY

    paths = [_curation_file(tmp_path, "a.mcap"), _curation_file(tmp_path, "b.mcap", "clean")]
    td, _ = read_offline_datasets(paths, MAIGDTConfig(context=2), 2, 12)
    assert td[SOURCE_KEY].tolist() == [0] * 10 + [1] * 10


@pytest.mark.parametrize("sampling", ["step", "file"])
def test_maigdt_stage_trains_with_weighted_slices(tmp_path, monkeypatch, expert_file, sampling):
    scen, path, _, _ = expert_file
    monkeypatch.chdir(tmp_path)
    metrics = STAGES["maigdt"](_cfg(*_stage_args(scen, path, f"maigdt.algo.sampling={sampling}")))
    assert metrics["updates"] == 6 and math.isfinite(metrics["last"]["loss"])
