"""The SAC learner's speed settings agree with its default update.

``group_optimizers`` is the same arithmetic as the three optimisers (equal to the bit) and keeps
their checkpoints; ``deactivate_vmap`` and ``compile`` (``compile_scope="optimizer"``) agree
with the defaults within float tolerance: losses and parameters after a few updates from the
same seed on the same batches, for MADAC (with its BC term) and MASAC (one critic head per
AUV). The ``"step"`` and ``"update"`` scopes take minutes of compilation even at these sizes;
they run only with ``FISHER_RL_COMPILE_TESTS=1`` in the environment.
"""

from __future__ import annotations

import copy
import os

import pytest
import torch
from tensordict import TensorDict

from fisher_rl.algos.common import ACTION_KEY, OBS_KEY
from fisher_rl.algos.discriminator import absorbing_transitions
from fisher_rl.algos.learner import AgentSpecs
from fisher_rl.algos.madac import MADAC, MADACConfig
from fisher_rl.algos.masac import MASAC, MASACConfig, env_transitions
from fisher_rl.algos.off_policy import SACConfig
from fisher_rl.train import ExperimentConfig

LOW, HIGH = torch.tensor([0.0, -1.0]), torch.tensor([2.4, 1.0])
N, OBS, B = 2, 12, 16
SPECS = AgentSpecs(N, OBS, LOW, HIGH)
EXPERIMENT = ExperimentConfig(batch_size=B, progress=False)
SLOW_COMPILE = pytest.mark.skipif(
    os.environ.get("FISHER_RL_COMPILE_TESTS") != "1",
    reason="minutes of compilation: set FISHER_RL_COMPILE_TESTS=1",
)


def _steps(b: int, seed: int) -> TensorDict:
    g = torch.Generator().manual_seed(seed)
    term = torch.rand(b, 1, generator=g) < 0.1
    return TensorDict(
        {
            OBS_KEY: 20.0 * torch.randn(b, N, OBS, generator=g),
            ACTION_KEY: LOW + (HIGH - LOW) * torch.rand(b, N, 2, generator=g),
            "next": {
                "agents": {
                    "observation": 20.0 * torch.randn(b, N, OBS, generator=g),
                    "reward": torch.randn(b, N, 1, generator=g),
                },
                "done": term.clone(),
                "terminated": term,
                "truncated": torch.zeros(b, 1, dtype=torch.bool),
            },
        },
        [b],
    )


class _Fixed:
    """An expert buffer that hands out the same batches in turn."""

    def __init__(self, batches):
        self.batches, self.i = batches, 0

    def sample(self):
        self.i += 1
        return self.batches[(self.i - 1) % len(self.batches)]


def _madac(**settings) -> MADAC:
    torch.manual_seed(0)
    cfg = MADACConfig(hidden=16, disc_hidden=16, bc_weight=0.5, bc_pretrain_updates=2, **settings)
    return MADAC(cfg, SPECS, EXPERIMENT)


def _masac(**settings) -> MASAC:
    torch.manual_seed(0)
    return MASAC(MASACConfig(hidden=16, **settings), SPECS, EXPERIMENT)


def _train(agent, updates: int = 6, start: int = 0) -> list[dict[str, float]]:
    """``updates`` updates on fixed batches (MADAC: BC pretraining first); the logged losses."""
    torch.manual_seed(1 + start)
    if isinstance(agent, MADAC):
        expert = _Fixed(
            [absorbing_transitions(_steps(B, 100 + i), agent.absorbing_action) for i in range(3)]
        )
        agent.expert = expert
        if start == 0:
            agent.pretrain()
        rows = [
            absorbing_transitions(_steps(B, i), agent.absorbing_action)[:B] for i in range(updates)
        ]
        return [{k: float(v) for k, v in agent.update(r).items()} for r in rows]
    rows = [env_transitions(_steps(B, i)) for i in range(updates)]
    return [{k: float(v) for k, v in agent.update(r).items()} for r in rows]


def _params(agent) -> list[torch.Tensor]:
    return [p.detach().clone() for p in agent.loss.state_dict().values()]


def _agree(a, b, la, lb, rtol, atol) -> None:
    assert [set(x) for x in la] == [set(x) for x in lb]
    for x, y in zip(la, lb, strict=True):
        for k in x:
            assert y[k] == pytest.approx(x[k], rel=rtol, abs=atol), k
    for p, q in zip(_params(a), _params(b), strict=True):
        torch.testing.assert_close(q, p, rtol=rtol, atol=atol)


@pytest.mark.parametrize("make", [_madac, _masac], ids=["madac", "masac"])
def test_grouped_optimizers_step_as_the_three_do(make):
    ref, grouped = make(), make(group_optimizers=True)
    assert len(grouped._sac_optimizers) == 1 and len(grouped._sac_optimizers[0].param_groups) == 3
    la, lb = _train(ref), _train(grouped)
    assert la == lb
    assert all(torch.equal(p, q) for p, q in zip(_params(ref), _params(grouped), strict=True))
    for name in ("opt_actor", "opt_critic", "opt_alpha"):  # the checkpoint's optimiser states
        sa, sb = ref.optimizers[name].state_dict(), grouped.optimizers[name].state_dict()
        assert sa["param_groups"] == sb["param_groups"] and sa["state"].keys() == sb["state"].keys()
        assert all(
            torch.equal(sa["state"][i][k], sb["state"][i][k])
            for i in sa["state"]
            for k in sa["state"][i]
        )


def test_a_grouped_agent_resumes_from_a_checkpoint_of_either_kind():
    ref = _madac()
    _train(ref)
    state = {k: v.state_dict() for k, v in ref.checkpoint_modules().items()}
    state = copy.deepcopy(state)  # as read from disk: no tensor shared with the running agent
    resumed = _madac(group_optimizers=True)
    for k, v in resumed.checkpoint_modules().items():
        v.load_state_dict(state[k])
    la, lb = _train(ref, 3, start=1), _train(resumed, 3, start=1)
    assert la == lb
    assert all(torch.equal(p, q) for p, q in zip(_params(ref), _params(resumed), strict=True))


@pytest.mark.parametrize("make", [_madac, _masac], ids=["madac", "masac"])
def test_sacloss_without_vmap_agrees_with_vmap(make):
    ref, loop = make(), make(deactivate_vmap=True)
    assert loop.loss.deactivate_vmap and not ref.loss.deactivate_vmap
    la, lb = _train(ref), _train(loop)
    _agree(ref, loop, la, lb, rtol=1e-4, atol=1e-5)


@pytest.mark.parametrize(
    "scope",
    [
        "optimizer",
        pytest.param("step", marks=SLOW_COMPILE),
        pytest.param("update", marks=SLOW_COMPILE),
    ],
)
def test_compiled_update_agrees_with_eager(scope):
    ref, compiled = _madac(), _madac(compile=True, compile_scope=scope, group_optimizers=True)
    la, lb = _train(ref), _train(compiled)
    _agree(ref, compiled, la, lb, rtol=1e-4, atol=1e-5)


def test_bad_compile_scope_is_refused():
    with pytest.raises(ValueError, match="compile_scope must be one of"):
        SACConfig(compile_scope="everything")
