"""APF planner, pursuit policy, demonstration generation and the expert-file store."""

from __future__ import annotations

import math

import pytest
import torch

import fisher_rl
from fisher_rl.eval.rollout import indicators_of_rollout, rollout_episodes
from fisher_rl.experts.apf import (
    APFConfig,
    FormationField,
    ParticlePlanner,
    apf_velocity,
    clear_of_obstacles,
    column_lags,
    column_ranks,
    slot_angles,
    tracking_slots,
    velocity_to_command,
)
from fisher_rl.experts.demos import ExpertPolicy
from fisher_rl.experts.generate import expert_demonstrations, random_transitions
from fisher_rl.experts.normalisation import (
    ReturnNormaliser,
    episode_returns,
    normalisation_constants,
)
from fisher_rl.experts.pursuit import PursuitPolicy

CFG = APFConfig()


def ideal_tracker(eta, nu, goal, goal_vel):
    """A stand-in for the learned point-reaching policy (keeps these tests independent of it)."""
    return velocity_to_command(goal_vel + 1.0 * (goal - eta[..., :2]), eta[..., 2], CFG)


def rollout_recording_goals(env, policy):
    """Roll ``policy`` (an ExpertPolicy) out and return its indicators and the stacked goal points
    and goal velocities that its planner handed the tracker, ``[T, B, N, 2]`` each."""
    goals, goal_vels = [], []
    tracker = policy.tracker

    def recording_tracker(eta, nu, goal, goal_vel):
        goals.append(goal)
        goal_vels.append(goal_vel)
        return tracker(eta, nu, goal, goal_vel)

    policy.tracker = recording_tracker
    ind = indicators_of_rollout(env, rollout_episodes(env, policy))
    return ind, torch.stack(goals), torch.stack(goal_vels)


def test_slots_stand_abreast_behind_the_target():
    ang = slot_angles(2, CFG)
    half = math.asin(8.0 / 12.0)  # chord 16 on radius 12
    assert torch.allclose(ang, torch.tensor([math.pi - half, math.pi + half]))
    tgt = torch.tensor([[10.0, 5.0]])
    slots = tracking_slots(tgt, torch.tensor([[1.2, 0.0]]), 2, CFG)
    assert torch.allclose(torch.linalg.norm(slots - tgt, dim=-1), torch.full((1, 2), 12.0))
    assert torch.linalg.norm(slots[0, 0] - slots[0, 1]) == pytest.approx(16.0, rel=1e-5)
    assert (slots[0, :, 0] < 10.0).all() and slots[0, 0, 1] > 5.0  # behind; agent 0 on +y


def test_slots_form_a_column_next_to_obstacles():
    obst = torch.tensor([[0.0, 22.0, 8.0]])  # 6 m from the upper abreast slot's edge
    tgt, vel = torch.tensor([[10.0, 0.0]]), torch.tensor([[1.2, 0.0]])
    slots = tracking_slots(tgt, vel, 2, CFG, obst)
    # column on the (straight) track: 12 m and 28 m behind, on y = 0
    assert torch.allclose(slots[0], torch.tensor([[-2.0, 0.0], [-18.0, 0.0]]), atol=1e-4)


def test_the_column_keeps_the_abreast_slots_order_along_the_track():
    assert column_ranks(2, CFG).tolist() == [0, 1]  # N = 2: the same column in every order
    # the flank slots are 1.3 m ahead of the target
    assert column_ranks(3, CFG).tolist() == [0, 2, 1]
    # flanks 7 m ahead, the middle 8.9 m behind
    assert column_ranks(4, CFG).tolist() == [0, 2, 3, 1]
    assert column_ranks(4, APFConfig(column_order="centre_out")).tolist() == [2, 0, 1, 3]
    assert column_ranks(4, APFConfig(column_order="index")).tolist() == [0, 1, 2, 3]
    assert column_lags(3, CFG, torch.zeros(1)).tolist() == [12.0, 44.0, 28.0]
    obst = torch.tensor([[8.0, 28.0, 8.0]])  # 8 m from AUV 0's abreast slot: full column
    slots = tracking_slots(torch.tensor([[10.0, 0.0]]), torch.tensor([[1.2, 0.0]]), 3, CFG, obst)
    assert torch.allclose(
        slots[0], torch.tensor([[-2.0, 0.0], [-34.0, 0.0], [-18.0, 0.0]]), atol=1e-4
    )
    for bad, match in (
        ({"column_order": "outside_in"}, "column_order must be one of"),
        ({"merge_distance": -1.0}, "merge_distance must be >= 0"),
        ({"merge_from_place": -1}, "merge_from_place must be >= 0"),
    ):
        with pytest.raises(ValueError, match=match):
            APFConfig(**bad)


def test_rear_auvs_fall_back_beside_the_column_before_closing_in():
    """N = 4 in full column (places: AUV 0, 3, 1, 2 at 12, 28, 44, 60 m behind the target at
    x = 10 on y = 0). AUV 1's abreast slot is at (1.06, 8): 8 m ahead of its column point it
    closes half of its 8 m sideways; AUV 2, 20 m ahead, none; places 0 and 1 go straight there."""
    tgt, vel = torch.tensor([[10.0, 0.0]]), torch.tensor([[1.2, 0.0]])
    obst = torch.tensor([[16.96, 23.78, 8.0]])  # 6 m from AUV 0's abreast slot's edge: full column
    pos = torch.tensor([[[-2.0, 0.0], [-26.0, 5.0], [-30.0, -8.0], [-18.0, 0.0]]])
    slots = tracking_slots(tgt, vel, 4, CFG, obst, agent_pos=pos)
    want = torch.tensor([[-2.0, 0.0], [-34.0, 4.0], [-50.0, -8.0], [-18.0, 0.0]])
    assert torch.allclose(slots[0], want, atol=1e-3), slots
    off = tracking_slots(tgt, vel, 4, APFConfig(merge_distance=0.0), obst, agent_pos=pos)
    assert torch.allclose(off[0, :, 1], torch.zeros(4), atol=1e-4)  # straight onto the track


@pytest.mark.parametrize(("n_agents", "closest"), [(3, 9.0), (4, 7.5)])
def test_the_column_forms_in_scenario_4_without_close_passes(n_agents, closest):
    """While the column formed, N = 3's third AUV crossed behind the second at 4.7 m (index order),
    N = 4's flank AUVs fell back past the middle ones at 6.0 m (centre-out order) and its two rear
    AUVs met at 6.6 m closing in at once (no merge distance); along-track order with the merge
    distance keeps 9.2-9.5 m and 8.0-9.2 m."""
    env = fisher_rl.make_env("4", num_envs=1, n_agents=n_agents)
    td = rollout_episodes(env, ExpertPolicy.for_env(env))
    pos = td["agents", "position"][0]  # [T, N, 2]
    pair = torch.cdist(pos, pos) + torch.eye(n_agents) * 1e9
    assert float(pair.amin()) > closest, float(pair.amin())


def test_apf_field_repels_from_obstacles_and_caps_speed():
    obst = torch.tensor([[0.0, 0.0, 8.0]])
    pos = torch.tensor([[[9.0, 0.0], [40.0, 40.0]]])  # agent 0 one metre from the edge
    v = apf_velocity(
        pos, torch.tensor([[9.0, -30.0]]), torch.zeros(1, 2), obst, CFG, slots=pos.clone()
    )  # at its slot: only repulsion acts
    assert v[0, 0, 0] > 0 and abs(float(v[0, 0, 1])) < 1e-6  # pushed radially outward
    assert torch.allclose(v[0, 1], torch.zeros(2))
    far = apf_velocity(pos, torch.tensor([[500.0, 0.0]]), torch.zeros(1, 2), obst, CFG)
    assert torch.linalg.norm(far, dim=-1).max() <= CFG.v_max + 1e-5


def test_velocity_to_command_turns_towards_and_slows_when_misaligned():
    cmd = velocity_to_command(
        torch.tensor([[[0.0, 2.0], [1.5, 0.0]]]), torch.tensor([[0.0, 0.0]]), CFG
    )
    assert cmd[0, 0].tolist() == pytest.approx([0.0, 1.0], abs=1e-6)  # 90 deg off: turn, no speed
    assert cmd[0, 1].tolist() == pytest.approx([1.5, 0.0], abs=1e-6)


def test_particle_planner_remembers_the_track_and_resets_per_env():
    plan = ParticlePlanner(torch.zeros(0, 3), CFG, dt=0.1, history=512)
    auv = torch.zeros(2, 2, 2)
    tgt, vel = torch.tensor([[0.0, 0.0], [5.0, 5.0]]), torch.tensor([[1.0, 0.0], [0.0, 1.0]])
    plan.reset_where(torch.ones(2, dtype=torch.bool), auv, tgt, vel)
    for _ in range(20):
        tgt = tgt + 0.1 * vel
        plan.advance(tgt, vel)
    col = plan.column_points(vel, 2)  # 12 m and 28 m of track ago: straight lines here
    assert torch.allclose(col[0], torch.tensor([[2.0 - 12.0, 0.0], [2.0 - 28.0, 0.0]]), atol=1e-4)
    assert torch.allclose(col[1], torch.tensor([[5.0, 7.0 - 12.0], [5.0, 7.0 - 28.0]]), atol=1e-4)
    before = plan.pos.clone()
    plan.reset_where(torch.tensor([True, False]), torch.full((2, 2, 2), 3.0), tgt, vel)
    assert torch.all(plan.pos[0] == 3.0) and torch.equal(plan.pos[1], before[1])


def test_feedforward_is_the_slots_motion_from_the_target_alone():
    """The column blend reads the AUVs' own distance to an obstacle, so the slots move when the
    AUVs do. That part is not feed-forward: with the target held still, moving the AUVs leaves
    only attraction and repulsion (differenced, that part made the particles flip at v_max)."""
    # > 16 m from every slot, 14 m from AUV 1: half column
    obst = torch.tensor([[-20.0, -30.0, 8.0]])
    field = FormationField(obst, CFG, dt=0.1, history=512)
    # a target at rest: the track is one point
    tgt, still = torch.tensor([[10.0, 0.0]]), torch.zeros(1, 2)
    field.reset_where(torch.ones(1, dtype=torch.bool), tgt, still)
    pos = torch.tensor([[[0.0, 8.0], [-20.0, -8.0]]])
    first = field.velocity(pos, tgt, still)
    # as the call saw it: the track is not recorded again until the next
    column = field.column_points(still, 2)
    slots_before = tracking_slots(tgt, still, 2, CFG, obst, column, pos)
    assert torch.allclose(
        first,
        apf_velocity(
            pos, tgt, still, obst, CFG, slots=slots_before, feedforward=torch.zeros(1, 2, 2)
        ),
    )  # a fresh start
    moved = pos + torch.tensor([0.0, 1.0])  # 1 m further from the obstacle: a quarter less column
    slots_after = tracking_slots(tgt, still, 2, CFG, obst, column, moved)
    assert (slots_after - slots_before).norm(dim=-1).max() > 0.5  # the AUVs' step moved the slots
    v = field.velocity(moved, tgt, still)
    assert torch.allclose(
        v,
        apf_velocity(
            moved, tgt, still, obst, CFG, slots=slots_after, feedforward=torch.zeros(1, 2, 2)
        ),
        atol=1e-5,
    )
    # the target sets off: the feed-forward is the slots' motion, both taken at
    # the AUVs' current positions
    vel = torch.tensor([[1.2, 0.0]])
    tgt2 = tgt + 0.1 * vel
    col1 = field.column_points(still, 2)
    v2 = field.velocity(moved, tgt2, vel)
    col2 = field.column_points(vel, 2)
    ff = (
        tracking_slots(tgt2, vel, 2, CFG, obst, col2, moved)
        - tracking_slots(tgt, still, 2, CFG, obst, col1, moved)
    ) / 0.1
    assert torch.allclose(
        v2,
        apf_velocity(
            moved,
            tgt2,
            vel,
            obst,
            CFG,
            slots=tracking_slots(tgt2, vel, 2, CFG, obst, col2, moved),
            feedforward=ff,
        ),
        atol=1e-4,
    )


def test_a_four_auv_column_leaves_scenario_4_without_chattering_particles():
    """As the column of four leaves scenario 4's obstacles (t > 136 s), the blend back to abreast
    used to make every particle reverse at v_max each step (goal velocities flipping by ~4 m/s,
    and the demonstrations' actions with them)."""
    env = fisher_rl.make_env("4", num_envs=1, n_agents=4)
    ind, _, goal_vel = rollout_recording_goals(
        env, ExpertPolicy.for_env(env, tracker=ideal_tracker)
    )
    jumps = goal_vel.diff(dim=0).norm(dim=-1)  # [T-1, B, N] m/s per step
    assert float(jumps[-300:].max()) < 1.5, float(jumps[-300:].max())  # 4.3 before
    assert torch.all(ind["danger_time"] == 0) and torch.all(ind["terminated"] == 0)


def test_clear_of_obstacles_projects_out_of_the_band_and_centres_in_gaps():
    one = torch.tensor([[0.0, 0.0, 8.0]])
    pts = torch.tensor([[[15.0, 0.0], [0.0, 30.0]]])  # 7 m from the edge; far away
    out = clear_of_obstacles(pts, one, 10.0)
    assert torch.allclose(out, torch.tensor([[[18.0, 0.0], [0.0, 30.0]]]))
    capped = clear_of_obstacles(pts, one, 10.0, max_step=0.5)
    assert torch.allclose(capped[0, 0], torch.tensor([15.5, 0.0]))
    gap = torch.tensor([[0.0, 18.0, 8.0], [0.0, -18.0, 8.0]])  # scenarios 3/4: a 20 m gap
    off = torch.tensor([[[0.0, 0.3], [0.0, -0.2], [5.0, 0.1]]])
    out = clear_of_obstacles(off, gap, 10.0)
    assert torch.allclose(out[0, :2], torch.zeros(2, 2), atol=1e-5)  # onto the centre line
    edge = torch.linalg.norm(out.unsqueeze(-2) - gap[:, :2], dim=-1) - gap[:, 2]
    assert edge.min() > 10.0 - 1e-4


def test_expert_plan_keeps_ten_metres_from_obstacles_through_a_gap():
    """Scenario 3 leaves through the 20 m gap between its obstacles, whose centre line is the
    only place 10 m from both edges: the planned points keep >= 10 m all the way."""
    env = fisher_rl.make_env("3", num_envs=1, start_jitter=1.0, speed_jitter=0.05)
    ind, goals, _ = rollout_recording_goals(env, ExpertPolicy.for_env(env, tracker=ideal_tracker))
    obst = env.scenario.obstacles
    goal_edge = torch.linalg.norm(goals.unsqueeze(-2) - obst[:, :2], dim=-1) - obst[:, 2]
    assert goal_edge.min() > 10.0 - 1e-3
    assert torch.all(ind["danger_time"] == 0) and torch.all(ind["terminated"] == 0)
    assert torch.all(ind["min_obstacle_distance"] > 9.9)  # the tracker's cm-level cross-track error


@pytest.mark.parametrize("scenario", ["1", "4"])
def test_pursuit_policy_tracks_without_danger(scenario):
    env = fisher_rl.make_env(scenario, num_envs=2, start_jitter=0.5)
    ind = indicators_of_rollout(env, rollout_episodes(env, PursuitPolicy.for_env(env)))
    assert torch.all(ind["danger_time"] == 0) and torch.all(ind["terminated"] == 0)
    assert torch.all((ind["min_distance_mean"] - 12.0).abs() < 1.5)


def test_expert_policy_demonstrations_meet_the_quality_bar():
    env = fisher_rl.make_env("4", num_envs=3, start_jitter=1.0, speed_jitter=0.05)
    td, summary = expert_demonstrations(env, ExpertPolicy.for_env(env, tracker=ideal_tracker))
    assert summary["danger_time"][0] == 0.0
    # the gap leaves 10.8 m (18 - 7.2) on its centre line
    assert summary["min_obstacle_distance"][0] > 10.6
    assert abs(summary["min_distance_mean"][0] - 12.0) < 1.5
    assert abs(summary["consistency_mean"][0] - 16.0) < 2.0
    # TED layout: flat over steps, contiguous episode ids, step counters restart per episode
    assert td.batch_dims == 1 and ("next", "agents", "reward") in td.keys(True)
    ep = td["episode"]
    assert torch.equal(torch.unique_consecutive(ep), torch.arange(3))
    first = torch.cat((torch.tensor([True]), ep[1:] != ep[:-1]))
    assert torch.all(td["step_count"][first] == 0)


def test_normalisation_constants_put_expert_at_one_and_random_at_zero():
    env = fisher_rl.make_env("1", num_envs=2)
    exp_td, _ = expert_demonstrations(env, ExpertPolicy.for_env(env, tracker=ideal_tracker))
    rnd_td = random_transitions(fisher_rl.make_env("1", num_envs=2, seed=3))
    consts = normalisation_constants(exp_td, rnd_td, env.scenario.obstacles, env.reward_cfg)
    for setting, c in consts.items():
        assert c["expert"] > c["random"], setting
        ret = episode_returns(exp_td, env.scenario.obstacles, env.reward_cfg, setting)
        normalise = ReturnNormaliser.of(consts, setting)
        assert float(normalise(ret.mean())) == pytest.approx(1.0, abs=1e-5)
        assert normalise(c["random"]) == pytest.approx(0.0)
    # the env's own reward equals the recomputed one in its setting
    own = exp_td["next", "agents", "reward"].squeeze(-1).mean(-1)
    ids, inv = torch.unique(exp_td["episode"], return_inverse=True)
    per_ep = torch.zeros(len(ids)).index_add_(0, inv, own)
    assert torch.allclose(
        per_ep,
        episode_returns(exp_td, env.scenario.obstacles, env.reward_cfg, env.reward_cfg.setting),
        rtol=1e-4,
    )


def test_expert_reanchors_a_far_particle_at_the_auv_and_keeps_a_near_one():
    from tensordict import TensorDict

    obst = torch.tensor([[0.0, 0.0, 8.0]])
    pol = ExpertPolicy(obst, ideal_tracker, 0.1, CFG, reanchor_m=2.0)
    td = TensorDict(
        {
            "agents": {
                "position": torch.tensor([[[30.0, 0.0], [0.0, 30.0]]]),
                "heading": torch.zeros(1, 2, 1),
                "velocity": torch.zeros(1, 2, 3),
            },
            "target": {
                "position": torch.tensor([[40.0, 0.0]]),
                "velocity": torch.tensor([[1.0, 0.0]]),
            },
            "time": torch.zeros(1, 1),
        },
        [1],
    )
    pol(td)  # reset: particles at the AUVs
    td["time"] = torch.ones(1, 1)
    # AUV 0 5 m from its particle, AUV 1 1 m
    pol.planner.pos = torch.tensor([[[35.0, 0.0], [0.0, 31.0]]])
    pol(td)
    step = CFG.v_max * 0.1 + 1e-5
    # re-planned from the AUV
    assert (pol.planner.pos[0, 0] - torch.tensor([30.0, 0.0])).norm() <= step
    # kept its own particle
    assert (pol.planner.pos[0, 1] - torch.tensor([0.0, 31.0])).norm() <= step
    with pytest.raises(ValueError, match="reanchor_m must be >= 0 metres"):
        ExpertPolicy(obst, ideal_tracker, 0.1, CFG, reanchor_m=-1.0)


def test_expert_options_are_refused_for_a_checkpoint(tmp_path):
    from fisher_rl.stages.common import policy_for

    env = fisher_rl.make_env("1", num_envs=1)
    assert isinstance(policy_for("experts", env, reanchor_m=2.0), ExpertPolicy)
    with pytest.raises(
        ValueError, match="expert options \\['reanchor_m'\\] apply to the sim2sim expert only"
    ):
        policy_for(tmp_path / "checkpoint.pt", env, reanchor_m=2.0)


def test_scenario_4_gap_leaves_the_journal_experts_clearance():
    """Scenario 4's target turns about the upper disc at radius 18 and passes between both discs:
    its own edge clearance is 18 - 7.2 = 10.8 m (the journal's expert score), and 10.0 m in the
    radius-8 reading kept as scenario 4r8."""
    for name, radius in (("4", 7.2), ("4r8", 8.0)):
        env = fisher_rl.make_env(name, num_envs=1)
        obst = env.scenario.obstacles
        assert obst[:, 2].tolist() == pytest.approx([radius, radius])
        track = env.scenario.path
        pos, _ = track.pose_at(torch.linspace(0.0, float(track.length), 4000))
        edge = (torch.linalg.norm(pos.unsqueeze(-2) - obst[:, :2], dim=-1) - obst[:, 2]).amin(-1)
        assert float(edge.min()) == pytest.approx(18.0 - radius, abs=0.01)
        assert float(
            edge[(pos[:, 0].abs() < 0.5) & (pos[:, 1].abs() < 0.5)].min()
        ) == pytest.approx(18.0 - radius, abs=0.01)
