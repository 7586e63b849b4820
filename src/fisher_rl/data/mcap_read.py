"""Reading a dataset: the whole file, selected keys, or episode by episode, with every
failure of a damaged or foreign file turned into one ``DatasetError`` naming it.

The layout is ``mcap_layout``'s; ``docs/dataset.md`` documents it.
"""

from __future__ import annotations

import collections
import contextlib
import json
import os
import struct
import threading
import zlib
from collections.abc import Iterable, Iterator, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import lz4.frame
import numpy as np
import torch
import zstandard
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.reader import make_reader
from mcap.records import Channel, Message, Metadata, Schema
from mcap.stream_reader import StreamReader
from tensordict import TensorDict

from .mcap_layout import (
    _DATA_END,
    DATA_TOPIC,
    FOOTER_BYTES,
    FORMAT,
    MAGIC,
    META_FORMAT,
    META_INDEX,
    META_USER,
    SCHEMA_ENCODING,
    SCHEMA_NAME,
    SCHEMA_VERSION,
    DatasetError,
    DatasetNotFoundError,
    Key,
    _decode_into,
    _decode_plan,
    _header,
    _Layout,
    _Sequencer,
    _td_key,
    _too_new,
)

_READ_THREADS = max(1, min(4, os.cpu_count() or 1))

# Everything a damaged or foreign file can make the mcap reader (or our parsing) raise.
_READ_ERRORS = (
    McapError, struct.error, zstandard.ZstdError, ValueError, RuntimeError, EOFError,
    OSError, KeyError, IndexError, TypeError, OverflowError, MemoryError,
)  # fmt: skip


# ----------------------------------------------------------------------------- reading


@contextlib.contextmanager
def _errors(path: Path, what: str) -> Iterator[None]:
    """Turn whatever a bad file makes the reader raise into one DatasetError naming the file."""
    try:
        yield
    except DatasetError:
        raise
    except FileNotFoundError:
        raise DatasetNotFoundError(f"{path}: no such file") from None
    except IsADirectoryError:
        raise DatasetError(f"{path}: is a directory, not a dataset file") from None
    except _READ_ERRORS as exc:
        raise DatasetError(f"{path}: {what} ({type(exc).__name__}: {exc})") from exc


@dataclass(frozen=True)
class DatasetInfo:
    """What :func:`dataset_info` reports, from the summary and metadata only (no data decoded)."""

    path: Path
    schema_version: int
    n_steps: int
    n_episodes: int
    episode_ids: list[int]
    episode_lengths: list[int]
    keys: dict[str | Key, tuple[torch.dtype, tuple[int, ...]]]  # full shapes, leading T included
    metadata: dict[str, Any]
    compression: str
    file_bytes: int
    decoded_bytes: int
    n_messages: int
    code_version: str
    git_hash: str
    created_utc: str
    foxglove_every: int  # 0: no scene channel


@dataclass
class _Opened:
    reader: Any
    summary: Any
    channel_id: int
    data_end: int  # offset of the DataEnd record: the data section is [0, data_end)
    data_crc: int  # CRC32 of the data section, 0 if not written
    layout: _Layout
    fmt: dict[str, str]
    index: dict[str, Any]
    metadata: dict[str, Any]
    compression: str
    file_bytes: int


def _check_format(path: Path, fmt: dict[str, str] | None) -> int:
    if fmt is None or fmt.get("format") != FORMAT:
        raise DatasetError(
            f"{path}: MCAP file is not a fisher_rl dataset (no '{META_FORMAT}' metadata record)"
        )
    version = int(fmt.get("schema_version", "0"))
    if version > SCHEMA_VERSION:
        raise DatasetError(_too_new(path, version))
    return version


def _user_metadata(record: dict[str, str]) -> dict[str, Any]:
    return {k: json.loads(v) for k, v in record.items()}


def _check_magic(path: Path, head: bytes) -> None:
    if head != MAGIC:
        if not head:
            raise DatasetError(f"{path}: empty file, not a dataset")
        if MAGIC.startswith(head):
            raise DatasetError(f"{path}: truncated MCAP file (cut inside the magic bytes)")
        raise DatasetError(f"{path}: not an MCAP file (bad magic bytes)")


def _open(path: Path, f) -> _Opened:
    """Validate the file's ends, summary CRC and fisher_rl records; read nothing from the data."""
    size = os.fstat(f.fileno()).st_size
    _check_magic(path, f.read(len(MAGIC)))
    if size < 2 * len(MAGIC) + FOOTER_BYTES:
        raise DatasetError(f"{path}: truncated MCAP file ({size} bytes); try recover=True")
    f.seek(size - len(MAGIC))
    if f.read(len(MAGIC)) != MAGIC:
        raise DatasetError(
            f"{path}: truncated or unfinished MCAP file (no closing magic); try recover=True"
        )
    f.seek(size - len(MAGIC) - FOOTER_BYTES)
    footer = f.read(FOOTER_BYTES)
    opcode, _, summary_start, _, summary_crc = struct.unpack("<BQQQI", footer)
    if opcode != 0x02 or not 0 < summary_start < size - len(MAGIC) - FOOTER_BYTES:
        raise DatasetError(f"{path}: MCAP file has no summary section; try recover=True")
    f.seek(summary_start - _DATA_END.size)
    opcode, length, data_crc = _DATA_END.unpack(f.read(_DATA_END.size))
    if opcode != Opcode.DATA_END or length != 4:
        raise DatasetError(f"{path}: MCAP file has no DataEnd record before its summary")
    if summary_crc:
        f.seek(summary_start)
        crc = zlib.crc32(f.read(size - len(MAGIC) - 4 - summary_start))
        if crc != summary_crc:
            raise DatasetError(f"{path}: summary section fails its CRC check; try recover=True")
    f.seek(0)
    reader = make_reader(f, validate_crcs=True)
    summary = reader.get_summary()
    records = {m.name: m.metadata for m in reader.iter_metadata()}
    _check_format(path, records.get(META_FORMAT))
    index = records.get(META_INDEX)
    if index is None:
        raise DatasetError(
            f"{path}: dataset has no '{META_INDEX}' record (unfinished write?); try recover=True"
        )
    channels = [c for c in summary.channels.values() if c.topic == DATA_TOPIC]
    if len(channels) != 1 or channels[0].schema_id not in summary.schemas:
        raise DatasetError(f"{path}: dataset has no '{DATA_TOPIC}' channel with a schema")
    schema = summary.schemas[channels[0].schema_id]
    if schema.name != SCHEMA_NAME or schema.encoding != SCHEMA_ENCODING:
        raise DatasetError(
            f"{path}: channel {DATA_TOPIC} has foreign schema {schema.name!r} ({schema.encoding!r})"
        )
    layout = _Layout.from_json(schema.data, path)
    idx = {
        "n_steps": int(index["n_steps"]),
        "n_messages": int(index["n_messages"]),
        "episode_ids": [int(i) for i in json.loads(index["episode_ids"])],
        "episode_lengths": [int(n) for n in json.loads(index["episode_lengths"])],
    }
    if sum(idx["episode_lengths"]) != idx["n_steps"] or len(idx["episode_ids"]) != len(
        idx["episode_lengths"]
    ):
        raise DatasetError(f"{path}: '{META_INDEX}' record is inconsistent")
    stats = summary.statistics
    if (
        stats is not None
        and stats.channel_message_counts.get(channels[0].id, 0) != idx["n_messages"]
    ):
        raise DatasetError(f"{path}: message count does not match the '{META_INDEX}' record")
    kinds = {c.compression or "none" for c in summary.chunk_indexes}
    return _Opened(
        reader=reader,
        summary=summary,
        channel_id=channels[0].id,
        data_end=summary_start - _DATA_END.size,
        data_crc=data_crc,
        layout=layout,
        fmt=records[META_FORMAT],
        index=idx,
        metadata=_user_metadata(records.get(META_USER, {})),
        compression="+".join(sorted(kinds)) or "none",
        file_bytes=size,
    )


@contextlib.contextmanager
def _opened(path: Path) -> Iterator[tuple[Any, _Opened]]:
    with _errors(path, "cannot read dataset"):
        with open(path, "rb") as f:
            opened = _open(path, f)
            yield f, opened


def _data_messages(opened: _Opened) -> Iterator[bytes]:
    # log_time_order=True streams chunk by chunk (data log times strictly increase, so this is
    # also file order); mcap's log_time_order=False reads every chunk before yielding anything.
    for _, _, msg in opened.reader.iter_messages(topics=[DATA_TOPIC], log_time_order=True):
        yield msg.data


def dataset_info(path: str | os.PathLike) -> DatasetInfo:
    """Counts, keys, metadata and provenance of a dataset, without decoding its data."""
    path = Path(path)
    with _opened(path) as (_, o):
        n = o.index["n_steps"]
        return DatasetInfo(
            path=path,
            schema_version=int(o.fmt["schema_version"]),
            n_steps=n,
            n_episodes=len(o.index["episode_ids"]),
            episode_ids=o.index["episode_ids"],
            episode_lengths=o.index["episode_lengths"],
            keys={_td_key(f.key): (f.dtype, (n, *f.shape)) for f in o.layout.fields},
            metadata=o.metadata,
            compression=o.compression,
            file_bytes=o.file_bytes,
            decoded_bytes=n * sum(f.step_nbytes for f in o.layout.fields),
            n_messages=o.index["n_messages"],
            code_version=o.fmt.get("code_version", "unknown"),
            git_hash=o.fmt.get("git_hash", "unknown"),
            created_utc=o.fmt.get("created_utc", ""),
            foxglove_every=int(o.fmt.get("foxglove_every", "0")),
        )


def read_dataset(
    path: str | os.PathLike,
    *,
    keys: Iterable[str | Sequence[str]] | None = None,
    recover: bool = False,
    with_metadata: bool = False,
) -> TensorDict | tuple[TensorDict, dict[str, Any]]:
    """Read a whole dataset (or only ``keys``) into one TensorDict of batch_size ``[T]``.

    The output is preallocated from the index record and each message is copied
    straight into its rows, so peak memory is the result plus one MCAP chunk.
    ``recover=True`` returns the complete episodes of a damaged (e.g. truncated)
    file instead of raising. ``with_metadata=True`` returns ``(td, metadata)``.
    """
    path = Path(path)
    try:
        td, meta = _read_indexed(path, keys)
    except DatasetError as exc:
        if not recover or isinstance(exc, DatasetNotFoundError):
            raise
        scan = _Scan(path)
        episodes = list(_episodes(scan.data_messages(), scan, path, keys, recover=True))
        if not episodes:
            raise DatasetError(f"{path}: no complete episode could be recovered ({exc})") from exc
        td, meta = torch.cat(episodes, 0), scan.metadata
    return (td, meta) if with_metadata else td


def _read_indexed(path: Path, keys) -> tuple[TensorDict, dict[str, Any]]:
    with _opened(path) as (f, o):
        layout = o.layout.select(keys, path)
        n_total = o.index["n_steps"]
        tensors = layout.allocate(n_total)
        plan = _decode_plan(layout, tensors)
        heads: list[tuple[int, int, int, int, int]] = []
        local = threading.local()

        def decode_chunk(record: bytes, start: int) -> None:
            # Messages carry their rows, so chunks decode in any order.
            if not hasattr(local, "zstd"):
                local.zstd = zstandard.ZstdDecompressor()
            buf = _chunk_data(record, start, path, local.zstd, check_crc=not o.data_crc)
            src = np.frombuffer(buf, dtype=np.uint8)
            for off, size in _chunk_messages(buf, o.channel_id):
                head = _header(buf, o.layout, path, off, size)
                if head[1] < 0 or head[1] + head[3] > n_total:
                    raise DatasetError(
                        f"{path}: data extends past the {n_total} steps in the index"
                    )
                _decode_into(src, plan, head[1], head[3], off)
                heads.append(head)

        # One pass over the data section in file order. Its CRC (over the compressed bytes,
        # half the work of the chunks' CRCs over decompressed bytes) is checked here while
        # worker threads decompress and decode data chunks: zstd, crc32 and the copies all
        # release the GIL. At most a few chunks are in flight.
        crc, pos, pending = 0, 0, collections.deque()
        with ThreadPoolExecutor(max_workers=_READ_THREADS) as pool:
            for c in sorted(o.summary.chunk_indexes, key=lambda c: c.chunk_start_offset):
                start, end = c.chunk_start_offset, c.chunk_start_offset + c.chunk_length
                if start < pos or end > o.data_end:
                    raise DatasetError(f"{path}: chunk index points outside the data section")
                wanted = not c.message_index_offsets or o.channel_id in c.message_index_offsets
                if o.data_crc:
                    crc = _crc_range(f, pos, start, crc, path)
                if o.data_crc or wanted:
                    record = _pread(f, start, c.chunk_length, path)
                    crc = zlib.crc32(record, crc) if o.data_crc else 0
                    if wanted:
                        pending.append(pool.submit(decode_chunk, record, start))
                    del record
                pos = end
                while len(pending) > _READ_THREADS:
                    pending.popleft().result()
            while pending:
                pending.popleft().result()
        if o.data_crc and _crc_range(f, pos, o.data_end, crc, path) != o.data_crc:
            raise DatasetError(f"{path}: data section fails its CRC check")
        seq = _Sequencer(path)
        for head in sorted(heads, key=lambda h: h[1]):
            seq.feed(*head)
        expected = list(zip(o.index["episode_ids"], o.index["episode_lengths"], strict=True))
        if seq.next_step != n_total or seq.seen != expected:
            raise DatasetError(f"{path}: data messages do not match the '{META_INDEX}' record")
        return layout.tensordict(tensors, n_total), o.metadata


def _crc_range(f, start: int, end: int, crc: int, path: Path) -> int:
    """``crc`` continued over file bytes [start, end), read in pieces."""
    for piece in range(start, end, 4 << 20):
        crc = zlib.crc32(_pread(f, piece, min(4 << 20, end - piece), path), crc)
    return crc


def _pread(f, offset: int, n: int, path: Path) -> bytes:
    data = os.pread(f.fileno(), n, offset)
    if len(data) != n:
        raise DatasetError(f"{path}: file ends inside the data section (byte {offset + len(data)})")
    return data


# Chunk record body: message_start_time, message_end_time, uncompressed_size, uncompressed_crc, ...
_CHUNK_FIXED = struct.Struct("<QQQI")
_RECORD = struct.Struct("<BQ")  # opcode, length
# Message record body: channel_id u16, sequence u32, log_time u64, publish_time u64, data
_MESSAGE_CHANNEL = struct.Struct("<H")


def _chunk_data(
    rec: bytes, start: int, path: Path, zstd: zstandard.ZstdDecompressor, check_crc: bool
):
    """The decompressed records of one Chunk record ``rec`` (MCAP spec), CRC-checked if asked."""
    if len(rec) < 9 + _CHUNK_FIXED.size + 12:
        raise DatasetError(f"{path}: chunk at byte {start} is cut short")
    opcode, length = _RECORD.unpack_from(rec, 0)
    _, _, usize, crc = _CHUNK_FIXED.unpack_from(rec, 9)
    o = 9 + _CHUNK_FIXED.size
    (clen,) = struct.unpack_from("<I", rec, o)
    compression = rec[o + 4 : o + 4 + clen].decode()
    o += 4 + clen
    (dlen,) = struct.unpack_from("<Q", rec, o)
    o += 8
    if opcode != Opcode.CHUNK or length != len(rec) - 9 or o + dlen != len(rec):
        raise DatasetError(f"{path}: chunk at byte {start} is damaged")
    data = memoryview(rec)[o:]
    if compression == "zstd":
        data = zstd.decompress(data, max_output_size=usize)
    elif compression == "lz4":
        data = lz4.frame.decompress(data)
    elif compression != "":
        raise DatasetError(
            f"{path}: chunk at byte {start} uses unknown compression {compression!r}"
        )
    if len(data) != usize or (check_crc and crc and zlib.crc32(data) != crc):
        raise DatasetError(f"{path}: chunk at byte {start} fails its CRC check")
    return data


def _chunk_messages(buf, channel_id: int) -> Iterator[tuple[int, int]]:
    """(offset, size) of the payload of each Message record on
    ``channel_id`` in a chunk's records."""
    o, end = 0, len(buf)
    while o < end:
        opcode, length = _RECORD.unpack_from(buf, o)
        o += 9
        if o + length > end or (opcode == Opcode.MESSAGE and length < 22):
            raise struct.error("record runs past the end of its chunk")
        if opcode == Opcode.MESSAGE and _MESSAGE_CHANNEL.unpack_from(buf, o)[0] == channel_id:
            yield o + 22, length - 22
        o += length


def iter_episodes(
    path: str | os.PathLike,
    *,
    keys: Iterable[str | Sequence[str]] | None = None,
    recover: bool = False,
) -> Iterator[TensorDict]:
    """Yield one episode at a time (batch_size ``[L]``), holding one chunk
    and one episode in memory.

    The file is validated before the first episode is yielded. With
    ``recover=True`` a damaged file is read sequentially and iteration stops
    quietly after the last complete episode.
    """
    path = Path(path)
    if recover:
        scan = _Scan(path)
        yield from _episodes(scan.data_messages(), scan, path, keys, recover=True)
        return
    with _opened(path) as (_, o):
        yield from _episodes(_data_messages(o), o, path, keys, recover=False)


def _episodes(
    messages: Iterator[bytes], source, path: Path, keys, recover: bool
) -> Iterator[TensorDict]:
    """Assemble episodes from data messages; ``source.layout`` is known once
    the first one arrives."""
    seq = _Sequencer(path)
    layout = tensors = plan = None
    for data in messages:  # a damaged source either raises or (recover) has already stopped
        if layout is None:
            layout = source.layout.select(keys, path)
        try:
            with _errors(path, "damaged data"):
                ep, g0, s0, n, length = _header(data, source.layout, path)
                done = seq.feed(ep, g0, s0, n, length)
        except DatasetError:
            if recover:
                return
            raise
        if s0 == 0:
            tensors = layout.allocate(length)
            plan = _decode_plan(layout, tensors)
        _decode_into(np.frombuffer(data, dtype=np.uint8), plan, s0, n)
        if done:
            yield layout.tensordict(tensors, length)


class _Scan:
    """Sequential record reader for damaged files: yields data messages
    until the first bad record."""

    def __init__(self, path: Path):
        self.path = path
        self.layout: _Layout | None = None
        self.metadata: dict[str, Any] = {}
        self.fmt: dict[str, str] | None = None

    def data_messages(self) -> Iterator[bytes]:
        path = self.path
        with _errors(path, "cannot read dataset"), open(path, "rb") as f:
            _check_magic(path, f.read(len(MAGIC)))
            f.seek(0)
            records = StreamReader(f, validate_crcs=True).records
            schemas: dict[int, Schema] = {}
            channel_id = None
            while True:
                try:
                    record = next(records, None)
                except _READ_ERRORS:
                    return  # first bad record: the rest of the file is lost
                if record is None:
                    return
                if isinstance(record, Metadata):
                    if record.name == META_FORMAT:
                        _check_format(path, record.metadata)
                        self.fmt = record.metadata
                    elif record.name == META_USER:
                        self.metadata = _user_metadata(record.metadata)
                elif isinstance(record, Schema):
                    schemas[record.id] = record
                elif isinstance(record, Channel) and record.topic == DATA_TOPIC:
                    schema = schemas.get(record.schema_id)
                    if self.fmt is None or schema is None or schema.name != SCHEMA_NAME:
                        _check_format(path, self.fmt)
                        raise DatasetError(f"{path}: channel {DATA_TOPIC} has no fisher_rl schema")
                    self.layout = _Layout.from_json(schema.data, path)
                    channel_id = record.id
                elif isinstance(record, Message) and record.channel_id == channel_id:
                    yield record.data
