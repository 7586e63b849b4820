"""Datasets on disk: a TED TensorDict flat over steps, stored as an MCAP file.

Why MCAP: a chunked, indexed, CRC-checked container with readers in many
languages and a viewer (Foxglove), so a dataset outlives this code. The layout
is documented in ``docs/dataset.md``; this module is its only implementation.

One message per episode (or per piece of a long episode) holds the raw
little-endian bytes of every key, key after key. A JSON schema, registered as
the channel's MCAP Schema, names each key with its dtype, per-step shape and
per-step byte offset, so decoding is one ``memcpy`` per key and message.
"""

from __future__ import annotations

import collections
import contextlib
import datetime
import functools
import json
import math
import os
import struct
import sys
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
from mcap.writer import LIBRARY_IDENTIFIER, CompressionType, Writer
from tensordict import TensorDict, TensorDictBase, is_tensor_collection

from . import foxglove

SCHEMA_VERSION = 1
"""Version of the layout below; readers refuse files with a larger number."""

FORMAT = "fisher_rl.dataset"
DATA_TOPIC = "/fisher_rl/steps"
SCHEMA_NAME = "fisher_rl.TensorBlock"
SCHEMA_ENCODING = "fisher_rl.layout+json"
MESSAGE_ENCODING = "fisher_rl.tensorblock"
META_FORMAT = "fisher_rl"  # written first: format, version, provenance
META_USER = "fisher_rl.metadata"  # the caller's metadata, one JSON value per top-level key
META_INDEX = "fisher_rl.index"  # written last: step/episode counts for preallocation
HEADER = struct.Struct("<5q")
HEADER_FIELDS = ("episode", "global_start", "episode_step", "n_steps", "episode_length")
MAGIC = b"\x89MCAP0\r\n"
FOOTER_BYTES = 1 + 8 + 8 + 8 + 4  # opcode, record length, summary_start, summary_offset_start, crc
_DATA_END = struct.Struct("<BQI")  # opcode, record length (4), data_section_crc
DEFAULT_STEP_NS = 100_000_000  # log-time spacing of steps when metadata has no "dt"
_READ_THREADS = max(1, min(4, os.cpu_count() or 1))

_DTYPES: dict[str, torch.dtype] = {
    str(d).removeprefix("torch."): d
    for d in (
        torch.bool, torch.uint8, torch.int8, torch.int16, torch.int32, torch.int64,
        torch.uint16, torch.uint32, torch.uint64, torch.float16, torch.bfloat16,
        torch.float32, torch.float64, torch.complex64, torch.complex128,
    )
}  # fmt: skip
_DTYPE_NAMES = {d: n for n, d in _DTYPES.items()}
_COMPRESSION = {
    "zstd": CompressionType.ZSTD,
    "lz4": CompressionType.LZ4,
    "none": CompressionType.NONE,
}

# Everything a damaged or foreign file can make the mcap reader (or our parsing) raise.
_READ_ERRORS = (
    McapError, struct.error, zstandard.ZstdError, ValueError, RuntimeError, EOFError,
    OSError, KeyError, IndexError, TypeError, OverflowError, MemoryError,
)  # fmt: skip


class DatasetError(Exception):
    """A dataset file is missing, damaged, foreign, too new, or a dataset is malformed."""


class DatasetExistsError(DatasetError, FileExistsError):
    """Refusing to overwrite an existing file (pass ``overwrite=True``)."""


class DatasetNotFoundError(DatasetError, FileNotFoundError):
    """The dataset path does not exist."""


Key = tuple[str, ...]


def _as_key(key: str | Sequence[str]) -> Key:
    return (key,) if isinstance(key, str) else tuple(key)


def _td_key(key: Key) -> str | Key:
    return key[0] if len(key) == 1 else key


# ----------------------------------------------------------------------------- layout


@dataclass(frozen=True)
class _Field:
    key: Key
    dtype: torch.dtype
    shape: tuple[int, ...]  # per step, i.e. without the leading T
    step_nbytes: int
    step_offset: int  # block offset in a message of n steps = HEADER.size + n * step_offset


@dataclass(frozen=True)
class _Layout:
    """Which keys a file holds and where their bytes sit inside each message."""

    fields: tuple[_Field, ...]
    tensordicts: tuple[tuple[Key, tuple[int, ...]], ...]  # nested TensorDicts: extra batch dims
    step_nbytes: int

    @classmethod
    def of(cls, td: TensorDictBase, path: Path) -> _Layout:
        fields, offset = [], 0
        for key in td.keys(include_nested=True, leaves_only=True):
            value = td.get(key)
            if not isinstance(value, torch.Tensor) or is_tensor_collection(value):
                raise DatasetError(
                    f"{path}: entry {key!r} is a {type(value).__name__}; only tensors can be stored"
                )
            if value.dtype not in _DTYPE_NAMES:
                raise DatasetError(f"{path}: entry {key!r} has unsupported dtype {value.dtype}")
            shape = tuple(value.shape[1:])
            nbytes = value.element_size() * math.prod(shape)
            fields.append(_Field(_as_key(key), value.dtype, shape, nbytes, offset))
            offset += nbytes
        tds = tuple(
            (_as_key(k), tuple(v.batch_size[1:]))
            for k, v in td.items(include_nested=True, leaves_only=False)
            if is_tensor_collection(v)
        )
        return cls(tuple(fields), tds, offset)

    def to_json(self) -> bytes:
        doc = {
            "format": MESSAGE_ENCODING,
            "schema_version": SCHEMA_VERSION,
            "byte_order": "little",
            "header": {
                "struct": HEADER.format,
                "nbytes": HEADER.size,
                "fields": list(HEADER_FIELDS),
            },
            "step_nbytes": self.step_nbytes,
            "fields": [
                {
                    "key": list(f.key),
                    "dtype": _DTYPE_NAMES[f.dtype],
                    "shape": list(f.shape),
                    "step_nbytes": f.step_nbytes,
                    "step_offset": f.step_offset,
                }
                for f in self.fields
            ],
            "tensordicts": [{"key": list(k), "batch_shape": list(b)} for k, b in self.tensordicts],
        }
        return json.dumps(doc, indent=1).encode()

    @classmethod
    def from_json(cls, data: bytes, path: Path) -> _Layout:
        doc = json.loads(data)
        version = int(doc.get("schema_version", 0))
        if version > SCHEMA_VERSION:
            raise DatasetError(_too_new(path, version))
        if doc.get("byte_order") != "little" or doc["header"]["nbytes"] != HEADER.size:
            raise DatasetError(f"{path}: unsupported message layout in schema {SCHEMA_NAME}")
        fields = []
        for f in doc["fields"]:
            dtype = _DTYPES.get(f["dtype"])
            if dtype is None:
                raise DatasetError(f"{path}: unknown dtype {f['dtype']!r} for key {f['key']}")
            shape = tuple(int(s) for s in f["shape"])
            nbytes = torch.empty((), dtype=dtype).element_size() * math.prod(shape)
            if nbytes != f["step_nbytes"]:
                raise DatasetError(
                    f"{path}: schema byte count of key {f['key']} does not match its shape"
                )
            fields.append(_Field(tuple(f["key"]), dtype, shape, nbytes, int(f["step_offset"])))
        tds = tuple((tuple(t["key"]), tuple(t["batch_shape"])) for t in doc.get("tensordicts", ()))
        step = int(doc["step_nbytes"])
        if any(f.step_offset < 0 or f.step_offset + f.step_nbytes > step for f in fields):
            raise DatasetError(f"{path}: schema field offsets exceed the step size")
        return cls(tuple(fields), tds, step)

    def select(self, keys: Iterable[str | Sequence[str]] | None, path: Path) -> _Layout:
        """Keep only ``keys`` (and everything nested under them); offsets are unchanged."""
        if keys is None:
            return self
        wanted = [_as_key(k) for k in keys]
        fields = tuple(f for f in self.fields if any(f.key[: len(w)] == w for w in wanted))
        missing = [w for w in wanted if not any(f.key[: len(w)] == w for f in self.fields)]
        if missing:
            raise DatasetError(f"{path}: no such key(s) {missing}")
        prefixes = {f.key[:i] for f in fields for i in range(1, len(f.key))}
        return _Layout(
            fields, tuple(t for t in self.tensordicts if t[0] in prefixes), self.step_nbytes
        )

    def allocate(self, n: int) -> list[torch.Tensor]:
        return [torch.empty((n, *f.shape), dtype=f.dtype) for f in self.fields]

    def tensordict(self, tensors: list[torch.Tensor], n: int) -> TensorDict:
        td = TensorDict({}, batch_size=[n])
        batch = dict(self.tensordicts)

        def ensure(prefix: Key) -> None:
            for i in range(1, len(prefix) + 1):
                sub = prefix[:i]
                if sub not in td.keys(include_nested=True):
                    td.set(_td_key(sub), TensorDict({}, batch_size=[n, *batch.get(sub, ())]))

        for f, t in zip(self.fields, tensors, strict=True):
            ensure(f.key[:-1])
            td.set(_td_key(f.key), t)
        for key, _ in self.tensordicts:  # nested TensorDicts without leaves
            ensure(key)
        return td


def _too_new(path: Path, version: int) -> str:
    return f"{path}: dataset schema version {version} is newer than this fisher_rl supports ({SCHEMA_VERSION}); upgrade fisher_rl"


# ----------------------------------------------------------------------------- messages


def _byte_view(t: torch.Tensor) -> np.ndarray:
    """The raw bytes of ``t`` (C order, host byte order) as a flat uint8 array, no copy if contiguous."""
    return t.detach().cpu().contiguous().reshape(-1).view(torch.uint8).numpy()


def _encode(layout: _Layout, tensors: list[torch.Tensor], head: tuple[int, ...]) -> bytearray:
    _, g0, _, n, _ = head
    buf = bytearray(HEADER.size + n * layout.step_nbytes)
    HEADER.pack_into(buf, 0, *head)
    out = np.frombuffer(buf, dtype=np.uint8)
    for f, t in zip(layout.fields, tensors, strict=True):
        if f.step_nbytes:
            start = HEADER.size + n * f.step_offset
            out[start : start + n * f.step_nbytes] = _byte_view(t[g0 : g0 + n])
    del out
    return buf


def _header(
    data, layout: _Layout, path: Path, off: int = 0, size: int | None = None
) -> tuple[int, int, int, int, int]:
    """The 5 header fields of the message at ``data[off:off+size]``, checked against its size."""
    size = len(data) - off if size is None else size
    if size < HEADER.size:
        raise DatasetError(f"{path}: data message shorter than its header")
    ep, g0, s0, n, length = HEADER.unpack_from(data, off)
    if n <= 0 or s0 < 0 or s0 + n > length or size != HEADER.size + n * layout.step_nbytes:
        raise DatasetError(
            f"{path}: malformed data message (episode {ep}, steps {s0}..{s0 + n} of {length})"
        )
    return ep, g0, s0, n, length


def _decode_plan(layout: _Layout, tensors: list[torch.Tensor]) -> list[tuple[int, int, np.ndarray]]:
    """(step_nbytes, step_offset, flat uint8 view of the output) per non-empty field."""
    return [
        (f.step_nbytes, f.step_offset, t.reshape(-1).view(torch.uint8).numpy())
        for f, t in zip(layout.fields, tensors, strict=True)
        if f.step_nbytes
    ]


def _decode_into(
    src: np.ndarray, plan: list[tuple[int, int, np.ndarray]], row: int, n: int, off: int = 0
) -> None:
    """Copy each key's block of the message at ``src[off:]`` (uint8) into rows ``row:row+n``: one memcpy per key."""
    base = off + HEADER.size
    for step_nbytes, step_offset, out in plan:
        a = base + n * step_offset
        out[row * step_nbytes : (row + n) * step_nbytes] = src[a : a + n * step_nbytes]


class _Sequencer:
    """Checks that message headers tile the steps in order, episode by episode."""

    def __init__(self, path: Path):
        self.path = path
        self.next_step = 0
        self.current: list[int] | None = None  # [episode id, length, steps seen]
        self.seen: list[tuple[int, int]] = []  # (episode id, length) in file order

    def feed(self, ep: int, g0: int, s0: int, n: int, length: int) -> bool:
        """Account for one message; True when it completes its episode."""
        cur = self.current
        if g0 != self.next_step:
            raise DatasetError(
                f"{self.path}: data message for step {g0} where step {self.next_step} was expected"
            )
        if s0 == 0:
            if cur is not None and cur[2] != cur[1]:
                raise DatasetError(f"{self.path}: episode {cur[0]} is incomplete")
            cur = self.current = [ep, length, 0]
            self.seen.append((ep, length))
        elif cur is None or (cur[0], cur[1], cur[2]) != (ep, length, s0):
            raise DatasetError(
                f"{self.path}: data message for episode {ep} step {s0} is out of sequence"
            )
        cur[2] += n
        self.next_step += n
        return cur[2] == length


# ----------------------------------------------------------------------------- writing


@functools.lru_cache(maxsize=1)
def _provenance() -> tuple[str, str]:
    """(fisher_rl version, git commit) without spawning processes; 'unknown' when not found."""
    try:
        import fisher_rl

        version = str(getattr(fisher_rl, "__version__", "unknown"))
        here = Path(next(iter(fisher_rl.__path__))).resolve()
    except Exception:
        return "unknown", "unknown"
    for root in (here, *here.parents):
        git = root / ".git"
        if git.is_dir():
            try:
                head = (git / "HEAD").read_text().strip()
                if not head.startswith("ref: "):
                    return version, head
                ref = head[5:]
                if (git / ref).is_file():
                    return version, (git / ref).read_text().strip()
                for line in (git / "packed-refs").read_text().splitlines():
                    if line.endswith(" " + ref):
                        return version, line.split()[0]
            except OSError:
                pass
            break
    return version, "unknown"


def _episode_runs(td: TensorDictBase, path: Path) -> tuple[list[int], list[int], list[int]]:
    """(start, length, id) of each contiguous run of equal ``"episode"`` values; ids must not repeat."""
    if "episode" not in td.keys():
        raise DatasetError(
            f"{path}: dataset has no 'episode' key (required: int64 episode id per step)"
        )
    ep = td.get("episode")
    T = td.batch_size[0]
    if (
        ep.dtype.is_floating_point
        or ep.dtype.is_complex
        or ep.dtype == torch.bool
        or ep.numel() != T
    ):
        raise DatasetError(
            f"{path}: 'episode' must be an integer tensor of shape [T] or [T, 1], got {ep.dtype} {list(ep.shape)}"
        )
    ep = ep.reshape(T).cpu()
    if T == 0:
        return [], [], []
    change = torch.nonzero(ep[1:] != ep[:-1]).flatten() + 1
    starts = torch.cat([torch.zeros(1, dtype=torch.long), change])
    lengths = torch.diff(torch.cat([starts, torch.tensor([T])]))
    ids = ep[starts]
    uniq, counts = torch.unique(ids, return_counts=True)
    if (counts > 1).any():
        bad = int(uniq[counts > 1][0])
        raise DatasetError(
            f"{path}: episode id {bad} appears in more than one contiguous run; episodes must be contiguous"
        )
    return starts.tolist(), lengths.tolist(), ids.tolist()


def _dumps(value: Any, path: Path, what: str) -> str:
    try:
        return json.dumps(value, allow_nan=False, sort_keys=False)
    except (TypeError, ValueError) as exc:
        raise DatasetError(f"{path}: metadata {what!r} is not JSON-serialisable ({exc})") from None


def write_dataset(
    path: str | os.PathLike,
    td: TensorDictBase,
    metadata: dict[str, Any] | None = None,
    *,
    compression: str = "zstd",
    chunk_size: int = 2 << 20,
    max_message_bytes: int = 2 << 20,
    foxglove_every: int = 10,
    overwrite: bool = False,
) -> Path:
    """Write ``td`` (batch_size ``[T]``, with an ``"episode"`` key) to ``path`` atomically.

    ``metadata`` (JSON-serialisable, string keys) is stored in MCAP metadata.
    ``chunk_size`` is the MCAP chunk size in bytes (the unit of compression and
    of read memory), ``max_message_bytes`` splits long episodes into pieces,
    ``foxglove_every`` is the step stride of the Foxglove scene channel
    (0 disables it). Returns the final path.
    """
    path = Path(path)
    if compression not in _COMPRESSION:
        raise DatasetError(
            f"{path}: compression must be one of {sorted(_COMPRESSION)}, got {compression!r}"
        )
    if not isinstance(td, TensorDictBase) or td.batch_dims != 1:
        raise DatasetError(
            f"{path}: expected a TensorDict with batch_size [T], got {getattr(td, 'batch_size', type(td))}"
        )
    if sys.byteorder != "little":
        raise DatasetError(f"{path}: writing on a big-endian host is not supported")
    metadata = dict(metadata or {})
    if not all(isinstance(k, str) for k in metadata):
        raise DatasetError(f"{path}: metadata keys must be strings")
    user = {k: _dumps(v, path, k) for k, v in metadata.items()}
    starts, lengths, ids = _episode_runs(td, path)
    layout = _Layout.of(td, path)
    tensors = [td.get(_td_key(f.key)) for f in layout.fields]
    if path.exists() and not overwrite:
        raise DatasetExistsError(f"{path}: file exists; pass overwrite=True to replace it")
    if not path.parent.is_dir():
        raise DatasetError(f"{path}: directory {path.parent} does not exist")

    dt = metadata.get("dt")
    step_ns = (
        max(1, round(dt * 1e9))
        if isinstance(dt, (int, float)) and 0 < dt < 1e6
        else DEFAULT_STEP_NS
    )
    scene = foxglove.SceneWriter.maybe(td, metadata, foxglove_every, step_ns)
    version, git_hash = _provenance()
    steps_per_msg = max(1, max_message_bytes // max(layout.step_nbytes, 1))

    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    try:
        with open(tmp, "wb") as f:
            w = Writer(
                f,
                chunk_size=chunk_size,
                compression=_COMPRESSION[compression],
                enable_data_crcs=True,
            )
            w.start(profile="", library=f"fisher_rl/{version}; {LIBRARY_IDENTIFIER}")
            w.add_metadata(META_FORMAT, {
                "format": FORMAT,
                "schema_version": str(SCHEMA_VERSION),
                "code_version": version,
                "git_hash": git_hash,
                "created_utc": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
                "torch_version": torch.__version__,
                "byte_order": "little",
                "data_topic": DATA_TOPIC,
                "scene_topic": foxglove.TOPIC if scene else "",
                "foxglove_every": str(foxglove_every if scene else 0),
                "step_time_ns": str(step_ns),
            })  # fmt: skip
            w.add_metadata(META_USER, user)
            schema_id = w.register_schema(SCHEMA_NAME, SCHEMA_ENCODING, layout.to_json())
            channel = w.register_channel(
                DATA_TOPIC, MESSAGE_ENCODING, schema_id, {"schema_version": str(SCHEMA_VERSION)}
            )
            if scene:
                scene.register(w)
            n_messages = 0
            for start, length, ep in zip(starts, lengths, ids, strict=True):
                for s0 in range(0, length, steps_per_msg):
                    n = min(steps_per_msg, length - s0)
                    g0 = start + s0
                    data = _encode(layout, tensors, (ep, g0, s0, n, length))
                    w.add_message(channel, g0 * step_ns, data, g0 * step_ns, sequence=n_messages)
                    n_messages += 1
            # Writer.flush (mcap >= 1.3) closes the current chunk: scene messages get chunks of
            # their own, which read_dataset never decompresses, and the index record comes last.
            flush = getattr(w, "flush", lambda: None)
            if scene:
                flush()
                scene.add_episodes(w, starts, lengths, ids)
            flush()
            w.add_metadata(META_INDEX, {
                "n_steps": str(td.batch_size[0]),
                "n_episodes": str(len(ids)),
                "n_messages": str(n_messages),
                "episode_ids": json.dumps(ids),
                "episode_lengths": json.dumps(lengths),
            })  # fmt: skip
            w.finish()
            f.flush()
            os.fsync(f.fileno())
        _publish(tmp, path, overwrite)
    except BaseException:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise
    return path


def _publish(tmp: Path, path: Path, overwrite: bool) -> None:
    """Move the finished temp file into place: never half a file, never a silent overwrite."""
    if overwrite:
        os.replace(tmp, path)
    else:
        try:
            os.link(tmp, path)  # atomic and fails if path appeared meanwhile
        except FileExistsError:
            raise DatasetExistsError(
                f"{path}: file exists; pass overwrite=True to replace it"
            ) from None
        except OSError:  # filesystem without hard links
            if path.exists():
                raise DatasetExistsError(
                    f"{path}: file exists; pass overwrite=True to replace it"
                ) from None
            os.replace(tmp, path)
        else:
            tmp.unlink()
    with contextlib.suppress(OSError):
        fd = os.open(path.parent, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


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
    """(offset, size) of the payload of each Message record on ``channel_id`` in a chunk's records."""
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
    """Yield one episode at a time (batch_size ``[L]``), holding one chunk and one episode in memory.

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
    """Assemble episodes from data messages; ``source.layout`` is known once the first one arrives."""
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
    """Sequential record reader for damaged files: yields data messages until the first bad record."""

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
