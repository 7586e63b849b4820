"""Inner velocity controller: the policy's action ``[v, omega]`` becomes a force ``tau``.

FISHER's action is a velocity command, while the Fossen model takes forces, so an inner
loop must sit between them.  We use feedback linearisation of the surge and yaw equations:

    X = [C(nu) nu + D(nu) nu]_u + m11 * k_u * (v_cmd - u)
    N = [C(nu) nu + D(nu) nu]_r + m33 * k_r * (omega_cmd - r)

which turns them into first-order lags ``u_dot = k_u (v_cmd - u)`` and
``r_dot = k_r (omega_cmd - r)``.  Sway is unactuated and decays by its own (strong)
damping.  With the default gains ``k_u = 2 /s`` and ``k_r = 4 /s`` the time constants are
0.5 s and 0.25 s, and the discrete loop is stable for ``k * dt < 2`` (here <= 0.32 at
12.5 Hz, less with sub-steps).  Optional thrust limits model a saturated actuator.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from .dynamics import FossenParams, coriolis_force, damping_force

__all__ = ["ControllerGains", "velocity_controller"]


@dataclass
class ControllerGains:
    """Gains (1/s) and optional saturation of the surge force (N) and yaw moment (N m)."""

    k_u: float = 2.0
    k_r: float = 4.0
    max_surge_force: float | None = None
    max_yaw_moment: float | None = None

    def __post_init__(self) -> None:
        if self.k_u <= 0 or self.k_r <= 0:
            raise ValueError(f"controller gains must be > 0, got k_u={self.k_u}, k_r={self.k_r}")


def velocity_controller(
    nu: torch.Tensor, command: torch.Tensor, params: FossenParams, gains: ControllerGains
) -> torch.Tensor:
    """Force ``tau = [X, 0, N]`` tracking ``command = [v, omega]`` (shape ``[..., 2]``)."""
    comp = coriolis_force(nu, params) + damping_force(nu, params) + params.restoring(nu)
    x = comp[..., 0] + params.m11 * gains.k_u * (command[..., 0] - nu[..., 0])
    n = comp[..., 2] + params.m33 * gains.k_r * (command[..., 1] - nu[..., 2])
    if gains.max_surge_force is not None:
        x = x.clamp(-gains.max_surge_force, gains.max_surge_force)
    if gains.max_yaw_moment is not None:
        n = n.clamp(-gains.max_yaw_moment, gains.max_yaw_moment)
    return torch.stack((x, torch.zeros_like(x), n), dim=-1)
