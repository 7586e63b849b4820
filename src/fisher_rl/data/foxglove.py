"""Optional Foxglove channel: ``foxglove.SceneUpdate`` messages, JSON-encoded.

Why: a person can drop a dataset file into Foxglove and watch the AUVs, the
target and the obstacles move; the training reader never looks at this channel.
It uses only ``("agents","position")``, ``("agents","heading")``,
``("target","position")`` and ``metadata["scenario"]["obstacles"]`` (or
``metadata["obstacles"]``), each optional, and is subsampled to every k-th
step of each episode so that it stays small next to the data channel.
"""

from __future__ import annotations

import functools
import json
import math
import re
from typing import Any

import torch
from tensordict import TensorDictBase

TOPIC = "/fisher_rl/scene"  # AUVs and target, every k-th step
OBSTACLES_TOPIC = "/fisher_rl/obstacles"  # static discs, one message
SCHEMA_NAME = "foxglove.SceneUpdate"
SCHEMA_ENCODING = "jsonschema"
MESSAGE_ENCODING = "json"
FRAME_ID = "world"
AGENT_POS, AGENT_HEADING, TARGET_POS = (
    ("agents", "position"),
    ("agents", "heading"),
    ("target", "position"),
)

_AUV_COLOR = {"r": 0.1, "g": 0.6, "b": 1.0, "a": 1.0}
_TARGET_COLOR = {"r": 1.0, "g": 0.2, "b": 0.2, "a": 1.0}
_OBSTACLE_COLOR = {"r": 0.5, "g": 0.5, "b": 0.5, "a": 0.6}


# ----------------------------------------------------------------------------- JSON schema
# The published foxglove.SceneUpdate JSON schema (github.com/foxglove/schemas,
# schemas/jsonschema/SceneUpdate.json), rebuilt from its parts. The primitive
# kinds we never fill (cubes, lines, triangles, texts, models) keep their
# property name and title but not their item fields.


def _obj(title: str, description: str, **props: Any) -> dict:
    return {"title": title, "description": description, "type": "object", "properties": props}


def _num(description: str) -> dict:
    return {"type": "number", "description": description}


def _time(description: str) -> dict:
    return {
        "type": "object",
        "title": "time",
        "properties": {
            "sec": {"type": "integer", "minimum": 0},
            "nsec": {"type": "integer", "minimum": 0, "maximum": 999999999},
        },
        "description": description,
    }


def _duration(description: str) -> dict:
    d = _time(description)
    d["title"] = "duration"
    d["properties"]["sec"] = {"type": "integer"}
    return d


def _vector3(description: str) -> dict:
    return _obj(
        "foxglove.Vector3", description, **{a: _num(f"{a} coordinate length") for a in "xyz"}
    )


def _pose(description: str) -> dict:
    return _obj(
        "foxglove.Pose",
        description,
        position=_vector3("Point denoting position in 3D space"),
        orientation=_obj(
            "foxglove.Quaternion",
            "Quaternion denoting orientation in 3D space",
            **{a: _num(f"{a} value") for a in "xyzw"},
        ),
    )


def _color(description: str) -> dict:
    names = {"r": "Red", "g": "Green", "b": "Blue", "a": "Alpha"}
    return _obj(
        "foxglove.Color",
        description,
        **{c: _num(f"{n} value between 0 and 1") for c, n in names.items()},
    )


def _array(items: dict, description: str) -> dict:
    return {"type": "array", "items": items, "description": description}


@functools.lru_cache(maxsize=1)
def schema() -> bytes:
    """The ``foxglove.SceneUpdate`` JSON schema registered for :data:`TOPIC`."""
    arrow = _obj(
        "foxglove.ArrowPrimitive",
        "A primitive representing an arrow",
        pose=_pose(
            "Position of the arrow's tail and orientation of the arrow. Identity orientation means the arrow points in the +x direction."
        ),
        shaft_length=_num("Length of the arrow shaft"),
        shaft_diameter=_num("Diameter of the arrow shaft"),
        head_length=_num("Length of the arrow head"),
        head_diameter=_num("Diameter of the arrow head"),
        color=_color("Color of the arrow"),
    )
    sphere = _obj(
        "foxglove.SpherePrimitive",
        "A primitive representing a sphere or ellipsoid",
        pose=_pose("Position of the center of the sphere and orientation of the sphere"),
        size=_vector3("Size (diameter) of the sphere along each axis"),
        color=_color("Color of the sphere"),
    )
    cylinder = _obj(
        "foxglove.CylinderPrimitive",
        "A primitive representing a cylinder, elliptic cylinder, or truncated cone",
        pose=_pose(
            "Position of the center of the cylinder and orientation of the cylinder. The flat face(s) are perpendicular to the z-axis."
        ),
        size=_vector3("Size of the cylinder's bounding box"),
        bottom_scale=_num(
            "0-1, ratio of the diameter of the cylinder's bottom face (min z) to the bottom of the bounding box"
        ),
        top_scale=_num(
            "0-1, ratio of the diameter of the cylinder's top face (max z) to the top of the bounding box"
        ),
        color=_color("Color of the cylinder"),
    )
    brief = {
        name: _array({"title": f"foxglove.{title}", "type": "object"}, f"{label} primitives")
        for name, title, label in [
            ("cubes", "CubePrimitive", "Cube"),
            ("lines", "LinePrimitive", "Line"),
            ("triangles", "TriangleListPrimitive", "Triangle list"),
            ("texts", "TextPrimitive", "Text"),
            ("models", "ModelPrimitive", "Model"),
        ]
    }
    entity = _obj(
        "foxglove.SceneEntity",
        "A visual element in a 3D scene. An entity may be composed of multiple primitives which all share the same frame of reference.",
        timestamp=_time("Timestamp of the entity"),
        frame_id={"type": "string", "description": "Frame of reference"},
        id={"type": "string", "description": "Identifier for the entity. A entity will replace any prior entity on the same topic with the same `id`."},
        lifetime=_duration("Length of time (relative to `timestamp`) after which the entity should be automatically removed. Zero value indicates the entity should remain visible until it is replaced or deleted."),
        frame_locked={"type": "boolean", "description": "Whether the entity should keep its location in the fixed frame (false) or follow the frame specified in `frame_id` as it moves relative to the fixed frame (true)"},
        metadata=_array(
            _obj("foxglove.KeyValuePair", "A key with its associated value",
                 key={"type": "string", "description": "Key"}, value={"type": "string", "description": "Value"}),
            "Additional user-provided metadata associated with the entity. Keys must be unique.",
        ),
        arrows=_array(arrow, "Arrow primitives"),
        cubes=brief["cubes"],
        spheres=_array(sphere, "Sphere primitives"),
        cylinders=_array(cylinder, "Cylinder primitives"),
        lines=brief["lines"],
        triangles=brief["triangles"],
        texts=brief["texts"],
        models=brief["models"],
    )  # fmt: skip
    deletion = _obj(
        "foxglove.SceneEntityDeletion",
        "Command to remove previously published entities",
        timestamp=_time("Timestamp of the deletion. Only matching entities earlier than this timestamp will be deleted."),
        type={
            "title": "foxglove.SceneEntityDeletionType",
            "description": "Type of deletion action to perform",
            "oneOf": [
                {"title": "MATCHING_ID", "const": 0, "description": "Delete the existing entity on the same topic that has the provided `id`"},
                {"title": "ALL", "const": 1, "description": "Delete all existing entities on the same topic"},
            ],
        },
        id={"type": "string", "description": "Identifier which must match if `type` is `MATCHING_ID`."},
    )  # fmt: skip
    doc = {
        "title": "foxglove.SceneUpdate",
        "description": "An update to the entities displayed in a 3D scene",
        "$comment": "Generated by https://github.com/foxglove/schemas",
        "type": "object",
        "properties": {
            "deletions": _array(deletion, "Scene entities to delete"),
            "entities": _array(entity, "Scene entities to add or replace"),
        },
    }
    return json.dumps(doc).encode()


# ----------------------------------------------------------------------------- messages


def obstacles_from(metadata: dict[str, Any]) -> list[tuple[float, float, float]]:
    """``[[x, y, r], ...]`` from ``metadata["scenario"]["obstacles"]`` or ``metadata["obstacles"]``; [] if absent or malformed."""
    scenario = metadata.get("scenario")
    obs = scenario.get("obstacles") if isinstance(scenario, dict) else None
    obs = metadata.get("obstacles") if obs is None else obs
    try:
        return [(float(o[0]), float(o[1]), float(o[2])) for o in obs or ()]
    except (TypeError, ValueError, IndexError):
        return []


def _stamp(t_ns: int) -> dict[str, int]:
    return {"sec": t_ns // 1_000_000_000, "nsec": t_ns % 1_000_000_000}


_IDENTITY = {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}
_FOREVER = {"sec": 0, "nsec": 0}


def _entity(eid: str, stamp: dict, meta: list, **primitives: list) -> dict:
    """A SceneEntity; primitive kinds left out are empty (Foxglove fills in missing fields)."""
    return {"timestamp": stamp, "frame_id": FRAME_ID, "id": eid, "lifetime": _FOREVER,
            "frame_locked": False, "metadata": meta, **primitives}  # fmt: skip


def _dumps(update: dict) -> bytes:
    return json.dumps(update, separators=(",", ":")).encode()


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
        """Marker size: 2% of the extent of all positions, so markers are visible at any world scale."""
        parts = [p[..., :2].reshape(-1, 2) for p in (self.agents, self.target) if p is not None]
        pts = torch.cat(parts).double() if parts else torch.zeros(0, 2)
        pts = pts[torch.isfinite(pts).all(-1)]
        extent = float((pts.amax(0) - pts.amin(0)).max()) if len(pts) else 1.0
        return float(f"{max(0.02 * extent, 1e-3):.3g}")  # 3 digits: short JSON

    def register(self, writer) -> None:
        schema_id = writer.register_schema(SCHEMA_NAME, SCHEMA_ENCODING, schema())
        self.channel = writer.register_channel(TOPIC, MESSAGE_ENCODING, schema_id)
        if self.obstacles:
            self.obstacle_channel = writer.register_channel(
                OBSTACLES_TOPIC, MESSAGE_ENCODING, schema_id
            )

    def add_episodes(self, writer, starts: list[int], lengths: list[int], ids: list[int]) -> None:
        """Every ``every``-th step of each episode on :data:`TOPIC`; the obstacles once, at the first step."""
        if self.obstacles and starts:
            t_ns = starts[0] * self.step_ns
            discs = [
                {"pose": {"position": {"x": x, "y": y, "z": 0.0}, "orientation": _IDENTITY},
                 "size": {"x": 2 * r, "y": 2 * r, "z": 0.2 * self.scale},
                 "bottom_scale": 1.0, "top_scale": 1.0, "color": _OBSTACLE_COLOR}
                for x, y, r in self.obstacles
            ]  # fmt: skip
            update = {
                "deletions": [],
                "entities": [_entity("obstacles", _stamp(t_ns), [], cylinders=discs)],
            }
            writer.add_message(self.obstacle_channel, t_ns, _dumps(update), t_ns)
        templates = self._templates()
        for start, length, episode in zip(starts, lengths, ids, strict=True):
            self._episode(writer, start, length, episode, *templates)

    def _templates(self) -> tuple[list[str], str]:
        """%-format templates of one AUV entity per agent and of the target entity (JSON is the hot loop)."""
        s = self.scale
        stamp = {"sec": "@sec", "nsec": "@nsec"}
        meta = [{"key": "episode", "value": "$ep"}, {"key": "step", "value": "$step"}]
        position = {"x": "@x", "y": "@y", "z": "@z"}
        arrow = {"pose": {"position": position, "orientation": {"x": 0.0, "y": 0.0, "z": "@qz", "w": "@qw"}},
                 "shaft_length": 1.5 * s, "shaft_diameter": 0.4 * s, "head_length": 0.8 * s,
                 "head_diameter": 0.9 * s, "color": _AUV_COLOR}  # fmt: skip
        sphere = {
            "pose": {"position": position, "orientation": _IDENTITY},
            "size": {"x": s, "y": s, "z": s},
            "color": _TARGET_COLOR,
        }
        n_agents = self.agents.shape[1] if self.agents is not None else 0
        auvs = [
            _template(_entity(f"auv/{a}", stamp, meta, arrows=[arrow])) for a in range(n_agents)
        ]
        return auvs, _template(_entity("target", stamp, meta, spheres=[sphere]))

    def _episode(
        self, writer, start: int, length: int, episode: int, auv_tpls: list[str], target_tpl: str
    ) -> None:
        rows = torch.arange(start, start + length, self.every)
        agents = _xyz(self.agents[rows]) if self.agents is not None else None  # [k, N, 3]
        target = _xyz(self.target[rows]) if self.target is not None else None  # [k, 3]
        quats = None
        if self.heading is not None:
            half = self.heading[rows].double() / 2
            quats = torch.stack([half.sin(), half.cos()], -1).mul(1e6).round().div(1e6).tolist()
        for i, row in enumerate(rows.tolist()):
            t_ns = row * self.step_ns
            slots = {
                "sec": t_ns // 1_000_000_000,
                "nsec": t_ns % 1_000_000_000,
                "ep": episode,
                "step": row - start,
            }
            parts = []
            for a, (x, y, z) in enumerate(agents[i] if agents is not None else ()):
                if math.isfinite(x + y + z):
                    qz, qw = quats[i][a] if quats is not None else (0.0, 1.0)
                    if not math.isfinite(qz + qw):
                        qz, qw = 0.0, 1.0
                    parts.append(
                        auv_tpls[a] % {**slots, "x": x, "y": y, "z": z, "qz": qz, "qw": qw}
                    )
            if target is not None and math.isfinite(sum(target[i])):
                x, y, z = target[i]
                parts.append(target_tpl % {**slots, "x": x, "y": y, "z": z})
            data = ('{"deletions":[],"entities":[' + ",".join(parts) + "]}").encode()
            writer.add_message(self.channel, t_ns, data, t_ns)


def _template(obj: dict) -> str:
    """JSON of ``obj`` where string ``"@name"`` becomes a number slot and ``"$name"`` a string-of-int slot."""
    text = json.dumps(obj, separators=(",", ":")).replace("%", "%%")
    text = re.sub(r'"@(\w+)"', r"%(\1)r", text)
    return re.sub(r'"\$(\w+)"', r'"%(\1)d"', text)


def _xyz(p: torch.Tensor) -> list:
    """Positions [..., 2|3] as lists of 3 Python floats rounded to 4 decimals (short JSON)."""
    p = p.double()
    if p.shape[-1] == 2:
        p = torch.cat([p, torch.zeros_like(p[..., :1])], -1)
    return (p[..., :3] * 1e4).round().div(1e4).tolist()
