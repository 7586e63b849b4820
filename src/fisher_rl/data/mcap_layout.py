"""The dataset format: a TED TensorDict flat over steps, stored as an MCAP file.

Why MCAP: a chunked, indexed, CRC-checked container with readers in many
languages and a viewer (Foxglove), so a dataset outlives this code. The layout
is documented in ``docs/dataset.md``; this module holds its constants, the
per-file key layout and the message encoding, ``mcap_write`` and ``mcap_read``
the two directions.

One message per episode (or per piece of a long episode) holds the raw
little-endian bytes of every key, key after key. A JSON schema, registered as
the channel's MCAP Schema, names each key with its dtype, per-step shape and
per-step byte offset, so decoding is one ``memcpy`` per key and message.
"""

from __future__ import annotations

import json
import math
import struct
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase, is_tensor_collection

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

_DTYPES: dict[str, torch.dtype] = {
    str(d).removeprefix("torch."): d
    for d in (
        torch.bool, torch.uint8, torch.int8, torch.int16, torch.int32, torch.int64,
        torch.uint16, torch.uint32, torch.uint64, torch.float16, torch.bfloat16,
        torch.float32, torch.float64, torch.complex64, torch.complex128,
    )
}  # fmt: skip
_DTYPE_NAMES = {d: n for n, d in _DTYPES.items()}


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
    return (
        f"{path}: dataset schema version {version} is newer than this fisher_rl supports "
        f"({SCHEMA_VERSION}); upgrade fisher_rl"
    )


# ----------------------------------------------------------------------------- messages


def _byte_view(t: torch.Tensor) -> np.ndarray:
    """The raw bytes of ``t`` (C order, host byte order) as a flat uint8 array,
    no copy if contiguous."""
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
    """Copy each key's block of the message at ``src[off:]`` (uint8) into rows
    ``row:row+n``: one memcpy per key."""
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
