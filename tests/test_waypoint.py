"""The point-reaching env, the shipped SAC policy and ``stage=waypoint``."""

from __future__ import annotations

import hashlib
import math
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from torchrl.envs.utils import check_env_specs

from fisher_rl.algos.waypoint_sac import WaypointSACConfig
from fisher_rl.envs.waypoint import (
    OBS_DIM,
    WaypointConfig,
    WaypointEnv,
    waypoint_observation,
    waypoint_reward,
)
from fisher_rl.experts.waypoint_policy import (
    HELD_OUT_SEED,
    SHIPPED_WEIGHTS,
    evaluate_tracking,
    load_waypoint_policy,
    waypoint_action,
)
from fisher_rl.stages.waypoint import TrackingValidation
from fisher_rl.train import ExperimentConfig, fit

ROOT = Path(__file__).resolve().parents[1]


def _tiny_train(seed: int):
    """The point-reaching SAC on 4 envs of 80-step goal paths, 256 frames, validated on 2 paths."""
    task = WaypointConfig(max_steps=80)
    ex = ExperimentConfig(
        total_frames=256,
        frames_per_batch=64,
        warmup_steps=128,
        utd=2 / 64,
        batch_size=32,
        buffer_size=600,
        eval_interval=2,
        progress=False,
        logger="none",
    )
    return fit(
        WaypointSACConfig(hidden=[16, 16]),
        ex,
        WaypointEnv(num_envs=4, cfg=task, seed=seed),
        seed=seed,
        validation=TrackingValidation(2, task, None, None),
    )


# --------------------------------------------------------------------------- env
@pytest.mark.parametrize("num_envs", [1, 8])
def test_specs(num_envs):
    env = WaypointEnv(num_envs=num_envs, seed=3)
    check_env_specs(env)
    td = env.reset()
    assert td["observation"].shape == (num_envs, OBS_DIM)
    for key, size in (
        ("position", 2),
        ("heading", 1),
        ("velocity", 3),
        ("goal_position", 2),
        ("goal_velocity", 2),
    ):
        assert td[key].shape == (num_envs, size)


def _set_state(env, eta, nu, goal, goal_heading, goal_speed):
    env._eta = torch.tensor(eta, dtype=torch.float32)
    env._nu = torch.tensor(nu, dtype=torch.float32)
    env._goal = torch.tensor(goal, dtype=torch.float32)
    env._g_heading = torch.tensor(goal_heading, dtype=torch.float32)
    env._g_speed = torch.tensor(goal_speed, dtype=torch.float32)


def test_reward_by_hand():
    # AUV at the origin facing +y at 1 m/s (world velocity (0, 1)); goal at (3, 4) moving (1, 1)
    eta, nu = torch.tensor([0.0, 0.0, math.pi / 2]), torch.tensor([1.0, 0.0, 0.0])
    gp, gv = torch.tensor([3.0, 4.0]), torch.tensor([1.0, 1.0])
    # distance 5, velocity error (1, 0): MSE = 0.5
    assert waypoint_reward(eta, nu, gp, gv).item() == pytest.approx(-5.5, abs=1e-5)
    assert waypoint_reward(eta, nu, gp, gv, w_distance=2.0, w_velocity=0.5).item() == pytest.approx(
        -10.25, abs=1e-5
    )
    # the env's reward is that function of its own next state, with the configured weights
    env = WaypointEnv(num_envs=2, cfg=WaypointConfig(w_distance=2.0, w_velocity=0.5), seed=1)
    td = env.reset()
    td["action"] = torch.tensor([[1.0, 0.2], [0.5, -0.3]])
    nxt = env.step(td)["next"]
    eta_n = torch.cat((nxt["position"], nxt["heading"]), -1)
    expect = waypoint_reward(
        eta_n, nxt["velocity"], nxt["goal_position"], nxt["goal_velocity"], 2.0, 0.5
    )
    torch.testing.assert_close(nxt["reward"].squeeze(-1), expect)


def test_observation_frame():
    # facing +y from (1, 1): a goal at (1, 3) is 2 m straight ahead; a goal velocity of
    # (-1, 0) (world) points to port: (0, 1) in the heading frame, minus the AUV's (u, v)
    eta = torch.tensor([1.0, 1.0, math.pi / 2])
    nu = torch.tensor([1.0, 0.05, 0.1])
    obs = waypoint_observation(eta, nu, torch.tensor([1.0, 3.0]), torch.tensor([-1.0, 0.0]))
    torch.testing.assert_close(
        obs, torch.tensor([2.0, 0.0, -1.0, 0.95, 1.0, 0.05, 0.1]), atol=1e-6, rtol=0
    )
    # rotating and shifting the whole world leaves it unchanged; leading dims broadcast
    a, shift = 0.7, torch.tensor([5.0, -2.0])
    rot = torch.tensor([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])
    eta2 = torch.cat((rot @ eta[:2] + shift, eta[2:] + a))
    obs2 = waypoint_observation(
        eta2.expand(2, 3, 3),
        nu.expand(2, 3, 3),
        (rot @ torch.tensor([1.0, 3.0]) + shift).expand(2, 3, 2),
        (rot @ torch.tensor([-1.0, 0.0])).expand(2, 3, 2),
    )
    assert obs2.shape == (2, 3, OBS_DIM)
    torch.testing.assert_close(obs2[1, 2], obs, atol=1e-5, rtol=0)
    # the env's observation is that function of its own keys
    env = WaypointEnv(num_envs=3, seed=2)
    td = env.reset()
    eta_e = torch.cat((td["position"], td["heading"]), -1)
    torch.testing.assert_close(
        td["observation"],
        waypoint_observation(eta_e, td["velocity"], td["goal_position"], td["goal_velocity"]),
    )


def test_goal_starts_near_and_moves_smoothly():
    cfg = WaypointConfig()
    env = WaypointEnv(num_envs=64, cfg=cfg, seed=5)
    td = env.reset()
    d0 = (td["goal_position"] - td["position"]).norm(dim=-1)
    assert bool(
        (d0 >= cfg.start_distance_min - 1e-5).all() and (d0 <= cfg.start_distance_max + 1e-5).all()
    )
    prev = td["goal_velocity"]
    for _ in range(50):
        td["action"] = torch.zeros(64, 2)
        td = env.step(td)["next"]
        speed = td["goal_velocity"].norm(dim=-1)
        assert bool((speed <= cfg.goal_speed_max + 1e-5).all())
        # |dv| <= accel dt + speed * curvature dt
        dv = (td["goal_velocity"] - prev).norm(dim=-1)
        assert bool(
            (dv <= (cfg.goal_accel + cfg.goal_speed_max / cfg.min_radius) * env.dt + 1e-4).all()
        )
        prev = td["goal_velocity"]


def test_partial_reset_and_seeding():
    env = WaypointEnv(num_envs=4, seed=7)
    td = env.reset()
    for _ in range(5):
        td["action"] = torch.full((4, 2), 0.5)
        td = env.step(td)["next"]
    before = td.clone()
    mask = torch.tensor([True, False, True, False]).unsqueeze(-1)
    td["_reset"] = mask
    out = env.reset(td)
    keep = ~mask.squeeze(-1)
    for key in ("position", "heading", "velocity", "goal_position", "goal_velocity", "observation"):
        torch.testing.assert_close(out[key][keep], before[key][keep])
    torch.testing.assert_close(
        out["time"].squeeze(-1), torch.where(keep, before["time"].squeeze(-1), 0.0)
    )
    # the AUV restarts at the origin with the goal a few metres away
    assert bool((out["position"][~keep].abs() < 1e-6).all())
    assert bool((out["time"][~keep] == 0).all())
    # the internal state follows: stepping on continues the kept envs from where they were
    out["action"] = torch.zeros(4, 2)
    nxt = env.step(out)["next"]
    assert bool(((nxt["position"][keep] - before["position"][keep]).norm(dim=-1) < 0.2).all())
    assert bool((nxt["position"][~keep].norm(dim=-1) < 0.2).all())
    # same seed, same paths; another seed, other paths
    a, b, c = (WaypointEnv(num_envs=3, seed=s).rollout(20) for s in (11, 11, 12))
    torch.testing.assert_close(a["next", "goal_position"], b["next", "goal_position"])
    assert not torch.allclose(a["next", "goal_position"], c["next", "goal_position"])


# --------------------------------------------------------------------------- shipped policy
def test_shipped_policy_tracks_below_20cm():
    actor = load_waypoint_policy()
    meta = actor.meta
    assert meta["tracking_error"] < 0.2
    assert SHIPPED_WEIGHTS.stat().st_size < 1_000_000
    # held out, never trained on
    err = evaluate_tracking(actor, n_paths=32, seed=HELD_OUT_SEED + 17)
    assert err < 0.2, f"held-out tracking error {err:.3f} m"


def test_waypoint_action_batched():
    actor = load_waypoint_policy()
    g = torch.Generator().manual_seed(0)
    eta = torch.randn(2, 3, 3, generator=g)
    nu = torch.rand(2, 3, 3, generator=g) * torch.tensor([2.0, 0.02, 0.3])
    gp, gv = torch.randn(2, 3, 2, generator=g) * 3, torch.randn(2, 3, 2, generator=g)
    act = waypoint_action(actor, eta, nu, gp, gv)
    assert act.shape == (2, 3, 2)
    assert bool(
        (act[..., 0] >= 0).all() and (act[..., 0] <= 2.4).all() and (act[..., 1].abs() <= 1.0).all()
    )
    torch.testing.assert_close(
        act[1, 2], waypoint_action(actor, eta[1, 2], nu[1, 2], gp[1, 2], gv[1, 2])
    )


# --------------------------------------------------------------------------- training / stage
def test_training_is_reproducible():
    (a1, m1), (a2, _), (a3, _) = _tiny_train(4), _tiny_train(4), _tiny_train(5)
    s1, s2, s3 = (a.kept_actor().state_dict() for a in (a1, a2, a3))
    assert m1["updates"] > 0 and m1["frames"] == 256
    assert all(torch.equal(s1[k], s2[k]) for k in s1)
    assert not all(torch.equal(s1[k], s3[k]) for k in s1)


_TINY_OVERRIDES = [
    "stage=waypoint",
    "waypoint.experiment.progress=false",
    "waypoint.eval_paths=2",
    "waypoint.experiment.total_frames=256",
    "waypoint.num_envs=4",
    "waypoint.experiment.frames_per_batch=64",
    "waypoint.experiment.warmup_steps=128",
    "waypoint.experiment.utd=0.03125",
    "waypoint.experiment.batch_size=32",
    "waypoint.algo.hidden=[16,16]",
    "waypoint.experiment.eval_interval=2",
    "waypoint.validation_paths=2",
    "waypoint.task.max_steps=80",
]


def _digest(path: Path) -> str | None:
    return hashlib.sha256(path.read_bytes()).hexdigest() if path.exists() else None


def test_stage_smoke_does_not_ship_by_default(tmp_path):
    before = _digest(SHIPPED_WEIGHTS)
    env = {**os.environ, "RL_WARNINGS": "False"}
    proc = subprocess.run(
        [sys.executable, "-m", "fisher_rl", *_TINY_OVERRIDES, f"hydra.run.dir={tmp_path}"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
        env=env,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "held-out tracking error" in proc.stdout
    assert (tmp_path / "waypoint.pt").is_file() and (tmp_path / "metrics.json").is_file()
    assert list((tmp_path / "waypoint" / "scalars").rglob("*.csv"))
    assert _digest(SHIPPED_WEIGHTS) == before
    actor = load_waypoint_policy(tmp_path / "waypoint.pt")
    assert actor.meta["train"]["total_frames"] == 256 and actor.meta["seed"] == 0


def test_stage_ship_writes_ship_path(tmp_path, monkeypatch):
    from hydra import compose, initialize_config_dir

    from fisher_rl.config import CONF_DIR, register_configs
    from fisher_rl.stages import STAGES

    register_configs()
    before = _digest(SHIPPED_WEIGHTS)
    ship = tmp_path / "shipped" / "waypoint.pt"
    monkeypatch.chdir(tmp_path)  # run_dir() outside Hydra's runtime is the cwd
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base=None):
        cfg = compose(
            "config",
            overrides=[
                *_TINY_OVERRIDES,
                "waypoint.ship=true",
                f"waypoint.ship_path={ship}",
                "seed=3",
            ],
        )
    summary = STAGES["waypoint"](cfg)
    assert Path(summary["shipped"]) == ship and ship.is_file()
    assert _digest(SHIPPED_WEIGHTS) == before
    assert load_waypoint_policy(ship).meta["seed"] == 3
