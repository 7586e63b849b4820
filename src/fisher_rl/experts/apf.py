"""Artificial potential field (Khatib 1986) for tracking a moving target in formation.

Each AUV is attracted to its *tracking slot*, a point ``slot_distance`` (d_min^t = 12 m)
from the target, the slots spread behind the target with ``spacing`` (d_min^l = 16 m)
between neighbours; it is repelled from obstacles whose edge is closer than
``obstacle_influence`` and from AUVs closer than ``spacing``.  The field gives a desired
world velocity; everything is batched over ``[B, N]``.  Near obstacles the team closes up
into a column on the target's track (see :class:`APFConfig` for the clearances).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch

from ..sim.dynamics import wrap_angle

__all__ = [
    "APFConfig",
    "slot_angles",
    "tracking_slots",
    "apf_velocity",
    "velocity_to_command",
    "clear_of_obstacles",
]


COLUMN_ORDERS = ("along_track", "centre_out", "index")


@dataclass
class APFConfig:
    """Gains and distances of the field (metres, seconds; obstacle distances to the disc's edge).

    Near obstacles the team flies in column on the target's remembered track: fully so
    once any slot or AUV is within ``column_clearance - column_blend`` (12 m) of an edge,
    abreast again beyond ``column_clearance`` (16 m).  Slots are then pushed out to
    ``slot_clearance`` (13 m) from every edge; where two obstacles are closer than that
    (scenarios 3 and 4: a 20 m gap) the two pushes meet on the gap's centre line, so the
    slots run down the middle.  :class:`ParticlePlanner` finally keeps its particles (the
    AUVs' goal points) ``particle_clearance`` (10 m) from every edge where that is possible,
    and on the centre line of a gap too narrow for it.
    """

    slot_distance: float = 12.0  # d_min^t
    spacing: float = 16.0  # d_min^l
    k_attract: float = 0.8  # 1/s, gain on the slot error
    obstacle_influence: float = 12.0  # edge distance (m) below which obstacles repel
    slot_clearance: float = 13.0  # slots closer than this to an obstacle edge are pushed out
    column_clearance: float = 16.0  # an abreast slot this close to an obstacle edge -> column
    column_blend: float = 4.0  # metres over which the formation blends from abreast to column
    particle_clearance: float = 10.0  # planner particles are projected out of this band
    k_obstacle: float = 3.0  # m/s of push at the obstacle edge
    k_agent: float = 1.0  # m/s of push between AUVs, linear below `spacing`
    agent_close: float = 8.0  # below this AUV distance a steep 1/d repulsion adds in
    k_agent_close: float = 8.0  # m of that repulsion (push = k (1/d - 1/close))
    v_max: float = 2.4
    k_heading: float = 2.0  # 1/s, heading-error gain when turning a velocity into [v, omega]
    omega_max: float = 1.0
    #: the order of the column: "along_track" (version 4: the AUV whose abreast slot is furthest
    #: ahead first, mirrored slots by index, so no AUV has to fall back past another one on its
    #: own side; AUVs from the front, N = 3: 0, 2, 1; N = 4: 0, 3, 1, 2), "centre_out" (version 3:
    #: the middle slots' AUVs first, then alternately outwards; N = 4's flank AUVs fall back past
    #: the middle ones) or "index" (version 2: AUV 0 first; N = 3's third AUV crosses behind the
    #: second in scenario 4). N = 2 gets the same column from all three
    column_order: str = "along_track"
    #: AUVs from column place ``merge_from_place`` on (0: right behind the target) close in
    #: sideways only once they are less than ``merge_distance`` metres ahead of their column
    #: point (0 m: off; version 4). An AUV falls back no faster than the target swims, so two that
    #: close in from opposite sides at once meet before either has fallen back (N = 4's two
    #: rearmost AUVs). Places 0 and 1 close in at once, as in versions <= 3, which leaves N = 2's
    #: demonstrations unchanged; holding place 1 too would keep N = 4's AUVs further apart, but
    #: change N = 2's
    merge_distance: float = 16.0
    merge_from_place: int = 2

    def __post_init__(self):
        if self.column_order not in COLUMN_ORDERS:
            raise ValueError(
                f"column_order must be one of {', '.join(map(repr, COLUMN_ORDERS))}, "
                f"got {self.column_order!r}"
            )
        if self.merge_distance < 0.0:
            raise ValueError(f"merge_distance must be >= 0 m (0: off), got {self.merge_distance}")
        if self.merge_from_place < 0:
            raise ValueError(f"merge_from_place must be >= 0, got {self.merge_from_place}")


def slot_angles(n_agents: int, cfg: APFConfig, device=None) -> torch.Tensor:
    """``[N]`` slot bearings relative to the target's heading (pi = straight behind)."""
    step = 2.0 * math.asin(min(1.0, cfg.spacing / (2.0 * cfg.slot_distance)))
    idx = torch.arange(n_agents, dtype=torch.float32, device=device) - (n_agents - 1) / 2.0
    return math.pi + step * idx  # agent 0 on the +y side, like the start offsets


def _edge_distance(points: torch.Tensor, obstacles: torch.Tensor) -> torch.Tensor:
    """``[..., P]`` distance of ``points`` ``[..., P, 2]`` to the nearest obstacle edge."""
    rel = points.unsqueeze(-2) - obstacles[:, :2]
    return (torch.hypot(rel[..., 0], rel[..., 1]) - obstacles[:, 2]).amin(-1)


def clear_of_obstacles(
    points: torch.Tensor,
    obstacles: torch.Tensor,
    clearance: float,
    max_step: float = math.inf,
    iters: int = 3,
) -> torch.Tensor:
    """``points`` ``[..., P, 2]`` moved radially out of the ``clearance`` band of every
    obstacle edge, each point by at most ``max_step`` metres.

    A few rounds of simultaneous radial pushes: away from one obstacle this is the exact
    projection; in a gap narrower than ``2 * clearance`` the pushes of the two sides balance
    on the centre line, the points of largest clearance.
    """
    if not obstacles.numel():
        return points
    out = points
    for _ in range(iters):
        rel = out.unsqueeze(-2) - obstacles[:, :2]  # [..., P, M, 2]
        dist = torch.linalg.vector_norm(rel, dim=-1, keepdim=True).clamp_min(1e-6)
        short = (obstacles[:, 2:3].T.unsqueeze(-1) + clearance - dist).clamp_min(0.0)
        out = out + (short * rel / dist).sum(-2)
    step = out - points
    norm = torch.linalg.vector_norm(step, dim=-1, keepdim=True)
    return points + step * (max_step / norm.clamp_min(1e-12)).clamp(max=1.0)


def tracking_slots(
    target_pos,
    target_vel,
    n_agents: int,
    cfg: APFConfig,
    obstacles=None,
    column=None,
    agent_pos=None,
) -> torch.Tensor:
    """``[B, N, 2]`` slot positions around the target (``[B, 2]`` position and velocity).

    In open water the slots stand abreast behind the target (``slot_distance`` away,
    ``spacing`` apart).  When an abreast slot comes within ``column_clearance`` of an
    obstacle edge, the whole team blends into a column on the target's track (agent k at
    ``slot_distance + k * spacing`` behind it), which passes wherever the target passes.
    ``column`` ``[B, N, 2]`` gives those track points (from the target's history, see
    :class:`ParticlePlanner`); without it the track is extrapolated straight back.  With
    ``agent_pos`` the team also stays in column while any AUV is still near an obstacle.
    Finally a slot closer than ``slot_clearance`` to an obstacle edge is moved radially out.
    """
    h = torch.atan2(target_vel[..., 1], target_vel[..., 0]).unsqueeze(-1)
    ang = h + slot_angles(n_agents, cfg, target_pos.device)
    slots = target_pos.unsqueeze(-2) + cfg.slot_distance * torch.stack(
        (torch.cos(ang), torch.sin(ang)), -1
    )
    if obstacles is not None and obstacles.numel():
        if column is None:
            back = -torch.cat((torch.cos(h), torch.sin(h)), -1).unsqueeze(-2)  # [B, 1, 2]
            column = (
                target_pos.unsqueeze(-2) + column_lags(n_agents, cfg, slots).unsqueeze(-1) * back
            )
        near = slots if agent_pos is None else torch.cat((slots, agent_pos), dim=-2)
        tight = _edge_distance(near, obstacles).amin(-1, keepdim=True)  # [B, 1]
        w = ((cfg.column_clearance - tight) / cfg.column_blend).clamp(0.0, 1.0).unsqueeze(-1)
        slots = slots + w * _merge_step(column - slots, h, n_agents, cfg, column, agent_pos)
        rel = slots.unsqueeze(-2) - obstacles[:, :2]  # [B, N, M, 2]
        dist = torch.linalg.vector_norm(rel, dim=-1, keepdim=True).clamp_min(1e-6)
        safe = obstacles[:, 2:3].T.unsqueeze(-1) + cfg.slot_clearance
        out = (safe - dist).clamp_min(0.0)
        slots = slots + (out * rel / dist).sum(-2)
    return slots


def _merge_step(step, heading, n_agents: int, cfg: APFConfig, column, agent_pos) -> torch.Tensor:
    """``step`` ``[B, N, 2]`` (abreast slot -> column point) with the sideways part of the AUVs
    from column place ``cfg.merge_from_place`` on held back while they are still more than
    ``cfg.merge_distance`` ahead of their column point along the target's heading: they drop back
    beside the column first, then close in.  (AUVs can only fall back at about the target's
    speed, so two that close in from opposite sides at once meet before either has fallen back.)"""
    if agent_pos is None or cfg.merge_distance <= 0.0 or n_agents <= cfg.merge_from_place:
        return step
    u = torch.cat((torch.cos(heading), torch.sin(heading)), -1).unsqueeze(-2)  # [B, 1, 2]
    along = (step * u).sum(-1, keepdim=True) * u
    ahead = ((agent_pos - column) * u).sum(-1)  # [B, N] metres still to fall back
    gate = (1.0 - ahead / cfg.merge_distance).clamp(0.0, 1.0)
    held = column_ranks(n_agents, cfg, step.device) >= cfg.merge_from_place
    gate = torch.where(held, gate, torch.ones_like(gate)).unsqueeze(-1)
    return along + gate * (step - along)


def column_ranks(n_agents: int, cfg: APFConfig, device=None) -> torch.Tensor:
    """``[N]`` place of each AUV in the column (0: right behind the target), see
    :attr:`APFConfig.column_order`; ties go to the lower index."""
    idx = torch.arange(n_agents, device=device)
    if cfg.column_order == "index":
        return idx
    if cfg.column_order == "along_track":  # the slot furthest ahead first; ties to the lower index
        behind = -torch.cos(slot_angles(n_agents, cfg, device))  # along-track lag / slot_distance
        behind = torch.round(behind * 1e4)  # exact ties for mirrored slots
        return torch.argsort(torch.argsort(behind * n_agents + idx))
    off = (2 * idx - (n_agents - 1)).abs()  # twice the distance from the middle slot
    return torch.argsort(torch.argsort(off * n_agents + idx))


def column_lags(n_agents: int, cfg: APFConfig, like: torch.Tensor) -> torch.Tensor:
    """``[N]`` distance behind the target of each AUV in column formation."""
    rank = column_ranks(n_agents, cfg, like.device).to(like.dtype)
    return cfg.slot_distance + cfg.spacing * rank


def apf_velocity(
    pos,
    target_pos,
    target_vel,
    obstacles,
    cfg: APFConfig,
    slots=None,
    column=None,
    feedforward=None,
) -> torch.Tensor:
    """Desired world velocity ``[B, N, 2]`` of AUVs at ``pos`` ``[B, N, 2]``.

    Feed-forward (the slots' own velocity when given, else the target's) + attraction to
    the slot + repulsions, with the total clipped to ``v_max``.
    """
    n = pos.shape[-2]
    if slots is None:
        slots = tracking_slots(target_pos, target_vel, n, cfg, obstacles, column, pos)
    ff = target_vel.unsqueeze(-2) if feedforward is None else feedforward
    v = ff + cfg.k_attract * (slots - pos)
    if obstacles.numel():
        rel = pos.unsqueeze(-2) - obstacles[:, :2]  # [B, N, M, 2] away from the centre
        dist = torch.linalg.vector_norm(rel, dim=-1, keepdim=True).clamp_min(1e-6)
        edge = dist - obstacles[:, 2:3].T.unsqueeze(-1)
        push = ((cfg.obstacle_influence - edge) / cfg.obstacle_influence).clamp(0.0, None)
        v = v + cfg.k_obstacle * (push * rel / dist).sum(-2)
    rel = pos.unsqueeze(-2) - pos.unsqueeze(-3)  # [B, N, N, 2]: i - j
    dist = torch.linalg.vector_norm(rel, dim=-1, keepdim=True)
    d = dist.clamp_min(0.5)
    push = cfg.k_agent * ((cfg.spacing - d) / cfg.spacing).clamp(0.0, 1.0)
    push = push + cfg.k_agent_close * (1.0 / d - 1.0 / cfg.agent_close).clamp_min(0.0)
    push = push * (dist > 1e-6)  # no self-repulsion
    v = v + (push * rel / d).sum(-2)
    speed = torch.linalg.vector_norm(v, dim=-1, keepdim=True)
    return v * (cfg.v_max / speed.clamp_min(cfg.v_max))


def velocity_to_command(v_des, heading, cfg: APFConfig) -> torch.Tensor:
    """Turn a desired world velocity into FISHER's action ``[v, omega]`` ``[B, N, 2]``.

    Turn towards the velocity's direction, and slow down while badly misaligned.
    """
    err = wrap_angle(torch.atan2(v_des[..., 1], v_des[..., 0]) - heading)
    speed = torch.linalg.vector_norm(v_des, dim=-1) * torch.cos(err).clamp_min(0.0)
    omega = (cfg.k_heading * err).clamp(-cfg.omega_max, cfg.omega_max)
    return torch.stack((speed.clamp(0.0, cfg.v_max), omega), dim=-1)


class FormationField:
    """The APF field with memory: it remembers the target's recent track (a ring buffer of
    ``history`` steps), so column formation follows the path the target actually swam, and
    the last slots, whose velocity is the field's feed-forward.  Batched over ``[B, N]``;
    used at the real AUVs (:class:`~fisher_rl.experts.pursuit.PursuitPolicy`) or at the
    particles of :class:`ParticlePlanner`.
    """

    def __init__(self, obstacles: torch.Tensor, cfg: APFConfig, dt: float, history: int = 1024):
        self.obstacles, self.cfg, self.dt, self.history = obstacles, cfg, dt, history
        self.track: torch.Tensor | None = None  # [B, H, 2] ring buffer of target positions
        self.ptr = 0
        # the previous step's target position, velocity and column points: the feed-forward is the
        # slots' motion between that step and this one, at the current positions
        self.previous: tuple[torch.Tensor, torch.Tensor, torch.Tensor] | None = None
        self.fresh: torch.Tensor | None = None  # [B] envs whose episode just started

    def reset_where(self, mask: torch.Tensor, target_pos, target_vel) -> None:
        """``mask`` ``[B]``: envs starting a new episode (all on first use); their track
        memory starts as a straight line behind the target."""
        b, h = target_pos.shape[0], self.history
        if self.track is None or self.track.shape[0] != b:
            self.track = target_pos.new_zeros(b, h, 2)
            self.ptr, self.previous = 0, None
            mask = torch.ones(b, dtype=torch.bool, device=target_pos.device)
        self.fresh = (
            mask.clone()
            if self.fresh is None or self.fresh.shape != mask.shape
            else (self.fresh | mask)
        )
        if bool(mask.any()):
            # ring slot of "k steps ago"
            k = (self.ptr - torch.arange(h, device=target_pos.device)) % h
            ago = torch.arange(h, device=target_pos.device, dtype=target_pos.dtype)
            line = target_pos.unsqueeze(1) - self.dt * ago.view(1, h, 1) * target_vel.unsqueeze(1)
            filled = self.track.clone()
            filled[:, k] = line
            self.track = torch.where(mask.view(-1, 1, 1), filled, self.track)

    def state(self) -> dict:
        """The field's memory (track, its cursor, the previous step, the fresh envs) as tensors and
        plain values: what a checkpoint keeps so that a resumed run plans as
        the uninterrupted one."""
        prev = None if self.previous is None else [t.clone() for t in self.previous]
        return {
            "track": None if self.track is None else self.track.clone(),
            "ptr": int(self.ptr),
            "previous": prev,
            "fresh": None if self.fresh is None else self.fresh.clone(),
        }

    def load_state(self, state: dict) -> None:
        """Restore what :meth:`state` returned."""
        self.track, self.ptr, self.fresh = state["track"], int(state["ptr"]), state["fresh"]
        self.previous = None if state["previous"] is None else tuple(state["previous"])

    def column_points(self, target_vel: torch.Tensor, n_agents: int) -> torch.Tensor:
        """``[B, N, 2]``: where the target was ``column_lags`` metres of track ago."""
        speed = torch.hypot(target_vel[..., 0], target_vel[..., 1]).clamp_min(1e-3)  # [B]
        lags = column_lags(n_agents, self.cfg, target_vel)
        steps = (
            (lags.unsqueeze(0) / (speed.unsqueeze(-1) * self.dt))
            .round()
            .long()
            .clamp(0, self.history - 1)
        )
        idx = (self.ptr - steps) % self.history  # [B, N]
        return torch.gather(self.track, 1, idx.unsqueeze(-1).expand(-1, -1, 2))

    def velocity(self, pos, target_pos, target_vel) -> torch.Tensor:
        """Record the target and return the desired world velocity ``[B, N, 2]`` at ``pos``.

        The feed-forward is how far the slots moved because the *target* moved: both slot sets
        are taken at the current ``pos``. The slots also depend on ``pos`` (the column blend
        reads how close the AUVs are to an obstacle: about 12 m of slot per metre of AUV for
        the last AUV of a column of four), and differencing that part fed each step back into
        the next with a gain of about 12: the particles flipped at ``v_max`` every step
        (scenario 4, N = 3 and 4, as the column left the obstacles).
        """
        self.ptr = (self.ptr + 1) % self.history
        self.track[:, self.ptr] = target_pos
        n = pos.shape[-2]
        column = self.column_points(target_vel, n)
        slots = tracking_slots(target_pos, target_vel, n, self.cfg, self.obstacles, column, pos)
        if self.previous is None:
            ff = target_vel.unsqueeze(-2).expand_as(slots)
        else:
            before = tracking_slots(
                *self.previous[:2], n, self.cfg, self.obstacles, self.previous[2], pos
            )
            ff = (slots - before) / self.dt
        ff = torch.where(self.fresh.view(-1, 1, 1), target_vel.unsqueeze(-2), ff)
        self.previous, self.fresh = (
            (target_pos.clone(), target_vel.clone(), column),
            torch.zeros_like(self.fresh),
        )
        return apf_velocity(
            pos, target_pos, target_vel, self.obstacles, self.cfg, slots=slots, feedforward=ff
        )


class ParticlePlanner(FormationField):
    """The sim2sim planning world: one massless particle per AUV, moved by the APF field.

    No hydrodynamics: ``x <- x + dt * v_apf(x)``, with the speed capped at ``cfg.v_max``, then
    projected out of the ``cfg.particle_clearance`` band around obstacles
    (:func:`clear_of_obstacles`, a correction of at most ``v_max * dt`` per step, so a particle that
    starts inside the band leaves it smoothly).  The particles' positions and velocities are the
    points that the real AUVs then reach with the learned point-reaching policy.
    """

    def __init__(self, obstacles: torch.Tensor, cfg: APFConfig, dt: float, history: int = 1024):
        super().__init__(obstacles, cfg, dt, history)
        self.pos: torch.Tensor | None = None

    def reset_where(self, mask: torch.Tensor, auv_pos, target_pos, target_vel) -> None:
        """Particles of the masked envs start at the AUVs' own positions."""
        if self.pos is None or self.pos.shape != auv_pos.shape:
            self.pos = auv_pos.clone()
        else:
            self.pos = torch.where(mask.view(-1, 1, 1), auv_pos, self.pos)
        super().reset_where(mask, target_pos, target_vel)

    def state(self) -> dict:
        return {**super().state(), "pos": None if self.pos is None else self.pos.clone()}

    def load_state(self, state: dict) -> None:
        super().load_state(state)
        self.pos = state["pos"]

    def advance(self, target_pos, target_vel) -> tuple[torch.Tensor, torch.Tensor]:
        """Move every particle one step; returns their positions and velocities."""
        v = self.velocity(self.pos, target_pos, target_vel)
        new = clear_of_obstacles(
            self.pos + self.dt * v,
            self.obstacles,
            self.cfg.particle_clearance,
            max_step=self.cfg.v_max * self.dt,
        )
        v = (new - self.pos) / self.dt
        self.pos = new
        return self.pos, v
