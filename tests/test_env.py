"""The batched TorchRL environment: specs, resets, seeding, termination, actions, errors."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from torchrl.envs.utils import check_env_specs

from fisher_rl.config import EnvConfig
from fisher_rl.envs import TrackingEnv, make_env
from fisher_rl.envs.geometry import others_index, world_geometry
from fisher_rl.envs.observation import build_observation
from fisher_rl.envs.rewards import tracking_reward
from fisher_rl.envs.scenarios import build_scenario
from fisher_rl.sim.sonar import SonarParams, communication_range, detection_radius

SCENARIOS = ["1", "2", "2ccw", "3", "4"]


def _step(env, td, action):
    td["agents", "action"] = (
        torch.as_tensor(action, dtype=torch.float32).expand(env.num_envs, env.n_agents, 2).clone()
    )
    return env.step(td)["next"]


def _const_policy(action):
    action = torch.as_tensor(action, dtype=torch.float32)

    def policy(td):
        b, n = td["agents", "position"].shape[:2]
        td["agents", "action"] = action.expand(b, n, 2).clone()
        return td

    return policy


# --------------------------------------------------------------------------- specs
@pytest.mark.parametrize("n_agents", [2, 3, 4])
@pytest.mark.parametrize("num_envs", [1, 8])
@pytest.mark.parametrize("sid", SCENARIOS)
def test_check_env_specs(sid, num_envs, n_agents):
    env = make_env(sid, num_envs=num_envs, n_agents=n_agents)
    check_env_specs(env, seed=0)
    obs = env.observation_spec["agents", "observation"]
    assert obs.shape == (num_envs, n_agents, 4 + 4 * (n_agents - 1) + 4)
    assert env.action_spec["agents", "action"].shape == (num_envs, n_agents, 2)
    assert env.reward_spec["agents", "reward"].shape == (num_envs, n_agents, 1)
    assert env.batch_size == torch.Size([num_envs])


def test_reset_state_matches_scenario():
    env = make_env(3, num_envs=2, n_agents=2)
    td = env.reset()
    scen = build_scenario(3, 2, env.dt)
    assert torch.allclose(td["agents", "position"], scen.auv_starts().expand(2, 2, 2))
    assert td["agents", "heading"].abs().max() == 0  # facing +x
    assert td["agents", "velocity"].abs().max() == 0
    assert td["target", "position"].tolist() == [[-41.0, 36.0]] * 2
    assert torch.allclose(td["target", "velocity"], torch.tensor([[1.2, 0.0]] * 2))
    assert td["time"].tolist() == [[0.0], [0.0]]
    assert not td["done"].any() and not td["terminated"].any() and not td["truncated"].any()


def test_step_outputs_are_consistent_with_geometry_reward_and_observation(scenario_dict):
    """The env's reward and observation equal eq. 15 / eq. 10 evaluated on the state it reports."""
    d = scenario_dict(obstacles=[(-10.0, 0.0, 3.0), (-25.0, 22.0, 2.0), (-30.0, -15.0, 2.0)])
    env = make_env(d, num_envs=3, n_agents=3, reward="split", seed=1, start_jitter=1.0)
    td = env.reset()
    gen = torch.Generator().manual_seed(0)
    sonar = SonarParams()
    scen = env.scenario
    for _ in range(8):
        act = torch.rand(3, 3, 2, generator=gen) * torch.tensor([2.4, 2.0]) - torch.tensor(
            [0.0, 1.0]
        )
        td = _step(env, td, act)
        pos, psi = td["agents", "position"], td["agents", "heading"][..., 0]
        nu = td["agents", "velocity"]
        c, s = torch.cos(psi), torch.sin(psi)
        vel = torch.stack((c * nu[..., 0] - s * nu[..., 1], s * nu[..., 0] + c * nu[..., 1]), -1)
        geo = world_geometry(pos, td["target", "position"], scen.obstacles)
        r = tracking_reward(geo.d_target, geo.d_others, geo.d_obstacle, env.reward_cfg)
        assert torch.allclose(td["agents", "reward"][..., 0], r, atol=1e-5)
        obs = build_observation(
            geo,
            psi,
            vel,
            td["target", "velocity"],
            others_index(3),
            sonar=sonar,
            detection_radius=detection_radius(),
            comm_range=communication_range(),
            n_obstacles_observed=2,
        )
        assert torch.allclose(td["agents", "observation"], obs, atol=1e-4)
    assert (td["agents", "observation"][..., -4:] != 0).any()  # obstacle features were exercised
    assert td["time"][:, 0].tolist() == pytest.approx([8 * 0.08] * 3)
    # the target moves along its path at 1.2 m/s
    assert td["target", "position"][:, 0].tolist() == pytest.approx([8 * 0.08 * 1.2] * 3, abs=1e-5)


def test_reward_setting_changes_reward(scenario_dict):
    # AUV 0 starts 14 m from the target, AUV 1 21.5 m; they are 10 m apart (r_o = r_l = 0)
    d = scenario_dict(offsets=[[-14.0, 0.0], [-20.0, 8.0]])
    rew = {}
    for setting in ("cooperative", "mixed", "split"):
        env = make_env(d, num_envs=1, reward=setting)
        assert env.reward_cfg.setting == setting
        rew[setting] = _step(env, env.reset(), [0.0, 0.0])["agents", "reward"][0, :, 0]
    # after one step the target has moved 0.096 m: d_i = |target - AUV_i|
    tgt = torch.tensor([0.096, 0.0])
    d0 = float(torch.linalg.vector_norm(tgt - torch.tensor([-14.0, 0.0])))
    d1 = float(torch.linalg.vector_norm(tgt - torch.tensor([-20.0, 8.0])))
    r0, r1 = d0 - 12.0, d1 - 12.0
    assert rew["cooperative"].tolist() == pytest.approx([3 - 0.125 * r0] * 2, abs=1e-4)
    assert rew["split"].tolist() == pytest.approx([3 - 0.125 * r0, 3 - 0.125 * r1], abs=1e-4)
    assert rew["mixed"].tolist() == pytest.approx(
        [3 - 0.125 * r0, 3 - 0.125 * (r0 + r1) / 2], abs=1e-4
    )


# --------------------------------------------------------------------------- resets
def test_partial_reset_with_mask():
    env = make_env(2, num_envs=4, seed=0)
    td = env.reset()
    start = td["agents", "position"].clone()
    for _ in range(10):
        td = _step(env, td, [2.0, 0.3])
    moved = td["agents", "position"].clone()
    moved_tgt = td["target", "position"].clone()
    assert torch.linalg.vector_norm(moved - start, dim=-1).min() > 0.5
    mask = torch.tensor([[True], [False], [True], [False]])
    td["_reset"] = mask
    r = env.reset(td)
    m = mask[:, 0]
    assert torch.equal(r["agents", "position"][m], start[m])
    assert torch.equal(r["agents", "position"][~m], moved[~m])
    assert (
        r["agents", "velocity"][m].abs().max() == 0 and r["agents", "velocity"][~m].abs().max() > 0
    )
    assert r["time"][:, 0].tolist() == pytest.approx([0.0, 0.8, 0.0, 0.8])
    assert torch.equal(r["target", "position"][~m], moved_tgt[~m])
    assert r["target", "position"][m].tolist() == [[-41.0, 20.0]] * 2
    # the internal state follows: with a zero command, reset AUVs stay put, the others keep gliding
    nxt = _step(env, r, [0.0, 0.0])
    assert torch.equal(nxt["agents", "position"][m], start[m])
    assert (nxt["agents", "position"][~m] - moved[~m]).abs().max() > 0.01
    assert nxt["time"][:, 0].tolist() == pytest.approx([0.08, 0.88, 0.08, 0.88])


def test_rollout_auto_resets_done_envs(scenario_dict):
    env = make_env(scenario_dict(path=[{"kind": "line", "length": 1.2}]), num_envs=2)
    ro = env.rollout(16, _const_policy([0.0, 0.0]), break_when_any_done=False)
    assert ro.batch_size == torch.Size([2, 16])
    trunc = ro["next", "truncated"][..., 0]
    assert trunc[:, 12].all() and not trunc[:, :12].any()
    # the step after the done one starts from a fresh reset
    assert ro["time"][:, 13, 0].tolist() == [0.0, 0.0]
    assert ro["time"][:, 12, 0].tolist() == pytest.approx([0.96, 0.96])


# --------------------------------------------------------------------------- seeding
JITTER = dict(start_jitter=1.5, heading_jitter_deg=10.0, speed_jitter=0.1, sensor_noise=0.05)


def _rollout(seed, steps=6, **kw):
    env = make_env(2, num_envs=3, seed=seed, **{**JITTER, **kw})
    return env.rollout(steps, _const_policy([1.0, 0.2]))


def test_same_seed_same_rollout_different_seed_differs():
    a, b, c = _rollout(7), _rollout(7), _rollout(8)
    for key in [
        ("agents", "position"),
        ("agents", "observation"),
        ("next", "agents", "reward"),
        ("target", "position"),
    ]:
        assert torch.equal(a[key], b[key]), key
    assert not torch.equal(a["agents", "position"][:, 0], c["agents", "position"][:, 0])
    # envs in one batch draw different jitter
    p0 = a["agents", "position"][:, 0]
    assert not torch.equal(p0[0], p0[1])


def test_jitter_is_bounded_and_set_seed_reproduces():
    env = make_env(2, num_envs=64, seed=3, **JITTER)
    nominal = build_scenario(2, 2, env.dt).auv_starts()
    td = env.reset()
    off = td["agents", "position"] - nominal
    assert off.abs().max() <= 1.5 + 1e-5 and off.abs().max() > 1.0
    assert td["agents", "heading"].abs().max() <= math.radians(10.0) + 1e-6
    speed = torch.linalg.vector_norm(td["target", "velocity"], dim=-1)
    assert float(speed.min()) >= 1.2 * 0.9 - 1e-5 and float(speed.max()) <= 1.2 * 1.1 + 1e-5
    assert float(speed.max() - speed.min()) > 0.05
    # slower targets get more steps: ceil(1645 / 0.9)
    assert env.max_steps == math.ceil(1645 / 0.9)
    env.set_seed(3)
    again = env.reset()
    assert torch.equal(again["agents", "position"], td["agents", "position"])


def test_no_jitter_means_seed_independent():
    a = make_env(2, num_envs=2, seed=1).reset()
    b = make_env(2, num_envs=2, seed=2).reset()
    assert torch.equal(a["agents", "position"], b["agents", "position"])


# --------------------------------------------------------------------------- episode ends
def test_truncation_at_end_of_target_path(scenario_dict):
    # 1.2 m at 1.2 m/s = 1 s = 12.5 control steps -> the 13th step passes the end
    env = make_env(scenario_dict(path=[{"kind": "line", "length": 1.2}]), num_envs=2)
    assert env.max_steps == 13
    td = env.reset()
    for k in range(1, 14):
        td = _step(env, td, [0.0, 0.0])
        done = k == 13
        assert td["truncated"].all() == done and td["truncated"].any() == done, k
        assert td["done"].all() == done
        assert not td["terminated"].any()
    # clamped at the end
    assert torch.allclose(td["target", "position"], torch.tensor([[1.2, 0.0]] * 2))


def test_truncation_at_explicit_max_steps(scenario_dict):
    env = make_env(scenario_dict(max_steps=5), num_envs=1)
    td = env.reset()
    flags = []
    for _ in range(5):
        td = _step(env, td, [0.5, 0.0])
        flags.append(bool(td["truncated"]))
    assert flags == [False] * 4 + [True]


def _run_until_done(env, td, action, max_steps=200):
    prev = td
    for k in range(1, max_steps + 1):
        td = _step(env, td, action)
        if td["done"].any():
            return k, prev, td
        prev = td
    raise AssertionError("episode never ended")


def test_termination_on_obstacle_collision(scenario_dict):
    # AUV starts at (-20, +-8); an obstacle of radius 2 whose edge is 2 m ahead of (-20, 8)
    env = make_env(scenario_dict(obstacles=[(-16.0, 8.0, 2.0)]), num_envs=2)
    obst = env.scenario.obstacles
    td = env.reset()
    # env 0 drives straight ahead, env 1 stays still
    act = torch.tensor([[[2.4, 0.0]] * 2, [[0.0, 0.0]] * 2])
    k, prev, td = _run_until_done(env, td, act)
    assert td["terminated"].tolist() == [[True], [False]]
    assert td["done"].tolist() == [[True], [False]] and not td["truncated"].any()
    edge = lambda t: torch.cdist(t["agents", "position"][0], obst[:, :2]) - obst[:, 2]  # noqa: E731
    assert float(edge(td).min()) < 0 <= float(edge(prev).min())
    assert 5 <= k <= 40


def test_termination_on_auv_collision(scenario_dict):
    # AUV 0 3 m behind AUV 1 on the same line; AUV 0 drives, AUV 1 holds still
    env = make_env(scenario_dict(offsets=[[-20.0, 0.0], [-17.0, 0.0]]), num_envs=1)
    td = env.reset()
    k, prev, td = _run_until_done(env, td, [[[2.4, 0.0], [0.0, 0.0]]])
    dist = lambda t: float(  # noqa: E731
        torch.linalg.vector_norm(t["agents", "position"][0, 0] - t["agents", "position"][0, 1])
    )
    assert bool(td["terminated"]) and not bool(td["truncated"])
    assert dist(td) < 1.0 <= dist(prev)  # collision_distance = 1 m
    # a larger collision distance ends the episode earlier
    env2 = make_env(
        scenario_dict(offsets=[[-20.0, 0.0], [-17.0, 0.0]]), num_envs=1, collision_distance=2.5
    )
    k2, prev2, td2 = _run_until_done(env2, env2.reset(), [[[2.4, 0.0], [0.0, 0.0]]])
    assert k2 < k and dist(td2) < 2.5 <= dist(prev2)


def test_termination_on_lost_target(scenario_dict):
    assert EnvConfig().lost_target_timeout == 10.0
    # both AUVs start ~100 m away (detection radius 25 m): lost from the first step
    env = make_env(
        scenario_dict(offsets=[[-100.0, 0.0], [-100.0, 10.0]]), num_envs=1, lost_target_timeout=0.5
    )
    td = env.reset()
    k, _, td = _run_until_done(env, td, [0.0, 0.0])
    assert k == 7  # 6 * 0.08 = 0.48 s < 0.5 s <= 7 * 0.08
    assert bool(td["terminated"]) and not bool(td["truncated"])
    assert td["agents", "observation"][..., :4].abs().max() == 0  # target masked out
    # a visible target never times out
    env = make_env(scenario_dict(), num_envs=1, lost_target_timeout=0.5)
    td = env.reset()
    for _ in range(20):
        td = _step(env, td, [1.2, 0.0])
        assert not td["done"].any()


# --------------------------------------------------------------------------- actions
def test_action_spec_bounds():
    env = make_env(1, num_envs=2)
    spec = env.action_spec["agents", "action"]
    assert spec.space.low[0, 0].tolist() == [0.0, -1.0]
    assert spec.space.high[0, 0].tolist() == pytest.approx([2.4, 1.0])
    import fisher_rl.envs.tracking as tracking

    assert "clipped to bounds" in tracking.__doc__  # the clipping is documented


def test_out_of_range_actions_are_clipped():
    wild = torch.tensor([[[5.0, -3.0], [-1.0, 2.0]], [[2.4, 0.5], [100.0, 1.0]]])
    clipped = torch.tensor([[[2.4, -1.0], [0.0, 1.0]], [[2.4, 0.5], [2.4, 1.0]]])
    a, b = make_env(1, num_envs=2), make_env(1, num_envs=2)
    ta, tb = a.reset(), b.reset()
    for _ in range(3):
        ta, tb = _step(a, ta, wild), _step(b, tb, clipped)
        for key in [
            ("agents", "position"),
            ("agents", "velocity"),
            ("agents", "heading"),
            ("agents", "reward"),
        ]:
            assert torch.equal(ta[key], tb[key]), key
    # and the clipped command is what the vehicle tracks: yaw rate heads towards -1 / +1
    assert float(ta["agents", "velocity"][0, 0, 2]) < 0 < float(ta["agents", "velocity"][0, 1, 2])


@pytest.mark.parametrize(
    "bad, env_i, agent_i", [(float("nan"), 1, 0), (float("inf"), 0, 1), (-float("inf"), 2, 1)]
)
def test_non_finite_actions_raise(bad, env_i, agent_i):
    env = make_env(1, num_envs=3)
    td = env.reset()
    act = torch.ones(3, 2, 2)
    act[env_i, agent_i, 1] = bad
    td["agents", "action"] = act
    with pytest.raises(ValueError, match=rf"non-finite action .* for env {env_i}, agent {agent_i}"):
        env.step(td)


def test_wrong_action_shape_raises():
    env = make_env(1, num_envs=2)
    with pytest.raises(ValueError, match="must have shape"):
        env._check_action(torch.zeros(2, 3, 2))


# --------------------------------------------------------------------------- construction
@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"n_agents": 1}, r"n_agents must be an integer >= 2, got 1"),
        ({"n_agents": 2.0}, r"n_agents must be an integer >= 2"),
        ({"n_agents": True}, r"n_agents must be an integer >= 2"),
        ({"num_envs": 0}, r"num_envs must be an integer >= 1, got 0"),
        ({"num_envs": -3}, r"num_envs must be an integer >= 1"),
        ({"reward": "greedy"}, r"unknown reward setting 'greedy'"),
        ({"setting": "greedy"}, r"unknown reward setting 'greedy'"),
        ({"team_aggregate": "mean"}, r"unknown reward team_aggregate 'mean'"),
        ({"not_an_option": 1}, r"make_env: unknown option 'not_an_option'"),
        ({"dt": -0.08}, r"env\.dt must be > 0"),
        ({"substeps": 0}, r"env\.substeps must be an integer >= 1"),
        ({"v_max": 0.0}, r"env\.v_max and env\.omega_max must be > 0"),
        ({"speed_jitter": 1.0}, r"env\.speed_jitter must be < 1"),
        ({"start_jitter": -1.0}, r"env\.start_jitter must be >= 0"),
        ({"n_obstacles_observed": -1}, r"env\.n_obstacles_observed must be >= 0"),
        ({"scenario": "nope"}, r"unknown scenario 'nope'; available: 1, 2, 2ccw, 3, 4"),
        ({"dynamics": {"m11": -1.0}}, r"FossenParams\.m11 must be > 0"),
    ],
)
def test_make_env_errors(kwargs, match):
    with pytest.raises(ValueError, match=match):
        make_env(**kwargs)


def test_make_env_zero_dt_is_a_value_error():
    """``dt=0`` must fail with the validator's message, not a ZeroDivisionError from
    ``build_scenario`` (``make_env`` compiles the scenario before validating the config)."""
    with pytest.raises(ValueError, match=r"env\.dt must be > 0"):
        make_env(dt=0.0)


def test_tracking_env_direct_construction_errors():
    scen = build_scenario(1, 2, 0.08)
    with pytest.raises(ValueError, match="n_agents must be an integer >= 2"):
        TrackingEnv(scen, n_agents=1)
    with pytest.raises(ValueError, match="num_envs must be an integer >= 1"):
        TrackingEnv(scen, num_envs=0)


def test_make_env_overrides():
    env = make_env(
        2,
        n_agents=3,
        reward="cooperative",
        d_safe=10.0,
        substeps=4,
        n_obstacles_observed=3,
        dynamics={"m11": 40.0},
        team_aggregate="max",
    )
    assert env.reward_cfg.setting == "cooperative" and env.reward_cfg.d_safe == 10.0
    assert env.reward_cfg.team_aggregate == "max"
    assert env.cfg.substeps == 4 and env.params.m11 == 40.0
    assert env.obs_dim == 4 + 8 + 6
    assert env.reset()["agents", "observation"].shape == (1, 3, 18)
    loud = make_env(1, source_level=110.0)
    assert loud.detection_radius > make_env(1).detection_radius
    assert make_env(1).detection_radius == pytest.approx(detection_radius())


def test_render_returns_rgb_array():
    env = make_env(4, num_envs=2, n_agents=3)
    td = env.reset()
    _step(env, td, [1.0, 0.1])
    img = env.render()
    assert isinstance(img, np.ndarray) and img.dtype == np.uint8
    assert img.ndim == 3 and img.shape[2] == 3 and img.shape[0] > 100 and img.shape[1] > 100
    assert img.std() > 1.0  # not a blank canvas
    img1 = env.render(env_index=1)
    assert img1.shape == img.shape


def test_a_device_torch_cannot_use_is_one_value_error_before_anything_is_built(monkeypatch):
    import fisher_rl
    import fisher_rl.envs.tracking as tracking

    def no_build(*args, **kwargs):
        raise AssertionError("built a scenario for a device that cannot exist")

    monkeypatch.setattr(tracking, "build_scenario", no_build)
    monkeypatch.setattr(torch.backends.cuda, "is_built", lambda: False)  # a CPU-only build
    with pytest.raises(ValueError) as err:
        fisher_rl.make_env(1, device="cuda:7")
    assert str(err.value) == "device 'cuda:7' is not available: this torch build has no CUDA"
    monkeypatch.setattr(torch.backends.cuda, "is_built", lambda: True)  # a CUDA build with 2 GPUs
    monkeypatch.setattr(torch.cuda, "device_count", lambda: 2)
    with pytest.raises(ValueError) as err:
        fisher_rl.make_env(1, device=torch.device("cuda", 7))
    assert str(err.value) == (
        "device 'cuda:7' is not available: CUDA device index 7 is out of range "
        "(2 device(s) visible)"
    )
    with pytest.raises(
        ValueError, match="^device 'gpu' is not a torch device: Expected one of cpu, cuda"
    ):
        fisher_rl.make_env(1, device="gpu")
    scen = build_scenario(1, 2, 0.08)  # the class itself checks too
    monkeypatch.setattr(torch.backends.cuda, "is_built", lambda: False)
    with pytest.raises(
        ValueError, match="^device 'cuda' is not available: this torch build has no CUDA$"
    ):
        TrackingEnv(scen, device="cuda")


def test_runs_on_cpu_device():
    env = make_env(3, num_envs=2, device="cpu")
    assert env.device == torch.device("cpu")
    ro = env.rollout(3, _const_policy([1.0, 0.0]))
    for key in [("agents", "observation"), ("next", "agents", "reward"), ("next", "done")]:
        assert ro[key].device == torch.device("cpu")
    assert ro.batch_size == torch.Size([2, 3])
