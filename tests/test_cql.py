"""CQL (stage 2 offline baseline): reward recomputation, the conservative penalty, updates,
the stage (single and multi-task), resume and the policy loader.

Offline data is made in-process with an ideal point tracker (never the shipped weights) and
stands in for the stage-1 dataset (``madac_scenario<id>_n<N>.mcap``, same TED layout).
"""

from __future__ import annotations

import json
import math
import shutil

import pytest
import torch
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf
from tensordict import TensorDict

import fisher_rl
from fisher_rl.algos.common import ACTION_KEY, OBS_KEY, NonFiniteLossError
from fisher_rl.algos.cql import CQL, CQLConfig, dataset_returns, offline_transitions
from fisher_rl.algos.learner import AgentSpecs
from fisher_rl.algos.registry import checkpoint_provenance, load_policy, read_checkpoint
from fisher_rl.config import CONF_DIR, RewardConfig, register_configs
from fisher_rl.data import load_transitions, read_dataset, write_dataset
from fisher_rl.experts.demos import EXPERT_VERSION, ExpertPolicy
from fisher_rl.experts.generate import expert_demonstrations, random_transitions
from fisher_rl.experts.normalisation import normalisation_constants
from fisher_rl.stages import STAGES
from fisher_rl.stages.expert import expert_dataset_path
from fisher_rl.utils.torch_files import save_state

from .helpers import ideal_tracker

register_configs()
torch.set_num_threads(1)

LOW, HIGH = torch.tensor([0.0, -1.0]), torch.tensor([2.4, 1.0])
TINY = [
    "cql.algo.hidden=16",
    "cql.algo.depth=1",
    "cql.experiment.batch_size=32",
    "cql.algo.num_random=2",
    "cql.experiment.progress=false",
    "cql.experiment.log_interval=2",
]


def _tiny_agent(**kw):
    cfg = CQLConfig(**{"hidden": 16, "depth": 1, "num_random": 4, **kw})
    return CQL(cfg, AgentSpecs(2, 12, LOW, HIGH))


def _rollout_rows(setting="mixed", t=16):
    env = fisher_rl.make_env("1", num_envs=2, reward=setting)
    td = env.rollout(t // 2, break_when_any_done=False).reshape(-1)
    return env, td


# --------------------------------------------------------------------------- reward recomputation
def test_reward_of_recorded_positions_by_hand_in_every_setting():
    # target at the origin, AUV 0 20 m east of it, AUV 1 30 m north; one far-away obstacle:
    # r_ti = (8, 18), r_tc = min = 8, r_o = 0, r_l = |(20, -30)| - 16, r_b = 3
    t = 1
    td = TensorDict(
        {
            OBS_KEY: torch.zeros(t, 2, 12),
            ACTION_KEY: torch.zeros(t, 2, 2),
            "next": {
                "agents": {
                    "observation": torch.zeros(t, 2, 12),
                    "position": torch.tensor([[[20.0, 0.0], [0.0, 30.0]]]),
                },
                "target": {"position": torch.zeros(t, 2)},
                "done": torch.zeros(t, 1, dtype=torch.bool),
                "terminated": torch.zeros(t, 1, dtype=torch.bool),
            },
        },
        [t],
    )
    obstacles = torch.tensor([[500.0, 500.0, 1.0]])
    r_l = math.hypot(20.0, 30.0) - 16.0
    expect = {
        "cooperative": (-0.125 * 8, -0.125 * 8),
        "mixed": (-0.125 * 8, -0.125 * (4 + 9)),
        "split": (-0.125 * 8, -0.125 * 18),
    }
    for setting, (a0, a1) in expect.items():
        rows = offline_transitions(td, RewardConfig(setting=setting), obstacles)
        r = rows["next", "agents", "reward"][0, :, 0]
        assert r.tolist() == pytest.approx(
            [a0 - 0.1 * r_l + 3.0, a1 - 0.1 * r_l + 3.0], abs=1e-5
        ), setting
    # the offline rows: zero absorbing flags, per-AUV done flags, truncated filled in
    assert torch.equal(rows["agents", "absorbing"], torch.zeros(t, 2, 1))
    assert torch.equal(rows["next", "agents", "absorbing"], torch.zeros(t, 2, 1))
    assert rows["next", "agents", "done"].shape == (t, 2, 1) and ("next", "truncated") in rows.keys(
        True
    )


@pytest.mark.parametrize("setting", ["cooperative", "mixed", "split"])
def test_recomputed_reward_matches_the_envs_on_recorded_data(setting):
    env, td = _rollout_rows(setting)
    rows = offline_transitions(td, env.reward_cfg, env.scenario.obstacles)
    assert torch.allclose(
        rows["next", "agents", "reward"], td["next", "agents", "reward"], atol=1e-5
    )
    # the same file rescored in another setting differs where the AUVs' distances differ
    other = "split" if setting != "split" else "cooperative"
    rescored = offline_transitions(td, RewardConfig(setting=other), env.scenario.obstacles)
    assert not torch.allclose(rescored["next", "agents", "reward"], td["next", "agents", "reward"])
    ret = dataset_returns(rows, td["episode"] if "episode" in td.keys() else None)
    assert ret.shape[-1] == 2


def test_dataset_returns_per_episode():
    rows = TensorDict(
        {
            ("next", "agents", "reward"): torch.tensor(
                [[1.0, 2.0], [3.0, 4.0], [5.0, 6.0]]
            ).unsqueeze(-1)
        },
        [3],
    )
    assert dataset_returns(rows, torch.tensor([7, 7, 9])).tolist() == [[4.0, 6.0], [5.0, 6.0]]


# --------------------------------------------------------------------------- the penalty
def _batch(b=16):
    env, td = _rollout_rows(t=b)
    return offline_transitions(td, env.reward_cfg, env.scenario.obstacles)


def test_cql_penalty_of_a_constant_q_by_hand():
    torch.manual_seed(0)
    agent = _tiny_agent(min_q_weight=5.0)
    batch = _batch()
    values = {}
    for c in (0.0, 7.0):  # Q(s, a) = c everywhere: weights 0, output bias c
        with torch.no_grad():
            for key, p in agent.loss.qvalue_network_params.items(True, True):
                p.zero_()
                if key[-1] == "bias" and p.shape[-1] == 1:  # the output layer's bias
                    p.fill_(c)
        torch.manual_seed(1)
        td = batch.clone()
        out = agent.loss(td)
        assert torch.allclose(td["pred_q1"], torch.full_like(td["pred_q1"], c))
        values[c] = float(out["loss_cql"].detach())
        pen = td["cql_q1_loss"]
        # same joint samples per AUV head
        assert pen.shape == (16, 2) and torch.allclose(pen[:, 0], pen[:, 1])
    # logsumexp(c - log mu) - c does not depend on c ...
    assert values[0.0] == pytest.approx(values[7.0], rel=1e-5)
    # ... and is at least its R uniform samples' part: 2 nets * w * (log R + N log |box|)
    bound = 2 * 5.0 * (math.log(4) + 2 * math.log(2.4 * 2.0))
    assert values[0.0] > bound > 0


def test_cql_penalty_lowers_q_off_the_data():
    torch.manual_seed(0)
    agent = _tiny_agent(min_q_weight=1.0, hidden=32)
    batch = _batch(32)
    opt = torch.optim.Adam(agent.critic_params, lr=1e-2)

    def gap():
        td = batch.clone()
        rnd = td.clone()
        u = torch.rand(td[ACTION_KEY].shape, generator=torch.Generator().manual_seed(5))
        rnd[ACTION_KEY] = LOW + (HIGH - LOW) * u
        q = agent.loss._vmap_qvalue_networkN0(
            td.select(*agent.critic.in_keys), agent.loss.qvalue_network_params
        )
        qr = agent.loss._vmap_qvalue_networkN0(
            rnd.select(*agent.critic.in_keys), agent.loss.qvalue_network_params
        )
        return float(
            (q["agents", "state_action_value"] - qr["agents", "state_action_value"]).mean().detach()
        )

    first, gap0 = None, gap()
    for _ in range(40):
        out = agent.loss(batch.clone())
        first = first if first is not None else float(out["loss_cql"].detach())
        opt.zero_grad()
        out["loss_cql"].backward()
        opt.step()
    assert float(agent.loss(batch.clone())["loss_cql"].detach()) < first
    assert gap() > max(gap0, 0.0) + 0.1  # the data's actions now score above random ones


# --------------------------------------------------------------------------- updates
def test_a_few_updates_change_the_networks_and_nan_is_refused():
    torch.manual_seed(0)
    agent = _tiny_agent(bc_updates=1)
    rb = load_transitions(_batch(32), batch_size=16)
    actor0 = [p.clone() for p in agent.actor.parameters()]
    critic0 = agent.loss.qvalue_network_params.clone()
    target0 = agent.loss.target_qvalue_network_params.clone()
    for _ in range(3):  # the first one by behaviour cloning
        m = agent.update(rb.sample())
        assert all(math.isfinite(v) for v in m.values())
    assert any(not torch.equal(a, b) for a, b in zip(actor0, agent.actor.parameters(), strict=True))
    assert not (critic0 == agent.loss.qvalue_network_params).all()
    assert not (target0 == agent.loss.target_qvalue_network_params).all()  # soft update
    assert float(agent.loss.log_alpha.detach()) != 0.0 and agent.loss.target_entropy == -2.0
    bad = rb.sample()
    bad["next", "agents", "reward"][0] = float("nan")
    agent.n_updates = 7
    with pytest.raises(NonFiniteLossError, match="update 7"):
        agent.update(bad)


# --------------------------------------------------------------------------- the stage
SHORT = {
    "name": "short",
    "obstacles": [{"center": [30.0, 14.0], "radius": 4.0}],
    "target": {
        "start": [0.0, 0.0],
        "heading_deg": 0.0,
        "speed": 1.2,
        "path": [{"kind": "line", "length": 100.0}],
    },
    "max_steps": 60,
}


@pytest.fixture(scope="module")
def data_dir(tmp_path_factory):
    """Two tiny tasks (mirrored obstacle), each with an expert file and a
    stand-in offline dataset."""
    d = tmp_path_factory.mktemp("cql")
    for name, y in (("short", 14.0), ("shortb", -14.0)):
        scen = d / f"{name}.yaml"
        OmegaConf.save(
            OmegaConf.create(
                {**SHORT, "name": name, "obstacles": [{"center": [30.0, y], "radius": 4.0}]}
            ),
            scen,
        )
        env = fisher_rl.make_env(str(scen), num_envs=2, start_jitter=0.5)
        td, _ = expert_demonstrations(env, ExpertPolicy.for_env(env, tracker=ideal_tracker))
        rnd = random_transitions(fisher_rl.make_env(str(scen), num_envs=2, seed=3))
        consts = normalisation_constants(td, rnd, env.scenario.obstacles, env.reward_cfg)
        write_dataset(
            expert_dataset_path(_cfg(f"scenario='{scen}'", f"paths.data='{d}'")),
            td,
            {"normalisation": consts, "expert_version": EXPERT_VERSION},
            foxglove_every=0,
        )
        write_dataset(
            d / f"madac_scenario{name}_n2.mcap", td, {"kind": "stand-in"}, foxglove_every=0
        )
    return d


def _cfg(*overrides):
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base=None):
        return compose(config_name="config", overrides=list(overrides))


def test_cql_config_defaults_and_multi_task_overrides():
    cfg = _cfg("stage=cql", "scenario=2", "cql.tasks=[2,2ccw]")
    a, ex = cfg.cql.algo, cfg.cql.experiment
    assert list(cfg.cql.tasks) == ["2", "2ccw"] and cfg.cql.dataset_paths is None
    assert (
        a.hidden,
        a.depth,
        a.lr_actor,
        a.lr_critic,
        ex.batch_size,
        a.tau,
        a.num_random,
        a.min_q_weight,
    ) == (256, 3, 1e-4, 3e-4, 256, 5e-3, 10, 5.0)
    with pytest.raises(ValueError, match="num_random"):
        CQLConfig(num_random=0)


def test_missing_default_dataset_names_the_file_and_the_command(tmp_path, data_dir):
    shutil.copy(data_dir / "short.yaml", tmp_path / "other.yaml")
    cfg = _cfg(
        "stage=cql", f"scenario='{tmp_path / 'other.yaml'}'", f"paths.data='{data_dir}'", *TINY
    )
    with pytest.raises(FileNotFoundError, match=r"madac_scenarioother_n2\.mcap.*stage=dataset"):
        STAGES["cql"](cfg)


def test_cql_refuses_dart_labelled_datasets(tmp_path, data_dir):
    td = read_dataset(data_dir / "madac_scenarioshort_n2.mcap")
    dart = write_dataset(
        tmp_path / "dart.mcap",
        td,
        {"kind": "offline_dataset", "action_label": "clean"},
        foxglove_every=0,
    )
    cfg = _cfg(
        "stage=cql",
        f"scenario='{data_dir / 'short.yaml'}'",
        f"paths.data='{data_dir}'",
        f"cql.dataset_paths=['{dart}']",
        *TINY,
    )
    with pytest.raises(ValueError, match=r"dart\.mcap: its actions are DART labels"):
        STAGES["cql"](cfg)


def test_cql_stage_multi_task_smoke_train_and_policy(tmp_path, monkeypatch, data_dir):
    monkeypatch.chdir(tmp_path)
    a, b = data_dir / "short.yaml", data_dir / "shortb.yaml"
    cfg = _cfg(
        "stage=cql",
        f"scenario='{a}'",
        f"paths.data='{data_dir}'",
        f"cql.tasks=['{a}','{b}']",
        "reward=split",
        "cql.experiment.updates=6",
        "cql.experiment.eval_interval=3",
        "cql.experiment.checkpoint_interval=4",
        *TINY,
    )
    metrics = STAGES["cql"](cfg)
    assert metrics["updates"] == 6 and metrics["updates_per_s"] > 0
    assert all(math.isfinite(v) for v in metrics["last"].values())
    evs = metrics["history"]["evaluations"]
    assert [e["updates"] for e in evs] == [3, 6] and all({str(a), str(b)} <= set(e) for e in evs)
    six = {
        "min_distance_mean",
        "min_distance_std",
        "consistency_mean",
        "consistency_std",
        "min_obstacle_distance",
        "danger_time",
    }
    assert six | {
        "normalised_return",
        "normalised_return_agent0",
        "normalised_return_agent1",
        "dataset_normalised_return",
    } <= set(evs[0][str(a)])
    # the score the run selects by: the mean over tasks of the normalised return
    assert evs[0]["score"] == pytest.approx(
        (evs[0][str(a)]["normalised_return"] + evs[0][str(b)]["normalised_return"]) / 2
    )
    # the dataset's own score is the expert file's in the split setting: its normalised return is 1
    assert metrics["dataset"][str(a)]["normalised_return"] == pytest.approx(1.0, abs=1e-3)
    assert metrics["dataset"][str(a)]["steps"] == 120
    assert json.loads((tmp_path / "metrics.json").read_text())["updates"] == 6
    assert list((tmp_path / "cql").rglob("*normalised_return*.csv"))
    ck = tmp_path / "checkpoint.pt"
    state = read_checkpoint(ck)
    assert state["extra"]["algo"] == "cql" and state["extra"]["tasks"] == [str(a), str(b)]
    assert state["counters"]["updates"] == 6 and state["extra"]["reward"] == "split"
    # the registered loader gives a policy that runs in the env
    env = fisher_rl.make_env(str(a), num_envs=2)
    policy = load_policy(ck, env)
    td = env.rollout(10, policy, break_when_any_done=False)
    act = td["agents", "action"]
    assert act.shape == (2, 10, 2, 2) and torch.isfinite(act).all()
    assert (act >= LOW - 1e-6).all() and (act <= HIGH + 1e-6).all()


def test_cql_stage_resumes_and_refuses_other_checkpoints(tmp_path, monkeypatch, data_dir):
    monkeypatch.chdir(tmp_path)
    scen = data_dir / "short.yaml"
    common = [
        "stage=cql",
        f"scenario='{scen}'",
        f"paths.data='{data_dir}'",
        "cql.experiment.eval_interval=0",
        "cql.experiment.logger=none",
        *TINY,
    ]
    first = STAGES["cql"](_cfg(*common, "cql.experiment.updates=4"))
    assert first["updates"] == 4
    saved = (tmp_path / "checkpoint.pt").rename(tmp_path / "first.pt")
    second = STAGES["cql"](_cfg(*common, "cql.experiment.updates=6", f"cql.resume='{saved}'"))
    # the history continues the first run's (it is in the checkpoint)
    assert second["updates"] == 6
    assert [r["updates"] for r in second["history"]["train"]] == [
        r["updates"] for r in first["history"]["train"]
    ] + [6]
    # a MADAC checkpoint is refused before any training
    env = fisher_rl.make_env(str(scen))
    other = save_state(
        tmp_path / "madac.pt", {"modules": {}, "extra": checkpoint_provenance("madac", {}, env, 0)}
    )
    with pytest.raises(ValueError, match="algorithm 'madac', expected cql"):
        STAGES["cql"](_cfg(*common, "cql.experiment.updates=6", f"cql.resume='{other}'"))
