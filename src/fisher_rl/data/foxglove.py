"""Optional Foxglove channel: ``foxglove.SceneUpdate`` messages, protobuf-encoded with the
upstream Foxglove schema (``foxglove-schemas-protobuf``).

Why: a person can drop a dataset file into Foxglove and watch the AUVs, the target and the
obstacles move; the training reader never looks at this channel. The messages are the upstream
protobuf types and the channel's schema is their own ``FileDescriptorSet``, so any Foxglove
reader (the app, the SDKs, ``mcap`` protobuf decoders) decodes them exactly. It uses only
``("agents","position")``, ``("agents","heading")``, ``("target","position")`` and
``metadata["scenario"]["obstacles"]`` (or ``metadata["obstacles"]``), each optional, and is
subsampled to every k-th step of each episode so that it stays small next to the data channel.
"""

from __future__ import annotations

import functools
import math
from typing import Any

import torch
from foxglove_schemas_protobuf.ArrowPrimitive_pb2 import ArrowPrimitive
from foxglove_schemas_protobuf.Color_pb2 import Color
from foxglove_schemas_protobuf.CylinderPrimitive_pb2 import CylinderPrimitive
from foxglove_schemas_protobuf.KeyValuePair_pb2 import KeyValuePair
from foxglove_schemas_protobuf.Pose_pb2 import Pose
from foxglove_schemas_protobuf.Quaternion_pb2 import Quaternion
from foxglove_schemas_protobuf.SceneEntity_pb2 import SceneEntity
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
from foxglove_schemas_protobuf.SpherePrimitive_pb2 import SpherePrimitive
from foxglove_schemas_protobuf.Vector3_pb2 import Vector3
from google.protobuf.descriptor_pb2 import FileDescriptorSet
from tensordict import TensorDictBase

TOPIC = "/fisher_rl/scene"  # AUVs and target, every k-th step
OBSTACLES_TOPIC = "/fisher_rl/obstacles"  # static discs, one message
SCHEMA_NAME = SceneUpdate.DESCRIPTOR.full_name  # "foxglove.SceneUpdate"
SCHEMA_ENCODING = "protobuf"
MESSAGE_ENCODING = "protobuf"
FRAME_ID = "world"
AGENT_POS, AGENT_HEADING, TARGET_POS = (
    ("agents", "position"),
    ("agents", "heading"),
    ("target", "position"),
)

_AUV_COLOR = Color(r=0.1, g=0.6, b=1.0, a=1.0)
_TARGET_COLOR = Color(r=1.0, g=0.2, b=0.2, a=1.0)
_OBSTACLE_COLOR = Color(r=0.5, g=0.5, b=0.5, a=0.6)


@functools.lru_cache(maxsize=1)
def schema() -> bytes:
    """The channel's schema: the ``FileDescriptorSet`` of ``foxglove/SceneUpdate.proto`` and every
    file it imports (Google's well-known types included), each file after its imports."""
    fds = FileDescriptorSet()
    done: set[str] = set()

    def add(file) -> None:
        if file.name in done:
            return
        for dep in file.dependencies:
            add(dep)
        done.add(file.name)
        file.CopyToProto(fds.file.add())

    add(SceneUpdate.DESCRIPTOR.file)
    return fds.SerializeToString()


# ----------------------------------------------------------------------------- messages


def obstacles_from(metadata: dict[str, Any]) -> list[tuple[float, float, float]]:
    """``[[x, y, r], ...]`` from ``metadata["scenario"]["obstacles"]`` or ``metadata["obstacles"]``;
    [] if absent or malformed."""
    scenario = metadata.get("scenario")
    obs = scenario.get("obstacles") if isinstance(scenario, dict) else None
    obs = metadata.get("obstacles") if obs is None else obs
    try:
        return [(float(o[0]), float(o[1]), float(o[2])) for o in obs or ()]
    except (TypeError, ValueError, IndexError):
        return []


def _entity(eid: str, t_ns: int, meta: dict[str, str] | None = None) -> SceneEntity:
    """A SceneEntity in the world frame, stamped ``t_ns``, shown until replaced (lifetime 0)."""
    e = SceneEntity(frame_id=FRAME_ID, id=eid, frame_locked=False)
    e.timestamp.FromNanoseconds(t_ns)
    for k, v in (meta or {}).items():
        e.metadata.append(KeyValuePair(key=k, value=v))
    return e


class SceneWriter:
    """Writes the scene channels of one dataset file: :data:`TOPIC` and :data:`OBSTACLES_TOPIC`."""

    def __init__(self, td: TensorDictBase, metadata: dict[str, Any], every: int, step_ns: int):
        keys = set(td.keys(include_nested=True, leaves_only=True))
        self.agents = td.get(AGENT_POS).flatten(2) if AGENT_POS in keys else None  # [T, N, 2|3]
        self.heading = (
            td.get(AGENT_HEADING).flatten(2)[..., 0]
            if AGENT_HEADING in keys and self.agents is not None
            else None
        )
        self.target = td.get(TARGET_POS).flatten(1) if TARGET_POS in keys else None  # [T, 2|3]
        self.obstacles = obstacles_from(metadata)
        self.every, self.step_ns = every, step_ns
        self.scale = self._scale()
        self.channel = self.obstacle_channel = 0

    @classmethod
    def maybe(
        cls, td: TensorDictBase, metadata: dict[str, Any], every: int, step_ns: int
    ) -> SceneWriter | None:
        """A writer if ``every > 0`` and ``td`` has positions to show, else None."""
        keys = set(td.keys(include_nested=True, leaves_only=True))
        if every <= 0 or not ({AGENT_POS, TARGET_POS} & keys):
            return None
        return cls(td, metadata, every, step_ns)

    def _scale(self) -> float:
        """Marker size: 2% of the extent of all positions, so markers are
        visible at any world scale."""
        parts = [p[..., :2].reshape(-1, 2) for p in (self.agents, self.target) if p is not None]
        pts = torch.cat(parts).double() if parts else torch.zeros(0, 2)
        pts = pts[torch.isfinite(pts).all(-1)]
        extent = float((pts.amax(0) - pts.amin(0)).max()) if len(pts) else 1.0
        return float(f"{max(0.02 * extent, 1e-3):.3g}")  # 3 digits: round marker sizes

    def register(self, writer) -> None:
        schema_id = writer.register_schema(SCHEMA_NAME, SCHEMA_ENCODING, schema())
        self.channel = writer.register_channel(TOPIC, MESSAGE_ENCODING, schema_id)
        if self.obstacles:
            self.obstacle_channel = writer.register_channel(
                OBSTACLES_TOPIC, MESSAGE_ENCODING, schema_id
            )

    def add_episodes(self, writer, starts: list[int], lengths: list[int], ids: list[int]) -> None:
        """Every ``every``-th step of each episode on :data:`TOPIC`; the obstacles
        once, at the first step."""
        if self.obstacles and starts:
            t_ns = starts[0] * self.step_ns
            entity = _entity("obstacles", t_ns)
            for x, y, r in self.obstacles:
                entity.cylinders.append(
                    CylinderPrimitive(
                        pose=Pose(position=Vector3(x=x, y=y, z=0.0), orientation=Quaternion(w=1.0)),
                        size=Vector3(x=2 * r, y=2 * r, z=0.2 * self.scale),
                        bottom_scale=1.0,
                        top_scale=1.0,
                        color=_OBSTACLE_COLOR,
                    )
                )
            update = SceneUpdate(entities=[entity])
            writer.add_message(self.obstacle_channel, t_ns, update.SerializeToString(), t_ns)
        for start, length, episode in zip(starts, lengths, ids, strict=True):
            self._episode(writer, start, length, episode)

    def _templates(self, n_agents: int) -> tuple[list[SceneEntity], SceneEntity]:
        """One AUV entity per agent and the target entity, all but pose, stamp and metadata values
        filled in: each step copies them, which is cheaper than building every field anew."""
        s = self.scale
        meta = {"episode": "", "step": ""}
        auvs = []
        for a in range(n_agents):
            e = _entity(f"auv/{a}", 0, meta)
            e.arrows.append(
                ArrowPrimitive(
                    shaft_length=1.5 * s,
                    shaft_diameter=0.4 * s,
                    head_length=0.8 * s,
                    head_diameter=0.9 * s,
                    color=_AUV_COLOR,
                )
            )
            auvs.append(e)
        target = _entity("target", 0, meta)
        target.spheres.append(
            SpherePrimitive(
                pose=Pose(orientation=Quaternion(w=1.0)),
                size=Vector3(x=s, y=s, z=s),
                color=_TARGET_COLOR,
            )
        )
        return auvs, target

    def _episode(self, writer, start: int, length: int, episode: int) -> None:
        rows = torch.arange(start, start + length, self.every)
        agents = _xyz(self.agents[rows]) if self.agents is not None else None  # [k, N, 3]
        target = _xyz(self.target[rows]) if self.target is not None else None  # [k, 3]
        quats = None
        if self.heading is not None:
            half = self.heading[rows].double() / 2
            quats = torch.stack([half.sin(), half.cos()], -1).tolist()
        auv_tpls, target_tpl = self._templates(len(agents[0]) if agents else 0)
        for i, row in enumerate(rows.tolist()):
            t_ns = row * self.step_ns
            update = SceneUpdate()
            for a, (x, y, z) in enumerate(agents[i] if agents is not None else ()):
                if not math.isfinite(x + y + z):
                    continue  # no position to show this step
                qz, qw = quats[i][a] if quats is not None else (0.0, 1.0)
                if not math.isfinite(qz + qw):
                    qz, qw = 0.0, 1.0
                pose = self._add(update, auv_tpls[a], t_ns, episode, row - start).arrows[0].pose
                pose.position.x, pose.position.y, pose.position.z = x, y, z
                pose.orientation.z, pose.orientation.w = qz, qw
            if target is not None and math.isfinite(sum(target[i])):
                sphere = self._add(update, target_tpl, t_ns, episode, row - start).spheres[0]
                sphere.pose.position.x, sphere.pose.position.y, sphere.pose.position.z = target[i]
            writer.add_message(self.channel, t_ns, update.SerializeToString(), t_ns)

    @staticmethod
    def _add(
        update: SceneUpdate, template: SceneEntity, t_ns: int, episode: int, step: int
    ) -> SceneEntity:
        """A copy of ``template`` appended to ``update``, stamped and labelled with its episode
        and step."""
        entity = update.entities.add()
        entity.CopyFrom(template)
        entity.timestamp.FromNanoseconds(t_ns)
        entity.metadata[0].value, entity.metadata[1].value = str(episode), str(step)
        return entity


def _xyz(p: torch.Tensor) -> list:
    """Positions [..., 2|3] as lists of 3 Python floats (z = 0 for planar positions)."""
    p = p.double()
    if p.shape[-1] == 2:
        p = torch.cat([p, torch.zeros_like(p[..., :1])], -1)
    return p[..., :3].tolist()
