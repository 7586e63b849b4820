"""Scenario geometry as data: obstacles, the target's path and the AUVs' start.

A scenario is read from a YAML file (``conf/scenarios/<id>.yaml``) into
:class:`fisher_rl.config.ScenarioConfig` and compiled here into tensors.  The target path
is "turtle" geometry: from a start pose, a list of straight ``line`` segments and circular
``arc`` segments, each continuing from the previous one's end pose, so paths are always
smooth.  The target position at arclength ``s`` is closed-form, hence batched and exact.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch

__all__ = ["CompiledPath", "Scenario", "compile_path", "arc_start_offsets"]


@dataclass
class CompiledPath:
    """Per-segment tables of a line/arc path (all tensors ``[K]`` or ``[K, 2]``)."""

    start: torch.Tensor  # [K, 2] segment start point
    heading: torch.Tensor  # [K] segment start heading (rad)
    curvature: torch.Tensor  # [K] 0 for a line, +1/R anticlockwise, -1/R clockwise
    s0: torch.Tensor  # [K] arclength at the segment start
    length: float  # total path length (m)

    def to(self, device) -> CompiledPath:
        return CompiledPath(
            self.start.to(device),
            self.heading.to(device),
            self.curvature.to(device),
            self.s0.to(device),
            self.length,
        )

    def pose_at(self, s: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Position ``[..., 2]`` and heading ``[...]`` at arclength ``s`` (clamped to the path)."""
        s = s.clamp(0.0, self.length)
        # segment index = number of later segment starts already passed (a compare-and-sum
        # instead of searchsorted, so torch.compile can fuse it; paths have few segments)
        k = (s.unsqueeze(-1) >= self.s0[1:]).sum(-1)
        sigma = s - self.s0[k]
        h0, kap, p0 = self.heading[k], self.curvature[k], self.start[k]
        h = h0 + kap * sigma
        straight = kap.abs() < 1e-12
        safe_kap = torch.where(straight, torch.ones_like(kap), kap)
        dx = torch.where(straight, sigma * torch.cos(h0), (torch.sin(h) - torch.sin(h0)) / safe_kap)
        dy = torch.where(straight, sigma * torch.sin(h0), (torch.cos(h0) - torch.cos(h)) / safe_kap)
        return p0 + torch.stack((dx, dy), dim=-1), h

    def sample(self, n: int = 400) -> torch.Tensor:
        """``[n, 2]`` points along the whole path, for plots."""
        s = torch.linspace(0.0, self.length, n, dtype=self.start.dtype, device=self.start.device)
        return self.pose_at(s)[0]


def compile_path(start, heading_deg: float, segments) -> CompiledPath:
    """Build the segment tables from the YAML segment list.

    ``segments`` items have ``kind`` ``"line"`` (with ``length``) or ``"arc"`` (with
    ``radius`` and signed ``angle_deg``: positive turns anticlockwise).
    """
    x, y = float(start[0]), float(start[1])
    h = math.radians(heading_deg)
    starts, heads, curvs, s0s = [], [], [], []
    s = 0.0
    for i, seg in enumerate(segments):
        kind = seg.kind
        if kind == "line":
            if seg.length is None or not seg.length > 0:
                raise ValueError(f"path segment {i}: a line needs length > 0, got {seg.length}")
            length, kap = float(seg.length), 0.0
        elif kind == "arc":
            if seg.radius is None or not seg.radius > 0:
                raise ValueError(f"path segment {i}: an arc needs radius > 0, got {seg.radius}")
            if seg.angle_deg is None or seg.angle_deg == 0:
                raise ValueError(f"path segment {i}: an arc needs a non-zero angle_deg")
            ang = math.radians(float(seg.angle_deg))
            length, kap = abs(ang) * float(seg.radius), math.copysign(1.0 / float(seg.radius), ang)
        else:
            raise ValueError(f"path segment {i}: unknown kind {kind!r} (expected 'line' or 'arc')")
        starts.append((x, y))
        heads.append(h)
        curvs.append(kap)
        s0s.append(s)
        if kap == 0.0:
            x, y = x + length * math.cos(h), y + length * math.sin(h)
        else:
            h1 = h + kap * length
            x, y = x + (math.sin(h1) - math.sin(h)) / kap, y + (math.cos(h) - math.cos(h1)) / kap
            h = h1
        s += length
    if not starts:
        raise ValueError("scenario target path has no segments")
    f = torch.float32
    return CompiledPath(
        torch.tensor(starts, dtype=f),
        torch.tensor(heads, dtype=f),
        torch.tensor(curvs, dtype=f),
        torch.tensor(s0s, dtype=f),
        s,
    )


def arc_start_offsets(n_agents: int, radius: float, spacing: float) -> torch.Tensor:
    """Default AUV start offsets ``[N, 2]`` in the target's frame.

    AUVs sit on an arc of ``radius`` behind the target with chord ``spacing`` between
    neighbours, symmetric about the target's track.  For N = 2 with radius
    ``|(-20, 8)| = 21.54`` and spacing 16 this is exactly the paper's (-20, +-8) m, and every
    AUV starts at the same distance from the target (inside detection range).
    """
    step = 2.0 * math.asin(min(1.0, spacing / (2.0 * radius)))
    idx = torch.arange(n_agents, dtype=torch.float32) - (n_agents - 1) / 2.0
    ang = math.pi + step * idx  # agent 0 on the +y side, like the paper's first AUV
    return torch.stack((radius * torch.cos(ang), radius * torch.sin(ang)), dim=-1)


@dataclass
class Scenario:
    """A compiled scenario: what the simulator needs, as tensors."""

    name: str
    obstacles: torch.Tensor  # [M, 3] (x, y, radius)
    path: CompiledPath
    target_speed: float
    target_start: torch.Tensor  # [2]
    auv_heading: float  # rad, initial heading of every AUV (world frame)
    offsets: torch.Tensor  # [N, 2] start offsets in the target's start frame
    max_steps: int
    explicit_max_steps: bool = False  # True when the YAML fixed max_steps

    def auv_starts(self) -> torch.Tensor:
        """Nominal AUV start positions ``[N, 2]`` in the world frame."""
        _, h = self.path.pose_at(torch.zeros(()))
        c, s = math.cos(float(h)), math.sin(float(h))
        rot = torch.tensor([[c, -s], [s, c]], dtype=torch.float32)
        return self.target_start + self.offsets @ rot.T

    def to(self, device) -> Scenario:
        out = Scenario(**{**self.__dict__})
        out.obstacles = self.obstacles.to(device)
        out.path = self.path.to(device)
        out.target_start = self.target_start.to(device)
        out.offsets = self.offsets.to(device)
        return out
