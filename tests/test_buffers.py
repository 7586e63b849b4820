"""Datasets into TorchRL replay buffers: one extend, slices that stay inside episodes."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from torchrl.data import LazyTensorStorage, SliceSampler, TensorDictReplayBuffer

from fisher_rl.data import DatasetError, load_sequences, load_transitions, write_dataset
from fisher_rl.data.buffers import WeightedSliceSampler

LENGTHS = [30, 4, 17, 9, 25, 2, 40]  # some shorter than the slice length below
IDS = [5, 1, 9, 0, 7, 3, 2]


def make_td(lengths=LENGTHS, ids=IDS, n_agents=2) -> TensorDict:
    T = sum(lengths)
    episode = torch.repeat_interleave(torch.tensor(ids), torch.tensor(lengths))
    step = torch.cat([torch.arange(n) for n in lengths])
    obs = torch.stack([episode.float(), step.float()], -1)[:, None].expand(T, n_agents, 2).clone()
    done = torch.zeros(T, 1, dtype=torch.bool)
    done[torch.cumsum(torch.tensor(lengths), 0) - 1] = True
    return TensorDict(
        {
            "episode": episode,
            "step_count": step[:, None],
            "agents": TensorDict(
                {
                    "observation": obs,
                    "action": torch.randn(
                        T, n_agents, 2, generator=torch.Generator().manual_seed(0)
                    ),
                },
                [T, n_agents],
            ),
            "next": {"done": done, "terminated": done.clone(), "truncated": torch.zeros_like(done)},
        },
        batch_size=[T],
    )


@pytest.fixture(scope="module")
def path(tmp_path_factory):
    return write_dataset(tmp_path_factory.mktemp("rb") / "d.mcap", make_td(), {"seed": 0})


def test_load_transitions_from_file(path):
    td = make_td()
    rb = load_transitions(path, batch_size=64)
    assert isinstance(rb, TensorDictReplayBuffer) and isinstance(rb._storage, LazyTensorStorage)
    assert len(rb) == td.batch_size[0]
    batch = rb.sample()
    assert batch.batch_size == (64,)
    idx = batch["index"]
    for key in td.keys(include_nested=True, leaves_only=True):  # each sampled row is the stored row
        assert torch.equal(batch[key], td[idx][key]), key
    assert batch["agents", "observation"].shape == (64, 2, 2)


def test_load_transitions_extends_once(monkeypatch):
    calls = []
    real = TensorDictReplayBuffer.extend

    def counting(self, data, *args, **kwargs):
        calls.append(data.batch_size[0])
        return real(self, data, *args, **kwargs)

    monkeypatch.setattr(TensorDictReplayBuffer, "extend", counting)
    td = make_td()
    rb = load_transitions(td, batch_size=8)
    assert calls == [td.batch_size[0]] and len(rb) == td.batch_size[0]


def test_sequences_never_cross_episodes(path):
    K = 8
    rb = load_sequences(path, slice_len=K, batch_size=8 * K)
    assert isinstance(rb._sampler, SliceSampler)
    long_enough = {i for i, n in zip(IDS, LENGTHS, strict=True) if n >= K}
    seen = set()
    for _ in range(50):
        batch = rb.sample()
        assert batch.batch_size == (8 * K,)
        slices = batch.reshape(-1, K)
        ep = slices["episode"]
        assert (ep == ep[:, :1]).all(), "a slice crossed an episode boundary"
        steps = slices["step_count"].squeeze(-1)
        assert (steps.diff(dim=1) == 1).all(), "steps inside a slice are not consecutive"
        obs = slices["agents", "observation"]
        assert (obs[..., 0] == ep[..., None].float()).all() and (
            obs[:, :, 0, 1] == steps.float()
        ).all()
        seen |= set(ep[:, 0].tolist())
    assert seen <= long_enough  # episodes shorter than K are never sampled
    assert len(seen) >= 3


def test_single_episode_buffer_does_not_wrap():
    td = make_td(lengths=[20], ids=[4])
    rb = load_sequences(td, slice_len=5, batch_size=50)
    for _ in range(20):
        steps = rb.sample().reshape(-1, 5)["step_count"].squeeze(-1)
        assert (steps.diff(dim=1) == 1).all()


def test_all_episodes_too_short():
    td = make_td(lengths=[3, 6, 2], ids=[0, 1, 2])
    with pytest.raises(DatasetError, match=r"slice_len=7 .*longest has 6 steps"):
        load_sequences(td, slice_len=7, batch_size=14)


def test_batch_size_must_be_multiple_of_slice_len():
    with pytest.raises(DatasetError, match="multiple of slice_len"):
        load_sequences(make_td(), slice_len=8, batch_size=20)


def test_missing_file_is_a_dataset_error(tmp_path):
    with pytest.raises(DatasetError, match="no such file"):
        load_transitions(tmp_path / "nope.mcap")


def test_weighted_slices_stay_inside_episodes_and_follow_the_start_weights():
    K = 8
    td = make_td()
    rb = load_sequences(td, slice_len=K, batch_size=4000 * K, start_weights=torch.ones(td.shape[0]))
    slices = rb.sample().reshape(-1, K)
    ep, steps = slices["episode"], slices["step_count"].squeeze(-1)
    assert (ep == ep[:, :1]).all() and (steps.diff(dim=1) == 1).all()
    # every possible start alike: an episode of n >= K steps is drawn in proportion to n - K + 1
    starts = {i: n - K + 1 for i, n in zip(IDS, LENGTHS, strict=True) if n >= K}
    total = sum(starts.values())
    for i, n in starts.items():
        assert (ep[:, 0] == i).float().mean().item() == pytest.approx(n / total, abs=0.03)
    assert set(ep[:, 0].tolist()) == set(starts)  # episodes shorter than K: never
    # a zero weight is never a start; one episode only
    w = (td["episode"] == 7).double()
    ep = load_sequences(td, slice_len=K, batch_size=100 * K, start_weights=w).sample()["episode"]
    assert (ep == 7).all()
    with pytest.raises(DatasetError, match="start_weights must be 127 finite values >= 0"):
        load_sequences(td, slice_len=K, batch_size=K, start_weights=-torch.ones(td.shape[0]))
    with pytest.raises(
        DatasetError, match="no step with start_weights > 0 can start a slice of 8 steps"
    ):
        load_sequences(td, slice_len=K, batch_size=K, start_weights=(td["episode"] == 1).double())


def test_weighted_slice_sampler_state_survives_a_buffer_dump_and_load(tmp_path):
    K, T = 8, sum(LENGTHS)
    td = make_td()
    w = torch.arange(T, dtype=torch.float64)  # start weight t at step t
    rb = load_sequences(
        td,
        slice_len=K,
        batch_size=4 * K,
        start_weights=w,
        generator=torch.Generator().manual_seed(3),
    )
    rb.sample()  # the generator moves on: the dump carries its state, not the seed
    rb.dumps(tmp_path / "rb")
    assert (tmp_path / "rb" / "sampler" / WeightedSliceSampler.STATE_FILE).is_file()

    fresh = TensorDictReplayBuffer(
        storage=LazyTensorStorage(T),
        sampler=WeightedSliceSampler(torch.ones(T), 1),
        batch_size=4 * K,
        generator=torch.Generator(),
    )
    fresh.loads(tmp_path / "rb")
    got, want = fresh._sampler.state_dict(), rb._sampler.state_dict()
    assert got["slice_len"] == K and torch.equal(got["cdf"], want["cdf"])
    # by hand: the steps that start a whole slice are 0-22, 34-43, 51-52, 60-77 and 87-119 (the
    # episodes of 4 and 2 steps start none), whose weights sum to 253 + 385 + 103 + 1233 + 3399 =
    # 5373; the last start, step 119, has 119 / 5373 of the mass and the cdf is 1 from there on
    cdf = got["cdf"]
    assert (cdf[119] - cdf[118]).item() == pytest.approx(119 / 5373)
    assert cdf[119:].tolist() == pytest.approx([1.0] * 8) and cdf[118].item() < 1.0
    for _ in range(3):  # the same slices, drawn with the restored generator state
        assert torch.equal(fresh.sample()["index"], rb.sample()["index"])
