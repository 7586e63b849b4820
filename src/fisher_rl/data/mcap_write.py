"""Writing a dataset: a TED TensorDict -> one MCAP file (temporary name, renamed when complete).

The layout is ``mcap_layout``'s; ``docs/dataset.md`` documents it.
"""

from __future__ import annotations

import contextlib
import datetime
import json
import os
import sys
from pathlib import Path
from typing import Any

import torch
from mcap.writer import LIBRARY_IDENTIFIER, CompressionType, Writer
from tensordict import TensorDictBase

from ..utils.provenance import code_commit, code_version
from . import foxglove
from .mcap_layout import (
    DATA_TOPIC,
    DEFAULT_STEP_NS,
    FORMAT,
    MESSAGE_ENCODING,
    META_FORMAT,
    META_INDEX,
    META_USER,
    SCHEMA_ENCODING,
    SCHEMA_NAME,
    SCHEMA_VERSION,
    DatasetError,
    DatasetExistsError,
    _encode,
    _Layout,
    _td_key,
)

_COMPRESSION = {
    "zstd": CompressionType.ZSTD,
    "lz4": CompressionType.LZ4,
    "none": CompressionType.NONE,
}


# ----------------------------------------------------------------------------- writing


def _provenance() -> tuple[str, str]:
    """(fisher_rl version, git commit); 'unknown' when not found."""
    return code_version(), code_commit()


def _episode_runs(td: TensorDictBase, path: Path) -> tuple[list[int], list[int], list[int]]:
    """(start, length, id) of each contiguous run of equal ``"episode"``
    values; ids must not repeat."""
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
            f"{path}: 'episode' must be an integer tensor of shape [T] or [T, 1], got "
            f"{ep.dtype} {list(ep.shape)}"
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
            f"{path}: episode id {bad} appears in more than one contiguous run; "
            "episodes must be contiguous"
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
            f"{path}: expected a TensorDict with batch_size [T], got "
            f"{getattr(td, 'batch_size', type(td))}"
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
            now = datetime.datetime.now(datetime.timezone.utc)
            w.add_metadata(META_FORMAT, {
                "format": FORMAT,
                "schema_version": str(SCHEMA_VERSION),
                "code_version": version,
                "git_hash": git_hash,
                "created_utc": now.isoformat(timespec="seconds"),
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
