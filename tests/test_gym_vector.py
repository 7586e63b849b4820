"""The native Gymnasium vector env (:mod:`fisher_rl.envs.gym_vector_env`) against Gymnasium's own
``SyncVectorEnv`` of single envs."""

from __future__ import annotations

import gymnasium
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode, SyncVectorEnv

import fisher_rl
from fisher_rl.envs.gym_env import ENV_ID, register_gymnasium
from fisher_rl.envs.gym_vector_env import TrackingVectorEnv

#: a 40-step straight line; the AUVs start 23.5 m behind the target (detection: 25 m), so a team
#: that stands still loses it after about 1.3 s and the episode ends 0.5 s later
SHORT = {
    "name": "short",
    "target": {"start": [0.0, 0.0], "path": [{"kind": "line", "length": 100.0}]},
    "start": {"offsets": [[-23.5, 1.0], [-23.5, -1.0]]},
    "max_steps": 40,
}
KW = dict(scenario=SHORT, lost_target_timeout=0.5)


@pytest.fixture(scope="module", autouse=True)
def _registered():
    register_gymnasium()


def _pair(num_envs: int, mode: AutoresetMode, **kw):
    native = gymnasium.make_vec(
        ENV_ID, num_envs, vectorization_mode="vector_entry_point", autoreset_mode=mode, **KW, **kw
    )
    sync = gymnasium.make_vec(
        ENV_ID,
        num_envs,
        vectorization_mode="sync",
        vector_kwargs={"autoreset_mode": mode},
        **KW,
        **kw,
    )
    return native, sync


def _actions(envs, steps: int, still: int = 0):
    """Random in-bounds actions; env ``still`` does not move (it loses the target early)."""
    rng = np.random.default_rng(1)
    space = envs.single_action_space
    out = rng.uniform(space.low, space.high, size=(steps, *envs.action_space.shape)).astype(
        np.float32
    )
    out[:, still] = 0.0
    return out


def _assert_same_info(a: dict, b: dict, where: str) -> None:
    assert set(a) == set(b), f"{where}: keys differ: {sorted(set(a) ^ set(b))}"
    for k in a:
        if k == "final_obs":
            assert [x is None for x in a[k]] == [y is None for y in b[k]], where
            for x, y in zip(a[k], b[k], strict=True):
                assert x is None or np.array_equal(x, y), f"{where}: final_obs"
        elif isinstance(a[k], dict):
            _assert_same_info(a[k], b[k], f"{where}/{k}")
        else:
            assert a[k].dtype == b[k].dtype and np.array_equal(a[k], b[k]), f"{where}: {k}"


def test_make_vec_builds_the_native_env_by_default():
    envs = gymnasium.make_vec(ENV_ID, 5)
    assert isinstance(envs.unwrapped, TrackingVectorEnv)
    assert envs.metadata["autoreset_mode"] is AutoresetMode.NEXT_STEP
    assert envs.observation_space.shape == (5, 2, envs.unwrapped.torchrl_env.obs_dim)
    assert envs.action_space.shape == (5, 2, 2)
    assert envs.single_action_space == gymnasium.make(ENV_ID).action_space
    envs.close()


@pytest.mark.parametrize("mode", [AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP])
def test_matches_sync_vector_env_step_for_step(mode):
    native, sync = _pair(3, mode)
    assert isinstance(sync, SyncVectorEnv) and native.metadata["autoreset_mode"] is mode
    obs_n, info_n = native.reset(seed=7)
    obs_s, info_s = sync.reset(seed=7)
    assert np.array_equal(obs_n, obs_s)
    _assert_same_info(info_n, info_s, "reset")
    ends = {"terminated": 0, "truncated": 0}
    for t, a in enumerate(_actions(native, 100)):
        out_n, out_s = native.step(a), sync.step(a)
        for name, x, y in zip(
            ("obs", "reward", "terminated", "truncated"), out_n[:4], out_s[:4], strict=True
        ):
            assert x.dtype == y.dtype and np.array_equal(x, y), f"step {t}: {name}"
        _assert_same_info(out_n[4], out_s[4], f"step {t}")
        ends["terminated"] += int(out_n[2].sum())
        ends["truncated"] += int(out_n[3].sum())
    # the still env terminated (target lost) and others reached the 40-step end, each twice or more
    assert ends["terminated"] >= 2 and ends["truncated"] >= 2


def test_same_step_reports_final_obs_and_restarts():
    native = gymnasium.make_vec(
        ENV_ID, 2, vectorization_mode="vector_entry_point", autoreset_mode="SameStep", **KW
    )
    first, _ = native.reset(seed=0)
    for a in _actions(native, 40, still=1):
        obs, _, term, trunc, info = native.step(a)
    assert trunc[0] and not term[0]  # env 0 moved: it reached the path's end at step 40
    assert info["_final_obs"][0] and info["final_obs"][0].shape == first.shape[1:]
    assert info["final_info"]["time"][0] == pytest.approx(40 * 0.08, rel=1e-6)
    assert np.array_equal(obs[0], first[0])  # restarted at once: the (deterministic) first state


def test_disabled_autoreset_and_reset_mask_match_sync():
    native, sync = _pair(3, AutoresetMode.DISABLED)
    native.reset(seed=0)
    sync.reset(seed=0)
    for a in _actions(native, 40):
        out_n, out_s = native.step(a), sync.step(a)
        if out_n[2].any() or out_n[3].any():
            break
    ended = out_n[2] | out_n[3]
    assert ended.any() and np.array_equal(ended, out_s[2] | out_s[3])
    with pytest.raises(ValueError, match="ended: reset them"):
        native.step(a)
    obs_n, info_n = native.reset(options={"reset_mask": ended})
    obs_s, info_s = sync.reset(options={"reset_mask": ended.copy()})
    assert np.array_equal(obs_n, obs_s)
    _assert_same_info(info_n, info_s, "masked reset")
    out_n, out_s = native.step(a), sync.step(a)
    assert np.array_equal(out_n[0], out_s[0]) and np.array_equal(out_n[1], out_s[1])


def test_one_batched_kernel_call_per_step(monkeypatch):
    envs = TrackingVectorEnv(8, scenario=1)
    kernel = envs.torchrl_env.kernel
    calls = []
    step = kernel.step
    monkeypatch.setattr(
        kernel, "step", lambda *a, **k: calls.append(a[0].shape[0]) or step(*a, **k)
    )
    envs.reset(seed=0)
    for a in _actions(envs, 5):
        envs.step(a)
    assert calls == [8] * 5


def test_seeded_randomisation_is_one_batched_stream():
    kw = dict(scenario=1, start_jitter=2.0, heading_jitter_deg=10.0)
    a, b = TrackingVectorEnv(4, **kw), TrackingVectorEnv(4, seed=None, **kw)
    obs_a, _ = a.reset(seed=3)
    obs_b, _ = b.reset(seed=3)
    assert np.array_equal(obs_a, obs_b)
    td = fisher_rl.make_env(
        1, num_envs=4, seed=3, start_jitter=2.0, heading_jitter_deg=10.0
    ).reset()
    assert np.array_equal(obs_a, td["agents", "observation"].numpy())
    assert not np.array_equal(obs_a[0], obs_a[1])  # each env drew its own start


def test_bad_inputs_are_one_line_errors():
    envs = TrackingVectorEnv(2)
    with pytest.raises(ValueError, match="call reset"):
        envs.step(np.zeros((2, 2, 2), np.float32))
    envs.reset()
    with pytest.raises(ValueError, match=r"shape \(2, 2, 2\)"):
        envs.step(np.zeros((2, 2), np.float32))
    with pytest.raises(ValueError, match="one int"):
        envs.reset(seed=[1, 2])
    with pytest.raises(ValueError, match="unknown options"):
        envs.reset(options={"bogus": 1})
    with pytest.raises(ValueError, match="reset_mask"):
        envs.reset(options={"reset_mask": np.array([1, 0])})
    with pytest.raises(ValueError, match="selects no env"):
        envs.reset(options={"reset_mask": np.zeros(2, bool)})
    with pytest.raises(ValueError, match="autoreset_mode must be one of"):
        TrackingVectorEnv(2, autoreset_mode="Sometimes")
    with pytest.raises(ValueError, match="does not render"):
        TrackingVectorEnv(2, render_mode="rgb_array")
