"""On-disk dataset format: exact round trips, the documented layout, errors, recovery."""

from __future__ import annotations

import json
import math
import os
import re
import struct
import tracemalloc

import mcap.writer
import numpy as np
import pytest
import torch
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
from mcap.reader import make_reader
from mcap.stream_reader import StreamReader
from tensordict import TensorDict

from fisher_rl.data import (
    SCHEMA_VERSION,
    DatasetError,
    dataset_info,
    foxglove,
    iter_episodes,
    mcap_layout,
    mcap_write,
    read_dataset,
    write_dataset,
)

LENGTHS = [7, 12, 1, 20, 5, 9]
IDS = [10, 3, 7, 0, 42, 5]  # not sorted: ids are labels, not positions
META = {
    "scenario": {"name": "two_auv", "obstacles": [[1.0, 2.0, 0.5], [-3.0, 4.0, 1.25]]},
    "config": {"algo": "madac", "lr": 3e-4, "layers": [64, 64]},
    "seed": 123,
    "n_agents": 2,
    "dt": 0.1,
    "expert_norm": {"obs_mean": [0.0, 1.5], "obs_std": [1.0, 2.0]},
}


def make_td(lengths=LENGTHS, ids=IDS, n_agents=2, seed=0) -> TensorDict:
    """A TED-layout dataset with nested keys, agent sub-batches and many dtypes."""
    g = torch.Generator().manual_seed(seed)
    T = sum(lengths)
    episode = torch.repeat_interleave(torch.tensor(ids[: len(lengths)]), torch.tensor(lengths))
    step = torch.cat([torch.arange(n) for n in lengths])[:, None]
    N = n_agents

    def agents(**kv):
        return TensorDict(kv, batch_size=[T, N])

    done = torch.zeros(T, 1, dtype=torch.bool)
    done[torch.cumsum(torch.tensor(lengths), 0) - 1] = True
    return TensorDict(
        {
            "episode": episode,
            "step_count": step,
            "agents": agents(
                observation=torch.randn(T, N, 12, generator=g),
                action=torch.rand(T, N, 2, generator=g, dtype=torch.float64),
                position=torch.randn(T, N, 2, generator=g).cumsum(0),
                heading=torch.rand(T, N, 1, generator=g) * 6.28,
                sonar=torch.randint(0, 255, (T, N, 3), generator=g, dtype=torch.uint8),
                half=torch.randn(T, N, 2, generator=g).half(),
                brain=torch.randn(T, N, 2, generator=g).bfloat16(),
            ),
            "target": {
                "position": torch.randn(T, 2, generator=g),
                "velocity": torch.randn(T, 2, generator=g),
            },
            "count32": torch.randint(-5, 5, (T, 2), generator=g, dtype=torch.int32),
            "phase": torch.randn(T, 1, generator=g, dtype=torch.complex64),
            "next": {
                "agents": agents(
                    observation=torch.randn(T, N, 12, generator=g),
                    reward=torch.randn(T, N, 1, generator=g),
                ),
                "done": done,
                "terminated": done.clone(),
                "truncated": torch.zeros(T, 1, dtype=torch.bool),
            },
        },
        batch_size=[T],
    )


def assert_same(a: TensorDict, b: TensorDict) -> None:
    """Same nested keys, batch sizes, dtypes, shapes and bytes."""
    assert a.batch_size == b.batch_size
    ka = set(a.keys(include_nested=True, leaves_only=True))
    assert ka == set(b.keys(include_nested=True, leaves_only=True))
    for key in ka:
        x, y = a.get(key), b.get(key)
        assert x.dtype == y.dtype and x.shape == y.shape, key
        assert torch.equal(
            x.contiguous().view(-1).view(torch.uint8), y.contiguous().view(-1).view(torch.uint8)
        ), key
    subs = {k: v.batch_size for k, v in a.items(True, False) if not isinstance(v, torch.Tensor)}
    assert subs == {
        k: v.batch_size for k, v in b.items(True, False) if not isinstance(v, torch.Tensor)
    }


@pytest.fixture(scope="module")
def td():
    return make_td()


@pytest.fixture(scope="module")
def written(td, tmp_path_factory):
    """Small chunks and messages, so that cut points fall inside many chunks and
    episodes span messages."""
    path = tmp_path_factory.mktemp("ds") / "demo.mcap"
    write_dataset(path, td, META, chunk_size=4096, max_message_bytes=2048, foxglove_every=3)
    return path


# ----------------------------------------------------------------------------- round trips


@pytest.mark.parametrize("compression", ["zstd", "lz4", "none"])
def test_round_trip_is_exact(td, tmp_path, compression):
    path = write_dataset(tmp_path / "d.mcap", td, META, compression=compression, chunk_size=8192)
    out, meta = read_dataset(path, with_metadata=True)
    assert_same(out, td)
    assert meta == META
    assert dataset_info(path).compression == compression


def test_round_trip_with_split_episodes(td, written):
    assert dataset_info(written).n_messages > len(LENGTHS)  # long episodes were split
    assert_same(read_dataset(written), td)


def test_empty_dataset_round_trips(tmp_path):
    empty = make_td()[:0]
    out = read_dataset(write_dataset(tmp_path / "e.mcap", empty))
    assert_same(out, empty)
    assert dataset_info(tmp_path / "e.mcap").n_episodes == 0


def test_read_selected_keys(td, written):
    out = read_dataset(written, keys=["episode", ("next", "agents")])
    assert set(out.keys(True, True)) == {
        "episode",
        ("next", "agents", "observation"),
        ("next", "agents", "reward"),
    }
    assert out["next", "agents"].batch_size == td["next", "agents"].batch_size
    assert torch.equal(out["next", "agents", "reward"], td["next", "agents", "reward"])
    with pytest.raises(DatasetError, match="no such key"):
        read_dataset(written, keys=["nope"])


def test_iter_episodes_yields_each_episode(td, written):
    episodes = list(iter_episodes(written))
    assert [e.batch_size[0] for e in episodes] == LENGTHS
    start = 0
    for ep_id, n, ep in zip(IDS, LENGTHS, episodes, strict=True):
        assert_same(ep, td[start : start + n])
        assert (ep["episode"] == ep_id).all()
        start += n
    only = next(iter_episodes(written, keys=[("agents", "position")]))
    assert set(only.keys(True, True)) == {("agents", "position")}


def test_hand_made_values_follow_documented_layout(tmp_path):
    """Decode a file with struct/numpy only, as docs/dataset.md describes, to pin the format."""
    td = TensorDict(
        {
            "episode": torch.tensor([4, 4, 9], dtype=torch.int64),
            "x": torch.tensor([[1.5, -2.0], [3.25, 4.0], [0.0, 8.0]], dtype=torch.float32),
            "flag": torch.tensor([True, False, True]),
        },
        batch_size=[3],
    )
    path = write_dataset(tmp_path / "h.mcap", td, foxglove_every=0)
    with open(path, "rb") as f:
        reader = make_reader(f, validate_crcs=True)
        (channel,) = reader.get_summary().channels.values()
        schema = reader.get_summary().schemas[channel.schema_id]
        messages = [m for _, _, m in reader.iter_messages(log_time_order=False)]
    assert (channel.topic, channel.message_encoding) == (
        "/fisher_rl/steps",
        "fisher_rl.tensorblock",
    )
    assert (schema.name, schema.encoding) == ("fisher_rl.TensorBlock", "fisher_rl.layout+json")
    doc = json.loads(schema.data)
    assert doc["byte_order"] == "little" and doc["header"]["struct"] == "<5q"
    fields = {tuple(f["key"]): f for f in doc["fields"]}
    assert fields[("x",)] == {
        "key": ["x"],
        "dtype": "float32",
        "shape": [2],
        "step_nbytes": 8,
        "step_offset": 8,
    }
    assert fields[("flag",)]["step_offset"] == 16 and doc["step_nbytes"] == 17

    assert len(messages) == 2
    m = messages[0].data
    # episode, global_start, episode_step, n_steps, episode_length
    assert struct.unpack_from("<5q", m) == (4, 0, 0, 2, 2)
    n = 2
    assert np.frombuffer(m, "<i8", n, 40 + n * 0).tolist() == [4, 4]
    assert np.frombuffer(m, "<f4", n * 2, 40 + n * 8).tolist() == [1.5, -2.0, 3.25, 4.0]
    assert np.frombuffer(m, "u1", n, 40 + n * 16).tolist() == [1, 0]
    assert len(m) == 40 + n * 17
    assert struct.unpack_from("<5q", messages[1].data) == (9, 2, 0, 1, 1)
    assert messages[1].log_time == 2 * mcap_layout.DEFAULT_STEP_NS


# --------------------------------------------------------------------- MCAP compliance and metadata


def test_upstream_reader_reads_every_message(td, written):
    info = dataset_info(written)
    expected_scene = sum(math.ceil(n / 3) for n in LENGTHS)
    with open(written, "rb") as f:
        reader = make_reader(f, validate_crcs=True)
        topics = [c.topic for _, c, _ in reader.iter_messages()]
    assert topics.count(mcap_layout.DATA_TOPIC) == info.n_messages
    assert topics.count(foxglove.TOPIC) == expected_scene
    assert topics.count(foxglove.OBSTACLES_TOPIC) == 1
    with open(written, "rb") as f:  # sequential read checks every chunk and the data-section CRC
        records = list(StreamReader(f, validate_crcs=True).records)
    assert sum(type(r).__name__ == "Message" for r in records) == len(topics)


def test_metadata_records(written):
    with open(written, "rb") as f:
        records = {m.name: m.metadata for m in make_reader(f, validate_crcs=True).iter_metadata()}
    fmt = records["fisher_rl"]
    assert fmt["format"] == "fisher_rl.dataset"
    assert fmt["schema_version"] == str(SCHEMA_VERSION)
    assert fmt["code_version"] != "" and fmt["step_time_ns"] == str(100_000_000)
    user = {k: json.loads(v) for k, v in records["fisher_rl.metadata"].items()}
    assert user["seed"] == 123 and user["config"] == META["config"]
    index = records["fisher_rl.index"]
    assert (
        json.loads(index["episode_lengths"]) == LENGTHS and json.loads(index["episode_ids"]) == IDS
    )


def test_dataset_info_is_complete(td, written):
    info = dataset_info(written)
    assert (info.n_steps, info.n_episodes) == (sum(LENGTHS), len(LENGTHS))
    assert info.episode_ids == IDS and info.episode_lengths == LENGTHS
    assert info.keys[("agents", "observation")] == (torch.float32, (sum(LENGTHS), 2, 12))
    assert info.keys["episode"] == (torch.int64, (sum(LENGTHS),))
    assert info.metadata == META and info.schema_version == SCHEMA_VERSION
    assert info.decoded_bytes == sum(v.numel() * v.element_size() for v in td.values(True, True))
    assert info.file_bytes == os.path.getsize(written) and info.foxglove_every == 3


def test_unserialisable_metadata_is_rejected_before_writing(td, tmp_path):
    with pytest.raises(DatasetError, match="not JSON-serialisable"):
        write_dataset(tmp_path / "m.mcap", td, {"bad": object()})
    with pytest.raises(DatasetError, match="not JSON-serialisable"):
        write_dataset(tmp_path / "m.mcap", td, {"nan": float("nan")})
    assert not list(tmp_path.iterdir())


# ----------------------------------------------------------------------------- Foxglove channel


def _scene(path, topic=foxglove.TOPIC):
    """``(schema, channel, update)`` of every message on ``topic``, each decoded with the upstream
    ``foxglove.SceneUpdate`` type (and checked to carry nothing that type does not know)."""
    out = []
    with open(path, "rb") as f:
        reader = make_reader(f, validate_crcs=True)
        for schema, channel, message in reader.iter_messages(topics=[topic]):
            update = SceneUpdate.FromString(message.data)
            update.DiscardUnknownFields()
            assert update.SerializeToString() == message.data  # no field unknown to the type
            out.append((schema, channel, update))
    return out


def _class_of_schema(schema_data: bytes, name: str):
    """The message class that an MCAP protobuf schema record (a FileDescriptorSet) defines."""
    from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

    pool = descriptor_pool.DescriptorPool()
    for file in descriptor_pb2.FileDescriptorSet.FromString(schema_data).file:
        pool.Add(file)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(name))


def test_every_scene_message_validates_against_the_upstream_schema(written):
    """Each message on both scene topics decodes, with no unknown field, under the schema record
    the file carries, and that record defines exactly the upstream foxglove.SceneUpdate."""
    with open(written, "rb") as f:
        reader = make_reader(f, validate_crcs=True)
        messages = list(reader.iter_messages(topics=[foxglove.TOPIC, foxglove.OBSTACLES_TOPIC]))
    assert len(messages) == sum(math.ceil(n / 3) for n in LENGTHS) + 1
    schema = messages[0][0]
    assert (schema.name, schema.encoding) == ("foxglove.SceneUpdate", "protobuf")
    from_file = _class_of_schema(schema.data, "foxglove.SceneUpdate")
    fields = SceneUpdate.DESCRIPTOR.fields_by_name.keys()
    assert from_file.DESCRIPTOR.fields_by_name.keys() == fields
    for s, channel, message in messages:
        assert s.id == schema.id and channel.message_encoding == "protobuf"
        decoded = from_file.FromString(message.data)
        decoded.DiscardUnknownFields()  # a field the schema does not define would go here
        assert decoded.SerializeToString(deterministic=True) == message.data
        upstream = SceneUpdate.FromString(message.data)
        upstream.DiscardUnknownFields()
        assert upstream.SerializeToString(deterministic=True) == message.data
        assert all(e.frame_id == "world" and e.id for e in decoded.entities)


def test_scene_schema_is_the_one_foxglove_sdk_registers(written):
    """The schema record, against the SceneUpdate schema of Foxglove's own SDK (its loggers write
    that one): both define the same messages, field for field."""
    sdk = pytest.importorskip("foxglove.messages")
    upstream = sdk.SceneUpdate.get_schema()
    with open(written, "rb") as f:
        reader = make_reader(f)
        ((schema, _, message),) = list(reader.iter_messages(topics=[foxglove.OBSTACLES_TOPIC]))
    assert (schema.name, schema.encoding) == (upstream.name, upstream.encoding)
    ours = _class_of_schema(schema.data, "foxglove.SceneUpdate")
    theirs = _class_of_schema(upstream.data, "foxglove.SceneUpdate")

    def layout(desc, seen=None):
        seen = set() if seen is None else seen
        if desc.full_name in seen:
            return desc.full_name
        seen.add(desc.full_name)
        return (
            desc.full_name,
            [
                (
                    f.name,
                    f.number,
                    f.type,
                    f.is_repeated,
                    layout(f.message_type, seen) if f.message_type else None,
                )
                for f in desc.fields
            ],
        )

    assert layout(ours.DESCRIPTOR) == layout(theirs.DESCRIPTOR)
    decoded = theirs.FromString(message.data)
    decoded.DiscardUnknownFields()
    assert decoded.SerializeToString() == message.data


def test_foxglove_scene_channel(td, written):
    scene = _scene(written)
    schema, channel, first = scene[0]
    encodings = (schema.name, schema.encoding, channel.message_encoding)
    assert encodings == ("foxglove.SceneUpdate", "protobuf", "protobuf")
    entities = {e.id: e for e in first.entities}
    assert set(entities) == {"auv/0", "auv/1", "target"}
    assert all(e.frame_id == "world" for e in first.entities)
    arrow = entities["auv/1"].arrows[0]
    pos, heading = td["agents", "position"][0, 1], float(td["agents", "heading"][0, 1, 0])
    assert arrow.pose.position.x == float(pos[0]) and arrow.pose.position.z == 0.0
    assert arrow.pose.orientation.z == pytest.approx(math.sin(heading / 2), abs=1e-12)
    assert arrow.pose.orientation.w == pytest.approx(math.cos(heading / 2), abs=1e-12)
    assert entities["target"].spheres[0].pose.position.y == float(td["target", "position"][0, 1])
    # every 3rd step of each episode, stamped with the global step time
    stamps = [u.entities[0].timestamp.ToNanoseconds() for _, _, u in scene]
    starts = np.cumsum([0, *LENGTHS[:-1]])
    rows = [s + k for s, n in zip(starts, LENGTHS, strict=True) for k in range(0, n, 3)]
    assert stamps == [r * 100_000_000 for r in rows]
    labels = [(m.key, m.value) for m in scene[1][2].entities[0].metadata]
    assert labels == [("episode", str(IDS[0])), ("step", "3")]
    # obstacles: one update on their own topic, discs of diameter 2r
    ((schema, _, update),) = _scene(written, foxglove.OBSTACLES_TOPIC)
    assert schema.name == "foxglove.SceneUpdate"
    discs = update.entities[0].cylinders
    assert [(d.pose.position.x, d.size.x) for d in discs] == [(1.0, 1.0), (-3.0, 2.5)]


def test_foxglove_channel_optional(td, tmp_path):
    off = write_dataset(tmp_path / "off.mcap", td, META, foxglove_every=0)
    assert _scene(off) == [] and _scene(off, foxglove.OBSTACLES_TOPIC) == []
    assert dataset_info(off).foxglove_every == 0
    bare = td.exclude("agents", "target")  # no positions: channel silently skipped
    assert _scene(write_dataset(tmp_path / "bare.mcap", bare, META)) == []
    only_target = td.exclude("agents")  # no obstacles in metadata either
    path = write_dataset(tmp_path / "t.mcap", only_target)
    assert {e.id for e in _scene(path)[0][2].entities} == {"target"}
    assert _scene(path, foxglove.OBSTACLES_TOPIC) == []


def test_foxglove_scene_skips_non_finite_values(td, tmp_path):
    bad = td.clone()
    bad["agents", "position"][0, 0, 0] = float("nan")  # AUV 0 at step 0: left out
    bad["agents", "heading"][0, 1, 0] = float("inf")  # AUV 1 at step 0: identity orientation
    path = write_dataset(tmp_path / "nan.mcap", bad, META, foxglove_every=3)
    first = _scene(path)[0][2]
    entities = {e.id: e for e in first.entities}
    assert set(entities) == {"auv/1", "target"}
    orientation = entities["auv/1"].arrows[0].pose.orientation
    assert (orientation.z, orientation.w) == (0.0, 1.0)
    assert_same(read_dataset(path), bad)


def test_foxglove_channel_is_small_next_to_data(tmp_path):
    td = make_td(lengths=[400] * 5, ids=list(range(5)))
    with_scene = write_dataset(tmp_path / "a.mcap", td, META).stat().st_size
    without = write_dataset(tmp_path / "b.mcap", td, META, foxglove_every=0).stat().st_size
    assert with_scene < 1.25 * without


# ----------------------------------------------------------------------------- atomic writes


def test_killed_writer_leaves_nothing(td, tmp_path, monkeypatch):
    calls = {"n": 0}
    real = mcap_write._encode

    def dying(*args):
        calls["n"] += 1
        if calls["n"] == 3:
            raise KeyboardInterrupt("killed mid-write")
        return real(*args)

    monkeypatch.setattr(mcap_write, "_encode", dying)
    with pytest.raises(KeyboardInterrupt):
        write_dataset(tmp_path / "k.mcap", td, META)
    assert calls["n"] == 3
    assert list(tmp_path.iterdir()) == []


def test_temp_file_is_in_same_directory_until_the_end(td, tmp_path, monkeypatch):
    seen = []
    real = mcap_write._publish

    def spy(tmp, path, overwrite):
        seen.append((tmp, tmp.exists(), path.exists()))
        real(tmp, path, overwrite)

    monkeypatch.setattr(mcap_write, "_publish", spy)
    write_dataset(tmp_path / "s.mcap", td)
    ((tmp, tmp_existed, final_existed),) = seen
    assert tmp.parent == tmp_path and re.fullmatch(r"\.s\.mcap\.tmp-\d+", tmp.name)
    assert tmp_existed and not final_existed
    assert [p.name for p in tmp_path.iterdir()] == ["s.mcap"]


def test_never_overwrites_silently(td, tmp_path):
    path = write_dataset(tmp_path / "o.mcap", td)
    before = path.read_bytes()
    with pytest.raises(DatasetError, match=re.escape(str(path))) as err:
        write_dataset(path, td[:5])
    assert isinstance(err.value, FileExistsError)
    assert path.read_bytes() == before
    write_dataset(path, td[:7], overwrite=True)
    assert read_dataset(path).batch_size[0] == 7
    assert [p.name for p in tmp_path.iterdir()] == ["o.mcap"]


# ----------------------------------------------------------------------------- bad inputs


def test_missing_episode_key(td, tmp_path):
    with pytest.raises(DatasetError, match="'episode'"):
        write_dataset(tmp_path / "x.mcap", td.exclude("episode"))
    assert not (tmp_path / "x.mcap").exists()


def test_episodes_must_be_contiguous(tmp_path):
    td = make_td(lengths=[3, 3, 3], ids=[1, 2, 1])
    with pytest.raises(DatasetError, match="episode id 1 .*contiguous"):
        write_dataset(tmp_path / "x.mcap", td)
    with pytest.raises(DatasetError, match="integer"):
        write_dataset(tmp_path / "y.mcap", td.set("episode", td["episode"].float()))


def test_bad_batch_size_is_rejected(td, tmp_path):
    with pytest.raises(DatasetError, match=r"batch_size \[T\]"):
        write_dataset(tmp_path / "x.mcap", td["agents"])


def test_nonexistent_path(tmp_path):
    missing = tmp_path / "nope.mcap"
    for call in (read_dataset, dataset_info, lambda p: list(iter_episodes(p))):
        with pytest.raises(DatasetError, match=re.escape(f"{missing}: no such file")) as err:
            call(missing)
        assert isinstance(err.value, FileNotFoundError)


@pytest.mark.parametrize(
    "content",
    [b"", os.urandom(5000), b"episode,step\n0,1\n" * 50, b"\x89MCAP0\r\n" + os.urandom(200)],
    ids=["empty", "random", "text", "magic-then-noise"],
)
def test_not_mcap(tmp_path, content):
    path = tmp_path / "bad.mcap"
    path.write_bytes(content)
    for call in (read_dataset, dataset_info, lambda p: read_dataset(p, recover=True)):
        with pytest.raises(DatasetError, match=re.escape(str(path))):
            call(path)


def test_foreign_mcap_file(tmp_path):
    path = tmp_path / "foreign.mcap"
    with open(path, "wb") as f:
        w = mcap.writer.Writer(f)
        w.start()
        sid = w.register_schema("Pose", "jsonschema", b'{"type":"object"}')
        cid = w.register_channel("/pose", "json", sid)
        for i in range(10):
            w.add_message(cid, i, json.dumps({"x": i}).encode(), i)
        w.add_metadata("other", {"k": "v"})
        w.finish()
    for call in (read_dataset, dataset_info, lambda p: read_dataset(p, recover=True)):
        with pytest.raises(DatasetError, match=re.escape(str(path)) + ".*not a fisher_rl dataset"):
            call(path)


def test_newer_schema_version_is_refused(td, tmp_path, monkeypatch):
    for module in (mcap_layout, mcap_write):  # the schema's and the file metadata's version
        monkeypatch.setattr(module, "SCHEMA_VERSION", SCHEMA_VERSION + 1)
    path = write_dataset(tmp_path / "new.mcap", td)
    for module in (mcap_layout, mcap_write):
        monkeypatch.setattr(module, "SCHEMA_VERSION", SCHEMA_VERSION)
    for call in (
        read_dataset,
        dataset_info,
        lambda p: read_dataset(p, recover=True),
        lambda p: list(iter_episodes(p)),
    ):
        with pytest.raises(DatasetError, match=f"version {SCHEMA_VERSION + 1} is newer"):
            call(path)


def _cut_points(size: int) -> list[int]:
    ends = [size - 1, size - 8, size - 9, size - 37, size - 38, size - 100]
    inside = np.linspace(30, size - 200, 20).astype(int).tolist()
    return sorted({0, 1, 4, 8, 9, 20, *inside, *ends})


def test_truncated_at_any_offset_raises(written, tmp_path):
    data = written.read_bytes()
    cuts = _cut_points(len(data))
    assert len(cuts) >= 30
    for cut in cuts:
        path = tmp_path / f"cut{cut}.mcap"
        path.write_bytes(data[:cut])
        for call in (read_dataset, dataset_info, lambda p: list(iter_episodes(p))):
            with pytest.raises(DatasetError, match=re.escape(str(path))):
                call(path)
        path.unlink()


def test_corrupted_byte_is_detected(written, tmp_path):
    data = bytearray(written.read_bytes())
    data[len(data) // 3] ^= 0xFF
    path = tmp_path / "flip.mcap"
    path.write_bytes(bytes(data))
    with pytest.raises(DatasetError, match=re.escape(str(path))):
        read_dataset(path)


@pytest.mark.parametrize("data_crc", [True, False], ids=["data-section-crc", "chunk-crcs"])
def test_flipped_tensor_byte_fails_crc(td, tmp_path, monkeypatch, data_crc):
    """Uncompressed chunks: only a CRC can notice a changed float, with or
    without the data-section CRC."""
    if not data_crc:
        real = mcap_write.Writer
        monkeypatch.setattr(
            mcap_write, "Writer", lambda *a, **k: real(*a, **{**k, "enable_data_crcs": False})
        )
    path = write_dataset(tmp_path / "n.mcap", td, compression="none", foxglove_every=0)
    monkeypatch.undo()
    data = bytearray(path.read_bytes())
    obs = td["agents", "observation"][3, 1, 5].numpy().tobytes()
    at = bytes(data).index(obs)  # a float inside the first data message
    data[at] ^= 0x01
    path.write_bytes(bytes(data))
    with pytest.raises(DatasetError, match=re.escape(str(path)) + ".*CRC"):
        read_dataset(path)


def test_recover_returns_complete_episodes(td, written, tmp_path):
    data = written.read_bytes()
    prefixes = set(np.cumsum(LENGTHS).tolist())
    assert_same(read_dataset(written, recover=True), td)  # intact file: everything
    recovered = []
    for cut in _cut_points(len(data)):
        path = tmp_path / f"r{cut}.mcap"
        path.write_bytes(data[:cut])
        try:
            out, meta = read_dataset(path, recover=True, with_metadata=True)
        except DatasetError as exc:
            assert str(path) in str(exc)
            assert cut < len(data) // 2  # only files cut early have nothing to recover
            continue
        n = out.batch_size[0]
        assert n in prefixes
        assert_same(out, td[:n])
        assert meta == META
        k = np.cumsum(LENGTHS).tolist().index(n) + 1
        assert [e.batch_size[0] for e in iter_episodes(path, recover=True)] == LENGTHS[:k]
        recovered.append(n)
    assert recovered[-1] == sum(LENGTHS)  # cut inside the footer: all data is there
    assert len(set(recovered)) >= 3  # cuts in the data give growing prefixes


def test_recover_raises_for_file_cut_in_header(written, tmp_path):
    path = tmp_path / "head.mcap"
    path.write_bytes(written.read_bytes()[:60])
    with pytest.raises(DatasetError, match=re.escape(str(path)) + ".*no complete episode"):
        read_dataset(path, recover=True)


# ----------------------------------------------------------------------------- memory


def test_read_holds_result_plus_a_few_chunks(tmp_path):
    """Python-side allocations while reading (chunk and message buffers) stay under half the result.

    The result itself is allocated by torch (invisible to tracemalloc), so the
    total stays under ~1.5x the decoded size.
    """
    td = make_td(lengths=[1000] * 8, ids=list(range(8)), seed=1)
    path = write_dataset(
        tmp_path / "big.mcap", td, chunk_size=128 << 10, max_message_bytes=64 << 10
    )
    decoded = dataset_info(path).decoded_bytes
    tracemalloc.start()
    try:
        out = read_dataset(path)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert decoded > 2 << 20
    assert peak < 0.5 * decoded, (peak, decoded)
    assert_same(out, td)
