"""Stage 1 around the learners: MASAC, exact resume, resume=true, provenance checks, the NaN
guard, the offline dataset (stage=dataset) and the bad inputs of the training stages."""

from __future__ import annotations

import math

import pytest
import torch
from hydra import compose, initialize_config_dir
from hydra.errors import ConfigCompositionException

import fisher_rl
from fisher_rl.algos.common import NonFiniteLossError, check_finite
from fisher_rl.algos.learner import AgentSpecs
from fisher_rl.algos.madac import MADACConfig
from fisher_rl.algos.masac import MASAC, MASACConfig, env_transitions
from fisher_rl.algos.registry import load_policy, read_checkpoint
from fisher_rl.config import CONF_DIR, register_configs
from fisher_rl.data import dataset_info, read_dataset
from fisher_rl.stages import STAGES
from fisher_rl.stages.dataset import NoisyPolicy, _levels

from .helpers import one_env, stage_overrides, train
from .test_madac import expert_file  # noqa: F401 - the module-scoped fixture

register_configs()
torch.set_num_threads(1)

TINY = dict(
    hidden=16,
    disc_hidden=16,
    batch_size=16,
    warmup_steps=60,
    frames_per_batch=60,
    utd=0.25,
    progress=False,
    logger="none",
)


def _cfg(*overrides):
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base=None):
        return compose(config_name="config", overrides=one_env(overrides))


def _params(agent):
    return torch.cat([p.detach().flatten() for p in agent.loss.parameters()])


# --------------------------------------------------------------------------- MASAC
def test_env_transitions_keep_the_env_reward_and_expand_flags():
    env = fisher_rl.make_env("1", num_envs=2)
    td = env.rollout(5, break_when_any_done=False).reshape(-1)
    rows = env_transitions(td)
    assert torch.equal(rows["next", "agents", "reward"], td["next", "agents", "reward"])
    assert rows["agents", "absorbing"].shape == (10, 2, 1) and not rows["agents", "absorbing"].any()
    assert rows["next", "agents", "done"].shape == (10, 2, 1)


@pytest.mark.parametrize("setting", ["cooperative", "mixed", "split"])
def test_masac_stage_runs_in_every_reward_setting(tmp_path, monkeypatch, expert_file, setting):  # noqa: F811
    scen, path = expert_file
    monkeypatch.chdir(tmp_path)
    cfg = _cfg(
        "stage=masac",
        f"scenario='{scen}'",
        f"reward={setting}",
        f"masac.expert_path='{path}'",
        *stage_overrides(
            "masac", MASACConfig, {k: v for k, v in TINY.items() if k != "disc_hidden"}
        ),
        "masac.experiment.total_frames=120",
        "masac.experiment.eval_interval=1",
    )
    m = STAGES["masac"](cfg)
    assert (m["frames"], m["updates"], m["episodes"]) == (120, 30, 2)  # 0.25 per frame from batch 1
    assert m["algo"] == "masac" and all(math.isfinite(v) for v in m["last"].values())
    ev = m["history"]["evaluations"][-1]
    assert {"normalised_return", "normalised_return_agent0", "return_agent1", "danger_time"} <= set(
        ev
    )
    ck = read_checkpoint(tmp_path / "checkpoint.pt")
    assert ck["extra"]["algo"] == "masac" and ck["extra"]["reward"] == setting
    assert ck["extra"]["config"]["share_critic_params"] is False  # one critic head per AUV


def test_masac_learns_from_the_env_reward():
    torch.manual_seed(0)
    agent = MASAC(
        MASACConfig(hidden=16),
        AgentSpecs(2, 12, torch.tensor([0.0, -1.0]), torch.tensor([2.4, 1.0])),
    )
    env = fisher_rl.make_env("1", num_envs=2)
    batch = env_transitions(env.rollout(8, break_when_any_done=False).reshape(-1))
    reward = batch["next", "agents", "reward"].clone()
    before = _params(agent).clone()
    out = agent.update(batch)
    assert torch.equal(batch["next", "agents", "reward"], reward)  # not relabelled
    assert not torch.equal(before, _params(agent)) and math.isfinite(out["loss_qvalue"])


# --------------------------------------------------------------------------- exact resume
class _Killer:
    """A logger that raises once the run has collected ``at`` frames: a crash mid-run."""

    def __init__(self, at):
        self.at = at

    def log_scalar(self, name, value, step=None):
        if step is not None and step >= self.at:
            raise KeyboardInterrupt("killed")


def _short_env(scen, seed=0):
    return fisher_rl.make_env(str(scen), num_envs=1, seed=seed)


def test_a_killed_run_resumed_from_its_checkpoint_ends_like_the_uninterrupted_run(
    tmp_path,
    expert_file,  # noqa: F811
):
    scen, path = expert_file
    experts = read_dataset(path)
    cfg = dict(**TINY, episodes=4, checkpoint_interval=1, eval_interval=2)

    whole_dir, crash_dir = tmp_path / "whole", tmp_path / "crash"
    whole_dir.mkdir(), crash_dir.mkdir()
    a, ma = train(
        MADACConfig,
        _short_env(scen),
        experts,
        **cfg,
        seed=3,
        out_dir=whole_dir,
        n_experts=2,
        eval_env=_short_env(scen, 9),
    )
    with pytest.raises(KeyboardInterrupt):  # killed while collecting episode 3
        train(
            MADACConfig,
            _short_env(scen),
            experts,
            **cfg,
            seed=3,
            out_dir=crash_dir,
            n_experts=2,
            eval_env=_short_env(scen, 9),
            run_logger=_Killer(at=170),
        )
    saved = read_checkpoint(crash_dir / "checkpoint.pt")
    assert saved["counters"]["episodes"] == 2  # the last checkpoint before the crash
    b, mb = train(
        MADACConfig,
        _short_env(scen),
        experts,
        **cfg,
        seed=3,
        out_dir=crash_dir,
        n_experts=2,
        eval_env=_short_env(scen, 9),
        resume=crash_dir / "checkpoint.pt",
    )
    assert (mb["frames"], mb["updates"], mb["episodes"]) == (
        ma["frames"],
        ma["updates"],
        ma["episodes"],
    )
    assert torch.equal(_params(a), _params(b))
    assert mb["last"] == ma["last"]
    assert mb["history"]["evaluations"] == ma["history"]["evaluations"]
    assert [r["env_return"] for r in mb["history"]["episodes"]] == [
        r["env_return"] for r in ma["history"]["episodes"]
    ]


def test_resume_refuses_another_algorithm_or_scenario(tmp_path, expert_file):  # noqa: F811
    scen, path = expert_file
    env = _short_env(scen)
    _, _ = train(
        MASACConfig,
        env,
        **{k: v for k, v in TINY.items() if k != "disc_hidden"},
        total_frames=60,
        out_dir=tmp_path,
    )
    with pytest.raises(ValueError, match="checkpoint of algorithm 'masac', expected madac"):
        train(
            MADACConfig,
            _short_env(scen),
            read_dataset(path),
            **TINY,
            total_frames=60,
            resume=tmp_path / "checkpoint.pt",
        )
    with pytest.raises(ValueError, match="checkpoint scenario is 'short' but the env's is '1'"):
        load_policy(tmp_path / "checkpoint.pt", fisher_rl.make_env("1"))
    with pytest.raises(ValueError, match="checkpoint n_agents is 2 but the env's is 3"):
        load_policy(tmp_path / "checkpoint.pt", fisher_rl.make_env(str(scen), n_agents=3))
    bad = tmp_path / "junk.pt"
    bad.write_bytes(b"not a checkpoint")
    with pytest.raises(ValueError, match="junk.pt: not a readable checkpoint"):
        load_policy(bad, env)


def test_resume_true_continues_the_checkpoint_in_the_runs_own_directory(tmp_path):
    from fisher_rl.stages.common import resume_checkpoint

    run = tmp_path / "outputs" / "madac" / "a"
    run.mkdir(parents=True)
    cfg = _cfg("stage=madac", "resume=true")
    with pytest.raises(
        FileNotFoundError,
        match=r"resume=true: no checkpoint.pt in this run's directory .*a; run it "
        r"again into the directory of the run to continue",
    ):
        resume_checkpoint(cfg, run, cfg.madac.resume, key="madac.resume")
    (run / "checkpoint.pt").write_bytes(b"x")
    assert resume_checkpoint(cfg, run, cfg.madac.resume, key="madac.resume") == str(
        run / "checkpoint.pt"
    )
    # a sibling run's checkpoint is never taken: a run knows its own directory
    assert not (tmp_path / "outputs" / "madac" / "b").exists()
    explicit = _cfg("stage=madac", "madac.resume=nowhere.pt")
    with pytest.raises(FileNotFoundError, match="madac.resume=nowhere.pt: no such checkpoint"):
        resume_checkpoint(explicit, run, explicit.madac.resume, key="madac.resume")
    fresh = _cfg("stage=madac")
    assert (
        resume_checkpoint(
            fresh, tmp_path / "outputs" / "madac" / "b", fresh.madac.resume, key="madac.resume"
        )
        is None
    )
    # a fresh run into a directory that holds a run refuses, before anything is written there
    with pytest.raises(
        FileExistsError,
        match=r"a/checkpoint.pt holds an earlier run of this job: pass "
        r"resume=true to continue it",
    ):
        resume_checkpoint(fresh, run, fresh.madac.resume, key="madac.resume")
    with pytest.raises(FileExistsError, match="holds an earlier run"):
        STAGES["madac"](fresh, run)
    assert (run / "checkpoint.pt").read_bytes() == b"x" and sorted(
        p.name for p in run.iterdir()
    ) == ["checkpoint.pt"]
    # the stage itself names its own key
    with pytest.raises(FileNotFoundError, match="madac.resume=nowhere.pt: no such checkpoint"):
        STAGES["madac"](explicit, run)


# --------------------------------------------------------------------------- episode rows
def test_episode_rows_sum_per_auv_until_done_and_carry_the_episodes_in_flight():
    """Two envs, two AUVs, three steps: env 0 ends at step 1 and again at step 2, env 1 never."""
    from fisher_rl.train.episodes import EpisodeStats, segment_sums

    sig = torch.tensor(
        [[[1.0, 3.0], [2.0, 4.0], [5.0, 5.0]], [[1.0, 1.0], [1.0, 1.0], [1.0, 1.0]]]
    )  # [env, T, N]
    done = torch.tensor([[False, True, True], [False, False, False]])
    sums, carry = segment_sums(sig, done, torch.tensor([[10.0, 0.0], [2.0, 2.0]]))
    # env 0: the episode in flight had 10 / 0, then 1+2 -> 13 / 7 at its end; the next one 5 / 5
    assert sums[0, 1].tolist() == [13.0, 7.0] and sums[0, 2].tolist() == [5.0, 5.0]
    assert sums[1, 2].tolist() == [5.0, 5.0] and carry.tolist() == [[0.0, 0.0], [5.0, 5.0]]
    # the rows: what RewardSum and StepCounter recorded at each done, the signal's sums beside
    from tensordict import TensorDict

    ep_reward = torch.tensor(
        [[[1.0, 3.0], [3.0, 7.0], [5.0, 5.0]], [[1.0, 1.0], [2.0, 2.0], [3.0, 3.0]]]
    )
    batch = TensorDict(
        {
            "next": {
                "done": done.unsqueeze(-1),
                "step_count": torch.tensor([[1, 2, 1], [1, 2, 3]]).unsqueeze(-1),
                "agents": TensorDict({"episode_reward": ep_reward.unsqueeze(-1)}, [2, 3, 2]),
            }
        },
        [2, 3],
    )
    stats = EpisodeStats(normalise=lambda r: r / 10)
    rows = stats.rows(batch, {"disc_return": sig})
    assert rows[0] == {
        "length": 2.0,
        "disc_return": 5.0,
        "disc_return_agent0": 3.0,
        "disc_return_agent1": 7.0,
        "env_return": 5.0,
        "env_return_agent0": 3.0,
        "env_return_agent1": 7.0,
        "normalised_return": 0.5,
    }
    assert rows[1]["length"] == 1.0 and rows[1]["env_return"] == 5.0 and len(rows) == 2
    assert stats.state_dict()["disc_return"].tolist() == [[0.0, 0.0], [3.0, 3.0]]


def test_reward_sum_restarts_per_env_on_partial_resets():
    from fisher_rl.train.episodes import EPISODE_REWARD_KEY, training_env

    env = training_env(fisher_rl.make_env("1", num_envs=3, seed=2, start_jitter=1.0))
    td = env.rollout(30, break_when_any_done=False)
    rew = td["next", "agents", "reward"]
    assert torch.allclose(td.get(("next", *EPISODE_REWARD_KEY)), rew.cumsum(1), atol=1e-4)
    # a reset of env 1 only: its sum and step count restart, the others go on
    cur = td[:, -1]["next"].clone()
    cur.set("_reset", torch.tensor([[False], [True], [False]]))
    out = env.reset(cur)
    assert out["agents", "episode_reward"][1].abs().sum() == 0 and out["step_count"].squeeze(
        -1
    ).tolist() == [30, 0, 30]


# --------------------------------------------------------------------------- NaN guard
def test_check_finite_names_the_update_and_the_loss():
    check_finite({"a": torch.tensor(1.0)}, 3)
    with pytest.raises(NonFiniteLossError, match=r"update 7: loss_qvalue is nan"):
        check_finite({"a": torch.tensor(1.0), "loss_qvalue": torch.tensor(float("nan"))}, 7)


def test_a_nan_loss_stops_training_and_keeps_the_last_good_checkpoint(
    tmp_path,
    expert_file,  # noqa: F811
    monkeypatch,
):
    scen, path = expert_file
    cfg = dict(**TINY, episodes=4, checkpoint_interval=1, eval_interval=0)
    from fisher_rl.algos import off_policy

    real = off_policy.MultiAgentSAC.sac_update

    def poisoned(self, batch):
        if self.n_updates >= 20:  # from the 21st update on, the rewards are NaN
            batch.set(
                ("next", "agents", "reward"),
                torch.full_like(batch["next", "agents", "reward"], float("nan")),
            )
        return real(self, batch)

    monkeypatch.setattr(off_policy.MultiAgentSAC, "sac_update", poisoned)
    with pytest.raises(NonFiniteLossError, match="update 21: loss_qvalue is nan"):
        train(MADACConfig, _short_env(scen), read_dataset(path), **cfg, out_dir=tmp_path)
    good = read_checkpoint(tmp_path / "checkpoint.pt")
    assert good["counters"]["updates"] == 15  # written after episode 1, before the NaN in batch 2
    assert all(
        torch.isfinite(v).all() for v in good["modules"]["loss"].values() if torch.is_tensor(v)
    )


# --------------------------------------------------------------------------- bad input
def test_training_stage_bad_inputs(tmp_path, monkeypatch, expert_file):  # noqa: F811
    scen, path = expert_file
    monkeypatch.chdir(tmp_path)
    base = [
        "stage=madac",
        f"scenario='{scen}'",
        f"madac.expert_path='{path}'",
        "madac.experiment.progress=false",
    ]
    with pytest.raises(ValueError, match="5 expert episodes requested but the dataset holds 2"):
        STAGES["madac"](_cfg(*base, "n_experts=5"))
    with pytest.raises(ValueError, match="n_experts must be >= 1"):
        STAGES["madac"](_cfg(*base, "n_experts=0"))
    corrupt = tmp_path / "corrupt.mcap"
    corrupt.write_bytes(path.read_bytes()[: len(path.read_bytes()) // 2])
    with pytest.raises(fisher_rl.data.DatasetError, match="corrupt.mcap"):
        STAGES["madac"](_cfg(*base[:2], f"madac.expert_path='{corrupt}'", "n_experts=1"))
    with pytest.raises(FileNotFoundError, match="missing.mcap"):
        STAGES["madac"](_cfg(*base[:2], "madac.expert_path=missing.mcap", "n_experts=1"))
    with pytest.raises(ConfigCompositionException) as bad:  # a choice fails at composition
        _cfg(*base, "n_experts=1", "discriminator=both")
    assert "Invalid value 'both', expected one of [centralized, decentralized]" in str(
        bad.value.__cause__
    )


def test_top_level_discriminator_override_gives_maidac(tmp_path, monkeypatch, expert_file):  # noqa: F811
    scen, path = expert_file
    monkeypatch.chdir(tmp_path)
    cfg = _cfg(
        "stage=madac",
        f"scenario='{scen}'",
        f"madac.expert_path='{path}'",
        "n_experts=1",
        "discriminator=decentralized",
        *stage_overrides("madac", MADACConfig, TINY),
        "madac.experiment.total_frames=60",
        "madac.experiment.eval_interval=0",
        "madac.dataset.episodes=0",
    )
    STAGES["madac"](cfg)
    ck = read_checkpoint(tmp_path / "checkpoint.pt")
    assert (
        ck["extra"]["algo"] == "maidac"
        and ck["extra"]["config"]["discriminator"] == "decentralized"
    )


# --------------------------------------------------------------------------- offline dataset
def test_noise_levels_are_spread_evenly_and_validated():
    assert _levels(6, [0.0, 0.5, 1.0]).tolist() == [0.0, 0.5, 1.0, 0.0, 0.5, 1.0]
    with pytest.raises(ValueError, match="noise_levels"):
        _levels(4, [])
    with pytest.raises(ValueError, match="dataset episodes must be >= 1"):
        _levels(0, [0.0])


def test_noisy_policy_adds_per_env_noise_within_the_box():
    env = fisher_rl.make_env("1", num_envs=3)
    const = torch.tensor([1.2, 0.0])

    def fixed(td):
        td.set(("agents", "action"), const.expand(3, 2, 2).clone())
        return td

    fixed.in_keys = [("agents", "observation")]
    pol = NoisyPolicy(
        fixed, torch.tensor([0.0, 0.1, 10.0]), env.action_low, env.action_high, seed=0
    )
    a = pol(env.reset())["agents", "action"]
    assert torch.equal(a[0], const.expand(2, 2))  # sigma 0: the deterministic action
    assert 0 < (a[1] - const).abs().max() < 0.6  # small noise
    assert (a >= env.action_low).all() and (a <= env.action_high).all()  # huge noise: clipped


def test_noisy_policy_runs_the_policys_mean_or_a_draw_of_it():
    """sample=False: the policy under DETERMINISTIC exploration (its mean); sample=True: under
    RANDOM (a draw of its own distribution), which is where a noise-free dataset's diversity comes
    from; the clean label is then the drawn action."""
    from torchrl.envs.utils import ExplorationType, exploration_type

    env = fisher_rl.make_env("1", num_envs=2)
    seen = []

    def spy(td):
        seen.append(exploration_type())
        mean = torch.tensor([1.2, 0.0]).expand(2, 2, 2)
        draw = mean + (0.5 if exploration_type() == ExplorationType.RANDOM else 0.0)
        td.set(("agents", "action"), draw.clone())
        return td

    spy.in_keys = [("agents", "observation")]
    for sample, shift in ((False, 0.0), (True, 0.5)):
        pol = NoisyPolicy(
            spy, torch.zeros(2), env.action_low, env.action_high, seed=0, sample=sample
        )
        out = pol(env.reset())
        assert torch.allclose(out["agents", "action"][..., 0], torch.full((2, 2), 1.2 + shift))
        # sigma 0: no added noise
        assert torch.equal(out["agents", "action"], out["agents", "clean_action"])
    assert seen == [ExplorationType.DETERMINISTIC, ExplorationType.RANDOM]


def test_noisy_policy_correlated_noise_is_ar1_with_unit_marginal_and_restarts_at_reset():
    from tensordict import TensorDict

    lo, hi = torch.tensor([-100.0, -100.0]), torch.tensor([100.0, 100.0])  # wide box: no clipping

    def zero(td):
        td.set(("agents", "action"), torch.zeros(4096, 1, 2))
        return td

    zero.in_keys = [("agents", "observation")]
    rho = 0.9
    # 0.01 x half range 100: e_t
    pol = NoisyPolicy(zero, torch.full((4096,), 0.01), lo, hi, seed=0, correlation=rho)
    steps = []
    for t in range(3):
        td = TensorDict(
            {
                "agents": {"observation": torch.zeros(4096, 1, 3)},
                "time": torch.full((4096, 1), float(t)),
            },
            [4096],
        )
        steps.append(pol(td)["agents", "action"])
    e0, e1, e2 = (x.flatten() for x in steps)
    # marginal N(0, 1) kept
    assert abs(float(e1.std()) - 1.0) < 0.05 and abs(float(e2.std()) - 1.0) < 0.05
    # lag-1 correlation rho
    assert abs(float(torch.corrcoef(torch.stack((e0, e1)))[0, 1]) - rho) < 0.03
    assert abs(float(torch.corrcoef(torch.stack((e0, e2)))[0, 1]) - rho**2) < 0.03
    td = TensorDict(
        {"agents": {"observation": torch.zeros(4096, 1, 3)}, "time": torch.zeros(4096, 1)}, [4096]
    )
    fresh = pol(td)["agents", "action"].flatten()  # time 0: a reset, fresh N(0, 1) noise
    assert abs(float(torch.corrcoef(torch.stack((e2, fresh)))[0, 1])) < 0.05
    with pytest.raises(ValueError, match="noise_correlation must be in"):
        NoisyPolicy(zero, torch.ones(2), lo, hi, correlation=1.0)


def test_madac_ends_with_an_offline_dataset_and_stage_dataset_remakes_it(
    tmp_path,
    monkeypatch,
    expert_file,  # noqa: F811
):
    scen, path = expert_file
    monkeypatch.chdir(tmp_path)
    train = [
        "stage=madac",
        f"scenario='{scen}'",
        f"madac.expert_path='{path}'",
        "n_experts=2",
        *stage_overrides("madac", MADACConfig, TINY),
        "madac.experiment.total_frames=120",
        "madac.experiment.eval_interval=0",
        "madac.dataset.episodes=6",
        "madac.dataset.noise_levels=[0.0,0.5,1.0]",
    ]
    m = STAGES["madac"](_cfg(*train))
    own = tmp_path / "offline_dataset.mcap"
    assert m["dataset"] == str(own)
    info = dataset_info(own)
    assert info.n_episodes == 6 and info.metadata["kind"] == "offline_dataset"
    assert [e["noise"] for e in info.metadata["episodes"]] == [0.0, 0.5, 1.0] * 2
    assert info.metadata["normalisation"] == dataset_info(path).metadata["normalisation"]
    assert all(e["normalised_return"] is not None for e in info.metadata["episodes"])
    shared = tmp_path / "data" / "madac_scenarioshort_n2.mcap"
    assert shared.exists()  # published for stage 2
    td = read_dataset(own)
    assert {("next", "agents", "reward"), ("agents", "position"), ("target", "position")} <= set(
        td.keys(True, True)
    )
    # stage=dataset from the checkpoint: refuses to overwrite, then writes where asked
    ds = [
        "stage=dataset",
        f"scenario='{scen}'",
        f"dataset.checkpoint='{tmp_path / 'checkpoint.pt'}'",
        "dataset.rollout.episodes=2",
    ]
    with pytest.raises(FileExistsError, match="madac_scenarioshort_n2.mcap exists"):
        STAGES["dataset"](_cfg(*ds))
    out = STAGES["dataset"](_cfg(*ds, "dataset.out=again.mcap"))
    assert dataset_info(out).n_episodes == 2
    with pytest.raises(ValueError, match="needs dataset.checkpoint"):
        STAGES["dataset"](_cfg("stage=dataset", f"scenario='{scen}'"))
    # sample_policy: the policy's own draws, seeded per policy: the same file twice, whatever the
    # caller's global stream
    from fisher_rl.stages.dataset import OfflineDatasetConfig, write_offline_dataset

    sampled = OfflineDatasetConfig(
        episodes=2, snapshots=0, noise_levels=[0.0], sample_policy=True, publish=False
    )
    meta = dataset_info(path).metadata
    torch.manual_seed(1)
    a = read_dataset(
        write_offline_dataset(
            _cfg(*ds), tmp_path / "checkpoint.pt", sampled, meta, out=tmp_path / "s1.mcap"
        )
    )
    torch.manual_seed(2)
    b = read_dataset(
        write_offline_dataset(
            _cfg(*ds), tmp_path / "checkpoint.pt", sampled, meta, out=tmp_path / "s2.mcap"
        )
    )
    assert torch.equal(a["agents", "action"], b["agents", "action"])


def test_training_snapshots_are_evenly_spaced_and_exclude_the_final_policy(tmp_path):
    from fisher_rl.stages.dataset import training_snapshots

    (tmp_path / "snapshots").mkdir()
    for k in (10, 20, 30, 40, 50, 60):
        (tmp_path / "snapshots" / f"episode{k:05d}.pt").write_bytes(b"x")
    names = [p.name for p in training_snapshots(tmp_path, 3)]
    # 60 = the final policy
    assert names == ["episode00010.pt", "episode00030.pt", "episode00050.pt"]
    assert len(training_snapshots(tmp_path, 10)) == 5 and training_snapshots(tmp_path, 0) == []
    assert training_snapshots(tmp_path / "nowhere", 3) == []


def test_expert_rollouts_with_clean_labels_are_dart(tmp_path, monkeypatch, expert_file):  # noqa: F811
    """``action_label=clean`` keeps the states of the noisy rollout and records the noise-free
    action there; with the same seed the two labels give the same states."""
    from fisher_rl.stages.dataset import OfflineDatasetConfig, write_offline_dataset

    scen, path = expert_file
    monkeypatch.chdir(tmp_path)
    cfg, meta = _cfg("stage=dataset", f"scenario='{scen}'"), dataset_info(path).metadata

    def write(label):
        ds = OfflineDatasetConfig(
            episodes=2,
            snapshots=0,
            noise_levels=[0.0, 0.5],
            noise_correlation=0.9,
            action_label=label,
            publish=False,
        )
        out = write_offline_dataset(cfg, "experts", ds, meta, out=tmp_path / f"{label}.mcap")
        return read_dataset(out), dataset_info(out).metadata

    (ran, m_ran), (dart, m_dart) = write("executed"), write("clean")
    assert m_dart["action_label"] == "clean" and m_ran["action_label"] == "executed"
    assert m_dart["algo"] == "experts" and m_dart["checkpoints"] == ["experts"]
    assert ("agents", "clean_action") not in dart.keys(True, True)
    # the same rollout
    assert torch.equal(ran["agents", "observation"], dart["agents", "observation"])
    ep = ran["episode"]
    a_ran, a_dart = ran["agents", "action"], dart["agents", "action"]
    assert torch.equal(a_ran[ep == 0], a_dart[ep == 0])  # noise 0: executed = clean
    # noise 0.5 x half range [1.2, 1.0]
    diff = (a_ran[ep == 1] - a_dart[ep == 1]).abs().mean(0).mean(0)
    assert (diff > 0.1).all() and (diff < 0.6).all()
    low, high = torch.tensor([0.0, -1.0]), torch.tensor([2.4, 1.0])
    assert (a_dart >= low).all() and (a_dart <= high).all()
    with pytest.raises(ConfigCompositionException) as bad:
        _cfg(
            "stage=dataset",
            f"scenario='{scen}'",
            "dataset.checkpoint=experts",
            "dataset.rollout.action_label=noisy",
        )
    assert "Invalid value 'noisy', expected one of [executed, clean]" in str(bad.value.__cause__)


def test_noisy_policy_bursts_perturb_burst_of_every_period_steps_at_a_phase_per_env():
    from tensordict import TensorDict

    lo, hi = torch.tensor([-100.0, -100.0]), torch.tensor([100.0, 100.0])

    def zero(td):
        td.set(("agents", "action"), torch.zeros(64, 1, 2))
        return td

    zero.in_keys = [("agents", "observation")]
    pol = NoisyPolicy(
        zero, torch.full((64,), 0.01), lo, hi, seed=0, correlation=0.9, burst=2, period=5
    )
    on, moved = [], []
    for t in range(12):
        if t == 10:  # every env resets: the pattern restarts at its phase
            t = 0
        td = TensorDict(
            {
                "agents": {"observation": torch.zeros(64, 1, 3)},
                "time": torch.full((64, 1), float(t)),
            },
            [64],
        )
        out = pol(td)
        on.append(out["perturbed"].squeeze(-1))
        moved.append(out["agents", "action"].abs().amax((-1, -2)) > 0)
    on, moved = torch.stack(on, 1), torch.stack(moved, 1)  # [env, step]
    assert torch.equal(on, moved)  # noise exactly in the flagged steps
    assert (on[:, :10].sum(1) == 4).all()  # 2 of every 5 steps
    # periodic, restarted
    assert torch.equal(on[:, :5], on[:, 5:10]) and torch.equal(on[:, 10:12], on[:, :2])
    assert len({tuple(r) for r in on[:, :5].int().tolist()}) > 1  # envs at different phases
    with pytest.raises(
        ValueError, match=r"noise_burst \(5\) must be >= 0 and, when > 0, below noise_period \(5\)"
    ):
        NoisyPolicy(zero, torch.ones(2), lo, hi, burst=5, period=5)


def test_noisy_policy_with_a_driver_runs_the_drivers_action_in_bursts_and_labels_the_policys():
    from tensordict import TensorDict

    lo, hi = torch.tensor([-100.0, -100.0]), torch.tensor([100.0, 100.0])
    seen = []

    def const(value, log=None):
        def pol(td):
            if log is not None:
                log.append(td["time"][0].item())
            td.set(("agents", "action"), torch.full((8, 1, 2), value))
            return td

        pol.in_keys = [("agents", "observation")]
        return pol

    pol = NoisyPolicy(
        const(1.0), torch.zeros(8), lo, hi, seed=0, burst=3, period=7, driver=const(-2.0, seen)
    )
    for t in range(14):
        td = TensorDict(
            {"agents": {"observation": torch.zeros(8, 1, 3)}, "time": torch.full((8, 1), float(t))},
            [8],
        )
        out = pol(td)
        on = out["perturbed"].view(8, 1, 1)
        # noise level 0: the driver's action exactly in the flagged steps, the policy's elsewhere
        assert torch.equal(out["agents", "action"], torch.where(on, -2.0, 1.0).expand(8, 1, 2))
        # the policy's label throughout
        assert torch.equal(out["agents", "clean_action"], torch.ones(8, 1, 2))
    assert seen == [float(t) for t in range(14)]  # the driver saw every step, not only its own
    with pytest.raises(ValueError, match="a driver acts in the burst steps only"):
        NoisyPolicy(const(1.0), torch.zeros(8), lo, hi, driver=const(0.0))


def test_burst_noise_dataset_records_recoveries_and_maigdt_skips_the_perturbed_steps(
    tmp_path,
    monkeypatch,
    expert_file,  # noqa: F811
):
    from fisher_rl.algos.maigdt import MAIGDTConfig
    from fisher_rl.algos.maigdt_data import DROP_KEY, read_offline_datasets
    from fisher_rl.stages.dataset import OfflineDatasetConfig, write_offline_dataset

    scen, path = expert_file
    monkeypatch.chdir(tmp_path)
    cfg, meta = _cfg("stage=dataset", f"scenario='{scen}'"), dataset_info(path).metadata

    def write(label):
        ds = OfflineDatasetConfig(
            episodes=2,
            snapshots=0,
            noise_levels=[0.5],
            noise_correlation=0.9,
            action_label=label,
            noise_burst=3,
            noise_period=10,
            publish=False,
        )
        return write_offline_dataset(cfg, "experts", ds, meta, out=tmp_path / f"{label}.mcap")

    ran_path, clean_path = write("executed"), write("clean")
    ran, clean = read_dataset(ran_path), read_dataset(clean_path)
    assert dataset_info(ran_path).metadata["noise_burst"] == 3
    hit = ran["perturbed"].squeeze(-1)
    assert 0 < int(hit.sum()) < len(hit)
    same = (ran["agents", "action"] - clean["agents", "action"]).abs().amax((-1, -2)) == 0
    assert bool(same[~hit].all()) and not bool(same[hit].all())  # between bursts: executed = clean
    td, _ = read_offline_datasets([ran_path], MAIGDTConfig(context=2), 2, 12)
    assert torch.equal(td[DROP_KEY], hit)
    # with clean labels the perturbed steps are labelled with the expert's own actions: all kept
    td, _ = read_offline_datasets([clean_path], MAIGDTConfig(context=2), 2, 12)
    assert DROP_KEY not in td.keys() and td.shape[0] == len(hit)
    with pytest.raises(
        ValueError, match=r"noise_burst \(3\) must be >= 0 and, when > 0, below noise_period \(0\)"
    ):
        STAGES["dataset"](
            _cfg(
                "stage=dataset",
                f"scenario='{scen}'",
                "dataset.checkpoint=experts",
                "dataset.rollout.noise_burst=3",
            )
        )
    # a driver (here the expert itself) in the bursts: recorded in the
    # metadata; refused without bursts
    out = STAGES["dataset"](
        _cfg(
            "stage=dataset",
            f"scenario='{scen}'",
            "dataset.checkpoint=experts",
            "dataset.driver=experts",
            "dataset.rollout.episodes=2",
            "dataset.rollout.noise_burst=3",
            "dataset.rollout.noise_period=10",
            f"dataset.out={tmp_path / 'driven.mcap'}",
        )
    )
    assert dataset_info(out).metadata["driver"] == "experts"
    out = STAGES["dataset"](
        _cfg(
            "stage=dataset",
            f"scenario='{scen}'",
            "dataset.checkpoint=experts",
            "dataset.rollout.episodes=1",
            "dataset.rollout.expert_reanchor_m=2.0",
            f"dataset.out={tmp_path / 'reanchored.mcap'}",
        )
    )
    assert dataset_info(out).metadata["expert_reanchor_m"] == 2.0
    with pytest.raises(ValueError, match="a driver acts in the burst steps only"):
        STAGES["dataset"](
            _cfg(
                "stage=dataset",
                f"scenario='{scen}'",
                "dataset.checkpoint=experts",
                "dataset.driver=experts",
                f"dataset.out={tmp_path / 'no.mcap'}",
            )
        )
