"""stage=export: an expert file as a Minari dataset (read back with ``minari.load_dataset``) and a
D4RL-style ``.npz``, both compared step for step with the MCAP file."""

from __future__ import annotations

import gymnasium
import numpy as np
import pytest
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

import fisher_rl.experts.demos as demos
from fisher_rl.config import CONF_DIR, register_configs
from fisher_rl.data import DatasetError, read_dataset
from fisher_rl.data.export import episode_arrays
from fisher_rl.envs.gym_env import ENV_ID
from fisher_rl.stages import STAGES
from fisher_rl.stages.expert import expert_dataset_path

from .helpers import SHORT_SCENARIO, ideal_tracker

minari = pytest.importorskip("minari")
register_configs()


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    """The short scenario's expert file (2 episodes, made by stage=expert) and its export."""
    d = tmp_path_factory.mktemp("export")
    scen = d / "short.yaml"
    OmegaConf.save(OmegaConf.create(SHORT_SCENARIO), scen)
    mp = pytest.MonkeyPatch()
    mp.setattr(demos, "load_waypoint_tracker", lambda path=None, device="cpu": ideal_tracker)
    mp.setenv("MINARI_DATASETS_PATH", str(d / "elsewhere"))  # the export must not write there
    overrides = [
        f"paths.data={d}",
        f"scenario={scen}",
        "n_experts=2",
        "expert.random_episodes=1",
        "reward=split",
    ]
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base=None):
        STAGES["expert"](compose(config_name="config", overrides=["stage=expert", *overrides]))
        cfg = compose(config_name="config", overrides=["stage=export", *overrides])
    source = expert_dataset_path(cfg)
    out = STAGES["export"](cfg, out_dir=d / "run")
    mp.undo()
    return source, out, cfg, d


def test_minari_dataset_matches_the_mcap_file_step_for_step(exported, monkeypatch):
    source, out, _, d = exported
    assert not (d / "elsewhere").exists() and not list(d.glob("*.lock"))  # no lock file left either
    monkeypatch.setenv("MINARI_DATASETS_PATH", out["minari_dir"])
    ds = minari.load_dataset(out["dataset_id"])
    td = read_dataset(source)
    episode = td["episode"]
    ids = episode.unique_consecutive().tolist()
    assert ds.total_episodes == len(ids) == 2 and ds.total_steps == td.shape[0]
    for ep, data in zip(ids, ds.iterate_episodes(), strict=True):
        rows = td[episode == ep]
        n = rows.shape[0]
        assert np.array_equal(data.observations[:n], rows["agents", "observation"].numpy())
        assert np.array_equal(
            data.observations[n], rows["next", "agents", "observation"][-1].numpy()
        )
        assert np.array_equal(data.actions, rows["agents", "action"].numpy())
        agent_rewards = rows["next", "agents", "reward"][..., 0].numpy()
        assert np.array_equal(data.rewards, agent_rewards.mean(-1, dtype=np.float64))
        assert np.array_equal(data.terminations, rows["next", "terminated"].reshape(-1).numpy())
        assert np.array_equal(data.truncations, rows["next", "truncated"].reshape(-1).numpy())
    assert data.truncations[-1]  # the 60-step scenario ran to its end


def test_recover_environment_gives_the_registered_env_of_that_world(exported, monkeypatch):
    _, out, _, _ = exported
    monkeypatch.setenv("MINARI_DATASETS_PATH", out["minari_dir"])
    ds = minari.load_dataset(out["dataset_id"])
    env = ds.recover_environment()
    assert (
        env.spec.id == ENV_ID
        and env.spec.kwargs["reward"] == "split"
        and env.spec.kwargs["n_agents"] == 2
    )
    assert env.unwrapped.torchrl_env.max_steps == 60  # the short scenario, not scenario 1
    assert env.observation_space == ds.observation_space and env.action_space == ds.action_space
    assert ds.recover_environment(eval_env=True).spec.kwargs == env.spec.kwargs
    # the task's nominal env (the experts' start jitter is theirs): it runs the recorded actions
    data = next(ds.iterate_episodes())
    obs, _ = env.reset(seed=0)
    assert obs.shape == data.observations[0].shape
    # the experts start up to 1 m (and 5 degrees) off the nominal start, with 0.05 m of sensor noise
    assert np.abs(obs - data.observations[0]).max() < 4.0
    steps = [env.step(a) for a in data.actions]
    assert steps[-1][3] and not any(s[2] for s in steps)  # truncated at the 60th step, as recorded
    # the expert file's normalisation constants are the dataset's reference scores
    assert minari.get_normalized_score(ds, np.array([data.rewards.sum()])).item() == pytest.approx(
        (data.rewards.sum() - ds.storage.metadata["ref_min_score"])
        / (ds.storage.metadata["ref_max_score"] - ds.storage.metadata["ref_min_score"])
    )


def test_d4rl_npz_holds_the_same_steps(exported):
    source, out, _, _ = exported
    td = read_dataset(source)
    with np.load(out["npz"]) as f:
        got = dict(f)
    t = td.shape[0]
    assert set(got) >= {"observations", "actions", "rewards", "terminals", "timeouts"}
    assert np.array_equal(
        got["observations"].reshape(t, 2, -1), td["agents", "observation"].numpy()
    )
    assert np.array_equal(
        got["next_observations"].reshape(t, 2, -1), td["next", "agents", "observation"].numpy()
    )
    assert np.array_equal(got["actions"].reshape(t, 2, 2), td["agents", "action"].numpy())
    assert np.allclose(got["rewards"], td["next", "agents", "reward"][..., 0].mean(-1).numpy())
    assert (
        got["terminals"].dtype == np.bool_ and got["timeouts"].sum() == 2
    )  # both episodes reached the end
    assert np.array_equal(got["episode"], td["episode"].numpy())


def test_export_refuses_to_overwrite_and_broken_trajectories(exported):
    _, out, cfg, d = exported
    with pytest.raises(FileExistsError, match="exists; pass export.overwrite=true"):
        STAGES["export"](cfg, out_dir=d / "run")
    td = read_dataset(exported[0])
    td["agents", "observation"][5] += 1.0
    with pytest.raises(DatasetError, match="not one trajectory: the observation at row 5"):
        episode_arrays(td, "bad.mcap")
    with pytest.raises(
        DatasetError, match=r"cannot export without \[\('next', 'agents', 'reward'\)\]"
    ):
        episode_arrays(td.exclude(("next", "agents", "reward")), "bare.mcap")


def test_export_config_composes_from_the_cli_spelling():
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base=None):
        cfg = compose(
            config_name="config", overrides=["stage=export", "export.dataset_id=ns/name-v1"]
        )
    assert cfg.export.dataset_id == "ns/name-v1" and cfg.export.overwrite is False
    assert gymnasium.spec(ENV_ID).vector_entry_point is not None


def test_a_relative_minari_dir_is_the_one_written(exported, tmp_path, monkeypatch):
    source, _, _, _ = exported
    from fisher_rl.data.export import write_minari
    from fisher_rl.stages.export import env_spec_of

    td, meta = read_dataset(source, with_metadata=True)
    monkeypatch.chdir(tmp_path)
    written = write_minari(
        "ns/again-v0",
        episode_arrays(td),
        env_spec_of(meta, 2),
        "rel",
        algorithm_name="experts",
        description="the short scenario's experts",
        requirements=[],
    )
    assert written == tmp_path / "rel" / "ns" / "again-v0" and not list(
        (tmp_path / "rel").glob(".*")
    )
    monkeypatch.setenv("MINARI_DATASETS_PATH", "rel")
    assert minari.load_dataset("ns/again-v0").total_steps == td.shape[0]
