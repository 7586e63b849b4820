"""3-DOF Fossen model of an AUV in the horizontal plane (paper eq. 1-4).

State per AUV: pose ``eta = [x, y, psi]`` in the world frame and body velocity
``nu = [u, v, r]`` (surge, sway, yaw rate).  The kinetic equation is

    M nu_dot + C(nu) nu + D(nu) nu + G(eta) = tau

with a diagonal inertia matrix ``M = diag(m11, m22, m33)`` (rigid body + added mass),
the rigid-body Coriolis/centripetal matrix of a diagonal 3-DOF model, linear plus
quadratic damping, and a restoring term that is zero at fixed depth (kept so a user can
add one).  Both equations are Euler-discretised (eq. 3-4) with optional sub-steps.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch

__all__ = ["FossenParams", "coriolis_force", "damping_force", "fossen_step", "wrap_angle"]


@dataclass
class FossenParams:
    """Hydrodynamic coefficients of one AUV class.

    Defaults are REMUS 100 values from Prestero (2001): rigid-body mass and yaw inertia plus
    added mass on the diagonal of ``M`` and quadratic damping coefficients (magnitudes, in
    kg/m and kg m^2); the linear damping follows Fossen's convention ``M / T`` with time
    constants of 20 s (surge, sway) and 5 s (yaw).
    """

    m11: float = 31.43  # m - X_udot = 30.51 + 0.93
    m22: float = 66.01  # m - Y_vdot = 30.51 + 35.5
    m33: float = 8.33  # I_z - N_rdot = 3.45 + 4.88
    d_lin_u: float = 31.43 / 20.0
    d_lin_v: float = 66.01 / 20.0
    d_lin_r: float = 8.33 / 5.0
    d_quad_u: float = 1.62
    d_quad_v: float = 1310.0
    d_quad_r: float = 94.0
    g_x: float = 0.0  # constant restoring force/moment (zero in the plane at fixed depth)
    g_y: float = 0.0
    g_psi: float = 0.0

    def __post_init__(self) -> None:
        for name in ("m11", "m22", "m33"):
            if not getattr(self, name) > 0:
                raise ValueError(f"FossenParams.{name} must be > 0, got {getattr(self, name)}")
        for name in ("d_lin_u", "d_lin_v", "d_lin_r", "d_quad_u", "d_quad_v", "d_quad_r"):
            if getattr(self, name) < 0:
                raise ValueError(f"FossenParams.{name} must be >= 0, got {getattr(self, name)}")

    def mass(self, like: torch.Tensor) -> torch.Tensor:
        """Diagonal of M as a tensor with the dtype/device of ``like``."""
        return like.new_tensor([self.m11, self.m22, self.m33])

    def d_lin(self, like: torch.Tensor) -> torch.Tensor:
        return like.new_tensor([self.d_lin_u, self.d_lin_v, self.d_lin_r])

    def d_quad(self, like: torch.Tensor) -> torch.Tensor:
        return like.new_tensor([self.d_quad_u, self.d_quad_v, self.d_quad_r])

    def restoring(self, like: torch.Tensor) -> torch.Tensor:
        return like.new_tensor([self.g_x, self.g_y, self.g_psi])


def wrap_angle(a: torch.Tensor) -> torch.Tensor:
    """Wrap angles to [-pi, pi)."""
    return torch.remainder(a + math.pi, 2.0 * math.pi) - math.pi


def coriolis_force(nu: torch.Tensor, params: FossenParams) -> torch.Tensor:
    """``C(nu) nu`` for a diagonal 3-DOF model.

    C(nu) = [[0, 0, -m22 v], [0, 0, m11 u], [m22 v, -m11 u, 0]], hence
    C(nu) nu = [-m22 v r, m11 u r, (m22 - m11) u v].
    """
    u, v, r = nu.unbind(-1)
    return torch.stack(
        (-params.m22 * v * r, params.m11 * u * r, (params.m22 - params.m11) * u * v), dim=-1
    )


def damping_force(nu: torch.Tensor, params: FossenParams) -> torch.Tensor:
    """``D(nu) nu`` with linear and quadratic terms, ``(D_l + D_q |nu|) nu``."""
    return (params.d_lin(nu) + params.d_quad(nu) * nu.abs()) * nu


def fossen_step(
    eta: torch.Tensor,
    nu: torch.Tensor,
    tau: torch.Tensor,
    params: FossenParams,
    dt: float,
) -> tuple[torch.Tensor, torch.Tensor]:
    """One explicit-Euler step of eq. 3-4.

    Args:
        eta: ``[..., 3]`` world pose ``[x, y, psi]``.
        nu: ``[..., 3]`` body velocity ``[u, v, r]``.
        tau: ``[..., 3]`` generalised force ``[X, Y, N]`` (``Y`` is zero for an
            underactuated AUV; the controller never commands it).
        dt: step length in seconds.

    Returns:
        The next ``(eta, nu)``; heading is wrapped to [-pi, pi).
    """
    psi = eta[..., 2]
    c, s = torch.cos(psi), torch.sin(psi)
    u, v, r = nu.unbind(-1)
    eta_dot = torch.stack((c * u - s * v, s * u + c * v, r), dim=-1)  # J(eta) nu, eq. 1
    force = tau - coriolis_force(nu, params) - damping_force(nu, params) - params.restoring(nu)
    nu_next = nu + dt * force / params.mass(nu)
    eta_next = eta + dt * eta_dot
    eta_next = torch.cat((eta_next[..., :2], wrap_angle(eta_next[..., 2:])), dim=-1)
    return eta_next, nu_next
