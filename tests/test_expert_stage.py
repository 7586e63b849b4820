"""stage=expert / stage=inspect and the shared expert file (lock, reuse, bad inputs)."""

from __future__ import annotations

import threading

import pytest
import torch
from hydra import compose, initialize_config_dir

import fisher_rl.experts.demos as demos
from fisher_rl.config import CONF_DIR, register_configs
from fisher_rl.data import DatasetError, dataset_info, read_dataset
from fisher_rl.stages import STAGES
from fisher_rl.stages.expert import ensure_expert_dataset, expert_dataset_path

from .test_experts import ideal_tracker

register_configs()


@pytest.fixture(autouse=True)
def _ideal_tracker(monkeypatch):
    """Expert generation without the shipped policy (tested on its own in test_waypoint)."""
    monkeypatch.setattr(
        demos, "load_waypoint_tracker", lambda path=None, device="cpu": ideal_tracker
    )


def _cfg(tmp_path, *overrides):
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base=None):
        return compose(config_name="config", overrides=[f"paths.data={tmp_path}", *overrides])


def test_expert_stage_writes_a_dataset_that_inspect_summarises(tmp_path, capsys):
    cfg = _cfg(tmp_path, "stage=expert", "scenario=2", "n_experts=3", "expert.random_episodes=2")
    meta = STAGES["expert"](cfg)
    path = expert_dataset_path(cfg)
    assert (
        path.parent == tmp_path and path.name.startswith("experts_scenario2_n2-") and path.exists()
    )
    info = dataset_info(path)
    assert info.n_episodes == 3 and info.metadata["kind"] == "expert_demonstrations"
    assert info.metadata["scenario"]["obstacles"] == [[0.0, 0.0, 8.0]]
    assert set(info.metadata["normalisation"]) == {"cooperative", "mixed", "split"}
    assert meta["indicators"]["danger_time"][0] == 0.0
    td = read_dataset(path)
    assert td["agents", "position"].shape[1:] == (2, 2) and td["target", "position"].shape[1:] == (
        2,
    )
    # the disturbances make the episodes differ
    starts = td["agents", "position"][td["step_count"].squeeze(-1) == 0]
    assert starts.shape[0] == 3 and not torch.allclose(starts[0], starts[1])
    # inspect recomputes the indicators from the recorded states
    summary = STAGES["inspect"](_cfg(tmp_path, "stage=inspect", f"path={path}"))
    out = capsys.readouterr().out
    assert "episodes:  3" in out and "scenario:  2" in out
    assert summary["min_distance_mean"][0] == pytest.approx(
        meta["indicators"]["min_distance_mean"][0], rel=1e-4
    )
    assert summary["danger_time"][0] == pytest.approx(meta["indicators"]["danger_time"][0])


def test_expert_stage_refuses_to_overwrite(tmp_path):
    cfg = _cfg(tmp_path, "stage=expert", "scenario=1", "n_experts=1", "expert.random_episodes=1")
    STAGES["expert"](cfg)
    with pytest.raises(FileExistsError, match="expert.overwrite=true"):
        STAGES["expert"](cfg)


def test_ensure_generates_once_under_concurrency_and_checks_counts(tmp_path, monkeypatch):
    cfg = _cfg(tmp_path, "scenario=1", "n_experts=1")
    # at least 2 even when 1 is asked
    monkeypatch.setattr("fisher_rl.stages.expert.MIN_SHARED_EPISODES", 2)
    calls = []
    import fisher_rl.stages.expert as expert

    real = expert.generate_expert_dataset

    def counting(*a, **k):
        calls.append(1)
        return real(*a, **k)

    expert.generate_expert_dataset = counting
    try:
        paths = []
        threads = [
            threading.Thread(target=lambda: paths.append(ensure_expert_dataset(cfg, 1)))
            for _ in range(3)
        ]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
    finally:
        expert.generate_expert_dataset = real
    assert len(calls) == 1 and len(set(paths)) == 1 and dataset_info(paths[0]).n_episodes == 2
    with pytest.raises(DatasetError, match="holds 2 expert episodes but n_experts=5"):
        ensure_expert_dataset(cfg, 5)
    with pytest.raises(ValueError, match="n_experts must be >= 1"):
        ensure_expert_dataset(cfg, 0)


def test_corrupt_expert_file_is_a_clear_error(tmp_path):
    cfg = _cfg(tmp_path, "scenario=1")
    path = expert_dataset_path(cfg)
    path.write_bytes(b"not an mcap file at all")
    with pytest.raises(DatasetError, match=str(path.name)):
        ensure_expert_dataset(cfg, 1)


def test_inspect_needs_a_path(tmp_path):
    with pytest.raises(ValueError, match="stage=inspect needs path="):
        STAGES["inspect"](_cfg(tmp_path, "stage=inspect"))


def test_another_geometry_of_the_scenario_gets_its_own_expert_file(tmp_path):
    """Scenario files can change (scenario 4's radius went from 8 m to 7.2 m): the shared file's
    name hashes the resolved geometry, so the old demonstrations are never read in the new one."""
    from omegaconf import OmegaConf

    from .helpers import SHORT_SCENARIO

    scen = tmp_path / "short.yaml"
    OmegaConf.save(OmegaConf.create({**SHORT_SCENARIO, "max_steps": 20}), scen)
    cfg = _cfg(tmp_path, f"scenario={scen}", "n_experts=1")
    path = ensure_expert_dataset(cfg, 1)
    assert ensure_expert_dataset(cfg, 1) == path  # same geometry: reused
    before = path.read_bytes()
    moved = {
        **SHORT_SCENARIO,
        "max_steps": 20,
        "obstacles": [{"center": [30.0, 14.0], "radius": 5.0}],
    }
    OmegaConf.save(OmegaConf.create(moved), scen)
    other = ensure_expert_dataset(cfg, 1)
    assert other != path and other.name.startswith("experts_scenarioshort_n2-")
    assert dataset_info(other).metadata["scenario"]["obstacles"] == [[30.0, 14.0, 5.0]]
    assert path.read_bytes() == before  # the old file is left as it was


def test_another_expert_version_gets_its_own_expert_file(tmp_path, monkeypatch):
    """A change to the planner changes the demonstrations (as expert version 2's feed-forward fix
    did): the version is part of the file's name, so files of another version are never read."""
    from omegaconf import OmegaConf

    import fisher_rl.stages.expert as expert_stage
    from fisher_rl.experts.demos import EXPERT_VERSION

    from .helpers import SHORT_SCENARIO

    scen = tmp_path / "short.yaml"
    OmegaConf.save(OmegaConf.create({**SHORT_SCENARIO, "max_steps": 20}), scen)
    cfg = _cfg(tmp_path, f"scenario={scen}", "n_experts=1")
    monkeypatch.setattr(expert_stage, "EXPERT_VERSION", EXPERT_VERSION - 1)
    old = ensure_expert_dataset(cfg, 1)
    assert dataset_info(old).metadata["expert_version"] == EXPERT_VERSION - 1
    monkeypatch.setattr(expert_stage, "EXPERT_VERSION", EXPERT_VERSION)
    assert expert_dataset_path(cfg) != old
    assert dataset_info(ensure_expert_dataset(cfg, 1)).metadata["expert_version"] == EXPERT_VERSION


def test_an_explicit_expert_file_of_another_version_is_refused(tmp_path, monkeypatch):
    """A file named by hand (``stage=expert expert.path=...``) carries no world key: the recorded
    version is still checked, and a file of another one refused with the command that remakes it."""
    from omegaconf import OmegaConf

    import fisher_rl.stages.expert as expert_stage
    from fisher_rl.experts.demos import EXPERT_VERSION

    from .helpers import SHORT_SCENARIO

    scen = tmp_path / "short.yaml"
    OmegaConf.save(OmegaConf.create({**SHORT_SCENARIO, "max_steps": 20}), scen)
    cfg = _cfg(
        tmp_path,
        f"scenario={scen}",
        "n_experts=1",
        "stage=expert",
        f"expert.path={tmp_path / 'mine.mcap'}",
    )
    monkeypatch.setattr(expert_stage, "EXPERT_VERSION", EXPERT_VERSION - 1)
    path = ensure_expert_dataset(cfg, 1)
    monkeypatch.setattr(expert_stage, "EXPERT_VERSION", EXPERT_VERSION)
    before = path.read_bytes()
    with pytest.raises(
        DatasetError,
        match=rf"mine\.mcap: made by expert version {EXPERT_VERSION - 1}, but this "
        rf"code makes version {EXPERT_VERSION} .*expert.overwrite=true",
    ):
        ensure_expert_dataset(cfg, 1)
    assert path.read_bytes() == before


def test_the_shared_expert_file_does_not_depend_on_the_training_seed_of_the_job_that_makes_it(
    tmp_path,
):
    """A sweep's jobs share one expert file, made by whichever takes the lock first. The file is
    seeded by ``expert_seed`` alone (its name hashes it), never by the job's training seed."""
    from omegaconf import OmegaConf

    from .helpers import SHORT_SCENARIO

    scen = tmp_path / "short.yaml"
    OmegaConf.save(OmegaConf.create({**SHORT_SCENARIO, "max_steps": 20}), scen)
    made = {}
    for seed in (0, 1):
        d = tmp_path / f"job{seed}"
        path = ensure_expert_dataset(_cfg(d, f"scenario={scen}", "n_experts=2", f"seed={seed}"), 2)
        made[seed] = read_dataset(path)
        assert dataset_info(path).metadata["seed"] == 0  # the expert seed, not the job's
    for key in made[0].keys(True, True):
        assert torch.equal(made[0].get(key), made[1].get(key)), key
    other = _cfg(tmp_path / "job0", f"scenario={scen}", "n_experts=2", "expert_seed=5")
    path5 = ensure_expert_dataset(other, 2)
    assert path5 != path.parent.parent / "job0" / path.name  # another file, beside the seed-0 one
    starts = [
        td["agents", "position"][td["step_count"].squeeze(-1) == 0]
        for td in (made[0], read_dataset(path5))
    ]
    assert not torch.allclose(*starts)  # another expert seed, other start disturbances
